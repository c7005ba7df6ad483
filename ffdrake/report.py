"""The report page of an output folder (`index.html`): what a person opens first after `ffdrake run` or
`ffdrake reproduce`. It opens with the headline: the claims (ffdrake.claims), each beside the value these runs
measured, its bound and a mark. Then, per run: its short table of metrics, its 3D replay (a link), the figures
that show it with what to see in each, its block diagram (a thumbnail of the SVG), the scenario as YAML and every
number of its summary (collapsed). Every link is relative and nothing is fetched from the network:
the folder can be zipped, mailed or served as it is."""

from __future__ import annotations

import datetime as _dt
import html
import json
import sys
from dataclasses import dataclass, field
from pathlib import Path

from pydrake.common.yaml import yaml_dump_typed

from ffdrake.claims import BEYOND, PAPER, ClaimResult, evaluate, run_rows
from ffdrake.scenario import Scenario, build_diagram, scenario_layout
from ffdrake.visualize import offline_meshcat, render_diagram, save_replay_html

INDEX = "index.html"
# What each figure shows and what to see in it; a capture's figures are named NAME_capture_... in a folder of
# several runs.
FIGURE_CAPTIONS = {
    "fig2_error_norm": "Fig. 2: the EE position error norm. See: the decoupling control's error keeps falling "
                       "(through the claims' 0.05 mm); PD's stops falling and grows again, pushed by the momentum it "
                       "does not compensate.",
    "fig3_joint_angles": "Fig. 3: the joint angles with the decoupling control. See: they keep moving once the EE "
                         "has converged; the momentum moves the arm under a still EE.",
    "fig4_base_attitude": "Fig. 4: the base attitude (roll, pitch, yaw). See: the base keeps turning after the EE "
                          "converged: the momentum is decoupled from the EE, not removed.",
    "fig5_nullspace_velocity": "Fig. 5: the null-space velocity v_n with the decoupling control. See: it decays to "
                               "zero under the damping D_n, also from the moving start of decoupling_nullspace.",
    "thrusters_momentum": "Base thrusters: |h|, linear and angular about To. See: with thrusters it falls by "
                          "orders of magnitude once the dump starts; without them (decoupling) it stays constant.",
    "thrusters_thrusts": "Base thrusters: the thrusts of the compensated run. See: within f_max, and over once the "
                         "momentum is dumped.",
    "thrusters_error_norm": "Base thrusters: the EE position error, compensated and naive law, and without "
                            "thrusters. See: the compensated law keeps the EE converged while thrusting; the naive "
                            "one is pushed off the target.",
    "thrusters_sigma_min": "Base thrusters: sigma_min(Jhat_m) against sigma_0. See: without thrusters it falls to "
                           "sigma_0 (the run leaves Q); with them it stays well above.",
    "tumbling_errors": "Tumbling target: E's position and attitude errors relative to G, with the bounds. See: "
                       "both fall below their bounds and stay there until the run leaves Q.",
    "tumbling_sigma_min": "Tumbling target: sigma_min(Jhat_m) against sigma_0. See: it falls while the arm "
                          "follows G; where it reaches sigma_0 the window ends.",
    "capture_ee_error": "Capture: E's position and attitude relative to G over the phases. See: they fall while "
                        "synchronizing, and the gripper closes once within its tolerances.",
    "capture_relative_twist": "Capture: E's twist relative to G. See: small at the closing (the grasp's "
                              "relative speed).",
    "capture_grasp_load": "Capture: the grasp's force and torque on G. See: the peak at the closing, within the "
                          "gripper's limits.",
    "capture_momentum": "Capture: the momentum of the servicer, the target and both. See: exchanged between the "
                        "bodies at the grasp, conserved in sum; then the thrusters bring the sum to zero.",
    "capture_thrust_sigma": "Capture: the thrusts and sigma_min(Jhat_m). See: the thrust ends at rest; sigma_min "
                            "stays above sigma_0.",
    "capture_filter": "Capture: the target filter's errors against the truth. See: settled before the grasp.",
}
STYLE = """
body { font-family: system-ui, sans-serif; margin: 0.8em auto; max-width: 80em; padding: 0 1em; color: #222; }
h1 { font-size: 1.4em; margin: 0.2em 0; } h2 { margin-top: 1.4em; border-bottom: 1px solid #ccc; }
p.stamp { margin: 0.2em 0 0.6em; color: #555; font-size: 0.9em; }
table { border-collapse: collapse; } td, th { border: 1px solid #bbb; padding: 0.2em 0.6em; }
th { background: #eef; text-align: left; } td.num { text-align: right; font-variant-numeric: tabular-nums; }
#headline h2 { margin-top: 0.4em; font-size: 1.2em; } #headline td, #headline th { padding: 0.15em 0.5em; }
#headline tr.group th { background: #dde; }
td.mark { text-align: center; font-weight: bold; } tr.holds td.mark { color: #080; }
tr.fails td.mark { color: #c00; } tr.fails { background: #fee; } tr.not-run { color: #777; }
div.why { font-size: 0.8em; color: #666; }
figure { display: inline-block; margin: 0.5em; vertical-align: top; }
figure img { max-width: 36em; border: 1px solid #ddd; }
figcaption { font-size: 0.9em; color: #555; max-width: 36em; }
img.thumb { max-width: 16em; max-height: 10em; border: 1px solid #ddd; }
pre { background: #f6f6f6; padding: 0.8em; overflow-x: auto; }
.note { background: #fff7d6; padding: 0.4em 0.8em; border-left: 4px solid #e0b000; }
"""
GROUP_TITLES = {PAPER: "The paper's claims (Section VII)", BEYOND: "Beyond the paper"}


@dataclass
class RunFiles:
    """The files of one run in the folder, relative names (None: not there)."""

    traces: str | None = None
    replay: str | None = None
    diagram_svg: str | None = None
    diagram_png: str | None = None
    diagram_dot: str | None = None


@dataclass
class ReportInput:
    """What the page shows. Args:
        title: the page's heading. runs: the scenarios by run name, as run. summary: summary.json's content.
        files: each run's files (RunFiles). sources: the original scenario file text by run name (optional).
        notes: lines shown in a box below the headline (e.g. "Graphviz missing: ...").
        claims: the headline's claims (None: claims.evaluate(summary), every claim).
    """

    title: str
    runs: dict[str, Scenario]
    summary: dict
    files: dict[str, RunFiles] = field(default_factory=dict)
    sources: dict[str, str] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    claims: list[ClaimResult] | None = None


def _e(x) -> str:
    return html.escape(str(x), quote=True)


def headline(results: list[ClaimResult]) -> str:
    """The claims block: per claim its text, reference, the value measured, the bound and a mark, the rows
    `data-claim="ID"` with class holds, fails or not-run, the cells of class value, bound and mark."""
    rows = ['<section id="headline">', "<h2>What the paper claims, and what these runs measured</h2>", "<table>",
            "<tr><th>claim</th><th>reference</th><th>measured</th><th>bound</th><th></th></tr>"]
    for group, title in GROUP_TITLES.items():
        mine = [r for r in results if r.claim.group == group]
        if not mine:
            continue
        rows.append(f'<tr class="group"><th colspan="5">{_e(title)}</th></tr>')
        for r in mine:
            kind = {True: "holds", False: "fails", None: "not-run"}[r.holds]
            why = "" if r.holds else f'<div class="why">{_e(r.message)}</div>'
            rows.append(f'<tr data-claim="{_e(r.claim.id)}" class="{kind}" title="{_e(r.message)}">'
                        f'<td class="claim">{_e(r.claim.text)}{why}</td><td class="reference">{_e(r.claim.reference)}'
                        f'</td><td class="value num">{_e(r.value_text())}</td>'
                        f'<td class="bound">{_e(r.claim.bound_text())}</td><td class="mark">{r.mark}</td></tr>')
    rows += ["</table>", f"<p>{_e(_tally(results))} The runs below give every number.</p>",
             "</section>"]
    return "\n".join(rows)


def _tally(results: list[ClaimResult]) -> str:
    n = {k: sum(r.holds is k for r in results) for k in (True, False, None)}
    return f"{n[True]} hold, {n[False]} fail, {n[None]} not run."


def metric_table(entry: dict) -> str:
    """A run's short table (claims.RUN_METRICS: the metrics it has, in their order, 3 significant figures)."""
    rows = [f'<tr><th>{_e(label)}</th><td class="num">{_e(text)}</td></tr>' for label, text in run_rows(entry)]
    return '<table class="metrics">\n' + "\n".join(rows) + "\n</table>"


def _figure(key: str, file: str, home: str, shows: list[str]) -> str:
    caption = FIGURE_CAPTIONS.get(key) or FIGURE_CAPTIONS.get(key.removeprefix(f"{home}_"), key)
    others = [n for n in shows if n != home]
    if others:
        caption += f" (Also shows: {', '.join(others)}.)"
    return (f'<figure><a href="{_e(file)}"><img src="{_e(file)}" alt="{_e(key)}"></a>'
            f"<figcaption>{_e(caption)}</figcaption></figure>")


def _run_section(name: str, entry: dict, files: RunFiles, figures: list[str], r: ReportInput) -> list[str]:
    parts = [f'<section class="run" id="run-{_e(name)}">', f"<h3>{_e(name)}</h3>"]
    if entry:
        parts.append(metric_table(entry))
    links = []
    if files.replay:
        links.append(f'3D replay: <a href="{_e(files.replay)}">{_e(files.replay)}</a> (opens in the browser, no '
                     "server; <i>Open Controls &rarr; Animations</i> to play, pause or scrub)")
    elif files.traces:
        links.append(f"No 3D replay in this folder: write one with <code>ffdrake replay {_e(files.traces)}</code>")
    if files.traces:
        links.append(f'traces: <a href="{_e(files.traces)}">{_e(files.traces)}</a>')
    if links:
        parts.append("<p>" + ". ".join(links) + ".</p>")
    shows = r.summary.get("figure_runs", {})
    parts += [_figure(k, r.summary["figures"][k], name, shows.get(k, [name])) for k in figures]
    if files.diagram_svg or files.diagram_dot:
        other = " ".join(f'<a href="{_e(x)}">{_e(Path(x).suffix[1:])}</a>'
                         for x in (files.diagram_svg, files.diagram_png, files.diagram_dot) if x)
        thumb = (f'<a href="{_e(files.diagram_svg)}"><img class="thumb" src="{_e(files.diagram_svg)}" '
                 f'alt="diagram of {_e(name)}"></a> ' if files.diagram_svg else "")
        parts.append(f'<p class="diagram">{thumb}The Diagram of this run ({other}).</p>')
    if name in r.runs:
        parts.append(f"<details><summary>The scenario as run (every field)</summary>"
                     f"<pre>{_e(yaml_dump_typed(r.runs[name]))}</pre></details>")
    if name in r.sources:
        parts.append(f"<details><summary>The scenario file as written</summary>"
                     f"<pre>{_e(r.sources[name])}</pre></details>")
    if entry:
        parts.append(f"<details><summary>Every number of this run (summary.json)</summary>"
                     f"<pre>{_e(json.dumps(entry, indent=2))}</pre></details>")
    parts.append("</section>")
    return parts


def render(r: ReportInput) -> str:
    """The page as HTML text."""
    from importlib.metadata import PackageNotFoundError, version
    try:
        versions = f"ffdrake {version('ffdrake')}, drake {version('drake')}"
    except PackageNotFoundError:
        versions = "ffdrake (not installed)"
    stamp = _dt.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")
    results = evaluate(r.summary) if r.claims is None else r.claims
    parts = ["<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">',
             f"<title>{_e(r.title)}</title>", f"<style>{STYLE}</style>", "</head>", "<body>",
             f"<h1>{_e(r.title)}</h1>", f'<p class="stamp">Written {_e(stamp)} by {_e(versions)}. Everything on '
             'this page is a file in this folder (<a href="summary.json">summary.json</a> holds every number).</p>']
    if results:
        parts.append(headline(results))
    for note in r.notes:
        parts.append(f'<p class="note">{_e(note)}</p>')
    entries = r.summary.get("runs", {})
    names = list(dict.fromkeys([*entries, *r.runs, *r.files]))
    figures = r.summary.get("figures", {})
    homes = {k: (r.summary.get("figure_runs", {}).get(k) or [None])[0] for k in figures}
    parts.append('<h2 id="runs">Runs</h2>')
    if not names:
        parts.append("<p>No runs in summary.json.</p>")
    for name in names:
        parts += _run_section(name, entries.get(name, {}), r.files.get(name, RunFiles()),
                              [k for k in figures if homes[k] == name], r)
    rest = [k for k in figures if homes[k] not in names]
    if rest:
        parts.append('<h2 id="figures">Other figures</h2>')
        parts += [_figure(k, figures[k], "", []) for k in rest]
    parts += ["</body>", "</html>", ""]
    return "\n".join(parts)


def write_report(out: str | Path, r: ReportInput) -> Path:
    path = Path(out) / INDEX
    path.write_text(render(r), encoding="utf-8")
    return path


def finish_folder(out: str | Path, runs: dict[str, Scenario], *, title: str, html_replays: bool,
                  sources: dict[str, str] | None = None, claims: list[ClaimResult] | None = None,
                  log=sys.stderr) -> Path:
    """After `ffdrake.reproduce.run_all` wrote NAME.npz, the figures and summary.json into `out`: write each run's
    diagram (diagram_NAME.dot, .svg and .png with Graphviz), the replays NAME_replay.html (if `html_replays`) and
    index.html, whose headline shows `claims` (None: every claim, claims.evaluate of the summary). Returns the
    path of index.html."""
    out = Path(out)
    summary = json.loads((out / "summary.json").read_text())
    files: dict[str, RunFiles] = {}
    notes: list[str] = []
    meshcat = offline_meshcat() if html_replays else None
    for name, scenario in runs.items():
        f = RunFiles()
        traces = out / f"{name}.npz"
        if traces.is_file():
            f.traces = traces.name
        d = render_diagram(build_diagram(scenario).diagram, out, f"diagram_{name}")
        f.diagram_dot = d.dot.name
        f.diagram_svg = d.svg.name if d.svg else None
        f.diagram_png = d.png.name if d.png else None
        if d.message and d.message not in notes:
            notes.append(d.message)
            print(f"diagram: {d.message}", file=log)
        if meshcat is not None and traces.is_file():
            layout = scenario_layout(scenario) if scenario.thrusters.enabled else None
            f.replay = save_replay_html(traces, out / f"{name}_replay.html", meshcat, thrusters=layout).name
        files[name] = f
    return write_report(out, ReportInput(title=title, runs=runs, summary=summary, files=files,
                                         sources=sources or {}, notes=notes, claims=claims))
