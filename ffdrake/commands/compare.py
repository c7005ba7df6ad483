"""`ffdrake compare --out DIR`: the decoupling control, PD (49) and feedback linearization on the same plant, with the
nominal model, uncertain models, sensor noise and delay (ffdrake.campaign.compare, docs/compare.md)."""

from __future__ import annotations

import sys

from ffdrake.atomic import jsonable
from ffdrake.commands import add_output_arguments, print_result
from ffdrake.console import MISSING, quantity, significant, table

QUICK_MEMBERS = 2


def register(sub) -> None:
    from ffdrake.commands.montecarlo import add_executor_options
    from ffdrake.campaign.compare import CONTROLLERS, DEFAULT_DURATION_S, DEFAULT_SCENARIO, QUICK_DURATION_S
    p = sub.add_parser("compare", help="compare the decoupling control, PD and feedback linearization "
                                       "(uncertain models, sensor noise, delay)",
                       description="Run each controller at each sensor level (the nominal model and uncertain "
                                   "models) and write compare.csv, compare.json, compare_runs.csv, the plots "
                                   "compare_*.png and one campaign folder per case (cases/LEVEL/CONTROLLER) into "
                                   "--out. See docs/compare.md.")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--scenario", default=DEFAULT_SCENARIO,
                   help=f"base scenario YAML file or packaged name (default {DEFAULT_SCENARIO})")
    p.add_argument("--n", type=int, default=None,
                   help="uncertain models at the ideal level (default 20, the paper's; --quick: "
                        f"{QUICK_MEMBERS}); the other levels run at most their own few")
    p.add_argument("--duration", type=float, default=None,
                   help=f"simulated time per run [s] (default {DEFAULT_DURATION_S:g}; --quick: "
                        f"{QUICK_DURATION_S:g}; 0 = the scenario's duration_s)")
    p.add_argument("--seed", type=int, default=0,
                   help="seed: member k's model from member_seed(seed, k), its sensor noise from noise_seed(seed, k)")
    p.add_argument("--quick", action="store_true",
                   help="a reduced comparison: levels ideal, sampled, delay_1ms, noise_1e-04m; "
                        f"{QUICK_MEMBERS} members; {QUICK_DURATION_S:g} s")
    p.add_argument("--levels", default=None,
                   help="comma-separated level names to run (default all; see docs/compare.md)")
    p.add_argument("--controllers", default=",".join(CONTROLLERS), help="comma-separated subset of "
                                                                         f"{','.join(CONTROLLERS)}")
    add_executor_options(p)
    p.add_argument("--max-wall", type=float, default=None,
                   help="wall-clock limit per run [s] (a run past it is recorded as stopped, 'wall limit')")
    p.add_argument("--resume", action="store_true", help="keep the runs on disk, compute only the missing ones")
    p.add_argument("--overwrite", action="store_true", help="start afresh in an existing non-empty folder")
    add_output_arguments(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from ffdrake.campaign import compare as cmp
    from ffdrake.campaign.records import PAPER_MEMBERS
    from ffdrake.campaign.sensor_levels import default_levels, quick_levels, select_levels
    from ffdrake.commands.montecarlo import campaign_out, make_executor
    from ffdrake.errors import CampaignError
    from ffdrake.scenario import load_scenario
    if args.resume and args.overwrite:
        raise CampaignError("give --resume (continue) or --overwrite (start afresh), not both.")
    scenario = load_scenario(args.scenario)
    n = args.n if args.n is not None else (QUICK_MEMBERS if args.quick else PAPER_MEMBERS)
    duration = args.duration if args.duration is not None else (cmp.QUICK_DURATION_S if args.quick
                                                                 else cmp.DEFAULT_DURATION_S)
    if n < 0:
        raise CampaignError(f"--n {n}: give the number of uncertain models (>= 0).")
    if duration < 0:
        raise CampaignError(f"--duration {duration}: give a time > 0 [s] (0 = the scenario's duration_s).")
    levels = quick_levels() if args.quick else default_levels(gains=scenario.gains)
    levels = select_levels(levels, [x.strip() for x in args.levels.split(",") if x.strip()]
                               if args.levels else None)
    controllers = [x.strip() for x in args.controllers.split(",") if x.strip()]
    bad = [c for c in controllers if c not in cmp.CONTROLLERS]
    if bad or not controllers:
        raise CampaignError(f"--controllers {args.controllers!r}: choose from {','.join(cmp.CONTROLLERS)}.")
    out = campaign_out(args)
    with make_executor(args) as (executor, where):  # on Ctrl-C run_campaigns says what is kept, then cli.main
        print(f"compare: {len(controllers)} controllers x {len(levels)} levels, {n} uncertain models at the "
              f"ideal level, {duration:g} s per run, on {where}", file=sys.stderr)
        summary = cmp.run_comparison(out, scenario=scenario, n=n, duration_s=duration, seed=args.seed,
                                     levels=levels, controllers=controllers, executor=executor,
                                     resume=args.resume, progress=not args.quiet, max_wall_s=args.max_wall)
    print_result(args, summary_text(summary) + f"\nwritten to {out} (compare.csv, compare.json, compare_runs.csv, "
                 "compare_*.png, cases/LEVEL/CONTROLLER)",
                 jsonable({"out": str(out), "runs": summary["runs"], "lost": summary["lost"],
                           "wall_s": round(summary["wall_s"], 1), "cases": summary["cases"],
                           "findings": summary["findings"]}))
    if summary["lost"]:
        print(f"compare: {summary['lost']} run(s) were lost (a worker died); rerun with --resume.", file=sys.stderr)
        return 3
    return 0


def cases_table(cases: list[dict]) -> str:
    """One row per case (compare_tables.CASE_COLUMNS): the nominal's final error [mm], the members' median and
    largest final error [mm], the worst deviation from the nominal [mm], the nominal's torque peak over the run and
    late in it [N m], its time of leaving Q [s], the runs done and failed, the stops by kind."""
    return table(["level", "controller", "final error", "members median", "members max", "worst deviation",
                  "peak tau", "late peak tau", "leave Q", "runs", "failed", "stops"],
                 [[r["level"], r["controller"], quantity(r["nominal_final_error_mm"], "mm"),
                   quantity(r["members_final_error_median_mm"], "mm"), quantity(r["members_final_error_max_mm"], "mm"),
                   quantity(r["worst_deviation_mm"], "mm"), quantity(r["nominal_peak_tau_Nm"], "N m"),
                   quantity(r["nominal_peak_tau_late_Nm"], "N m"), quantity(r["nominal_t_leave_Q_s"], "s"),
                   significant(r["runs_done"]), significant(r["failed"]), r["stop_reasons"] or MISSING]
                  for r in cases])


def summary_text(summary: dict) -> str:
    """The cases' table, then per level the decoupling control's advantage over PD (the verdict and the ratio of
    their median final errors) and the first level of each family where it is lost."""
    fnd = summary["findings"]
    text = cases_table(summary["cases"])
    if fnd["advantage"]:
        text += "\n\n" + table(["level", "decoupling vs PD", "PD / decoupling final error"],
                                [[lv, a["verdict"], significant(a.get("ratio_pd_over_decoupling"))]
                                 for lv, a in fnd["advantage"].items()])
    lost = [f"{family}: {lv or 'never'}" for family, lv in fnd["advantage_lost_at"].items()]
    return text + ("\nadvantage lost first at: " + "; ".join(lost) if lost else "")
