"""`ffdrake reproduce --out DIR`: Section VII of the paper."""

from __future__ import annotations

import json

from ffdrake.commands import output_dir


def register(sub) -> None:
    from ffdrake.visualize import add_view_arguments
    p = sub.add_parser("reproduce", help="run the paper's Section VII (both controllers, 6-DoF, null space)")
    p.add_argument("--out", required=True,
                   help="output folder (index.html, summary.json, figures, diagrams, one .npz per run)")
    p.add_argument("--duration", type=float, default=None,
                   help="override every run's duration [s] (a capture shortened below its own is its approach and "
                        "grasp only)")
    p.add_argument("--overwrite", action="store_true", help="write into an existing non-empty folder")
    add_view_arguments(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from ffdrake.report import finish_folder
    from ffdrake.reproduce import paper_runs, run_all
    from ffdrake.visualize import finish_live_view, start_live_view
    runs = paper_runs(duration_s=args.duration)
    out = output_dir(args.out, args.overwrite)
    live = start_live_view(args, out, next(iter(runs.values())))
    try:
        summary = run_all(out, runs=runs)
        index = finish_folder(out, runs, title="ffdrake reproduce: the paper's Section VII", html_replays=args.html)
        for name, s in summary["runs"].items():
            print(f"{name:22s} stop {s['t_stop']:6.2f} s  error at 10 s: {s['error_mm_at']['10']} mm  "
                  f"({s['stop_reason']})")
        print(json.dumps({"out": str(out), "index": str(index)}))
    finally:
        finish_live_view(live)
    return 0
