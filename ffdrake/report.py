"""The report page of an output folder (`index.html`): what a person opens first after `ffdrake run` or
`ffdrake reproduce`. It shows the summary numbers as a table, the figures, the 3D replays (links), the block
diagram of each run, and the scenarios as YAML. Every link is relative and nothing is fetched from the network:
the folder can be zipped, mailed or served as it is."""

from __future__ import annotations

import datetime as _dt
import html
import json
import sys
from dataclasses import dataclass, field
from pathlib import Path

from pydrake.common.yaml import yaml_dump_typed

from ffdrake.scenario import Scenario, build_diagram, scenario_layout
from ffdrake.visualize import offline_meshcat, render_diagram, save_replay_html

INDEX = "index.html"
FIGURE_CAPTIONS = {
    "fig2_error_norm": "End-effector position error norm of each run (what the paper's Fig. 2 shows).",
    "fig3_joint_angles": "Joint angles (Fig. 3).",
    "fig4_base_attitude": "Base attitude, roll-pitch-yaw (Fig. 4).",
    "fig5_nullspace_velocity": "Null-space velocity v_n (Fig. 5).",
    "thrusters_momentum": "Base thrusters: the true momentum, linear and angular about To (without thrusters: constant).",
    "thrusters_thrusts": "Base thrusters: the thrusts of the compensated run.",
    "thrusters_error_norm": "Base thrusters: the EE position error, compensated and naive law, and without thrusters.",
    "thrusters_sigma_min": "Base thrusters: sigma_min(Jhat_m) against sigma_0 (the run without thrusters leaves Q).",
}
# summary.json keys (flattened with ".") -> row label; rows come in this order, unknown keys after them.
METRIC_LABELS = {
    "controller": "controller",
    "t_stop": "run ended at [s]",
    "stop_reason": "why it ended",
    "error_mm_at.1": "EE position error at 1 s [mm]",
    "error_mm_at.2": "EE position error at 2 s [mm]",
    "error_mm_at.5": "EE position error at 5 s [mm]",
    "error_mm_at.10": "EE position error at 10 s [mm]",
    "error_mm_at.15": "EE position error at 15 s [mm]",
    "max_error_mm_after_5s": "largest EE position error after 5 s [mm]",
    "t_converged_0p05mm": "error below 0.05 mm for good from [s]",
    "momentum_drift_rel": "momentum drift max |h - h(0)| / |h(0)| [-]",
    "estimator_error_rel": "estimator error max |h_est - h| / max |h| [-]",
    "thrusters.total_impulse_Ns": "thrusters: total impulse [N s]",
    "thrusters.propellant_kg": "thrusters: propellant [kg]",
    "thrusters.t_linear_dumped_s": "thrusters: linear momentum below 1 % from [s]",
    "thrusters.t_angular_dumped_s": "thrusters: angular momentum below 1 % from [s]",
    "thrusters.momentum_balance_rel": "thrusters: max |h - h(0) - thrust impulse| / |h(0)| [-]",
    "thrusters.sigma_min_min": "thrusters: smallest sigma_min(Jhat_m) [-]",
    "thrusters.max_error_mm_after_start": "thrusters: largest EE error after the dump starts [mm]",
    "traces": "traces (.npz)",
}
STYLE = """
body { font-family: system-ui, sans-serif; margin: 1.5em auto; max-width: 80em; padding: 0 1em; color: #222; }
h1 { font-size: 1.6em; } h2 { margin-top: 1.6em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; } td, th { border: 1px solid #bbb; padding: 0.25em 0.6em; }
th { background: #eef; text-align: left; } td.num { text-align: right; font-variant-numeric: tabular-nums; }
figure { display: inline-block; margin: 0.5em; vertical-align: top; }
figure img { max-width: 38em; border: 1px solid #ddd; }
figcaption { font-size: 0.9em; color: #555; max-width: 38em; }
.diagram { overflow-x: auto; border: 1px solid #ddd; padding: 0.5em; }
.diagram img { max-width: none; height: 34em; }
pre { background: #f6f6f6; padding: 0.8em; overflow-x: auto; }
.note { background: #fff7d6; padding: 0.4em 0.8em; border-left: 4px solid #e0b000; }
ul.links li { margin: 0.2em 0; }
"""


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
        notes: lines shown in a box at the top (e.g. "Graphviz missing: ...").
    """

    title: str
    runs: dict[str, Scenario]
    summary: dict
    files: dict[str, RunFiles] = field(default_factory=dict)
    sources: dict[str, str] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


def _e(x) -> str:
    return html.escape(str(x), quote=True)


def _flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, f"{key}."))
        else:
            out[key] = v
    return out


def _cell(value) -> str:
    if value is None:
        return '<td class="num">&ndash;</td>'
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return f"<td>{_e(value)}</td>"
    return f'<td class="num">{value:.4g}</td>'


def summary_table(summary: dict) -> str:
    """The runs' numbers as an HTML table: one column per run, one row per metric."""
    runs = summary.get("runs", {})
    if not runs:
        return "<p>No runs in summary.json.</p>"
    flat = {name: _flatten(entry) for name, entry in runs.items()}
    keys = [k for k in METRIC_LABELS if any(k in f for f in flat.values())]
    keys += sorted({k for f in flat.values() for k in f} - set(keys))
    rows = ["<table>", "<tr><th></th>" + "".join(f"<th>{_e(n)}</th>" for n in runs) + "</tr>"]
    for key in keys:
        cells = []
        for name in runs:
            value = flat[name].get(key)
            if key == "traces" and value:
                cells.append(f'<td><a href="{_e(value)}">{_e(value)}</a></td>')
            else:
                cells.append(_cell(value))
        rows.append(f'<tr><th title="{_e(key)}">{_e(METRIC_LABELS.get(key, key))}</th>{"".join(cells)}</tr>')
    rows.append("</table>")
    return "\n".join(rows)


def render(r: ReportInput) -> str:
    """The page as HTML text."""
    from importlib.metadata import PackageNotFoundError, version
    try:
        versions = f"ffdrake {version('ffdrake')}, drake {version('drake')}"
    except PackageNotFoundError:
        versions = "ffdrake (not installed)"
    stamp = _dt.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")
    parts = ["<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">',
             f"<title>{_e(r.title)}</title>", f"<style>{STYLE}</style>", "</head>", "<body>",
             f"<h1>{_e(r.title)}</h1>", f"<p>Written {_e(stamp)} by {_e(versions)}. Everything on this page is a "
             "file in this folder.</p>"]
    for note in r.notes:
        parts.append(f'<p class="note">{_e(note)}</p>')

    parts.append('<h2 id="replays">3D replays</h2>')
    links = []
    for name, f in r.files.items():
        if f.replay:
            links.append(f'<li><a href="{_e(f.replay)}">{_e(name)}</a></li>')
    if links:
        parts += ["<p>Each opens in the browser, no server needed. Drag to turn, scroll to zoom, <i>Open Controls "
                  "&rarr; Animations</i> to play, pause or scrub. Magenta: the end-effector path; orange: the base "
                  "path; the triad: the target frame.</p>", '<ul class="links">', *links, "</ul>"]
    else:
        parts.append("<p>No replays in this folder: run again with <code>--html</code>, or write them from the "
                     "traces with <code>ffdrake replay NAME.npz</code>.</p>")

    parts += ['<h2 id="summary">Summary</h2>', '<p>From <a href="summary.json">summary.json</a>.</p>',
              summary_table(r.summary)]

    figures = r.summary.get("figures", {})
    if figures:
        parts.append('<h2 id="figures">Figures</h2>')
        for key, file in figures.items():
            caption = FIGURE_CAPTIONS.get(key, key)
            parts.append(f'<figure><a href="{_e(file)}"><img src="{_e(file)}" alt="{_e(key)}"></a>'
                         f"<figcaption>{_e(caption)}</figcaption></figure>")

    parts.append('<h2 id="diagrams">Diagrams</h2>')
    for name, f in r.files.items():
        if not (f.diagram_svg or f.diagram_dot):
            continue
        other = " ".join(f'<a href="{_e(x)}">{_e(Path(x).suffix[1:])}</a>'
                         for x in (f.diagram_svg, f.diagram_png, f.diagram_dot) if x)
        parts.append(f"<h3>{_e(name)}</h3><p>The Diagram of this run ({other}).</p>")
        if f.diagram_svg:
            parts.append(f'<div class="diagram"><a href="{_e(f.diagram_svg)}"><img src="{_e(f.diagram_svg)}" '
                         f'alt="diagram of {_e(name)}"></a></div>')

    parts.append('<h2 id="scenarios">Scenarios</h2>')
    for name, scenario in r.runs.items():
        parts.append(f"<h3>{_e(name)}</h3><p>As run (every field):</p><pre>{_e(yaml_dump_typed(scenario))}</pre>")
        if name in r.sources:
            parts.append(f"<details><summary>The scenario file as written</summary>"
                         f"<pre>{_e(r.sources[name])}</pre></details>")
    parts += ["</body>", "</html>", ""]
    return "\n".join(parts)


def write_report(out: str | Path, r: ReportInput) -> Path:
    path = Path(out) / INDEX
    path.write_text(render(r), encoding="utf-8")
    return path


def finish_folder(out: str | Path, runs: dict[str, Scenario], *, title: str, html_replays: bool,
                  sources: dict[str, str] | None = None, log=sys.stderr) -> Path:
    """After `ffdrake.reproduce.run_all` wrote NAME.npz, the figures and summary.json into `out`: write each run's
    diagram (diagram_NAME.dot, .svg and .png with Graphviz), the replays NAME_replay.html (if `html_replays`) and
    index.html. Returns the path of index.html."""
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
                                         sources=sources or {}, notes=notes))
