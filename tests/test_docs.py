"""The documentation's generators and its committed results: the results pages show what the code produces; the
tables generated from the package (API modules, equation table, scenario fields, ports) are complete. The site
itself is built (and its tutorials executed) by the docs build in .ci/run."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "docs" / "_ext"))
import ffdrake_docs as fd  # noqa: E402

RESULTS = ROOT / "docs" / "measurements"


def test_every_committed_result_has_its_files_and_provenance():
    folders = [p for p in RESULTS.iterdir() if p.is_dir()]
    assert folders, "docs/measurements/ is empty: python scripts/docs_results.py all"
    for folder in folders:
        meta = json.loads((folder / "meta.json").read_text())
        assert {"command", "date", "machine", "versions", "commit", "files"} <= meta.keys()
        for name in meta["files"]:
            assert (folder / name).is_file(), f"{folder.name}/{name} listed in meta.json but not committed"
            assert (folder / name).stat().st_size < 512_000, f"{folder.name}/{name}: only small files belong here"


def test_every_committed_result_renders_its_table():
    """Each committed result's page section is its table (what the docs build includes), not a note or an error."""
    for name in fd.RESULT_TABLES:
        if (RESULTS / name / "meta.json").is_file():
            text = fd.results_markdown(name)
            assert "No committed results" not in text and "|" in text, name


@pytest.mark.slow
def test_committed_reproduce_summary_is_what_the_code_produces():
    """The first 2 s of the committed `decoupling` and `pd` runs, simulated again: the EE errors at 1 s and 2 s.
    The runs are deterministic (fixed RK3 steps of the control period); another CPU or BLAS changes them in the
    last bits (~1e-12 relative), any change of the dynamics, the law or the scenario by far more than 1e-6."""
    from ffdrake.metrics import error_mm_at
    from ffdrake.reproduce import paper_runs
    from ffdrake.simulation import simulate

    committed = json.loads((RESULTS / "reproduce" / "summary.json").read_text())["runs"]
    runs = paper_runs(duration_s=2.0)
    for name in ("decoupling", "pd"):
        got = error_mm_at(simulate(runs[name], progress=False), times=(1.0, 2.0))
        for t in ("1", "2"):
            assert got[t] == pytest.approx(committed[name]["error_mm_at"][t], rel=1e-6), (name, t)


def test_equation_table_covers_1_to_50_and_every_name_and_test_exists():
    rows = fd.load_equations()
    assert fd.check_equations(rows) == []
    # Not vacuous: a stale name, a missing test and a gap are each reported.
    stale = {"eq": "3", "what": "x", "code": ["ffdrake.dynamics.no_such"],
             "tests": ["tests/test_dynamics.py::test_no_such"]}
    problems = fd.check_equations(rows[2:] + [stale])
    assert any("no_such does not import" in p for p in problems)
    assert any("test_no_such does not exist" in p for p in problems)
    assert any("without a row" in p and "[1, 2]" in p for p in problems)


def test_api_lists_every_public_module_and_no_private_one():
    """The modules found by pkgutil against the package's files on disk."""
    modules = fd.public_modules()
    pkg = ROOT / "ffdrake"
    on_disk = {"ffdrake"}
    for path in pkg.rglob("*.py"):
        parts = ("ffdrake",) + path.relative_to(pkg).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        if "__pycache__" not in parts and not any(p.startswith("_") for p in parts):
            on_disk.add(".".join(parts))
    assert set(modules) == on_disk
    assert all(importlib.util.find_spec(m) for m in modules)


def test_scenario_fields_table_has_every_field_with_its_meaning():
    import dataclasses

    classes = fd.scenario_configs()
    table, problems = fd.fields_markdown(classes)
    assert problems == []
    for cls in classes:
        for f in dataclasses.fields(cls):
            assert f"| `{f.name}` |" in table
    rows = {line.split("|")[1].strip(): line for line in table.splitlines() if line.startswith("| `")}
    assert "| deg/s |" in rows["`qdot0_deg_s`"] and "| N m s/rad |" in rows["`D_n`"]  # units from the docstrings


def test_port_tables_show_the_papers_sizes():
    """For the 7-joint robot (r = 1): the decoupling controller reads h (6) and v_n (1) and writes tau (7); the
    estimator reads the 12-number EE pose; the momentum manager of the 12 thrusters writes 12 thrusts and the
    6-number base wrench, which the thrust compensation turns into 7 torques."""
    table = fd.ports_markdown(fd.public_systems(), fd.system_arguments())
    sections = {s.split("\n", 1)[0]: s for s in table.split("### ")[1:]}
    ctl = sections["MomentumDecouplingController"]
    assert "| `h` | input | 6 |" in ctl and "| `v_n` | input | 1 |" in ctl and "| `tau` | output | 7 |" in ctl
    assert "| `ee_pose` | input | 12 |" in sections["MomentumEstimator"]
    assert "| `v_n` | input |" not in sections["GeneralizedJacobianPD"]
    manager = sections["MomentumManager"]
    assert "| `thrust` | output | 12 |" in manager and "| `wrench` | output | 6 |" in manager
    assert "| `h` | input | 6 |" in manager and "| `ee_pose` | input | 12 |" in manager
    comp = sections["ThrustCompensation"]
    assert "| `wrench` | input | 6 |" in comp and "| `tau` | output | 7 |" in comp
    assert "| `plant_state` | input | 27 |" in sections["WrenchInTarget"]


def test_plain_docstrings_become_valid_rst():
    """ffdrake's plain-text conventions (|x| norms, `*`, "Args:" after a sentence, indented formulas, bullets)
    parse without a docutils message once converted; unconverted, the same text gives several."""
    import docutils.core
    import docutils.utils

    text = ("The error |e(t) - e_0| of x * y. Args:\n    a: the first [m].\n    b, c: two more.\n\n"
            "A formula:\n    f = M a + C v\nthen text again.\n* a bullet\n  continued\n* another\n")

    def messages(rst: str) -> int:
        settings = {"report_level": 5, "halt_level": 5, "warning_stream": False}
        doc = docutils.core.publish_doctree(rst, settings_overrides=settings)
        stream = [n for n in doc.findall(docutils.nodes.system_message) if n["level"] >= 2]
        return len(stream)

    from sphinx.ext.napoleon import Config
    from sphinx.ext.napoleon.docstring import GoogleDocstring
    converted = str(GoogleDocstring(fd.plain_docstring_to_rst(text.splitlines()), Config(napoleon_use_param=True)))
    assert messages(converted) == 0
    assert ":param a: the first [m]." in converted
    assert messages(text) >= 2
