"""`ffdrake diagram SCENARIO.yaml --out DIR`: the scenario's Diagram as .dot (always), .svg and .png (Graphviz)."""

from __future__ import annotations

import sys
from pathlib import Path


def register(sub) -> None:
    from ffdrake.visualize import DIAGRAM_DEPTH
    p = sub.add_parser("diagram", help="render a scenario's block diagram (.dot, and .svg/.png with Graphviz)")
    p.add_argument("scenario", nargs="*", help="scenario YAML files (or packaged names, e.g. paper_sec7)")
    p.add_argument("--all", action="store_true", help="every packaged scenario (ffdrake/scenarios/*.yaml)")
    p.add_argument("--out", required=True, help="output folder (NAME.dot, NAME.svg, NAME.png)")
    p.add_argument("--depth", type=int, default=DIAGRAM_DEPTH,
                   help=f"nesting depth shown (default {DIAGRAM_DEPTH}: every block with its ports)")
    p.add_argument("--overwrite", action="store_true", help="write into an existing non-empty folder")
    p.set_defaults(func=run)


def render_scenarios(scenarios: dict, out: Path, *, depth: int) -> list:
    """Render each scenario's diagram into `out` as STEM.dot/.svg/.png; returns the DiagramFiles."""
    from ffdrake.scenario import build_diagram
    from ffdrake.visualize import render_diagram
    return [render_diagram(build_diagram(s).diagram, out, stem, max_depth=depth) for stem, s in scenarios.items()]


def run(args) -> int:
    from ffdrake.commands import output_dir
    from ffdrake.errors import UsageError
    from ffdrake.scenario import load_scenario, packaged_scenarios
    names = list(args.scenario) + ([str(p) for p in packaged_scenarios().values()] if args.all else [])
    if not names:
        raise UsageError("give a scenario file (or a packaged name) or --all.")
    if args.depth < 0:
        raise UsageError(f"--depth is {args.depth}; give 0 or more.")
    scenarios = {Path(n).stem: load_scenario(n) for n in names}  # all validated before anything is written
    out = output_dir(args.out, args.overwrite)
    message = None
    for f in render_scenarios(scenarios, out, depth=args.depth):
        written = [p.name for p in (f.dot, f.svg, f.png) if p is not None]
        print(f"{out}: {', '.join(written)}")
        message = message or f.message
    if message:
        print(f"ffdrake diagram: {message}", file=sys.stderr)
    return 0
