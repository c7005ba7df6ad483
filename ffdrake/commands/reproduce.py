"""`ffdrake reproduce --out DIR`: Section VII of the paper."""

from __future__ import annotations

import json

from ffdrake.commands import output_dir


def register(sub) -> None:
    p = sub.add_parser("reproduce", help="run the paper's Section VII (both controllers, 6-DoF, null space)")
    p.add_argument("--out", required=True, help="output folder (summary.json, figures, one .npz per run)")
    p.add_argument("--duration", type=float, default=None, help="override every run's duration [s]")
    p.add_argument("--overwrite", action="store_true", help="write into an existing non-empty folder")
    p.set_defaults(func=run)


def run(args) -> int:
    from ffdrake.reproduce import paper_runs, run_all
    out = output_dir(args.out, args.overwrite)
    summary = run_all(out, runs=paper_runs(duration_s=args.duration))
    for name, s in summary["runs"].items():
        print(f"{name:22s} stop {s['t_stop']:6.2f} s  error at 10 s: {s['error_mm_at']['10']} mm  "
              f"({s['stop_reason']})")
    print(json.dumps({"out": str(out)}))
    return 0
