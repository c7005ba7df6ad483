"""`ffdrake run SCENARIO.yaml --out DIR`: one scenario file."""

from __future__ import annotations

from pathlib import Path

from ffdrake.commands import add_output_arguments, print_result


def register(sub) -> None:
    from ffdrake.visualize import add_view_arguments
    p = sub.add_parser("run", help="run one scenario file")
    p.add_argument("scenario", help="scenario YAML file (or a packaged name, e.g. paper_sec7)")
    p.add_argument("--out", required=True, help="output folder (index.html: open it first)")
    p.add_argument("--overwrite", action="store_true", help="write into an existing non-empty folder")
    add_view_arguments(p)
    add_output_arguments(p)
    p.set_defaults(func=run)


def scenario_source(name_or_path: str) -> str | None:
    """The text of the scenario file that load_scenario reads for `name_or_path` (None if none)."""
    from ffdrake.scenario import packaged_scenarios
    p = Path(name_or_path)
    if not p.is_file():
        p = packaged_scenarios().get(p.name if not p.suffix else "", Path())
    return p.read_text() if p.is_file() else None


def result_text(name: str, entry: dict, results) -> str:
    """The run's short table (claims.RUN_METRICS) and the claims that apply to it, with their marks."""
    from ffdrake.claims import claims_table, run_rows
    from ffdrake.console import table
    text = table([name, ""], run_rows(entry))
    if results:
        text += "\n\n" + claims_table(results, reference=False)
    return text


def run(args) -> int:
    from ffdrake.claims import evaluate
    from ffdrake.commands import output_dir
    from ffdrake.report import finish_folder
    from ffdrake.reproduce import run_all
    from ffdrake.scenario import load_scenario
    from ffdrake.visualize import finish_live_view, start_live_view
    scenario = load_scenario(args.scenario)
    out = output_dir(args.out, args.overwrite)
    name = Path(args.scenario).stem
    live = start_live_view(args, out, scenario)
    try:
        summary = run_all(out, runs={name: scenario}, progress=False if args.quiet else None)
        results = [r for r in evaluate(summary) if r.holds is not None]  # the claims that apply to this run
        source = scenario_source(args.scenario)
        index = finish_folder(out, {name: scenario}, title=f"ffdrake run {name}", html_replays=args.html,
                              sources={name: source} if source else None, claims=results)
        entry = summary["runs"][name]
        print_result(args, f"{result_text(name, entry, results)}\n\nresults in {out}; open {index}",
                     {"out": str(out), "index": str(index), "run": entry,
                      "claims": [r.as_dict() for r in results]})
    finally:
        finish_live_view(live)
    return 0
