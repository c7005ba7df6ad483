"""3D replays, live view, diagrams and the report page (no browser here: see test_browser.py)."""

from __future__ import annotations

import functools
import html.parser
import importlib.util
import json
import socket
import types
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from pydrake.common.yaml import yaml_dump_typed

from ffdrake.cli import main as cli
from ffdrake.console import quantity
from ffdrake.scenario import build_diagram, load_scenario, packaged_scenarios, with_changes
from ffdrake.simulation import simulate
from ffdrake.visualize import (GRAPHVIZ_MISSING, REPLAY_FPS, LiveView, diagram_dot, graphviz_available,
                               offline_meshcat, open_meshcat, record_replay, replay_html, save_replay_html,
                               split_viewer_script)

ROOT = Path(__file__).resolve().parent.parent
SHORT_S = 0.2  # s: long enough for a few animation frames, short enough for the slow reference controller
REPRODUCE_S = 0.1  # s: each of the four runs of `reproduce`
needs_graphviz = pytest.mark.skipif(not graphviz_available(), reason="Graphviz's `dot` is not installed "
                                    "(apt-get install graphviz); CI installs it")


@pytest.fixture(scope="module")
def short_traces():
    return simulate(with_changes(load_scenario("paper_sec7"), duration_s=SHORT_S), progress=False)


SCRIPT = ROOT / "diagrams" / "build_diagram.py"


def _script():
    """diagrams/build_diagram.py as a module."""
    spec = importlib.util.spec_from_file_location("build_diagram_script", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# ---------------------------------------------------------------------------------------------------------------
# Diagrams


@pytest.fixture(scope="module")
def checking_script():
    """diagrams/build_diagram.py as a module whose --check builds each packaged scenario's Diagram once for the
    module: its problems() computes diagram_dot(build_diagram(load_scenario(name)).diagram) per name, here the
    same three calls memoised by name (the real ones, the first time a name is asked for)."""
    script = _script()

    @functools.cache
    def dot_of(name: str) -> str:
        return diagram_dot(build_diagram(load_scenario(name)).diagram)

    script.load_scenario = lambda name: name
    script.build_diagram = lambda name: types.SimpleNamespace(diagram=name)
    script.diagram_dot = dot_of
    return script


def test_committed_diagrams_match_the_code(checking_script):
    """diagrams/ holds the .dot (and .svg) of every packaged scenario, as the code builds them now."""
    assert checking_script.main(["--check"]) == 0, "run: python diagrams/build_diagram.py --all"


def test_check_reports_stale_missing_and_left_over_diagrams(checking_script, tmp_path, capsys):
    script = checking_script
    for f in [*(ROOT / "diagrams").glob("*.dot"), *(ROOT / "diagrams").glob("*.svg")]:
        (tmp_path / f.name).write_bytes(f.read_bytes())
    assert script.problems(tmp_path) == []
    dot = tmp_path / "paper_sec7_pd.dot"
    dot.write_text(dot.read_text().replace("name=controller\n", "name=ctrl\n"))
    (tmp_path / "zero_momentum.svg").unlink()
    (tmp_path / "zero_momentum.dot").unlink()
    (tmp_path / "retired.svg").write_text("<svg/>")
    assert script.main(["--check", "--out", str(tmp_path)]) == 1
    assert capsys.readouterr().out.splitlines() == [
        "paper_sec7_pd.dot differs from the Diagram the code builds now", "zero_momentum.dot is missing",
        "zero_momentum.svg is missing", "retired.svg belongs to no packaged scenario",
        "Regenerate with: python diagrams/build_diagram.py --all"]


def test_dot_is_deterministic_and_shows_every_block_with_its_ports():
    s = load_scenario("paper_sec7")
    first = diagram_dot(build_diagram(s).diagram)
    build_diagram(load_scenario("paper_sec7_pd"))  # moves Drake's system-id counter
    assert diagram_dot(build_diagram(s).diagram) == first
    for block in ("plant", "scene_graph", "state_sampler", "joint_sensors", "camera", "estimator", "truth",
                  "controller", "log_state", "log_truth", "log_h_est", "log_tau"):
        assert f"name={block}\n" in first, block
    held_torque = diagram_dot(build_diagram(with_changes(s, momentum_source="truth")).diagram)
    assert "name=torque_hold\n" in held_torque and "name=state_sampler\n" not in held_torque
    for port in ("actuation", "plant_state", "ee_pose", "ee_twist", "q", "qdot", "h", "v_n", "tau", "sigma_min",
                 "h_true", "ee_position_error_norm"):
        assert f">{port}</TD>" in first, port
    assert "0x" not in first and "s2out:y2:e" in first


@pytest.mark.slow
def test_copyable_script_renders_the_committed_diagram(tmp_path):
    import subprocess
    import sys
    res = subprocess.run([sys.executable, str(SCRIPT), "paper_sec7_pd", "--out", str(tmp_path)],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "paper_sec7_pd.dot").read_text() == (ROOT / "diagrams" / "paper_sec7_pd.dot").read_text()


def test_copyable_script_simulates_a_packaged_scenario_and_a_file(tmp_path, capsys):
    """--simulate 0.2 prints the final end-effector error: finite, and below the initial target step (the
    closed loop moves the end effector toward the target)."""
    mine = tmp_path / "mine.yaml"
    mine.write_text(yaml_dump_typed(with_changes(load_scenario("paper_sec7_6dof"), target_dp_cm=[0.0, 2.0, 0.0])))
    script = _script()
    for scenario, step_mm in (("paper_sec7", 10 * np.hypot(3.5, 3.0)), (str(mine), 20.0)):
        assert script.main([scenario, "--simulate", str(SHORT_S)]) == 0
        line = capsys.readouterr().out.strip()
        assert line.startswith(f"{scenario}: t = {SHORT_S:.3f} s") and line.endswith("(duration reached)"), line
        error_mm = float(line.split("|p_E - p_T| = ")[1].split()[0])
        assert np.isfinite(error_mm) and 0 < error_mm < step_mm, line


@needs_graphviz
@pytest.mark.slow
def test_diagram_command_writes_dot_svg_png_and_refuses_an_existing_folder(tmp_path, capsys):
    out = tmp_path / "d"
    assert cli(["diagram", "paper_sec7_pd", "--out", str(out)]) == 0
    assert (out / "paper_sec7_pd.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    svg = (out / "paper_sec7_pd.svg").read_text()
    assert "GeneralizedJacobianPD" in svg and "name=log_tau" in svg
    assert (out / "paper_sec7_pd.dot").read_text() == (ROOT / "diagrams" / "paper_sec7_pd.dot").read_text()
    capsys.readouterr()
    assert cli(["diagram", "paper_sec7_pd", "--out", str(out)]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert cli(["diagram", "--all", "--out", str(out), "--overwrite"]) == 0
    assert {p.stem for p in out.glob("*.svg")} == set(packaged_scenarios())


def test_diagram_command_without_graphviz_writes_dot_and_names_the_package(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("PATH", str(tmp_path / "no-programs-here"))
    assert cli(["diagram", "paper_sec7", "--out", str(tmp_path / "d")]) == 0
    assert (tmp_path / "d" / "paper_sec7.dot").is_file()
    assert not (tmp_path / "d" / "paper_sec7.svg").exists()
    err = capsys.readouterr().err
    assert GRAPHVIZ_MISSING in err and "apt-get install graphviz" in err


def test_diagram_command_refuses_a_bad_scenario_before_writing(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("duration_s: -1.0\n")
    assert cli(["diagram", str(bad), "--out", str(tmp_path / "d")]) == 2
    assert "'duration_s'" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()


# ---------------------------------------------------------------------------------------------------------------
# Replays and Meshcat


class _Links(html.parser.HTMLParser):
    def __init__(self):
        super().__init__()
        self.links: list[str] = []

    def handle_starttag(self, tag, attrs):
        self.links += [v for k, v in attrs if k in ("href", "src") and v]


def test_replay_draws_the_logged_motion(short_traces, tmp_path):
    """The replay's plant (Drake's kinematics of the SDF) puts the end effector and the base where the run's own
    monitor (ffdrake.dynamics) logged them: the recording is the simulated motion."""
    tr = short_traces
    meshcat = offline_meshcat()
    rep = record_replay(tr, meshcat)
    np.testing.assert_allclose(rep.ee_path.T, tr.X_WT[:3, 3] + tr["ee_position_error"], atol=1e-9)
    np.testing.assert_allclose(rep.base_path.T, tr["base_position"], atol=1e-12)
    assert rep.frames[0] == 0 and rep.frames[-1] == len(tr.t) - 1
    assert len(rep.frames) >= SHORT_S * REPLAY_FPS
    for path in ("/ffdrake/target/x", "/ffdrake/ee_path", "/ffdrake/base_path", "/drake/robot/free_floating_7dof/base"):
        assert meshcat.HasPath(path), path
    page = save_replay_html(tr, tmp_path / "r.html", meshcat).read_text()
    assert page.startswith("<!DOCTYPE html>") and "data:application/octet-binary;base64," in page
    parser = _Links()
    parser.feed(page)  # the page's own tags (script text is not parsed): the viewer's script beside it, else data:
    scripts = [link for link in parser.links if not link.startswith("data:")]
    assert [p.name for p in tmp_path.glob("meshcat_viewer_*.js")] == scripts, parser.links


def _animation_tracks(page: str) -> dict[tuple[str, str], list[dict]]:
    """(path, property) -> the keys [{time (frame), value}] of the animation in a StaticHtml page: its Meshcat
    commands are inline msgpack (base64); the set_animation command holds one clip per path."""
    import base64
    import re
    msgpack = pytest.importorskip("msgpack")
    tracks = {}
    for blob in re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", page):
        cmd = msgpack.unpackb(base64.b64decode(blob), strict_map_key=False)
        if isinstance(cmd, dict) and cmd.get("type") == "set_animation":
            for anim in cmd["animations"]:
                for track in anim["clip"]["tracks"]:
                    tracks[(anim["path"], track["name"].lstrip("."))] = track["keys"]
    return tracks


def test_replay_shows_the_thrusters_following_the_logged_thrust(tmp_path):
    """A run with base thrusters (dumping from 0.1 s): the replay holds a plume cone per thruster, and the
    recording's animation (read from the standalone page) gives plume i, at each frame, the length
    PLUME_M_PER_N x its logged thrust (hidden at zero thrust) and the plumes' frame the base pose logged."""
    from pydrake.geometry import MeshcatAnimation

    from ffdrake.visualize import PLUME_M_PER_N, PLUME_MIN_N, REPLAY_FPS, THRUSTERS
    tr = simulate(with_changes(load_scenario("paper_sec7_thrusters"), duration_s=0.4,
                               thrusters={"start_s": 0.1}), progress=False)
    thrust = np.asarray(tr["thrust"])
    assert thrust[-1].max() > 1.0 and not thrust[0].any()  # off, then firing
    meshcat = offline_meshcat()
    rep = record_replay(tr, meshcat)
    assert rep.thrusters is not None and rep.thrusters.m == thrust.shape[1] == 12
    for i in range(12):
        assert meshcat.HasPath(f"{THRUSTERS}/{i}/plume/cone")
    tracks = _animation_tracks(meshcat.StaticHtml())
    # the sample each animation frame shows (Meshcat's frame number of the sample's time)
    sample = {MeshcatAnimation(REPLAY_FPS).frame(tr.t[k] - tr.t[0]): k for k in rep.frames}
    for i in range(12):
        scale = tracks[(f"{THRUSTERS}/{i}/plume", "scale")]
        visible = tracks[(f"{THRUSTERS}/{i}/plume", "visible")]
        assert [k["time"] for k in scale] == sorted(sample)
        f = thrust[[sample[k["time"]] for k in scale], i]
        lengths = np.array([k["value"][2] for k in scale])
        on = f > PLUME_MIN_N
        np.testing.assert_allclose(lengths[on], PLUME_M_PER_N * f[on], rtol=1e-12)
        assert [k["value"] for k in visible] == list(on)
    position = tracks[(THRUSTERS, "position")]
    np.testing.assert_allclose([k["value"] for k in position], tr.state[[sample[k["time"]] for k in position], 4:7],
                               atol=1e-12)


def test_replays_in_a_folder_share_one_viewer_script(short_traces, tmp_path):
    """Two replays in one folder load one viewer script file, written once (the second replay finds it there with
    the same text and leaves it) and inlined in neither page; the script is the one Meshcat's standalone page
    (replay_html) inlines, and put back in place of the link it gives that page again."""
    meshcat = offline_meshcat()
    first = save_replay_html(short_traces, tmp_path / "a_replay.html", meshcat)
    [script_file] = tmp_path.glob("meshcat_viewer_*.js")
    written = script_file.stat().st_mtime_ns
    second = save_replay_html(short_traces, tmp_path / "b_replay.html", meshcat)
    assert list(tmp_path.glob("*.js")) == [script_file] and script_file.stat().st_mtime_ns == written
    script = script_file.read_text()
    tag = f'<script src="{script_file.name}">'
    for page in (first.read_text(), second.read_text()):
        assert page.count(tag) == 1 and script[:2000] not in page and script[-2000:] not in page
        assert "MeshCat.Viewer(" in page and len(page) < len(script) / 10  # the page's own script, not the bundle
    standalone = replay_html(short_traces, meshcat)
    inline, linked = split_viewer_script(standalone)
    assert inline == script and linked.replace(tag, '<script type="text/javascript">' + script, 1) == standalone
    script_file.write_text("stale")  # not the viewer's text: written again
    save_replay_html(short_traces, tmp_path / "a_replay.html", meshcat)
    assert script_file.read_text() == script


def test_replay_command_shares_the_script_beside_the_traces_and_inlines_it_with_out(short_traces, tmp_path, capsys):
    """`ffdrake replay RUN.npz` writes RUN_replay.html and the viewer's script beside the traces; with `--out` the
    one page holds the script (the same text) and nothing is written beside it."""
    short_traces.save(tmp_path / "run.npz")
    assert cli(["replay", str(tmp_path / "run.npz")]) == 0
    [script] = tmp_path.glob("meshcat_viewer_*.js")
    assert f'<script src="{script.name}">' in (tmp_path / "run_replay.html").read_text()
    (tmp_path / "mail").mkdir()
    assert cli(["replay", str(tmp_path / "run.npz"), "--out", str(tmp_path / "mail" / "x.html")]) == 0
    assert [p.name for p in (tmp_path / "mail").iterdir()] == ["x.html"]
    assert split_viewer_script((tmp_path / "mail" / "x.html").read_text())[0] == script.read_text()
    assert capsys.readouterr().out.split() == [str(tmp_path / "run_replay.html"), str(tmp_path / "mail" / "x.html")]


# msgpack sizes of one animation key of Meshcat's recording (a fixmap of "time", a frame number below 65536, and
# "value", a fixarray of float64): position 1 + 5 + 3 + 6 + 1 + 3 x 9 = 43 B, quaternion 52 B; base64 in the page.
KEY_BYTES = {"position": 43, "quaternion": 52}
PAGE_BYTES_PER_BODY_FRAME = int(np.ceil(4 / 3 * sum(KEY_BYTES.values())))  # 127 B


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_a_2s_replay_costs_its_frames_and_no_viewer(tmp_path):
    """The replay of a 2 s run (REPLAY_FPS frames per second) is at most its static scene (the same replay with its
    first and last frames only) plus, per further frame, one position and one quaternion key per link of the SDF
    (PAGE_BYTES_PER_BODY_FRAME): about 20 kB above the static scene, against the 2.2 MB viewer script a page that
    inlined it again would add."""
    tr = simulate(with_changes(load_scenario("paper_sec7"), duration_s=2.0), progress=False)
    meshcat = offline_meshcat()
    frames = len(record_replay(tr, meshcat).frames)
    assert frames == int(2.0 * REPLAY_FPS) + 1
    static = save_replay_html(tr, tmp_path / "static.html", meshcat, fps=0.5).stat().st_size  # frames at 0, 2 s
    page = save_replay_html(tr, tmp_path / "r.html", meshcat).stat().st_size
    bound = static + (frames - 2) * tr.model_sdf.count("<link ") * PAGE_BYTES_PER_BODY_FRAME
    viewer = next(tmp_path.glob("meshcat_viewer_*.js")).stat().st_size
    assert static < page <= bound < viewer / 10, (static, page, bound, viewer)


def test_meshcat_port_in_use_is_reported_and_another_taken(capsys):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        busy = s.getsockname()[1]
        meshcat = open_meshcat(busy)
        assert meshcat.port() != busy
    err = capsys.readouterr().err
    assert f"port {busy} on localhost is in use; took port {meshcat.port()}" in err
    assert meshcat.web_url().startswith("http://localhost:")


@pytest.mark.slow
def test_live_view_serves_on_loopback_and_replays_each_run(short_traces, tmp_path, capfd):
    short_traces.save(tmp_path / "old.npz")  # there before: not shown
    live = LiveView(tmp_path, port=0, initial=load_scenario("paper_sec7"))
    try:
        assert live.url.startswith("http://localhost:")
        with urllib.request.urlopen(live.url, timeout=10) as r:  # the page, from this machine
            assert b"<html" in r.read().lower()
        short_traces.save(tmp_path / "decoupling.npz")
        live.wait_idle()
        assert live.replayed == ["decoupling"] and not live.failed
    finally:
        live.close()
    assert live._proc.returncode == 0
    assert f"Meshcat live view: {live.url}" in capfd.readouterr().err


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_live_view_on_a_port_in_use_takes_another(tmp_path, capfd):
    """The live view's child process (`ffdrake replay --serve`, ~2 s to start) on a busy port takes another and
    says so. Slow: its fallback is open_meshcat's, which test_meshcat_port_in_use_is_reported_and_another_taken
    checks in the fast layer."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        busy = s.getsockname()[1]
        live = LiveView(tmp_path, port=busy)
        live.close()
    assert f":{busy}" not in live.url
    assert f"port {busy} on localhost is in use" in capfd.readouterr().err


# ---------------------------------------------------------------------------------------------------------------
# The report page


@pytest.mark.slow
def test_reproduce_writes_a_report_with_replays_diagrams_and_figures(tmp_path):
    out = tmp_path / "out"
    # exit 1: the paper's claims (error at 10 s, ...) cannot hold in 0.1 s, and the page says so
    assert cli(["reproduce", "--duration", str(REPRODUCE_S), "--out", str(out)]) == 1
    page = (out / "index.html").read_text()
    parser = _Links()
    parser.feed(page)
    links = set(parser.links)
    for link in links:
        assert "://" not in link and not link.startswith("/"), link
        assert (out / link).is_file(), link
    summary = json.loads((out / "summary.json").read_text())
    for name, entry in summary["runs"].items():
        assert {f"{name}_replay.html", f"{name}.npz", f"diagram_{name}.svg"} <= links, name
        assert entry["traces"] in links
        assert f"<h3>{name}</h3>" in page
    assert set(summary["figures"].values()) <= links and "summary.json" in links
    assert "http:" not in page and "https:" not in page
    assert "controller: pd" in page and f"duration_s: {REPRODUCE_S}" in page  # the scenarios as run, as YAML
    assert f'<td class="num">{quantity(REPRODUCE_S, "s")}</td>' in page  # t_stop in the run's table


@pytest.mark.slow
def test_run_writes_a_report_without_replays_and_keeps_the_file_text(tmp_path):
    scenario = tmp_path / "mine.yaml"
    scenario.write_text("# my short run\n" + yaml_dump_typed(
        with_changes(load_scenario("paper_sec7_6dof"), duration_s=0.05)))
    out = tmp_path / "out"
    assert cli(["run", str(scenario), "--out", str(out), "--no-html"]) == 0
    page = (out / "index.html").read_text()
    assert "# my short run" in page and "ffdrake replay" in page
    assert not list(out.glob("*_replay.html")) and not list(out.glob("*.js"))
    assert (out / "diagram_mine.dot").is_file()


def test_run_refuses_an_existing_folder_unless_overwrite(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    assert cli(["run", "paper_sec7", "--out", str(out), "--html"]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert [p.name for p in out.iterdir()] == ["keep.txt"]


def test_read_stl_reads_binary_and_ascii_alike(tmp_path):
    """The same two triangles written as binary and as ASCII STL read back as the same vertices and faces (binary
    in float32: exact for these values)."""
    from ffdrake.visualize import read_stl
    tri = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 0, 1], [1, 0.5, 1], [0, 1, 1.25]]], dtype=float)
    binary = np.zeros(2, dtype=[("normal", "<f4", 3), ("v", "<f4", (3, 3)), ("attribute", "<u2")])
    binary["v"] = tri
    (tmp_path / "b.stl").write_bytes(b"\0" * 80 + np.uint32(2).tobytes() + binary.tobytes())
    facets = "".join("facet normal 0 0 1\n outer loop\n" + "".join(f"  vertex {x} {y} {z}\n" for x, y, z in t)
                     + " endloop\nendfacet\n" for t in tri)
    (tmp_path / "a.stl").write_text(f"solid two\n{facets}endsolid two\n")
    for name in ("b.stl", "a.stl"):
        vertices, faces = read_stl(tmp_path / name)
        np.testing.assert_array_equal(vertices.T.reshape(2, 3, 3), tri)
        np.testing.assert_array_equal(faces, np.arange(6).reshape(2, 3).T)
