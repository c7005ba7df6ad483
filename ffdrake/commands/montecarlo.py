"""`ffdrake montecarlo --out DIR`: robustness campaigns with uncertain controller models (Fig. 6), sweeps of one
scenario parameter, and (--capture) the capture campaign over tumble rate and servicer momentum
(ffdrake.campaign.capture_campaign), on a local process pool or a Dask cluster (see docs/campaigns.md)."""

from __future__ import annotations

import contextlib
import sys
from pathlib import Path

from ffdrake.atomic import jsonable
from ffdrake.commands import add_output_arguments, output_dir, print_result, resume_dir
from ffdrake.console import quantity, significant, stop, table

DEFAULT_SCENARIO = "paper_sec7"
CAPTURE_SCENARIO = "capture_tumbling"
CAMPAIGN_DURATION_S = 15.0  # s: Fig. 6 is a step response; the nominal error is < 0.01 mm from t = 8 s


def register(sub) -> None:
    p = sub.add_parser("montecarlo", help="robustness campaign: N uncertain controller models (Fig. 6), or a sweep",
                       description="Run the nominal response and N members whose controller and estimator use a "
                                   "randomly perturbed model (the plant stays nominal); write members/*.json, "
                                   "members.csv, summary.json and envelope.png into --out.")
    p.add_argument("--scenario", default=None,
                   help=f"scenario YAML file or packaged name (default {DEFAULT_SCENARIO}; with --capture "
                        f"{CAPTURE_SCENARIO})")
    p.add_argument("--n", type=int, default=20, help="members (default 20, the paper's)")
    p.add_argument("--seed", type=int, default=0, help="campaign seed; member k is seeded by SeedSequence(seed, k)")
    add_executor_options(p)
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--resume", action="store_true", help="keep the members on disk, compute only the missing ones")
    p.add_argument("--overwrite", action="store_true", help="start afresh in an existing non-empty folder")
    p.add_argument("--duration", type=float, default=None,
                   help=f"simulated time per member [s] (default {CAMPAIGN_DURATION_S:g} s: the step response of "
                        "Fig. 6, whose nominal error is below 0.01 mm after 8 s; with --capture the scenario's; 0 = "
                        "the scenario's duration_s)")
    p.add_argument("--sweep", metavar="KEY=v1,v2,...", default=None,
                   help="a campaign per value of one scenario field, e.g. momentum_scale=0,0.5,1,2, "
                        "gains.D_n=10,40, control_rate_hz=2000,4000 (folders OUT/KEY=VALUE)")
    p.add_argument("--capture", action="store_true",
                   help="the capture campaign: a campaign per (--rates, --momenta) case in OUT/rate=R_momentum=K, "
                        "the plant's target inertia perturbed too; OUT/capture_cases.csv, capture_summary.json, "
                        "capture_envelope.png")
    p.add_argument("--rates", default="1,2,3,5", help="--capture: target tumble rates [deg/s] (default 1,2,3,5)")
    p.add_argument("--momenta", default="0,0.5,1",
                   help="--capture: momentum_scale values, the servicer's initial momentum times the scenario's "
                        "(default 0,0.5,1)")
    p.add_argument("--mass-uncertainty", type=float, default=0.10, help="mass factor U(1-u, 1+u) (default 0.1)")
    p.add_argument("--inertia-uncertainty", type=float, default=0.40,
                   help="principal-moment factors U(1-u, 1+u) (default 0.4)")
    p.add_argument("--com-uncertainty", type=float, default=0.40,
                   help="CoM-offset factor U(1-u, 1+u), per body (default 0.4)")
    p.add_argument("--com-abs-mm", type=float, default=0.0,
                   help="additive CoM offset U(-a, a) per axis [mm] for bodies whose CoM is at their frame "
                        "origin (the base, link 7), where a factor does nothing (default 0)")
    add_output_arguments(p)
    p.set_defaults(func=run)


def add_executor_options(p) -> None:
    """The options choosing where the runs go (--workers, --dask-local, --scheduler; see make_executor)."""
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None,
                       help="local process pool of W workers (default: all cores; 0 = serial in this process)")
    where.add_argument("--dask-local", type=int, metavar="W", default=None,
                       help="start a dask.distributed LocalCluster of W single-threaded workers")
    where.add_argument("--scheduler", metavar="ADDRESS", default=None,
                       help="run on the Dask scheduler at tcp://HOST:PORT (workers need ffdrake installed)")


def campaign_out(args) -> Path:
    """--out: with --resume the campaign's existing folder (resume_dir), else a new or empty one (output_dir)."""
    return resume_dir(args.out) if args.resume else output_dir(args.out, args.overwrite)


@contextlib.contextmanager
def make_executor(args):
    """The executor the options ask for (closed on exit)."""
    from ffdrake.campaign import executors
    from ffdrake.errors import CampaignError
    if args.dask_local is not None:
        with executors.dask_executor(local_workers=args.dask_local) as ex:
            yield ex, f"Dask LocalCluster, {args.dask_local} workers"
    elif args.scheduler is not None:
        with executors.dask_executor(scheduler=args.scheduler) as ex:
            yield ex, f"Dask scheduler {args.scheduler}"
    elif args.workers == 0:
        yield executors.SerialExecutor(), "serial"
    else:
        if args.workers is not None and args.workers < 0:
            raise CampaignError(f"--workers {args.workers}: give a number of workers >= 0.")
        ex = executors.process_pool(args.workers)
        try:
            yield ex, f"process pool, {ex._max_workers} workers"
        finally:
            ex.shutdown(wait=True, cancel_futures=True)


def run(args) -> int:
    from ffdrake.campaign import records, runner, sweeps
    from ffdrake.campaign.perturbation import Uncertainty
    from ffdrake.campaign.summary import PAPER_WORST_DEVIATION_MM
    from ffdrake.errors import CampaignError
    from ffdrake.scenario import load_scenario, with_changes
    if args.resume and args.overwrite:
        raise CampaignError("give --resume (continue) or --overwrite (start afresh), not both.")
    if args.capture:
        return run_capture(args)
    scenario = load_scenario(args.scenario or DEFAULT_SCENARIO)
    duration = CAMPAIGN_DURATION_S if args.duration is None else args.duration
    if duration < 0:
        raise CampaignError(f"--duration {duration}: give a time > 0 [s] (0 = the scenario's duration_s).")
    if duration > 0:
        scenario = with_changes(scenario, duration_s=duration)
    unc = Uncertainty(mass=args.mass_uncertainty, inertia=args.inertia_uncertainty, com=args.com_uncertainty,
                      com_abs_m=args.com_abs_mm * 1e-3)
    out = Path(args.out)
    plan = dict(n=args.n, seed=args.seed, uncertainty=unc)
    if args.sweep:
        key, values = sweeps.parse_sweep(args.sweep)
        camps = sweeps.sweep_campaigns(scenario, out, key, values, **plan)
    else:
        camps = [records.Campaign(scenario, out, **plan)]
    for c in camps:
        c.tasks()  # fail early on a missing model file
    campaign_out(args)  # the folder last: nothing is created for a campaign refused above
    if args.overwrite and not args.resume:
        _clear(out, camps)
    with make_executor(args) as (executor, where):  # on Ctrl-C run_campaigns says what is kept, then cli.main
        print(f"montecarlo: {len(camps)} campaign(s) x ({args.n} members + nominal), "
              f"{scenario.duration_s:g} s each, on {where}", file=sys.stderr)
        how = dict(executor=executor, resume=args.resume, progress=not args.quiet)
        if args.sweep:
            sums = sweeps.run_sweep(scenario, out, key, values, **plan, **how)["campaigns"]
        else:
            sums = runner.run_campaigns(camps, **how)
    results = [campaign_result(c.label or out.name, c.out, s) for c, s in zip(camps, sums)]
    missing = sum(r["missing"] for r in results)
    if missing:
        print(f"montecarlo: {missing} member(s) were lost (a worker died or the pool broke); rerun with --resume "
              "to compute only those.", file=sys.stderr)
    print_result(args, campaigns_table(results) + f"\nthe paper's worst deviation (Fig. 6): "
                 f"{quantity(PAPER_WORST_DEVIATION_MM, 'mm')}\nwritten to {out} (summary.json, members.csv, "
                 f"envelope.png{' per campaign' if args.sweep else ''})",
                 jsonable({"out": str(out), "sweep": bool(args.sweep),
                           "paper_worst_deviation_mm": PAPER_WORST_DEVIATION_MM, "campaigns": results}))
    return 3 if missing else 0


def run_capture(args) -> int:
    """`ffdrake montecarlo --capture`: the capture campaign (ffdrake.campaign.capture_campaign)."""
    from ffdrake.campaign import capture_campaign as cc
    from ffdrake.campaign.perturbation import Uncertainty
    from ffdrake.errors import CampaignError
    from ffdrake.scenario import load_scenario, with_changes
    if args.sweep:
        raise CampaignError("--capture sweeps rate and momentum (--rates, --momenta); leave out --sweep.")
    scenario = load_scenario(args.scenario or CAPTURE_SCENARIO)
    if args.duration is not None and args.duration < 0:
        raise CampaignError(f"--duration {args.duration}: give a time > 0 [s] (0 = the scenario's duration_s).")
    if args.duration:
        scenario = with_changes(scenario, duration_s=args.duration)
    rates, momenta = _numbers("--rates", args.rates), _numbers("--momenta", args.momenta)
    unc = Uncertainty(mass=args.mass_uncertainty, inertia=args.inertia_uncertainty, com=args.com_uncertainty,
                      com_abs_m=args.com_abs_mm * 1e-3)
    out = Path(args.out)
    plan = dict(n=args.n, seed=args.seed, uncertainty=unc)
    camps = cc.capture_campaigns(scenario, out, rates, momenta, **plan)
    for c in camps:
        c.tasks()  # fail early on a missing model file
    campaign_out(args)
    if args.overwrite and not args.resume:
        _clear(out, camps)
        for c in camps:
            for name in cc.CASE_FILES:
                (c.out / name).unlink(missing_ok=True)
        for name in cc.CAPTURE_FILES:
            (out / name).unlink(missing_ok=True)
    with make_executor(args) as (executor, where):
        print(f"montecarlo --capture: {len(camps)} case(s) x ({args.n} members + nominal), "
              f"{scenario.duration_s:g} s each, on {where}", file=sys.stderr)
        summary = cc.run_capture(scenario, out, rates, momenta, **plan, executor=executor, resume=args.resume,
                                 progress=not args.quiet)
    cases = [capture_result(row) for row in summary["cases"]]
    missing = sum(r["missing"] for r in cases)
    if missing:
        print(f"montecarlo: {missing} member(s) were lost (a worker died or the pool broke); rerun with --resume "
              "to compute only those.", file=sys.stderr)
    print_result(args, capture_table(cases) + f"\nwritten to {out} ({', '.join(cc.CAPTURE_FILES)}; a folder per "
                 "case)", jsonable({"out": str(out), "capture": True, "cases": cases}))
    return 3 if missing else 0


def _numbers(option: str, text: str) -> list[float]:
    """'1,2,3' -> [1.0, 2.0, 3.0]; refuses text that is not a list of numbers."""
    from ffdrake.errors import CampaignError
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:  # float() refuses text that is not a number
        raise CampaignError(f"{option} {text!r}: give numbers separated by commas (e.g. 1,2,3).") from None
    if not values:
        raise CampaignError(f"{option} {text!r}: give at least one number.")
    return values


def campaign_result(label: str, folder: Path, s: dict) -> dict:
    """The figures of a campaign's summary (runner.run_campaigns) that `montecarlo` reports [mm, s]."""
    nom = s["nominal"] or {}
    return {"campaign": label, "folder": str(folder), "worst_deviation_mm": s["worst_deviation_mm"],
            "worst_member": s["worst_member"], "median_deviation_mm": s["median_deviation_mm"],
            "failed": s["failed"], "missing": len(s["missing"]),
            "worst_deviation_mm_all": s["worst_deviation_mm_all"] if s["failed"] else None,
            "worst_member_all": s["worst_member_all"] if s["failed"] else None,
            "median_deviation_mm_all": s["median_deviation_mm_all"] if s["failed"] else None,
            "nominal_final_error_mm": nom.get("final_error_mm"), "nominal_stop_reason": nom.get("stop_reason"),
            "nominal_t_stop_s": nom.get("t_stop")}


def campaigns_table(results: list[dict]) -> str:
    """One row per campaign: the members' deviation from the nominal response (worst, its member, median), the
    nominal's final error and stop, the failed and missing members; with failed members, the worst deviation over
    the time they ran too."""
    with_failed = any(r["failed"] for r in results)
    headers = ["campaign", "worst deviation", "member", "median deviation", "nominal final error", "nominal stop",
               "failed", "missing"] + (["worst with failed", "member"] if with_failed else [])
    rows = [[r["campaign"], quantity(r["worst_deviation_mm"], "mm"), significant(r["worst_member"]),
             quantity(r["median_deviation_mm"], "mm"), quantity(r["nominal_final_error_mm"], "mm"),
             stop(r["nominal_stop_reason"], r["nominal_t_stop_s"]), str(r["failed"]), str(r["missing"])]
            + ([quantity(r["worst_deviation_mm_all"], "mm"), significant(r["worst_member_all"])] if with_failed else [])
            for r in results]
    return table(headers, rows)


def capture_result(row: dict) -> dict:
    """The figures of a capture case's row (capture_campaign.run_capture) that `montecarlo --capture` reports."""
    from ffdrake.campaign import capture_campaign as cc
    return {"case": row["folder"], "captured_share": row["captured_share"], "detumbled_share": row["detumbled_share"],
            "done": row["done"], "missing": row["missing"],
            "failed": {k: row[cc.failure_column(k)] for k in cc.FAILURES if row[cc.failure_column(k)]}}


def capture_table(cases: list[dict]) -> str:
    """One row per capture case: the shares of members captured and at rest [%], of how many, the failures by
    kind, the missing members."""
    rows = [[r["case"], _percent(r["captured_share"]), _percent(r["detumbled_share"]), str(r["done"]),
             ", ".join(f"{k} {v}" for k, v in r["failed"].items()) or "none", str(r["missing"])] for r in cases]
    return table(["case", "captured", "at rest", "members", "failed", "missing"], rows)


def _percent(share) -> str:
    return quantity(None if share is None else 100 * share, "%")


def _clear(out: Path, camps) -> None:
    """--overwrite: remove what a campaign writes (and nothing else) before starting afresh."""
    from ffdrake.campaign.records import MEMBERS_DIR, OUTPUT_FILES
    from ffdrake.campaign.sweeps import SWEEP_FILES
    for c in camps:
        for name in OUTPUT_FILES:
            (c.out / name).unlink(missing_ok=True)
        mdir = c.out / MEMBERS_DIR
        if mdir.is_dir():
            for p in list(mdir.glob("*.json")) + list(mdir.glob(".*.tmp")):
                p.unlink()
    for name in SWEEP_FILES:
        (out / name).unlink(missing_ok=True)
