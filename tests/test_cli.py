"""The command line's errors: every bad path option of every command ends in exit 2 and one line naming the option
and the path, before anything runs; any other exception (a bug) keeps its traceback.

Fast: the work each command would do (simulations, campaigns, the benchmark, the diagrams, the drift prediction)
is replaced by a function that fails the test if it is reached, so every check must fire before it.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import ffdrake
from ffdrake.cli import main
from ffdrake.errors import FfdrakeError

# Where each command's work starts (module, attribute): reaching it means a check came too late.
WORK = {
    "bench": ("ffdrake.benchmark", "run"),
    "compare": ("ffdrake.campaign.compare", "run_comparison"),
    "diagram": ("ffdrake.commands.diagram", "render_scenarios"),
    "montecarlo": ("ffdrake.campaign.runner", "run_campaigns"),
    "replay": ("ffdrake.visualize", "save_replay_html"),
    "reproduce": ("ffdrake.reproduce", "run_all"),
    "run": ("ffdrake.reproduce", "run_all"),
    "replay --serve": ("ffdrake.visualize", "serve_folder"),
    "singularity": ("ffdrake.analysis", "predict_drift"),
    "tune": ("ffdrake.tuning", "propose_gains"),
}
# The arguments of each command apart from --out (the scenario: a packaged one), and the kind of --out.
BASE = {
    "bench": ["bench", "--quick"],
    "compare": ["compare", "--quick", "--workers", "0", "--quiet"],
    "diagram": ["diagram", "paper_sec7"],
    "montecarlo": ["montecarlo", "--n", "1", "--workers", "0", "--quiet"],
    "reproduce": ["reproduce"],
    "run": ["run", "paper_sec7"],
    "singularity": ["singularity", "--scenario", "paper_sec7", "--no-simulation"],
    "tune": ["tune", "paper_sec7"],
}
FOLDER_COMMANDS = sorted(set(BASE) - {"bench", "tune"})  # --out is a folder (bench, tune: a file)
SCENARIO_COMMANDS = ("compare", "diagram", "montecarlo", "run", "singularity", "tune")
CAMPAIGN_COMMANDS = ("compare", "montecarlo")


@pytest.fixture(scope="module", autouse=True)
def every_module_imported():
    """Every ffdrake module imported before anything is patched: a module first imported while a function is patched
    (a command's lazy `from ffdrake.report import ...`, whose `from ffdrake.visualize import save_replay_html` binds
    the name) would keep the fake for the tests that run after these in the same process."""
    import importlib
    import pkgutil

    import ffdrake

    for info in pkgutil.walk_packages(ffdrake.__path__, "ffdrake."):
        importlib.import_module(info.name)


@pytest.fixture(autouse=True)
def nothing_runs(monkeypatch):
    import importlib

    for command, (module, name) in WORK.items():
        def reached(*args, _command=command, **kw):
            raise AssertionError(f"ffdrake {_command}: the work started before the inputs were checked")
        monkeypatch.setattr(importlib.import_module(module), name, reached)


@pytest.fixture
def files(tmp_path) -> dict[str, Path]:
    """Bad inputs: a file, a non-empty folder, a path under a file, a missing path, a broken YAML, a YAML list,
    a text file called .npz, an .npz that is not traces."""
    f = {"file": tmp_path / "a_file", "full": tmp_path / "full", "missing": tmp_path / "missing.yaml"}
    f["file"].write_text("mine\n")
    f["full"].mkdir()
    (f["full"] / "keep.txt").write_text("mine\n")
    f["under_file"] = f["file"] / "sub"
    f["broken_yaml"] = tmp_path / "broken.yaml"
    f["broken_yaml"].write_text("duration_s: [1\n  controller: pd\n")  # a parse error reported over several lines
    f["list_yaml"] = tmp_path / "list.yaml"
    f["list_yaml"].write_text("- duration_s\n- 1\n")
    f["text_npz"] = tmp_path / "text.npz"
    f["text_npz"].write_text("not an archive\n")
    f["other_npz"] = tmp_path / "other.npz"
    np.savez(f["other_npz"], a=np.zeros(3))
    return f


def refused(argv: list[str], capsys) -> str:
    """Run `ffdrake ARGV`: it must exit 2 with exactly one line on stderr, `ffdrake CMD: error: ...`; the line."""
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"ffdrake {argv[0]}: error: "), err
    assert "Traceback" not in err
    return lines[0]


# ---------------------------------------------------------------------------------------------------------------
# --out


@pytest.mark.parametrize("command", FOLDER_COMMANDS)
@pytest.mark.parametrize("bad, says", [("file", "is a file"), ("full", "--overwrite"),
                                       ("under_file", "cannot be created")])
def test_a_bad_out_folder_is_refused_naming_it(command, bad, says, files, capsys):
    out = files[bad]
    line = refused(BASE[command] + ["--out", str(out)], capsys)
    assert f"--out {out}" in line and says in line
    assert [p.name for p in files["full"].iterdir()] == ["keep.txt"]  # nothing written into a refused folder


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root may write into any folder")
@pytest.mark.parametrize("command", FOLDER_COMMANDS)
def test_an_out_folder_that_is_not_writable_is_refused(command, tmp_path, capsys):
    parent = tmp_path / "locked"
    parent.mkdir()
    parent.chmod(0o500)
    try:
        line = refused(BASE[command] + ["--out", str(parent / "out")], capsys)
    finally:
        parent.chmod(0o700)
    assert f"--out {parent / 'out'}" in line


@pytest.mark.parametrize("bad, says", [("full", "is a folder"), ("under_file", "cannot be created")])
def test_a_bad_bench_out_file_is_refused_naming_it(bad, says, files, capsys):
    out = files[bad] / "bench.json" if bad == "under_file" else files[bad]
    line = refused(BASE["bench"] + ["--out", str(out)], capsys)
    assert f"--out {out}" in line and says in line


# ---------------------------------------------------------------------------------------------------------------
# Scenarios, campaign folders, traces


def scenario_argv(command: str, scenario: Path, out: Path) -> list[str]:
    argv = [x if x != "paper_sec7" else str(scenario) for x in BASE[command]]
    if command in ("compare", "montecarlo"):
        argv += ["--scenario", str(scenario)]
    return argv + ["--out", str(out)]


@pytest.mark.parametrize("command", SCENARIO_COMMANDS)
@pytest.mark.parametrize("bad, says", [("missing", "does not exist"), ("broken_yaml", "line 2"),
                                       ("list_yaml", "mapping")])
def test_a_bad_scenario_is_refused_before_the_out_folder_is_made(command, bad, says, files, tmp_path, capsys):
    out = tmp_path / "new"
    line = refused(scenario_argv(command, files[bad], out), capsys)
    assert str(files[bad]) in line and says in line
    assert not out.exists()


@pytest.mark.parametrize("command", CAMPAIGN_COMMANDS)
@pytest.mark.parametrize("bad, says", [("missing", "does not exist"), ("file", "is a file")])
def test_resume_needs_the_campaign_folder(command, bad, says, files, capsys):
    line = refused(BASE[command] + ["--out", str(files[bad]), "--resume"], capsys)
    assert line.startswith(f"ffdrake {command}: error: --resume: --out {files[bad]} {says}"), line


@pytest.mark.parametrize("bad, says", [("missing", "does not exist"), ("full", "is a folder"),
                                       ("text_npz", "not an .npz archive"), ("other_npz", "not traces written")])
def test_bad_traces_are_refused_before_the_out_folder_is_made(bad, says, files, tmp_path, capsys):
    out = tmp_path / "new"
    argv = ["singularity", "--scenario", "paper_sec7", "--traces", str(files[bad]), "--out", str(out)]
    line = refused(argv, capsys)
    assert f"--traces {files[bad]}" in line and says in line
    assert not out.exists()


@pytest.mark.parametrize("joints, says", [(6, "not a run of the scenario's robot (7 joints"),
                                           (7, "not at the scenario's q0")])
def test_traces_of_another_run_are_refused_before_the_out_folder_is_made(joints, says, tmp_path, capsys):
    """paper_sec7's robot has 7 joints and starts away from q = 0: a 6-joint run, or a run from q = 0, is not its."""
    from ffdrake.traces import Traces

    state = np.zeros((1, 2 * joints + 13))
    state[0, 0] = 1.0  # the identity quaternion, the joints at 0
    run = Traces(t=np.zeros(1), state=state, state_names=[f"x{k}" for k in range(state.shape[1])], X_WT=np.eye(4),
                 model_sdf="", ee_frame="ee", controller="pd", stop_reason="duration reached", t_stop=0.0)
    path = run.save(tmp_path / "other_run.npz")
    out = tmp_path / "new"
    line = refused(["singularity", "--scenario", "paper_sec7", "--traces", str(path), "--out", str(out)], capsys)
    assert f"--traces {path}" in line and says in line
    assert not out.exists()


@pytest.mark.slow
def test_the_command_line_names_an_existing_out_file_without_a_traceback(files):
    """`ffdrake run paper_sec7 --out FILE` (an existing file) is one line, not a NotADirectoryError traceback, and
    the file is left as it was."""
    root = str(Path(ffdrake.__file__).parents[1])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([root, os.environ.get("PYTHONPATH", "")])}
    r = subprocess.run([sys.executable, "-m", "ffdrake.cli", "run", "paper_sec7", "--out", str(files["file"])],
                       capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 2, r.stderr
    assert r.stderr.splitlines() == [f"ffdrake run: error: --out {files['file']} is a file; give a folder (new or "
                                     "empty) to write into."]
    assert files["file"].read_text() == "mine\n"


# ---------------------------------------------------------------------------------------------------------------
# Bugs are not disguised


# A function each command calls first, once its arguments are parsed.
FIRST_CALL = {
    "bench": ("ffdrake.commands", "output_file"),
    "compare": ("ffdrake.scenario", "load_scenario"),
    "diagram": ("ffdrake.scenario", "load_scenario"),
    "montecarlo": ("ffdrake.scenario", "load_scenario"),
    "reproduce": ("ffdrake.reproduce", "paper_runs"),
    "run": ("ffdrake.scenario", "load_scenario"),
    "singularity": ("ffdrake.scenario", "load_scenario"),
}


@pytest.mark.parametrize("command", sorted(FIRST_CALL))
@pytest.mark.parametrize("exc", [np.linalg.LinAlgError("Singular matrix"), ValueError("a bug"),
                                 KeyError("a bug")], ids=lambda e: type(e).__name__)
def test_a_bug_keeps_its_traceback(command, exc, monkeypatch, tmp_path, capsys):
    import importlib

    assert not isinstance(exc, FfdrakeError)

    def bug(*args, **kw):
        raise exc
    module, name = FIRST_CALL[command]
    monkeypatch.setattr(importlib.import_module(module), name, bug)
    with pytest.raises(type(exc)) as info:
        main(BASE[command] + ["--out", str(tmp_path / "out")])
    assert info.value is exc
    assert "error:" not in capsys.readouterr().err


def test_an_interrupt_is_one_line_and_exit_130(monkeypatch, tmp_path, capsys):
    def interrupted(*args, **kw):
        raise KeyboardInterrupt
    monkeypatch.setattr("ffdrake.scenario.load_scenario", interrupted)
    assert main(["run", "paper_sec7", "--out", str(tmp_path / "out")]) == 130
    assert capsys.readouterr().err.splitlines() == ["ffdrake run: interrupted."]


def test_an_ffdrake_error_from_deep_inside_is_one_line(monkeypatch, tmp_path, capsys):
    from ffdrake.errors import SingularConfigurationError

    def singular(*args, **kw):
        raise SingularConfigurationError("T_N is singular at q = ...\n  (sigma_min = 0): move away from it")
    monkeypatch.setattr("ffdrake.scenario.load_scenario", singular)
    assert main(["run", "paper_sec7", "--out", str(tmp_path / "out")]) == 2
    assert capsys.readouterr().err.splitlines() == [
        "ffdrake run: error: T_N is singular at q = ... (sigma_min = 0): move away from it"]


# ---------------------------------------------------------------------------------------------------------------
# ffdrake replay (replays of traces files, the --serve view)


@pytest.mark.parametrize("bad, says", [("missing", "does not exist"), ("text_npz", "not an .npz archive"),
                                       ("other_npz", "not traces written")])
def test_replay_refuses_bad_traces_files(bad, says, files, capsys):
    line = refused(["replay", str(files[bad])], capsys)
    assert line.startswith(f"ffdrake replay: error: {files[bad]} ") and says in line


@pytest.mark.parametrize("argv, says", [([], "give traces files"),
                                        (["a.npz", "b.npz", "--out", "r.html"], "--out takes one traces file"),
                                        (["a.npz", "--serve", "."], "--serve FOLDER takes no traces files"),
                                        (["--serve", ".", "--port", "x"], "--port x")])
def test_replay_refuses_bad_combinations(argv, says, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    line = refused(["replay", *argv], capsys)
    assert says in line
    assert not list(tmp_path.iterdir())


def test_a_meshcat_that_cannot_serve_is_one_line(tmp_path, monkeypatch, capsys):
    def cannot(*args, **kw):
        raise RuntimeError("Meshcat failed to open a websocket port")
    monkeypatch.setattr("ffdrake.visualize.serve_folder", cannot)
    line = refused(["replay", "--serve", str(tmp_path), "--host", "no.such.host"], capsys)
    assert "--serve: Meshcat could not serve (Meshcat failed to open a websocket port)" in line


@pytest.mark.parametrize("given", ["folder/missing", "a_folder"])
def test_a_scenario_path_is_never_taken_for_a_packaged_name(tmp_path, monkeypatch, capsys, given):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "a_folder").mkdir()
    code = main(["run", given, "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.splitlines()
    assert code == 2 and len(err) == 1 and f"scenario file {given} " in err[0], err
    assert not (tmp_path / "out").exists()
