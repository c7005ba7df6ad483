"""`ffdrake run SCENARIO.yaml --out DIR`: one scenario file."""

from __future__ import annotations

from pathlib import Path


def register(sub) -> None:
    p = sub.add_parser("run", help="run one scenario file")
    p.add_argument("scenario", help="scenario YAML file (or a packaged name, e.g. paper_sec7)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--overwrite", action="store_true", help="write into an existing non-empty folder")
    p.set_defaults(func=run)


def run(args) -> int:
    from ffdrake.commands import output_dir
    from ffdrake.reproduce import run_all
    from ffdrake.scenario import load_scenario
    scenario = load_scenario(args.scenario)
    out = output_dir(args.out, args.overwrite)
    name = Path(args.scenario).stem
    summary = run_all(out, runs={name: scenario})
    s = summary["runs"][name]
    print(f"{name}: stop {s['t_stop']:.2f} s ({s['stop_reason']}); results in {out}")
    return 0
