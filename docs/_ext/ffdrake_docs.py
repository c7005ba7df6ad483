"""Sphinx extension of ffdrake's documentation: the pages' tables are generated from the package at build time.

At `config-inited` it writes Markdown (and one reST) fragments into docs/_generated/, which the pages include:

- `docs/api.rst` (not committed): the autosummary list of every public module of ffdrake (found by pkgutil; a module or package
  whose name has a leading underscore is private and left out), so a module moved or added needs no edit here.
- `equations.md`: the table of docs/equations.yaml (the paper's equations, the code that computes each one and the
  tests that check it). Every dotted name must import and every test node id must exist: a missing one is a
  warning, so the build (run with -W) fails where the code moved and the table did not follow.
- `systems.md`: the port tables of the Drake systems of ffdrake.systems, read from instances of the systems.
- `scenario_fields.md` and `scenario_defaults.md`: the fields of ffdrake.scenario.Scenario and its nested configs
  (type, default, unit, description from the class docstring's Args), and the defaults as YAML.
- `results_*.md`: the tables of the measured results committed under docs/measurements/ (written by
  scripts/docs_results.py), with the machine, date and versions they came from.

The generators are plain functions (tested in tests/test_docs.py); `setup` wires them into Sphinx.
"""

from __future__ import annotations

import ast
import dataclasses
import functools
import importlib
import inspect
import io
import json
import pkgutil
import re
import tokenize
import typing
from pathlib import Path

import yaml

DOCS = Path(__file__).resolve().parent.parent
ROOT = DOCS.parent
GENERATED = DOCS / "_generated"
RESULTS = DOCS / "measurements"
PAPER_EQUATIONS = 50  # the table covers (1) to (50): (51)-(54) are the appendix's proof of Lemma 1


# ---------------------------------------------------------------------------------------------------------------
# The API: public modules.


def public_modules(package: str = "ffdrake") -> list[str]:
    """Every module and package under `package` with no private (leading underscore) part in its name, sorted."""
    pkg = importlib.import_module(package)
    names = [package]
    for info in pkgutil.walk_packages(pkg.__path__, prefix=f"{package}."):
        if not any(part.startswith("_") for part in info.name.split(".")):
            names.append(info.name)
    return sorted(names)


def api_page(modules: list[str]) -> str:
    """docs/api.rst: the autosummary of `modules`, one generated page each (docs/_templates/autosummary)."""
    lines = ["API reference", "=============", "",
             "Every public module of the package, listed at build time from the package itself (a module whose name",
             "starts with an underscore is private and not listed). Each page shows the module's documented classes",
             "and functions; equations are cited by the paper's numbers.", "",
             ".. autosummary::", "   :toctree: generated", ""]
    return "\n".join(lines + [f"   {m}" for m in modules]) + "\n"


def cli_parser():
    """ffdrake.cli.parser() with its help texts escaped for reST (for sphinx-argparse on the CLI page): the help
    strings are plain text (`scenarios/*.yaml`)."""
    import argparse

    from ffdrake.cli import parser

    def escape(p: argparse.ArgumentParser) -> None:
        p.description = p.description and _escape(p.description)
        for action in p._actions:
            if action.help:
                action.help = _escape(action.help)
            if isinstance(action, argparse._SubParsersAction):
                for choice in action._get_subactions():
                    choice.help = choice.help and _escape(choice.help)
                for sub in action.choices.values():
                    escape(sub)

    p = parser()
    escape(p)
    return p


# ---------------------------------------------------------------------------------------------------------------
# The equation table.


def resolve(dotted: str):
    """Import `a.b.c.d` as the longest importable module prefix and attributes after it; raise ImportError or
    AttributeError naming what is missing."""
    parts = dotted.split(".")
    for k in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:k]))
        except ModuleNotFoundError:
            continue
        for attr in parts[k:]:
            obj = getattr(obj, attr)
        return obj
    raise ImportError(f"no module in {dotted!r}")


@functools.cache
def _parsed(file: Path, mtime_ns: int) -> ast.Module:
    """A test file's syntax tree, parsed once per version of the file."""
    return ast.parse(file.read_text())


def test_exists(nodeid: str, root: Path = ROOT) -> bool:
    """Whether `tests/test_x.py::test_name` (or `...::TestClass::test_name`) is defined in that file (read with
    ast, not collected: the check costs no import of the tests)."""
    path, *names = nodeid.split("::")
    file = root / path
    if not file.is_file() or not names:
        return False
    body = _parsed(file, file.stat().st_mtime_ns).body
    for name in names:
        found = [n for n in body if isinstance(n, (ast.FunctionDef, ast.ClassDef)) and n.name == name]
        if not found:
            return False
        body = found[0].body if isinstance(found[0], ast.ClassDef) else []
    return True


def load_equations(path: Path = DOCS / "equations.yaml") -> list[dict]:
    return yaml.safe_load(path.read_text())["equations"]


def equation_numbers(label: str) -> list[int]:
    """'24a-b' -> [24], '34-44' -> [34, ..., 44], '45a' -> [45]."""
    nums = [int(x) for x in re.findall(r"\d+", label)]
    return list(range(nums[0], nums[-1] + 1))


def check_equations(rows: list[dict], root: Path = ROOT) -> list[str]:
    """The problems of the table: dotted names that do not import, test node ids that do not exist, equations of
    (1)-(50) without a row."""
    problems = []
    covered = set()
    for row in rows:
        covered.update(equation_numbers(str(row["eq"])))
        for dotted in row.get("code", []):
            try:
                resolve(dotted)
            except (ImportError, AttributeError) as exc:
                problems.append(f"equation ({row['eq']}): code {dotted} does not import ({exc})")
        for nodeid in row.get("tests", []):
            if not test_exists(nodeid, root):
                problems.append(f"equation ({row['eq']}): test {nodeid} does not exist")
        if not row.get("code") and not row.get("note"):
            problems.append(f"equation ({row['eq']}): no code and no note saying why")
    missing = sorted(set(range(1, PAPER_EQUATIONS + 1)) - covered)
    if missing:
        problems.append(f"equations without a row in docs/equations.yaml: {missing}")
    return problems


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def equations_markdown(rows: list[dict]) -> str:
    out = ["| eq. | what | computed by | checked by |", "| --- | --- | --- | --- |"]
    for row in rows:
        code = "<br>".join(f"{{py:obj}}`{c.removeprefix('ffdrake.')} <{c}>`" for c in row.get("code", [])) \
            or _cell(row.get("note", ""))
        if row.get("code") and row.get("note"):
            code += f"<br>{_cell(row['note'])}"
        tests = "<br>".join(f"`{t.removeprefix('tests/').replace('.py::', '::')}`" for t in row.get("tests", [])) or "-"
        out.append(f"| ({row['eq']}) | {_cell(row['what'])} | {code} | {tests} |")
    return "\n".join(out) + "\n"


# ---------------------------------------------------------------------------------------------------------------
# The systems and their ports.


def system_arguments():
    """The arguments the systems' constructors are built with: the paper's robot (7 joints, r = 1) and the
    thrusters of paper_sec7_thrusters (12)."""
    from ffdrake.momentum_management import MomentumGains
    from ffdrake.scenario import (initial_state, linear_target, load_scenario, scenario_gains, scenario_layout,
                                  scenario_robot_model, target_pose)

    scenario = load_scenario("paper_sec7")
    model = scenario_robot_model(scenario)
    x0 = initial_state(scenario, model)
    X_WT = target_pose(scenario, model, x0)
    gains = scenario_gains(scenario, model.r)
    from ffdrake.models import target_path
    from ffdrake.target import target_body
    thrusters = load_scenario("paper_sec7_thrusters")
    th = thrusters.thrusters
    return {"model": model, "n": model.n, "X_WT": X_WT, "gains": gains,
            "target": linear_target(model, x0, X_WT, gains), "layout": scenario_layout(thrusters),
            "momentum_gains": MomentumGains(k_linear=th.k_linear, k_angular=th.k_angular),
            "body": target_body(target_path()), "law": "decoupling"}


def public_systems() -> list[type]:
    """The System classes that ffdrake.systems exports."""
    from pydrake.systems.framework import System

    import ffdrake.systems as systems
    names = getattr(systems, "__all__", [n for n in dir(systems) if not n.startswith("_")])
    return [getattr(systems, n) for n in names if inspect.isclass(getattr(systems, n))
            and issubclass(getattr(systems, n), System)]


def instantiate(cls: type, arguments: dict):
    """An instance of `cls` from the required parameters of its constructor, by name."""
    sig = inspect.signature(cls.__init__)
    kwargs = {}
    for name, p in list(sig.parameters.items())[1:]:
        if p.default is inspect.Parameter.empty and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
            if name not in arguments:
                raise KeyError(f"{cls.__name__}({name}=...): docs/_ext/ffdrake_docs.system_arguments has no "
                               f"value for {name!r}")
            kwargs[name] = arguments[name]
    return cls(**kwargs)


def first_paragraph(obj) -> str:
    doc = inspect.getdoc(obj) or ""
    return " ".join(doc.split("\n\n")[0].split())


def ports_markdown(classes: list[type], arguments: dict) -> str:
    out = []
    for cls in classes:
        system = instantiate(cls, arguments)
        out += [f"### {cls.__name__}", "", f"{{py:class}}`{cls.__module__}.{cls.__name__}`: "
                f"{_cell(first_paragraph(cls))}", "", "| port | direction | size |", "| --- | --- | --- |"]
        for i in range(system.num_input_ports()):
            port = system.get_input_port(i)
            out.append(f"| `{port.get_name()}` | input | {port.size()} |")
        for i in range(system.num_output_ports()):
            port = system.get_output_port(i)
            out.append(f"| `{port.get_name()}` | output | {port.size()} |")
        out.append("")
    return "\n".join(out)


# ---------------------------------------------------------------------------------------------------------------
# The scenario fields.


def _source_comments(cls: type) -> dict[str, str]:
    """field name -> the comment at the end of its line in the class source (the unit, e.g. `# deg`), and in its
    dataclass bases' for the fields it inherits."""
    out = {}
    for source in [c for c in reversed(cls.__mro__) if dataclasses.is_dataclass(c)]:
        tokens = tokenize.generate_tokens(io.StringIO(inspect.getsource(source)).readline)
        current = None
        for tok in tokens:
            if tok.type == tokenize.NAME and tok.start[1] == 4 and current is None:
                current = tok.string
            elif tok.type == tokenize.COMMENT and current:
                out[current] = tok.string.lstrip("# ").strip()
            if tok.type == tokenize.NEWLINE:
                current = None
    return out


def args_descriptions(cls: type) -> dict[str, tuple[str, str]]:
    """field name -> (unit, description) from the class docstring's `Args:` text, and its dataclass bases' for the
    fields it inherits. Fields listed together (`a [m], b [rad]: noise`) share the description; a `[unit]` right
    after a name is its unit."""
    out = {}
    for base in reversed(cls.__mro__[1:]):
        if dataclasses.is_dataclass(base):
            out.update(_own_args_descriptions(base))
    return {**out, **_own_args_descriptions(cls)}


def _own_args_descriptions(cls: type) -> dict[str, tuple[str, str]]:
    doc = cls.__doc__ or ""
    text = " ".join(doc.split("Args:", 1)[-1].split())
    names = [f.name for f in dataclasses.fields(cls)]
    label = re.compile(r"(?:^|(?<=\. )|(?<=, )|(?<=; ))(" + "|".join(map(re.escape, names)) +
                       r")(?: (\[[^\]]*\]))?(?: \(([^)]*)\))?(?=[,:])")
    hits = list(label.finditer(text))
    out, group = {}, []
    for k, m in enumerate(hits):
        end = hits[k + 1].start() if k + 1 < len(hits) else len(text)
        rest = text[m.end():end].strip()
        group.append((m.group(1), (m.group(2) or "").strip("[]"), m.group(3)))
        if rest.startswith(":"):
            desc = rest[1:].strip()
            for name, unit, aside in group:
                out.setdefault(name, (unit, f"{desc} ({aside})" if aside else desc))
            group = []
    return out


def _type_name(t) -> str:
    if isinstance(t, str):
        return t
    if typing.get_origin(t) is not None:
        return str(t).replace("typing.", "")
    return getattr(t, "__name__", str(t))


def _default(f: dataclasses.Field):
    if f.default is not dataclasses.MISSING:
        return f.default
    return f.default_factory()


def scenario_configs() -> list[type]:
    """Scenario and the dataclasses nested in it, in the order met."""
    from ffdrake.scenario import Scenario
    out, todo = [], [Scenario]
    while todo:
        cls = todo.pop(0)
        out.append(cls)
        hints = typing.get_type_hints(cls)
        todo += [hints[f.name] for f in dataclasses.fields(cls)
                 if dataclasses.is_dataclass(hints[f.name]) and hints[f.name] not in out + todo]
    return out


def _short(comment: str) -> str:
    """A source comment used as the unit column only if it is one (short, no explanation)."""
    return comment if len(comment) <= 24 and ":" not in comment else ""


def fields_markdown(classes: list[type]) -> tuple[str, list[str]]:
    """The tables of the fields and the problems (a field without a description)."""
    out, problems = [], []
    for cls in classes:
        hints = typing.get_type_hints(cls)
        units = _source_comments(cls)
        desc = args_descriptions(cls)
        out += [f"### {cls.__name__}", "", f"{{py:class}}`{cls.__module__}.{cls.__name__}`", "",
                "| field | type | default | unit | meaning |", "| --- | --- | --- | --- | --- |"]
        for f in dataclasses.fields(cls):
            unit, text = desc.get(f.name, ("", ""))
            if not text:
                problems.append(f"{cls.__name__}.{f.name} has no description in the docstring's Args")
            default = _default(f)
            shown = f"{type(default).__name__} (below)" if dataclasses.is_dataclass(default) else f"`{default!r}`"
            out.append(f"| `{f.name}` | `{_type_name(hints[f.name])}` | {_cell(shown)} | "
                       f"{_cell(unit or _short(units.get(f.name, '')))} | {_cell(text)} |")
        out.append("")
    return "\n".join(out), problems


def scenario_defaults_yaml() -> str:
    from pydrake.common.yaml import yaml_dump_typed

    from ffdrake.scenario import Scenario
    return "```yaml\n" + yaml_dump_typed(Scenario()) + "```\n"


# ---------------------------------------------------------------------------------------------------------------
# Committed results.


def _fmt(x, digits: int = 3) -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.{digits}g}"
    return str(x)


def provenance_markdown(meta: dict) -> str:
    v = ", ".join(f"{k} {val}" for k, val in meta.get("versions", {}).items())
    m = meta.get("machine", {})
    load = "load not recorded" if m.get("load_before", "?") is None else f"load {m.get('load_before', '?')}"
    note = f" {meta['note']}" if meta.get("note") else ""
    return (f"*Measured {meta.get('date', '?')} by `{meta.get('command', '?')}` ({_fmt(meta.get('wall_s'))} s wall) "
            f"on {m.get('cpus', '?')} CPUs ({m.get('processor') or m.get('machine', '?')}, {m.get('platform', '?')}, "
            f"{load}), commit {meta.get('commit', '?')}; {v}.{note}*\n")


def read_results(name: str) -> tuple[dict, dict] | None:
    folder = RESULTS / name
    if not (folder / "meta.json").is_file():
        return None
    meta = json.loads((folder / "meta.json").read_text())
    data = {p.stem: json.loads(p.read_text()) for p in folder.glob("*.json") if p.name != "meta.json"}
    return meta, data


def reproduce_markdown(summary: dict) -> str:
    out = ["| run | error at 1 / 2 / 5 / 10 / 15 s [mm] | below 0.05 mm from [s] | stops [s] | leaves Q, "
           "predicted [s] | momentum drift | estimator error |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for name, s in summary["runs"].items():
        err = " / ".join(_fmt(s["error_mm_at"][t]) for t in ("1", "2", "5", "10", "15"))
        out.append(f"| `{name}` | {err} | {_fmt(s['t_converged_0p05mm'], 4)} | {_fmt(s['t_stop'], 5)} "
                   f"({_cell(s['stop_reason'].split(':')[0])}) | {_fmt(s['t_leave_Q_predicted'], 5)} | "
                   f"{_fmt(s['momentum_drift_rel'], 2)} | {_fmt(s['estimator_error_rel'], 2)} |")
    return "\n".join(out) + "\n"


def campaign_markdown(summary: dict) -> str:
    rows = [("members", summary.get("n")), ("failed", summary.get("failed")),
            ("worst deviation from the nominal response [mm]", summary.get("worst_deviation_mm")),
            ("worst member", summary.get("worst_member")),
            ("median deviation [mm]", summary.get("median_deviation_mm")),
            ("mean deviation [mm]", summary.get("mean_deviation_mm")),
            ("the paper's worst deviation (Fig. 6) [mm]", summary.get("paper_worst_deviation_mm")),
            ("simulated time per member [s]", summary.get("duration_s")),
            ("wall time [s]", summary.get("wall_s"))]
    return "\n".join(["| | |", "| --- | --- |"] + [f"| {k} | {_fmt(v)} |" for k, v in rows]) + "\n"


def bench_markdown(bench: dict) -> str:
    out = ["| figure | median | min - max |", "| --- | --- | --- |"]
    spread = bench.get("eval_us_spread", {})
    for key, value in bench.get("eval_us", {}).items():
        s = spread.get(key, {})
        out.append(f"| one evaluation of `{key}` [us] | {_fmt(value)} | {_fmt(s.get('min'))} - {_fmt(s.get('max'))} |")
    for ctl, modes in bench.get("wall_per_sim_s", {}).items():
        for mode, value in modes.items():
            s = bench.get("wall_per_sim_s_spread", {}).get(ctl, {}).get(mode, {})
            out.append(f"| `{ctl}`, `{mode}`: wall s per simulated s | {_fmt(value)} | {_fmt(s.get('min'))} - "
                       f"{_fmt(s.get('max'))} |")
    for ctl, d in bench.get("observer_per_sim_s", {}).items():
        out.append(f"| `{ctl}` with the observer (`paper_sec7_camera30hz`): wall s per simulated s | "
                   f"{_fmt(d['median'])} | {_fmt(d['min'])} - {_fmt(d['max'])} |")
    for key in ("plant_floor_per_sim_s", "campaign_20_s"):
        if key in bench:
            out.append(f"| `{key}` | {_fmt(bench[key])} | |")
    for n, us in bench.get("scaling_us", {}).items():
        out.append(f"| one evaluation, generated chain of {n} joints [us] | {_fmt(us)} | |")
    peer = bench.get("peer")
    if peer:
        for key, u in peer["us"].items():
            out.append(f"| {peer['name']} peer: `{key}` [us] ({_fmt(peer['over_fast'].get(key))} x the compiled) | "
                       f"{_fmt(u['median'])} | {_fmt(u['min'])} - {_fmt(u['max'])} |")
        cd = peer["coriolis_difference"]
        out.append(f"| {peer['name']} peer with its own C: relative difference of C from S, of the torque | "
                   f"{_fmt(cd['C_rel'])}, {_fmt(cd['tau_rel'])} | |")
    return "\n".join(out) + "\n"


COMPARE_COLUMNS = (("level", "level"), ("controller", "controller"),
                   ("nominal_final_error_mm", "final error [mm]"),
                   ("members_final_error_median_mm", "members: median final error [mm]"),
                   ("members_final_error_max_mm", "members: max final error [mm]"),
                   ("worst_deviation_mm", "worst deviation [mm]"),
                   ("nominal_peak_tau_late_Nm", "peak tau after 2 s [N m]"),
                   ("nominal_t_leave_Q_s", "leaves Q [s]"), ("failed", "stopped"), ("runs_done", "runs"),
                   ("stop_reasons", "why"))


def compare_markdown(data: dict) -> str:
    out = ["| " + " | ".join(label for _, label in COMPARE_COLUMNS) + " |", "|" + " --- |" * len(COMPARE_COLUMNS)]
    for row in data["cases"]:
        out.append("| " + " | ".join(_cell(_fmt(row.get(key))) for key, _ in COMPARE_COLUMNS) + " |")
    f = data.get("findings", {})
    if f:
        out += ["", "**Where the decoupling control's advantage over PD is lost first**, per family of levels: " +
                ", ".join(f"{fam}: `{lv}`" for fam, lv in f.get("advantage_lost_at", {}).items()) + "."]
    return "\n".join(out) + "\n"


def singularity_markdown(summary: dict) -> str:
    pf = summary.get("preflight", {})
    rows = [("sigma_min(Jhat_m(q(0)))", summary.get("sigma_min_initial"), ""), ("sigma_0", summary.get("sigma_0"), ""),
            ("leaves Q [s]", summary.get("t_leave_Q_predicted"), summary.get("t_leave_Q_simulated")),
            (f"joint {summary.get('joint_at_limit')} reaches its limit [s]", summary.get("t_joint_limit_predicted"),
             summary.get("t_joint_limit_simulated")),
            ("leaves Q, pre-flight (from q(0), EE at its initial pose) [s]", pf.get("t_leave_Q"), ""),
            (f"joint {pf.get('joint_at_limit')} at its limit, pre-flight [s]", pf.get("t_joint_limit"), "")]
    out = ["| | predicted | simulated |", "| --- | --- | --- |"]
    out += [f"| {k} | {_fmt(a, 6)} | {_fmt(b, 6) if b != '' else ''} |" for k, a, b in rows]
    out += ["", f"Prediction from: {_cell(summary.get('prediction_start', '-'))}.", "",
            "**Sweep** (pre-flight; `-` = not within the horizon; jK = joint K reaches its limit first):", ""]
    sweep = summary.get("sweep", [])
    kinds = list(dict.fromkeys(r["kind"] for r in sweep))
    out += ["| scale | " + " | ".join(f"{k}: leaves Q [s] | {k}: joint limit [s]" for k in kinds) + " |",
            "|" + " --- |" * (1 + 2 * len(kinds))]
    for scale in dict.fromkeys(r["scale"] for r in sweep):
        cells = []
        for k in kinds:
            r = next(x for x in sweep if x["scale"] == scale and x["kind"] == k)
            lim = _fmt(r["t_joint_limit_predicted"], 4)
            cells += [_fmt(r["t_leave_Q_predicted"], 4), lim + (f" (j{r['joint_at_limit']})" if lim != "-" else "")]
        out.append(f"| {scale:g} | " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"


def tumbling_markdown(summary: dict) -> str:
    run = summary.get("run", {})
    rows = [("relative position error below 0.1 mm from [s] (until the run ends)", run.get("t_position_below_s")),
            ("relative position error at the end [mm]", run.get("final_position_error_mm")),
            ("relative attitude error below 0.01 deg from [s] (until the run ends)", run.get("t_angle_below_s")),
            ("relative attitude error at the end [deg]", run.get("final_angle_error_deg")),
            ("momentum drift, servicer (relative, about Wo)", run.get("momentum_drift_rel_robot")),
            ("momentum drift, target (relative, about Wo)", run.get("momentum_drift_rel_target")),
            ("window, simulated [s]", run.get("window_simulated_s")),
            ("window, predicted from convergence [s]", run.get("window_predicted_s")),
            ("window, relative difference", run.get("window_rel_error")),
            ("window, pre-flight prediction [s]", summary.get("preflight", {}).get("t_leave_Q"))]
    out = [f"**The run at {summary.get('rate_deg_s')} deg/s:**", "", "| | |", "| --- | --- |"]
    out += [f"| {k} | {_fmt(v, 6)} |" for k, v in rows]
    series = summary.get("against_rate", {})
    if series:
        names = list(series)
        out += ["", "**The window against the rate** [s] (predicted pre-flight; simulated, and predicted from the "
                "run's convergence, where simulated; `-`: did not leave Q in the run):", "",
                "| rate [deg/s] | " + " | ".join(f"{n}: predicted" for n in names) +
                " | simulated | predicted from convergence | difference |", "|" + " --- |" * (len(names) + 4)]
        for i, row in enumerate(series[names[0]]):
            cells = [_fmt(series[n][i]["window_s"], 4) for n in names]
            cells += [_fmt(row.get("window_simulated_s"), 5), _fmt(row.get("window_predicted_from_convergence_s"), 5),
                      _fmt(row.get("window_rel_error"), 2)]
            out.append(f"| {row['rate_deg_s']:g} | " + " | ".join(cells) + " |")
    best = summary.get("best_momentum")
    if best:
        cmp_ = best.get("compared_window_s", {})
        out += ["", f"**The best initial momentum** at {summary.get('rate_deg_s')} deg/s (pre-flight windows, search "
                f"horizon {_fmt(best.get('horizon_s'))} s, {best.get('evaluations')} predictions; bounds |v_b| <= "
                f"{_fmt(best['bounds']['v_max_mm_s'])} mm/s, |w_b| <= {_fmt(best['bounds']['w_max_deg_s'])} deg/s):",
                "", "| initial momentum | base twist v_b [mm/s], w_b [deg/s] | window, predicted [s] | "
                "window, simulated [s] |", "| --- | --- | --- | --- |",
                f"| the scenario's (the paper's) | - | {_fmt(cmp_.get('scenario'), 4)} | "
                f"{_fmt(summary.get('run', {}).get('window_simulated_s'), 5)} |",
                f"| zero | 0 | {_fmt(cmp_.get('zero'), 4)} | "
                f"{_fmt(best.get('zero_momentum_run', {}).get('window_simulated_s'), 5)} |",
                f"| the best found | {[round(x, 2) for x in best['base_linear_velocity_mm_s']]}, "
                f"{[round(x, 3) for x in best['base_angular_velocity_deg_s']]} | {_fmt(best.get('window_s'), 4)} | "
                f"{_fmt(best.get('run', {}).get('window_simulated_s'), 5)} |"]
        if best.get("run"):
            r = best["run"]
            out += ["", f"With the best momentum the run's relative errors stay below 0.1 mm from "
                    f"{_fmt(r.get('t_position_below_s'))} s and below 0.01 deg from {_fmt(r.get('t_angle_below_s'))} s "
                    f"to its end ({_fmt(r.get('final_position_error_mm'))} mm, {_fmt(r.get('final_angle_error_deg'))} "
                    "deg there; `-` in the simulated column: it held the grasp point for the whole run)."]
    return "\n".join(out) + "\n"


def dumping_markdown(dumping: dict) -> str:
    """The latest start of the thrusters' dump per thrust level (`ffdrake singularity --dumping`)."""
    out = ["| f_max per thruster [N] | latest start [s] | smallest sigma_min from it | note |",
           "| --- | --- | --- | --- |"]
    for r in dumping.get("levels", []):
        out.append(f"| {r['f_max_N']:g} | {_fmt(r['latest_start_s'], 4)} | {_fmt(r.get('sigma_min_min'), 4)} | "
                   f"{_cell(r.get('note') or '')} |")
    out += ["", f"Without thrusters the drift leaves Q at {_fmt(dumping.get('t_leave_Q_without_s'), 4)} s. "
            f"Prediction from: {_cell(dumping.get('start', '-'))}."]
    return "\n".join(out) + "\n"


def observer_markdown(summary: dict) -> str:
    names = {"with_observer": "decoupling + observer", "pd_with_observer": "PD + observer",
             "without_observer": "decoupling on the camera directly"}
    out = [f"| run | EE error RMS after {summary['settled_t_s']:g} s [mm] | final error [mm] | stops [s] | "
           f"max h error after {summary['h_t_s']:g} s | h error < 1 % from [s] |", "|" + " --- |" * 6]
    for name, r in summary["runs"].items():
        out.append(f"| {names.get(name, name)} | {_fmt(r['rms_error_after_settled_mm'])} | "
                   f"{_fmt(r['final_error_mm'])} | {_fmt(r['t_stop_s'], 4)} ({_cell(r['stop_reason'].split(':')[0])})"
                   f" | {_fmt(r.get('h_error_rel_after_h_t'))} | {_fmt(r.get('t_h_error_below_1pc_s'))} |")
    out += ["", f"PD's RMS error over the decoupling control's: {_fmt(summary['pd_over_decoupling_rms'])}."]
    return "\n".join(out) + "\n"


def observer_sweep_markdown(data: dict) -> str:
    out = [f"{data['n']} uncertain model(s) per case, {data['duration_s']:g} s per run.", "",
           "| camera [Hz] | latency [ms] | noise | controller | final error [mm] | members: median final error "
           "[mm] | members: max final error [mm] | status | advantage over PD |", "|" + " --- |" * 9]
    for r in data["rows"]:
        out.append(f"| {r['camera_hz']:g} | {r['latency_ms']:g} | x{r['noise_factor']:g} | {r['controller']} | "
                   f"{_fmt(r['nominal_final_error_mm'])} | {_fmt(r['members_final_error_median_mm'])} | "
                   f"{_fmt(r['members_final_error_max_mm'])} | {r['nominal_status']} | "
                   f"{_cell(_fmt(r['advantage_over_pd']))} |")
    return "\n".join(out) + "\n"


def capture_markdown(summary: dict) -> str:
    """The capture run's phases and figures (ffdrake.capture_summary) as tables."""
    out = []
    for name, s in summary["runs"].items():
        c = s.get("capture")
        if not c:
            continue
        out += [f"**`{name}`** (stops at {_fmt(s['t_stop'], 4)} s: {_cell(s['stop_reason'])})", "",
                "| phase | starts at [s] |", "| --- | --- |"]
        out += [f"| {phase} | {_fmt(t, 4)} |" for phase, t in c["phases"].items()]
        g, d = c.get("grasp", {}), c.get("detumble", {})
        rows = [("relative speed at contact [mm/s]", g.get("relative_speed_mm_s")),
                ("relative rate at contact [deg/s]", g.get("relative_rate_deg_s")),
                ("peak grasp force [N]", g.get("peak_force_N")), ("peak grasp torque [N m]", g.get("peak_torque_Nm")),
                ("momentum balance over the grasp's first second, linear / angular (relative)",
                 f"{_fmt(g.get('momentum_balance_linear_rel'))} / {_fmt(g.get('momentum_balance_angular_rel'))}"),
                ("joined momentum at the grasp, linear [kg m/s]", d.get("momentum_at_grasp_linear")),
                ("joined momentum at the grasp, angular about the joined CoM [kg m^2/s]",
                 d.get("momentum_at_grasp_angular_cm")),
                ("time to detumble [s]", d.get("time_to_detumble_s")),
                ("time to rest, linear / angular [s]",
                 f"{_fmt(d.get('time_to_rest_linear_s'))} / {_fmt(d.get('time_to_rest_angular_s'))}"),
                ("estimate the thrusters drove to zero, left at the end, linear / angular (relative)",
                 f"{_fmt(d.get('estimate_left_linear_rel'))} / {_fmt(d.get('estimate_left_angular_rel'))}"),
                ("momentum left at the end, linear / angular (relative)",
                 f"{_fmt(d.get('momentum_left_linear_rel'))} / {_fmt(d.get('momentum_left_angular_rel'))}"),
                ("momentum balance after the grasp (relative)", d.get("momentum_balance_rel")),
                ("largest joint deviation from the grasp's configuration [deg]", d.get("max_joint_deviation_deg")),
                ("peak joint torque after the grasp [N m]",
                 max(d["peak_joint_torque_Nm"]) if d.get("peak_joint_torque_Nm") else None),
                ("propellant after the grasp / in all [kg]",
                 f"{_fmt(d.get('propellant_kg'))} / {_fmt(c.get('propellant_kg'))}"),
                ("smallest sigma_min", c.get("sigma_min_min")),
                ("target filter at the grasp: angular velocity error [deg/s]",
                 c.get("filter", {}).get("angular_velocity_deg_s_at_grasp")),
                ("target filter at the grasp: G's position / attitude error [mm / deg]",
                 f"{_fmt(c.get('filter', {}).get('position_mm_at_grasp'))} / "
                 f"{_fmt(c.get('filter', {}).get('angle_deg_at_grasp'))}"),
                ("the joined CoM's speed at the end [mm/s]", d.get("final_speed_mm_s")),
                ("E's speed relative to G at the end [mm/s]", c.get("final_relative_speed_mm_s"))]
        out += ["", "| | |", "| --- | --- |"] + [f"| {k} | {_fmt(v)} |" for k, v in rows] + [""]
    return "\n".join(out) + "\n"


def capture_campaign_markdown(summary: dict) -> str:
    """The capture campaign's cases (ffdrake.campaign.capture_campaign) as a table."""
    out = [f"{summary['n']} uncertain member(s) per case and the nominal; the target's inertia "
           f"+-{100 * summary['target_uncertainty']['inertia']:g} % in the plant.", "",
           "| rate [deg/s] | momentum (x paper) | captured | at rest | turning stopped | grasp at, median [s] | "
           "contact speed, max [mm/s] | grasp force, max [N] | detumble, median / max [s] | propellant, max [kg] | "
           "failures |",
           "|" + " --- |" * 11]
    for r in summary["cases"]:
        fails = ", ".join(f"{k.removeprefix('failed_')}: {v}" for k, v in r.items() if k.startswith("failed_") and v)
        out.append(f"| {r['rate_deg_s']:g} | {r['momentum_scale']:g} | {_fmt(r['captured_share'])} | "
                   f"{_fmt(r['detumbled_share'])} | {_fmt(r.get('turning_stopped_share'))} | "
                   f"{_fmt(r['t_grasp_median_s'])} | "
                   f"{_fmt(r['relative_speed_max_mm_s'])} | {_fmt(r['peak_force_max_N'])} | "
                   f"{_fmt(r['time_to_detumble_median_s'])} / {_fmt(r['time_to_detumble_max_s'])} | "
                   f"{_fmt(r['propellant_max_kg'])} | {_cell(fails) or '-'} |")
    return "\n".join(out) + "\n"


def ci_markdown(record: dict) -> str:
    """The suite's timing (ci.json of scripts/docs_results.py ci: {"ci": ...}): `.ci/run` as a whole, its pytest
    part, the fast layer, and the slowest tests pytest listed."""
    ci = record["ci"]
    out = ["| | |", "| --- | --- |",
           f"| `.ci/run` on a fresh clone (setup, every test, the docs) [s] | {_fmt(ci['ci_run_s'])} |",
           f"| of which pytest, {ci['passed']} passed, {ci['skipped']} skipped [s] | {_fmt(ci['pytest_s'])} |",
           f"| the fast layer, {ci['fast_layer_passed']} passed: the command / pytest's own count [s] | "
           f"{_fmt(ci['fast_layer_s'])} / {_fmt(ci['fast_layer_pytest_s'])} |", "",
           "The slowest tests (pytest's `--durations`; a module fixture's time is its first test's setup):", "",
           "| test | phase | s |", "| --- | --- | --- |"]
    out += [f"| `{_cell(d['test'])}` | {d['phase']} | {_fmt(d['s'])} |" for d in ci["slowest"]]
    return "\n".join(out) + "\n"


RESULT_TABLES = {"reproduce": ("summary", reproduce_markdown), "campaign": ("summary", campaign_markdown),
                 "singularity": ("summary", singularity_markdown), "thrusters": ("dumping", dumping_markdown),
                 "thrusters_campaign": ("summary", campaign_markdown), "tumbling": ("summary", tumbling_markdown),
                 "bench": ("bench", bench_markdown), "compare": ("compare", compare_markdown),
                 "observer": ("summary", observer_markdown), "composed": ("summary", reproduce_markdown),
                 "observer_sweep": ("observer_sweep", observer_sweep_markdown),
                 "capture": ("summary", capture_markdown),
                 "capture_campaign": ("capture_summary", capture_campaign_markdown), "ci": ("ci", ci_markdown)}


def results_markdown(name: str) -> str:
    got = read_results(name)
    if got is None:
        return (f"```{{note}}\nNo committed results for `{name}` yet: `python scripts/docs_results.py {name}` "
                "writes them.\n```\n")
    meta, data = got
    key, render = RESULT_TABLES[name]
    images = [f"```{{image}} /measurements/{name}/{f}\n:alt: {f}\n```\n" for f in meta["files"] if f.endswith(".png")]
    return provenance_markdown(meta) + "\n" + render(data[key]) + "\n" + "".join(images)


def substitutions() -> dict:
    """The committed results as MyST substitutions ({{ reproduce.runs.decoupling.t_stop }} in a page)."""
    out = {}
    for name in RESULT_TABLES:
        got = read_results(name)
        if got is not None:
            meta, data = got
            out[name] = {**data.get(RESULT_TABLES[name][0], {}), "meta": meta}
    return out


# ---------------------------------------------------------------------------------------------------------------
# Sphinx.


def write_generated(warn) -> None:
    GENERATED.mkdir(exist_ok=True)
    (DOCS / "api.rst").write_text(api_page(public_modules()))
    rows = load_equations()
    for problem in check_equations(rows):
        warn(problem)
    (GENERATED / "equations.md").write_text(equations_markdown(rows))
    (GENERATED / "systems.md").write_text(ports_markdown(public_systems(), system_arguments()))
    fields, problems = fields_markdown(scenario_configs())
    for problem in problems:
        warn(problem)
    (GENERATED / "scenario_fields.md").write_text(fields)
    (GENERATED / "scenario_defaults.md").write_text(scenario_defaults_yaml())
    for name in RESULT_TABLES:
        (GENERATED / f"results_{name}.md").write_text(results_markdown(name))
    from ffdrake.benchmark import breakdown_markdown, goals_markdown  # the committed bench's breakdown and goals
    bench = read_results("bench")
    (GENERATED / "results_bench_breakdown.md").write_text(breakdown_markdown(bench[1]["bench"] if bench else {}))
    (GENERATED / "results_bench_goals.md").write_text(goals_markdown(bench[1]["bench"] if bench else {}))


def _config_inited(app, config) -> None:
    from sphinx.util import logging
    log = logging.getLogger("ffdrake_docs")
    write_generated(lambda msg: log.warning(msg, type="ffdrake", subtype="docs"))
    config.myst_substitutions = {**config.myst_substitutions, **substitutions()}


_ARGS = re.compile(r"^(?P<indent>\s*)(?P<head>.*?)\s*\bArgs:\s*(?P<rest>.*)$")
_ENTRY = re.compile(r"^[A-Za-z_]\w*(?:, [A-Za-z_]\w*)*(?: \([^)]*\))?: ")
_SPECIAL = re.compile(r"([*|\\])")
_TRAILING_UNDERSCORE = re.compile(r"(?<=\w)_(?=[^\w]|$)")


def _escape(line: str) -> str:
    """Escape reST's inline markup characters outside `code` spans: ffdrake's docstrings are plain text
    (|x| is a norm, * a product)."""
    def esc(text: str) -> str:  # also a word's trailing underscore (`name_` is a reference in reST)
        return _TRAILING_UNDERSCORE.sub(r"\\_", _SPECIAL.sub(r"\\\1", text))

    parts = line.split("`")
    if len(parts) % 2 == 0:  # an unpaired backtick: escape everything
        return esc(line)
    return "`".join(esc(p) if i % 2 == 0 else p for i, p in enumerate(parts))


def _indent(line: str) -> int:
    return len(line) - len(line.lstrip())


def plain_docstring_to_rst(lines: list[str]) -> list[str]:
    """ffdrake's plain-text docstring as reST for Napoleon: an `Args:` that ends (or starts) a line of text gets a
    section of its own, with its entries indented under it; an indented block after a line of text (a formula)
    becomes a block quote; inline markup characters are escaped."""
    out: list[str] = []
    i, bullet = 0, None  # bullet: the indentation of the list item being continued
    while i < len(lines):
        line = lines[i]
        m = _ARGS.match(line)
        if m and not line.strip().startswith(">>>"):
            if m.group("head"):
                out += [m.group("indent") + _escape(m.group("head")), ""]
            base = _indent(line)
            out.append(" " * base + "Args:")
            body = [m.group("rest")] if m.group("rest") else []
            i += 1
            start = i
            while i < len(lines) and lines[i].strip():
                i += 1
            inner = min((_indent(x) for x in lines[start:i]), default=0)
            body += [x[inner:] for x in lines[start:i]]
            entries = [b for b in body if not b.startswith(" ")]
            if entries and all(_ENTRY.match(b) for b in entries):
                # Google-style entries under the header; continuation lines (indented in the source) further in
                out += [" " * (base + 4) + _escape(b) for b in body]
            else:  # free text after "Args:": a paragraph
                out[-1] = " " * base + "*Args:* " + " ".join(_escape(b.strip()) for b in body)
            out.append("")
            continue
        prev = out[-1] if out else ""
        stripped = line.lstrip()
        if stripped[:2] in ("* ", "- "):  # a bullet: a list, with a blank line before it
            if prev.strip() and bullet is None:
                out.append("")
            bullet = _indent(line)
            out.append(line[:bullet + 2] + _escape(line[bullet + 2:]))
            i += 1
            continue
        if not (bullet is not None and stripped and _indent(line) == bullet + 2):  # not a bullet's continuation
            bullet = None if stripped else bullet
            if stripped and prev.strip() and _indent(line) != _indent(prev):
                out.append("")  # a block quote (a formula) needs a blank line before and after
        out.append(_escape(line))
        i += 1
    return out


def _docstring_to_rst(app, what, name, obj, options, lines) -> None:
    lines[:] = plain_docstring_to_rst(list(lines))


def setup(app):
    app.connect("config-inited", _config_inited)
    app.connect("autodoc-process-docstring", _docstring_to_rst, priority=400)  # before Napoleon (500)
    return {"version": "1", "parallel_read_safe": True}
