"""`ffdrake observer --out DIR`: the momentum-aware observer with a slow, late camera (docs/observer.md).

Without --sweep: the report of ffdrake.observer_report (summary.json, h_estimate.png, ee_error.png,
innovations.png). With --sweep: camera rate x latency x noise for the decoupling control and PD with uncertain
models (ffdrake.campaign.observer_sweep on the comparison's machinery; resumable): the comparison's files,
observer_sweep.csv and final_error_vs_latency.png.
"""

from __future__ import annotations

import sys

from ffdrake.atomic import jsonable
from ffdrake.commands import add_output_arguments, print_result
from ffdrake.console import MISSING, quantity, significant, stop, table


def _floats(text: str, option: str) -> list[float]:
    from ffdrake.errors import UsageError
    try:
        vals = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise UsageError(f"{option} {text!r}: give comma-separated numbers.") from None
    if not vals or any(v < 0 for v in vals):
        raise UsageError(f"{option} {text!r}: give comma-separated numbers >= 0.")
    return vals


def register(sub) -> None:
    from ffdrake.campaign import observer_sweep as osw
    from ffdrake.commands.montecarlo import add_executor_options
    p = sub.add_parser("observer", help="the momentum-aware observer with a slow, late camera: the report, or "
                                        "(--sweep) camera rate x latency x noise with uncertain models")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--scenario", default=osw.DEFAULT_SCENARIO,
                   help=f"scenario with observer.enabled (default {osw.DEFAULT_SCENARIO})")
    p.add_argument("--sweep", action="store_true", help="run the sweep instead of the report")
    p.add_argument("--rates", default=",".join(f"{x:g}" for x in osw.RATES_HZ), help="camera rates [Hz]")
    p.add_argument("--latencies-ms", default=",".join(f"{x:g}" for x in osw.LATENCIES_MS), help="latencies [ms]")
    p.add_argument("--noise", default=",".join(f"{x:g}" for x in osw.NOISE_FACTORS),
                   help="noise factors on the scenario's camera and encoder noise")
    p.add_argument("--n", type=int, default=20, help="uncertain models per case (default 20, the paper's)")
    p.add_argument("--duration", type=float, default=0.0, help="simulated time per run [s] (0 = the scenario's)")
    p.add_argument("--seed", type=int, default=0, help="seed of the members' models and noise")
    add_executor_options(p)
    p.add_argument("--resume", action="store_true", help="keep the runs on disk, compute only the missing ones")
    p.add_argument("--overwrite", action="store_true", help="write into an existing non-empty folder")
    add_output_arguments(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from ffdrake.commands import output_dir
    from ffdrake.errors import ScenarioError
    from ffdrake.scenario import load_scenario
    scenario = load_scenario(args.scenario)
    if not scenario.observer.enabled:
        raise ScenarioError(f"--scenario {args.scenario}: observer.enabled is false; give a scenario with the observer "
                            "(e.g. paper_sec7_camera30hz).")
    if not args.sweep:
        from ffdrake.observer_report import write_report
        out = output_dir(args.out, args.overwrite)
        s = write_report(out, scenario)
        print_result(args, report_table(s) + f"\nPD / decoupling RMS error: {significant(s['pd_over_decoupling_rms'])}"
                     f"\nwritten to {out} (summary.json, h_estimate.png, ee_error.png, innovations.png)",
                     jsonable({"out": str(out), "pd_over_decoupling_rms": s["pd_over_decoupling_rms"],
                               **{k: v["rms_error_after_settled_mm"] for k, v in s["runs"].items()},
                               "runs": s["runs"]}))
        return 0
    from ffdrake.campaign import compare as cmp
    from ffdrake.campaign import observer_sweep as osw
    from ffdrake.commands.montecarlo import campaign_out, make_executor
    from ffdrake.errors import CampaignError
    if args.resume and args.overwrite:
        raise CampaignError("give --resume (continue) or --overwrite (start afresh), not both.")
    if args.n < 0:
        raise CampaignError(f"--n {args.n}: give the number of uncertain models (>= 0).")
    levels = osw.observer_levels(scenario, rates_hz=_floats(args.rates, "--rates"),
                                 latencies_ms=_floats(args.latencies_ms, "--latencies-ms"),
                                 noise_factors=_floats(args.noise, "--noise"))
    out = campaign_out(args)
    with make_executor(args) as (executor, where):
        print(f"observer sweep: 2 controllers x {len(levels)} levels x (1 + {args.n}) runs, on {where}",
              file=sys.stderr)
        summary = cmp.run_comparison(out, scenario=scenario, n=args.n, duration_s=args.duration, seed=args.seed,
                                     levels=levels, controllers=("decoupling", "pd"), executor=executor,
                                     resume=args.resume, progress=not args.quiet)
    rows = osw.write_sweep(out, summary, levels)
    print_result(args, sweep_table(rows) + f"\n{summary['runs']} runs, {summary['lost']} lost, "
                 f"{quantity(summary['wall_s'], 's')} of wall time\nwritten to {out} (observer_sweep.csv, "
                 "observer_sweep.json, final_error_vs_latency.png; the comparison's files)",
                 jsonable({"out": str(out), "cases": len(rows), "runs": summary["runs"], "lost": summary["lost"],
                           "wall_s": round(summary["wall_s"], 1), "rows": rows}))
    return 3 if summary["lost"] else 0


def report_table(s: dict) -> str:
    """One row per run of the observer's report (observer_report.summary): the EE error once settled (RMS) and at
    the end [mm], the estimate of h (its largest relative error from h_t_s on, when it first stays below 1 %), the
    stop."""
    rows = [[name, quantity(r["rms_error_after_settled_mm"], "mm"), quantity(r["final_error_mm"], "mm"),
             significant(r.get("h_error_rel_after_h_t")), quantity(r.get("t_h_error_below_1pc_s"), "s"),
             stop(r["stop_reason"], r["t_stop_s"])] for name, r in s["runs"].items()]
    return table(["run", f"RMS error after {s['settled_t_s']:g} s", "final error",
                  f"h rel. error after {s['h_t_s']:g} s", "h within 1 % from", "stop"], rows)


def sweep_table(rows: list[dict]) -> str:
    """One row per case of the sweep (observer_sweep.sweep_rows): camera rate, latency, noise factor, controller,
    the nominal's final error [mm] and status, the members' median and largest final error [mm], the failed
    members, the decoupling control's advantage over PD."""
    return table(["camera", "latency", "noise", "controller", "nominal final error", "nominal", "members median",
                  "members max", "failed", "advantage over PD"],
                 [[quantity(r["camera_hz"], "Hz"), quantity(r["latency_ms"], "ms"),
                   f"x{r['noise_factor']:g}",
                   r["controller"], quantity(r["nominal_final_error_mm"], "mm"), str(r["nominal_status"]),
                   quantity(r["members_final_error_median_mm"], "mm"), quantity(r["members_final_error_max_mm"], "mm"),
                   significant(r["failed"]), r["advantage_over_pd"] or MISSING] for r in rows])
