"""`ffdrake reproduce --out DIR`: Section VII of the paper, and the claims checked against it."""

from __future__ import annotations

import sys

from ffdrake.commands import add_output_arguments, output_dir, print_result


def register(sub) -> None:
    from ffdrake.visualize import add_view_arguments
    p = sub.add_parser("reproduce", help="run the paper's Section VII (both controllers, 6-DoF, null space) and check "
                                         "its claims (exit 1 if one fails)")
    p.add_argument("--out", required=True,
                   help="output folder (index.html, summary.json, figures, diagrams, one .npz per run)")
    p.add_argument("--duration", type=float, default=None,
                   help="override every run's duration [s] (a capture shortened below its own is its approach and "
                        "grasp only; claims that need a longer run fail)")
    p.add_argument("--overwrite", action="store_true", help="write into an existing non-empty folder")
    add_view_arguments(p)
    add_output_arguments(p)
    p.set_defaults(func=run)


def runs_table(summary: dict, results) -> str:
    """The runs, one line each: claims.RUN_METRICS' columns and the marks of the claims that read the run."""
    from ffdrake.claims import columns, marks_of_run
    from ffdrake.console import table
    cols = columns()
    rows = [[name, *(m.text(entry) for m in cols), marks_of_run(name, results)]
            for name, entry in summary["runs"].items()]
    return table(["run", *(m.column for m in cols), "claims"], rows)


def run(args) -> int:
    from ffdrake.claims import claims_table, evaluate, failure_line
    from ffdrake.report import finish_folder
    from ffdrake.reproduce import paper_runs, run_all
    from ffdrake.visualize import finish_live_view, start_live_view
    runs = paper_runs(duration_s=args.duration)
    out = output_dir(args.out, args.overwrite)
    live = start_live_view(args, out, next(iter(runs.values())))
    try:
        summary = run_all(out, runs=runs, progress=False if args.quiet else None)
        results = evaluate(summary)
        index = finish_folder(out, runs, title="ffdrake reproduce: the paper's Section VII", html_replays=args.html,
                              claims=results)
        text = (f"{runs_table(summary, results)}\n\n{claims_table(results)}\n\nresults in {out}; open {index}")
        print_result(args, text, {"out": str(out), "index": str(index),
                                  "claims": [r.as_dict() for r in results]})
    finally:
        finish_live_view(live)
    bad = failure_line(results)
    if bad:
        print(f"ffdrake reproduce: {bad}", file=sys.stderr)
        return 1
    return 0
