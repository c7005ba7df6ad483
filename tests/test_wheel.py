"""The wheel carries its models: build the wheel from a copy of the checkout, install it into a fresh virtual
environment outside the checkout, and run the command line there from an empty folder.

The new environment gets ffdrake from the wheel only (installed with --no-deps; the checkout is not on its path:
the commands run in an empty folder without PYTHONPATH, and the test asserts where ffdrake is imported from). Its
dependencies (Drake, numba, ...) come from the test's own environment through a .pth file naming the folders they
are installed in, so nothing is downloaded but the build backend (setuptools, from the package index, as for any
`pip wheel .`). Numba's cache of the checkout's kernels (filled here by a short run if it is not yet) is copied
beside the installed modules, so the commands load the kernels instead of compiling them again (about a minute):
numba keys an entry on its module's contents and the function's bytecode, the same in the wheel, and compiles
anything it cannot load. The runs are short (0.2 s simulated).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import zipfile
from importlib import metadata
from pathlib import Path

import pytest

CHECKOUT = Path(__file__).resolve().parent.parent
# What is not source: setuptools writes build/ and *.egg-info into the tree it builds, hence the copy; docs/_build is
# the site (.ci/run builds it while the tests run).
NOT_SOURCE = shutil.ignore_patterns(".git", ".venv", "build", "_build", "dist", "*.egg-info", "__pycache__",
                                    ".pytest_cache", "results", "out")
COMMAND_TIMEOUT_S = 600  # one command; one that compiled numba's kernels would take about a minute here


def _run(cmd: list, cwd: Path, env: dict | None = None) -> subprocess.CompletedProcess:
    proc = subprocess.run([str(c) for c in cmd], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=COMMAND_TIMEOUT_S)
    assert proc.returncode == 0, f"{' '.join(map(str, cmd))} exited {proc.returncode}:\n{proc.stdout}\n{proc.stderr}"
    return proc


def _source_files() -> set[str]:
    """The package's files in the checkout, by their path in the wheel (models/sdf installs as ffdrake/sdf)."""
    out = set()
    for root, prefix in ((CHECKOUT / "ffdrake", "ffdrake"), (CHECKOUT / "models" / "sdf", "ffdrake/sdf")):
        for p in root.rglob("*"):
            if p.is_file() and "__pycache__" not in p.parts and p.suffix in (".py", ".yaml", ".sdf"):
                out.add(f"{prefix}/{p.relative_to(root).as_posix()}")
    return out


def _copy_kernel_caches(site: Path) -> None:
    """Fill numba's cache of this process's kernels (ffdrake.fast and systems._kernels) for what the commands run, by
    a short simulation (loaded if cached), and copy it with the digest of the kernel sources
    (ffdrake.fast.clear_stale_caches) beside the wheel's modules in `site`."""
    import ffdrake
    from ffdrake.scenario import load_scenario, with_changes
    from ffdrake.simulation import simulate
    simulate(with_changes(load_scenario("paper_sec7"), duration_s=0.002), progress=False)
    for package in ("fast", "systems"):
        cache = Path(ffdrake.__file__).parent / package / "__pycache__"
        into = site / "ffdrake" / package / "__pycache__"
        into.mkdir(exist_ok=True)
        for f in [*cache.glob("*.nb[ic]"), *cache.glob("kernel_sources.sha256")]:
            shutil.copy2(f, into / f.name)


def _dependency_folders(wheel: Path) -> list[str]:
    """The folders holding this environment's installs of the wheel's requirements (Requires-Dist, no extras)."""
    with zipfile.ZipFile(wheel) as z:
        meta = next(n for n in z.namelist() if n.endswith(".dist-info/METADATA"))
        lines = z.read(meta).decode().splitlines()
    names = [re.match(r"[A-Za-z0-9._-]+", line.split(":", 1)[1].strip()).group(0)
             for line in lines if line.startswith("Requires-Dist:") and "extra ==" not in line]
    assert "drake" in names, lines
    return sorted({str(Path(metadata.distribution(n).locate_file("")).resolve()) for n in names})


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_the_wheel_runs_the_command_line_from_a_fresh_environment(tmp_path):
    src, dist, env_dir, work, scenarios = (tmp_path / d for d in ("src", "dist", "venv", "work", "scenarios"))
    shutil.copytree(CHECKOUT, src, ignore=NOT_SOURCE)
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", dist, src], cwd=tmp_path)
    (wheel,) = dist.glob("ffdrake-*.whl")
    with zipfile.ZipFile(wheel) as z:
        missing = _source_files() - set(z.namelist())
    assert not missing, f"the wheel lacks {sorted(missing)}: list the package in pyproject.toml"

    _run([sys.executable, "-m", "venv", env_dir], cwd=tmp_path)
    paths = json.loads(_run([env_dir / "bin" / "python", "-c",
                             "import json, sysconfig; print(json.dumps(sysconfig.get_paths()))"], cwd=tmp_path).stdout)
    site, scripts = Path(paths["purelib"]), Path(paths["scripts"])
    _run([scripts / "python", "-m", "pip", "install", "-q", "--no-deps", "--no-index", wheel], cwd=tmp_path)
    (site / "ffdrake_test_dependencies.pth").write_text("\n".join(_dependency_folders(wheel)) + "\n")
    _copy_kernel_caches(site)

    work.mkdir()
    scenarios.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    where = json.loads(_run([scripts / "python", "-c",
                             "import json, ffdrake; from ffdrake.models import model_path; "
                             "print(json.dumps([ffdrake.__file__, str(model_path('free_floating_7dof'))]))"],
                            cwd=work, env=env).stdout)
    for path in (Path(p).resolve() for p in where):
        assert path.is_relative_to(site.resolve()) and not path.is_relative_to(CHECKOUT), where

    ffdrake = scripts / "ffdrake"
    (scenarios / "short.yaml").write_text("model: free_floating_7dof\nduration_s: 0.2\n")
    _run([ffdrake, "run", scenarios / "short.yaml", "--out", "run"], cwd=work, env=env)
    summary = json.loads((work / "run" / "summary.json").read_text())
    assert summary["runs"]["short"]["stop_reason"] == "duration reached", summary["runs"]["short"]
    assert (work / "run" / "index.html").is_file() and (work / "run" / "short.npz").is_file()

    _run([ffdrake, "diagram", "paper_sec7", "--out", "diagram"], cwd=work, env=env)
    assert (work / "diagram" / "paper_sec7.dot").is_file()

    _run([ffdrake, "singularity", "--scenario", "paper_sec7", "--no-simulation", "--grid", "5", "--scales", "0", "1",
          "--out", "singularity"], cwd=work, env=env)
    singularity = json.loads((work / "singularity" / "summary.json").read_text())
    assert singularity["model"] == "free_floating_7dof" and singularity["t_leave_Q_predicted"] > 0, singularity

    _run([ffdrake, "montecarlo", "--n", "2", "--duration", "0.2", "--workers", "0", "--quiet", "--out", "mc"],
         cwd=work, env=env)
    assert sorted(p.name for p in (work / "mc" / "members").iterdir()) == [
        "member_0000.json", "member_0001.json", "nominal.json"]
    assert (work / "mc" / "summary.json").is_file() and (work / "mc" / "members.csv").is_file()
