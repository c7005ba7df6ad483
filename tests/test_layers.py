"""The package's layers (docs/architecture.md, "Layers") as import-linter contracts in pyproject.toml: the tree keeps
them (ffdrake.scenario is a package: its row covers its submodules), and they do catch what they forbid (an upward
import, a cycle, a module without a layer, an upward import from a submodule).

Each check runs `lint-imports` on a source tree in a subprocess (under a second: grimp parses every module, imports
none), so the copies in tmp_path are checked exactly as the tree is."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LINT_TIMEOUT_S = 120  # s: one run takes ~0.6 s here; the limit is for a loaded machine
LINT = "import sys; from importlinter.cli import lint_imports_command; sys.exit(lint_imports_command())"


def lint(root: Path) -> subprocess.CompletedProcess:
    """`lint-imports` with this repository's contracts on the package below `root` (ffdrake/)."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(root), os.environ.get("PYTHONPATH", "")])}
    return subprocess.run([sys.executable, "-c", LINT, "--config", str(ROOT / "pyproject.toml"), "--no-cache"],
                          cwd=root, env=env, capture_output=True, text=True, timeout=LINT_TIMEOUT_S)


def copy_package(tmp_path: Path) -> Path:
    """The package's Python sources copied to tmp_path/ffdrake (what the contracts read)."""
    shutil.copytree(ROOT / "ffdrake", tmp_path / "ffdrake", ignore=shutil.ignore_patterns("__pycache__", "*.yaml"))
    return tmp_path / "ffdrake"


def test_the_package_keeps_its_layers():
    r = lint(ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "2 kept, 0 broken" in r.stdout


def test_an_upward_import_and_a_cycle_break_the_contracts(tmp_path):
    pkg = copy_package(tmp_path)
    with open(pkg / "dynamics.py", "a") as f:  # the mathematics layer importing the scenarios' layer
        f.write("\nfrom ffdrake import scenario as _upward  # noqa\n")
    r = lint(tmp_path)
    assert r.returncode == 1 and "ffdrake.dynamics -> ffdrake.scenario" in r.stdout, r.stdout + r.stderr
    assert "ffdrake's layers BROKEN" in r.stdout
    assert "no import cycles between sibling modules (within a layer too) BROKEN" in r.stdout


def test_a_new_module_must_be_given_a_layer(tmp_path):
    pkg = copy_package(tmp_path)
    (pkg / "unplaced.py").write_text('"""A module no layer names."""\n')
    r = lint(tmp_path)
    assert r.returncode == 1 and "ffdrake.unplaced" in r.stdout, r.stdout + r.stderr


def test_a_submodule_of_the_scenario_package_is_held_to_its_layer(tmp_path):
    pkg = copy_package(tmp_path)
    with open(pkg / "scenario" / "stages.py", "a") as f:  # the scenarios' layer importing a study
        f.write("\nfrom ffdrake import campaign as _upward  # noqa\n")
    r = lint(tmp_path)
    assert r.returncode == 1 and "ffdrake.scenario.stages -> ffdrake.campaign" in r.stdout, r.stdout + r.stderr
