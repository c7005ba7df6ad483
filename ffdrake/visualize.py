"""Seeing a run: 3D replays of saved Traces in Meshcat (an HTML page that opens from file:, or a served live view)
and the scenario's Diagram rendered with pydot and Graphviz.

Replays are recorded from `Traces.state` after the run, with a fresh plant built from `Traces.model_sdf` (its
visual geometry) and a `MeshcatVisualizer`: the poses shown are exactly the simulated ones and recording costs
nothing during the simulation. The replays of a folder share one copy of Meshcat's viewer script (VIEWER_SCRIPT,
about 2.2 MB), which each page loads with a relative `<script src>`. Meshcat serves on loopback (`localhost`)
unless told otherwise. The command line: `ffdrake replay` (ffdrake/commands/replay.py).
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import logging
import re
import select
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.geometry import (Cylinder, Mesh, Meshcat, MeshcatCone, MeshcatParams, MeshcatVisualizer,
                              MeshcatVisualizerParams, Rgba, Role, Sphere)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import DiagramBuilder

from ffdrake import layouts
from ffdrake.capture_summary import PHASES, phase_times
from ffdrake.errors import VisualizeError
from ffdrake.conventions import rotation_from_quaternion
from ffdrake.plant import ModelOptions, add_free_floating_plant
from ffdrake.thrusters import ThrusterLayout, faces12
from ffdrake.traces import Traces

LOOPBACK = "localhost"
DEFAULT_PORT = 7000  # Drake's first default port
# Frames per second of simulated time in a recorded replay. The viewer interpolates between frames (positions
# linearly, rotations by slerp); a frame costs the page 127 B per moving body (a position and a quaternion key,
# base64) and 78 B per thruster: the 120 s thruster run's replay is 2.9 MB at 10 frames per second, 7.7 MB at 30.
REPLAY_FPS = 10.0
# The file, beside the replays, of Meshcat's viewer script (three.js and MeshCat) that StaticHtml inlines; named by
# the first 12 hex digits of its SHA-256, so a replay always loads the viewer it was written with.
VIEWER_SCRIPT = "meshcat_viewer_{digest}.js"
_VIEWER_TAG = '<script type="text/javascript">'  # StaticHtml's first script: the viewer's bundle
SCENE = "/ffdrake"  # Meshcat path of the target triad and the paths
EE_PATH_RGBA = Rgba(0.85, 0.1, 0.75, 1.0)  # magenta
BASE_PATH_RGBA = Rgba(1.0, 0.45, 0.0, 1.0)  # orange: the base frame's origin (its CoM)
TRIAD_LENGTH = 0.25  # m
TRIAD_RADIUS = 0.012  # m
THRUSTERS = f"{SCENE}/thrusters"  # Meshcat path of the thruster plumes (moves with the base)
PLUME_M_PER_N = 0.05  # m/N: a plume's length per newton of thrust (10 N: 0.5 m, half the base's side)
PLUME_RADIUS = 0.06  # m: the plume cone's radius at its full length
PLUME_MIN_N = 1e-9  # N: a plume shows above this thrust (below it a thrust is the allocation's rounding, ~1e-16 N)
PLUME_RGBA = Rgba(1.0, 0.55, 0.1, 0.75)
GRASP = f"{SCENE}/grasp"  # Meshcat path of the gripper's marker at G: open (amber), closed (green)
GRASP_RADIUS = 0.05  # m
GRASP_RGBA = {"open": Rgba(1.0, 0.75, 0.0, 0.8), "closed": Rgba(0.1, 0.8, 0.2, 0.9)}

# Diagrams: depth 1 shows every block of build_diagram (plant, scene graph, joint sensors, camera, estimator, truth
# monitor, controller, zero-order holds, loggers) with its port names; the plant is split into an input node and an
# output node so the signal flows left to right.
DIAGRAM_DEPTH = 1
DIAGRAM_OPTIONS = {"plant/split": "I/O"}
GRAPHVIZ_PACKAGE = "graphviz"
GRAPHVIZ_MISSING = (f"Graphviz's `dot` program was not found on PATH, so only the .dot file was written. Install "
                    f"it for SVG and PNG: `apt-get install {GRAPHVIZ_PACKAGE}` (Debian/Ubuntu; the package "
                    f"'{GRAPHVIZ_PACKAGE}' elsewhere too), or render the .dot file yourself.")


# ---------------------------------------------------------------------------------------------------------------
# Meshcat servers


@contextlib.contextmanager
def _quiet_drake_log():
    """Silence Drake's "Meshcat listening for connections" INFO line (we print our own, or none)."""
    logger = logging.getLogger("drake")
    level = logger.level
    logger.setLevel(logging.WARNING)
    try:
        yield
    finally:
        logger.setLevel(level)


def open_meshcat(port: int | None = DEFAULT_PORT, host: str = LOOPBACK, *, quiet: bool = False,
                 out=None) -> Meshcat:
    """A Meshcat server on `host` (loopback by default) and `port` (0: an ephemeral port, None: the first free port
    from 7000). A port in use is reported and another one taken. Meshcat must then be used from this thread only
    (Drake enforces it)."""
    out = out or sys.stderr
    if host not in (LOOPBACK, "127.0.0.1", "::1") and not quiet:
        print(f"Meshcat: serving on {host!r}, not loopback: other machines may reach this view.", file=out)
    with _quiet_drake_log():
        try:
            meshcat = Meshcat(MeshcatParams(host=host, port=port, show_stats_plot=False))
        except RuntimeError as exc:
            if port in (None, 0) or "port" not in str(exc):
                raise
            meshcat = Meshcat(MeshcatParams(host=host, port=None, show_stats_plot=False))
            print(f"Meshcat: port {port} on {host} is in use; took port {meshcat.port()} instead.", file=out)
    return meshcat


def offline_meshcat() -> Meshcat:
    """A Meshcat for recording only: loopback, an ephemeral port, no messages."""
    return open_meshcat(0, LOOPBACK, quiet=True)


# ---------------------------------------------------------------------------------------------------------------
# Replays


@dataclass
class Replay:
    """What `record_replay` put into a Meshcat. Args:
        frames: the sample indices of `Traces` that became animation frames.
        ee_path, base_path: the end-effector and base positions in W per sample [m] (3 x N), as drawn.
        duration_s: the simulated time the animation covers [s].
        thrusters: the thruster layout drawn (None: the traces hold no `thrust`).
    """

    frames: np.ndarray
    ee_path: np.ndarray
    base_path: np.ndarray
    duration_s: float
    thrusters: ThrusterLayout | None = None


@dataclass
class _ReplayPlant:
    diagram: object
    ffp: object
    context: object
    plant_context: object
    ee_frame: object
    scratch: object = None  # the folder of the .obj copies of .stl meshes (_stl_as_obj, if any), removed with it

    @property
    def plant(self):
        return self.ffp.plant


def _replay_plant(model_sdf: str, ee_frame: str, meshcat: Meshcat | None, prefix: str = "robot",
                  target_sdf: str = "", options: ModelOptions = ModelOptions()) -> _ReplayPlant:
    """A plant of the SDF (its visual geometry, its meshes found through the packages of `options`), and of the
    target's SDF if any (a tumbling target: its state follows the robot's in Traces.state), with its SceneGraph and,
    given `meshcat`, a MeshcatVisualizer."""
    builder = DiagramBuilder()
    ffp = add_free_floating_plant(builder, model_text=model_sdf, ee_frame=ee_frame, target_text=target_sdf or None,
                                  options=options)
    scratch = _stl_as_obj(ffp)
    if meshcat is not None:
        MeshcatVisualizer.AddToBuilder(builder, ffp.scene_graph, meshcat, MeshcatVisualizerParams(prefix=prefix))
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant = ffp.plant
    return _ReplayPlant(diagram, ffp, context, plant.GetMyMutableContextFromRoot(context), ffp.ee(), scratch)


def read_stl(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """The triangles of an STL file, binary or ASCII: (vertices 3 x 3M, faces 3 x M), each face its own three
    vertices."""
    data = Path(path).read_bytes()
    if data[:5].lower() == b"solid" and b"facet" in data[:1024]:
        numbers = re.findall(rb"vertex\s+(\S+)\s+(\S+)\s+(\S+)", data)
        vertices = np.array(numbers, dtype=float).reshape(-1, 3)
    else:
        count = int(np.frombuffer(data, dtype="<u4", count=1, offset=80)[0])
        facets = np.frombuffer(data, dtype=[("normal", "<f4", 3), ("v", "<f4", (3, 3)), ("attribute", "<u2")],
                               count=count, offset=84)
        vertices = facets["v"].reshape(-1, 3).astype(float)
    return np.asfortranarray(vertices.T), np.asfortranarray(np.arange(len(vertices), dtype=np.int32).reshape(-1, 3).T)


def _stl_as_obj(ffp) -> tempfile.TemporaryDirectory | None:
    """Replace each .stl mesh of the illustration geometry by the same triangles as an .obj file (the scale kept),
    in a temporary folder it returns (None: no .stl): Meshcat's viewer does not read the STL files Drake sends it
    (its STL loader wants an ArrayBuffer, meshcat-dev/meshcat#50, and the page stops applying commands), while it
    reads OBJ."""
    inspector = ffp.scene_graph.model_inspector()
    stl = [g for g in inspector.GetAllGeometryIds(Role.kIllustration)
           if isinstance(inspector.GetShape(g), Mesh) and inspector.GetShape(g).extension() == ".stl"]
    if not stl:
        return None
    scratch = tempfile.TemporaryDirectory(prefix="ffdrake_replay_")
    for g in stl:
        shape = inspector.GetShape(g)
        vertices, faces = read_stl(shape.source().path())
        obj = Path(scratch.name) / f"{g.get_value()}.obj"
        lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in vertices.T] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces.T]
        obj.write_text("\n".join(lines) + "\n")
        ffp.scene_graph.ChangeShape(ffp.plant.get_source_id(), g, Mesh(str(obj), shape.scale3()))
    return scratch


def paths_from_states(rp: _ReplayPlant, states: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(p_WE, p_WB, positions of every body origin) per state, from the plant's kinematics: 3 x N, 3 x N, M x 3."""
    plant, pc = rp.plant, rp.plant_context
    ee, base = np.empty((3, len(states))), np.empty((3, len(states)))
    bodies = []
    stride = max(1, len(states) // 40)
    for i, x in enumerate(states):
        plant.SetPositionsAndVelocities(pc, x)
        ee[:, i] = rp.ee_frame.CalcPoseInWorld(pc).translation()
        base[:, i] = x[layouts.BASE_POSE.slices["base_position"]]
        if i % stride == 0 or i == len(states) - 1:
            instances = list(rp.ffp.instances) + ([rp.ffp.target] if rp.ffp.target is not None else [])
            bodies += [plant.EvalBodyPoseInWorld(pc, plant.get_body(b)).translation()
                       for i in instances for b in plant.GetBodyIndices(i)]
    return ee, base, np.array(bodies)


def draw_triad(meshcat: Meshcat, path: str, X_W: RigidTransform, *, length: float = TRIAD_LENGTH,
               radius: float = TRIAD_RADIUS, opacity: float = 1.0) -> None:
    """A frame triad (x red, y green, z blue cylinders, a grey sphere at the origin) at X_W."""
    meshcat.SetTransform(path, X_W)
    axes = (("x", RotationMatrix.MakeYRotation(np.pi / 2), [1, 0, 0]),
            ("y", RotationMatrix.MakeXRotation(-np.pi / 2), [0, 1, 0]),
            ("z", RotationMatrix(), [0, 0, 1]))
    for name, R, direction in axes:
        meshcat.SetObject(f"{path}/{name}", Cylinder(radius, length), Rgba(*direction, opacity))
        meshcat.SetTransform(f"{path}/{name}", RigidTransform(R, 0.5 * length * np.asarray(direction, float)))
    meshcat.SetObject(f"{path}/origin", Sphere(1.6 * radius), Rgba(0.5, 0.5, 0.5, opacity))


def _clear(meshcat: Meshcat) -> None:
    """Delete the robot (under /drake), our scene (an absolute path, outside /drake) and the recording."""
    meshcat.Delete()
    meshcat.Delete(SCENE)
    meshcat.DeleteRecording()
    meshcat.SetProperty("/Grid", "visible", False)  # a space robot: no floor


def _frame_indices(t: np.ndarray, fps: float) -> np.ndarray:
    """The sample index shown at each animation frame (the last sample not after the frame's time), unique."""
    if len(t) == 0:
        return np.zeros(0, dtype=int)
    frames = np.arange(0.0, t[-1] - t[0] + 0.5 / fps, 1.0 / fps) + t[0]
    idx = np.searchsorted(t, frames + 1e-9, side="right") - 1
    return np.unique(np.append(np.clip(idx, 0, len(t) - 1), len(t) - 1))


def _set_camera(meshcat: Meshcat, points: np.ndarray, margin: float = 0.6) -> None:
    """Look at the cloud of points (grown by `margin` [m], about half the base's side) from above and to the
    side (+x, a little -y), far enough to see all of it: the arm of the packaged robots reaches along +y."""
    lo, hi = points.min(axis=0) - margin, points.max(axis=0) + margin
    center = 0.5 * (lo + hi)
    radius = max(0.5 * float(np.linalg.norm(hi - lo)), 1.0)
    direction = np.array([0.6, -0.2, 0.5])
    meshcat.SetCameraPose(center + 1.4 * radius * direction / np.linalg.norm(direction), center)


def _thruster_layout(traces: Traces, layout: ThrusterLayout | None) -> ThrusterLayout | None:
    """The layout to draw: None without a `thrust` trace; `layout`, else the packaged faces12, if it has as many
    thrusters as the trace."""
    if "thrust" not in traces.signals:
        return None
    layout = layout or faces12()
    m = np.asarray(traces["thrust"]).shape[1]
    if layout.m != m:
        raise VisualizeError(f"the traces hold {m} thrusts and the thruster layout has {layout.m}; give the "
                             "scenario's layout (ffdrake.scenario.scenario_layout).")
    return layout


def plume_pose(position: np.ndarray, direction: np.ndarray) -> RigidTransform:
    """X_BP of a thruster's plume in B: at the thruster, +z_P along the plume (-d_i: the gas leaves opposite to the
    force on the base)."""
    return RigidTransform(RotationMatrix.MakeFromOneVector(-np.asarray(direction, float), 2), position)


def _draw_thrusters(meshcat: Meshcat, layout: ThrusterLayout) -> None:
    """A plume cone per thruster under THRUSTERS/i (apex at the nozzle, unit length along +z_P, scaled per frame)."""
    for i, (p, d) in enumerate(zip(np.asarray(layout.positions), np.asarray(layout.directions))):
        meshcat.SetTransform(f"{THRUSTERS}/{i}", plume_pose(p, d))
        meshcat.SetObject(f"{THRUSTERS}/{i}/plume/cone", MeshcatCone(1.0, PLUME_RADIUS, PLUME_RADIUS), PLUME_RGBA)


def _animate_thrusters(meshcat: Meshcat, x: np.ndarray, thrust: np.ndarray, t: float) -> None:
    """One frame: the plumes at the base pose of plant state x, plume i PLUME_M_PER_N * thrust[i] long (hidden at
    thrusts up to PLUME_MIN_N)."""
    base = layouts.BASE_POSE.slices
    meshcat.SetTransform(THRUSTERS, RigidTransform(RotationMatrix(rotation_from_quaternion(x[base["base_quaternion"]])),
                                                   x[base["base_position"]]), time_in_recording=t)
    for i, f in enumerate(thrust):
        on = float(f) > PLUME_MIN_N
        meshcat.SetProperty(f"{THRUSTERS}/{i}/plume", "visible", on, time_in_recording=t)
        meshcat.SetProperty(f"{THRUSTERS}/{i}/plume", "scale", [1.0, 1.0, PLUME_M_PER_N * float(f) if on else 1e-6],
                            time_in_recording=t)


def _animate_grasp(meshcat: Meshcat, rp: _ReplayPlant, G, closed: bool, t: float) -> None:
    """One frame: the gripper's marker at the pose of the frame G in the replay plant's context, the open or the
    closed one shown."""
    meshcat.SetTransform(GRASP, G.CalcPoseInWorld(rp.plant_context), time_in_recording=t)
    meshcat.SetProperty(f"{GRASP}/open", "visible", not closed, time_in_recording=t)
    meshcat.SetProperty(f"{GRASP}/closed", "visible", closed, time_in_recording=t)


def record_replay(traces: Traces, meshcat: Meshcat, *, fps: float = REPLAY_FPS, prefix: str = "robot",
                  thrusters: ThrusterLayout | None = None) -> Replay:
    """Record `traces` into `meshcat` as an animation (StartRecording / PublishRecording): the robot from the SDF's
    visual geometry at every logged plant state (and a tumbling target's, both bodies), the target frame as a triad
    (a tumbling target's G at t = 0), the end-effector path and the base path as lines, the camera set to show it
    all. Any previous content of `meshcat` is deleted.

    When the traces hold `thrust` (base thrusters), a plume cone per thruster of `thrusters` (default: the packaged
    faces12 layout) rides on the base, PLUME_M_PER_N times the logged thrust long at each frame. When they hold the
    gripper's status, a marker rides on G, amber while the gripper is open and green from its closing."""
    if len(traces.t) == 0:
        raise VisualizeError("the traces hold no samples; nothing to replay.")
    layout = _thruster_layout(traces, thrusters)
    _clear(meshcat)
    rp = _replay_plant(traces.model_sdf, traces.ee_frame, meshcat, prefix, traces.target_sdf,
                       ModelOptions.from_json(traces.model_options))
    ee, base, bodies = paths_from_states(rp, traces.state)
    X_WT = RigidTransform(np.asarray(traces.X_WT))
    draw_triad(meshcat, f"{SCENE}/target", X_WT)
    for name, points, rgba in (("ee_path", ee, EE_PATH_RGBA), ("base_path", base, BASE_PATH_RGBA)):
        meshcat.SetLine(f"{SCENE}/{name}", points, 3.0, rgba)
        # Drawn over the robot: the end effector sits inside the last joint's sphere, the base origin in the box.
        meshcat.SetProperty(f"{SCENE}/{name}/<object>", "material.depthTest", False)
        meshcat.SetProperty(f"{SCENE}/{name}/<object>", "renderOrder", 10.0)
    _set_camera(meshcat, np.vstack([bodies, ee.T, base.T, X_WT.translation()[None, :]]))
    if layout is not None:
        _draw_thrusters(meshcat, layout)
    grasp = "gripper_closed" in traces.signals
    if grasp:
        G = rp.plant.GetFrameByName(traces.grasp_frame, rp.ffp.target)
        for state, rgba in GRASP_RGBA.items():
            meshcat.SetObject(f"{GRASP}/{state}", Sphere(GRASP_RADIUS), rgba)
    frames = _frame_indices(np.asarray(traces.t), fps)
    meshcat.StartRecording(frames_per_second=fps, set_visualizations_while_recording=True)
    t0 = float(traces.t[0])
    for k in frames:
        t = float(traces.t[k]) - t0
        rp.context.SetTime(t)
        rp.plant.SetPositionsAndVelocities(rp.plant_context, traces.state[k])
        rp.diagram.ForcedPublish(rp.context)
        if layout is not None:
            _animate_thrusters(meshcat, traces.state[k], traces["thrust"][k], t)
        if grasp:
            _animate_grasp(meshcat, rp, G, bool(traces["gripper_closed"][k, 0] > 0.5), t)
    meshcat.StopRecording()
    meshcat.PublishRecording()
    return Replay(frames=frames, ee_path=ee, base_path=base, duration_s=float(traces.t[-1] - t0), thrusters=layout)


def replay_html(traces: Traces, meshcat: Meshcat | None = None, *, fps: float = REPLAY_FPS,
                thrusters: ThrusterLayout | None = None) -> str:
    """A standalone HTML page (Meshcat's StaticHtml: everything inline, no server needed) that plays the run; for
    a capture, with the phase and the time written over the scene (phase_overlay)."""
    mc = meshcat or offline_meshcat()
    record_replay(traces, mc, fps=fps, thrusters=thrusters)
    html = mc.StaticHtml()
    if "gripper_closed" not in traces.signals:
        return html
    return html.replace("</body>", phase_overlay(phase_times(traces), float(traces.t[0])) + "</body>", 1)


PHASE_ID = "ffdrake-phase"  # the id of the overlay's element in a replay page


def phase_overlay(phases: dict[str, float | None], t0: float = 0.0) -> str:
    """An HTML element and a script that write the capture's phase (capture_summary.PHASES, each from its start
    time, relative to t0 as the recording is) and the replay's time over the scene, read from Meshcat's animation
    clock (the time of the viewer's animation action, which playing and seeking both set) at every browser frame."""
    starts = [[phases[name] - t0, name] for name in PHASES if phases.get(name) is not None]
    return (f'<div id="{PHASE_ID}" style="position:absolute;top:10px;left:10px;z-index:10;padding:4px 8px;'
            'font:16px sans-serif;color:#fff;background:rgba(0,0,0,0.55);border-radius:4px"></div>\n<script>\n'
            f"(function() {{ const starts = {json.dumps(starts)}; const el = document.getElementById('{PHASE_ID}');\n"
            "  function show() { let t = 0; try { t = viewer.animator.actions[0].time; } catch (e) {}\n"
            "    let name = starts.length ? starts[0][1] : ''; for (const [t0, n] of starts) if (t >= t0) name = n;\n"
            "    el.textContent = name + '   t = ' + t.toFixed(1) + ' s'; requestAnimationFrame(show); }\n"
            "  show(); })();\n</script>\n")


def viewer_script_name(script: str) -> str:
    """The file name (VIEWER_SCRIPT) of a viewer script."""
    return VIEWER_SCRIPT.format(digest=hashlib.sha256(script.encode()).hexdigest()[:12])


def split_viewer_script(page: str) -> tuple[str, str]:
    """(the viewer's script, the page that loads it from the file viewer_script_name(script) beside it) of a
    StaticHtml page: the script is the text of its first `<script type="text/javascript">` element (Meshcat's
    bundle, which defines MeshCat), replaced by `<script src=...>` in the same place (it runs before the page's
    own scripts, as inline)."""
    start = page.find(_VIEWER_TAG)
    end = page.find("</script>", start)
    script = page[start + len(_VIEWER_TAG):end] if start >= 0 and end >= 0 else ""
    if "MeshCat" not in script:
        raise VisualizeError("Meshcat's StaticHtml page holds no inline viewer script (has Drake changed its "
                             "page?); write the replay with standalone=True.")
    return script, f'{page[:start]}<script src="{viewer_script_name(script)}">{page[end:]}'


def write_viewer_script(folder: str | Path, script: str) -> Path:
    """The file viewer_script_name(script) in `folder`: written unless it is there already with that text."""
    path = Path(folder) / viewer_script_name(script)
    if not (path.is_file() and path.read_text(encoding="utf-8") == script):
        path.write_text(script, encoding="utf-8")
    return path


def save_replay_html(traces: Traces | str | Path, path: str | Path, meshcat: Meshcat | None = None, *,
                     fps: float = REPLAY_FPS, thrusters: ThrusterLayout | None = None,
                     standalone: bool = False) -> Path:
    """Write the replay of `traces` (or of an .npz file) to `path` (`thrusters`: see record_replay). The page loads
    the viewer's script from VIEWER_SCRIPT beside it (written there once, shared by the folder's replays) and
    still opens from file: without a server or a network; `standalone`: the viewer inline, one file on its own
    (replay_html)."""
    tr = traces if isinstance(traces, Traces) else Traces.load(traces)
    path = Path(path)
    page = replay_html(tr, meshcat, fps=fps, thrusters=thrusters)
    if not standalone:
        script, page = split_viewer_script(page)
        write_viewer_script(path.parent, script)
    path.write_text(page, encoding="utf-8")
    return path


def show_pose(meshcat: Meshcat, model_sdf: str, ee_frame: str, x: np.ndarray, X_WT: RigidTransform,
              options: ModelOptions = ModelOptions()) -> None:
    """Show one plant state and the target (no animation): what the live view shows before a run is done."""
    _clear(meshcat)
    rp = _replay_plant(model_sdf, ee_frame, meshcat, options=options)
    _, _, bodies = paths_from_states(rp, np.asarray(x)[None, :])
    draw_triad(meshcat, f"{SCENE}/target", X_WT)
    _set_camera(meshcat, np.vstack([bodies, X_WT.translation()[None, :]]))
    rp.plant.SetPositionsAndVelocities(rp.plant_context, x)
    rp.diagram.ForcedPublish(rp.context)


def _npz_mtimes(folder: Path) -> dict[str, float]:
    return {p.stem: p.stat().st_mtime for p in folder.glob("*.npz")}


def serve_folder(folder: str | Path, *, port: int | None = DEFAULT_PORT, host: str = LOOPBACK,
                 initial: str | Path | None = None, new_only: bool = False, poll_s: float = 0.25,
                 messages=None) -> None:
    """Serve a Meshcat that shows the runs of `folder`: the initial pose and target of the scenario file `initial`
    at once, then the replay of each NAME.npz as it appears or changes (with `new_only`, files there before are
    left out). Runs until a line "stop", or end of file, arrives on stdin (Enter on a terminal).

    `messages` (a text stream) receives one JSON object per line: {"url"}, {"replayed"}, {"failed", "error"}."""

    folder = Path(folder)
    seen = _npz_mtimes(folder) if new_only else {}

    def emit(**msg):
        if messages is not None:
            print(json.dumps(msg), file=messages, flush=True)

    meshcat = open_meshcat(port, host)
    url = meshcat.web_url()
    print(f"Meshcat live view: {url} (open it in a browser; each run appears when it is done)", file=sys.stderr,
          flush=True)
    if initial is not None:
        from ffdrake.scenario import build_diagram, load_scenario
        st = build_diagram(load_scenario(initial))
        show_pose(meshcat, st.ffp.model_text, st.ffp.ee_frame, st.x0, st.X_WT, st.ffp.options)
    emit(url=url)
    while True:
        for name, mtime in sorted(_npz_mtimes(folder).items(), key=lambda kv: kv[1]):
            if seen.get(name) == mtime:
                continue
            try:
                tr = Traces.load(folder / f"{name}.npz")
            except Exception:  # noqa: BLE001 (still being written: next poll)
                continue
            seen[name] = mtime
            try:
                record_replay(tr, meshcat)
            except Exception as exc:  # noqa: BLE001 (a bad file must not end the view)
                print(f"Meshcat live view: cannot replay {name}.npz: {exc}", file=sys.stderr, flush=True)
                emit(failed=name, error=str(exc))
                continue
            print(f"Meshcat live view: showing {name} ({tr.t[-1]:.2f} s) at {url}", file=sys.stderr, flush=True)
            emit(replayed=name)
        ready, _, _ = select.select([sys.stdin], [], [], poll_s)
        if ready:
            line = sys.stdin.readline()
            if not line or line.strip() in ("stop", ""):
                break


class LiveView:
    """The --meshcat view of a run: a child process (`ffdrake replay --serve FOLDER`) serving Meshcat
    on loopback by default, showing the first scenario's initial pose and target at once and each run's replay as
    soon as its traces (NAME.npz) are written.

    Why after each run and not during it: the Diagram of `ffdrake.scenario.build_diagram` has no visualizer in it,
    so nothing can draw while the integrator runs; the replay is recorded from the saved states (exact). Why a
    process: Drake's Meshcat may only be used, and destroyed, on the thread that made it, and a separate process
    costs the simulation nothing."""

    def __init__(self, folder: str | Path, *, port: int | None = DEFAULT_PORT, host: str = LOOPBACK,
                 initial=None, timeout_s: float = 120.0):
        import subprocess
        import tempfile

        from pydrake.common.yaml import yaml_dump_typed
        self.folder = Path(folder)
        self.replayed: list[str] = []
        self.failed: dict[str, str] = {}
        self._before = _npz_mtimes(self.folder)
        self._initial_file = None
        cmd = [sys.executable, "-m", "ffdrake.cli", "replay", "--serve", str(self.folder), "--host", host,
               "--port", "none" if port is None else str(port), "--new-only", "--messages"]
        if initial is not None:
            fd, name = tempfile.mkstemp(prefix="ffdrake_live_", suffix=".yaml")
            with open(fd, "w") as f:
                f.write(yaml_dump_typed(initial))
            self._initial_file = Path(name)
            cmd += ["--initial", name]
        self._proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        msg = self._next_message(timeout_s)
        if not msg or "url" not in msg:
            self.close()
            raise RuntimeError("the Meshcat server did not start (its error is printed above)")
        self.url: str = msg["url"]

    def _next_message(self, timeout_s: float) -> dict | None:
        ready, _, _ = select.select([self._proc.stdout], [], [], timeout_s)
        if not ready:
            return None
        line = self._proc.stdout.readline()
        if not line:
            return None
        msg = json.loads(line)
        if "replayed" in msg:
            self.replayed.append(msg["replayed"])
        if "failed" in msg:
            self.failed[msg["failed"]] = msg["error"]
        return msg

    def wait_idle(self, timeout_s: float = 120.0) -> None:
        """Wait until every traces file written since the start has been shown (or failed)."""
        want = {k for k, m in _npz_mtimes(self.folder).items() if self._before.get(k) != m}
        deadline = time.monotonic() + timeout_s
        while not want <= set(self.replayed) | set(self.failed) and self._proc.poll() is None:
            left = deadline - time.monotonic()
            if left <= 0 or self._next_message(left) is None:
                break

    def hold(self) -> None:
        """Keep serving until Enter (only when stdin is a terminal)."""
        if sys.stdin.isatty() and self._proc.poll() is None:
            try:
                input(f"Meshcat live view still serving at {self.url}; press Enter to stop. ")
            except (EOFError, KeyboardInterrupt):
                pass

    def close(self) -> None:
        """Stop the server (our own child process) and clean up."""
        import subprocess
        if self._proc.poll() is None:
            try:
                self._proc.stdin.write("stop\n")
                self._proc.stdin.close()
                self._proc.wait(timeout=10)
            except (OSError, subprocess.TimeoutExpired):
                self._proc.terminate()
                self._proc.wait(timeout=10)
        if self._proc.stdout:
            self._proc.stdout.close()
        if self._initial_file is not None:
            self._initial_file.unlink(missing_ok=True)


# ---------------------------------------------------------------------------------------------------------------
# Diagrams

# System ids in Drake's Graphviz text: the graph name `_12`, clusters `cluster12...`, nodes `s12`, `s12in`, `s12out`
# (one counter: a diagram's id and its subsystems' ids are renumbered together).
_ADDRESS = re.compile(r"@((?:0x)?[0-9a-fA-F]{8,16})\b")
_SYSTEM_IDS = re.compile(r"\b_(\d+)\b|\bcluster(\d+)|\bs(\d+)(?=in\b|out\b|\b)")


def normalise_dot(text: str) -> str:
    """Drake's Graphviz text with the system ids (a process-wide counter) renumbered in order of first
    appearance, memory addresses in default system names ("MatrixGain@0000561f...") renumbered likewise, and the
    edges (listed in memory-address order) sorted: the same diagram gives the same text."""
    order: dict[str, int] = {}

    def sub(m: re.Match) -> str:
        key = m.group(m.lastindex)
        order.setdefault(key, len(order) + 1)
        start = m.start(m.lastindex) - m.start()
        whole = m.group(0)
        return whole[:start] + str(order[key]) + whole[start + len(key):]

    addresses: dict[str, int] = {}

    def address(m: re.Match) -> str:  # default names of unnamed systems hold a memory address
        addresses.setdefault(m.group(1), len(addresses) + 1)
        return f"@{addresses[m.group(1)]}"

    text = _ADDRESS.sub(address, _SYSTEM_IDS.sub(sub, text))
    lines = text.splitlines()
    out, edges = [], []
    for line in lines:
        if " -> " in line:
            edges.append(line)
            continue
        if edges:
            out += sorted(edges)
            edges = []
        out.append(line)
    out += sorted(edges)
    return "\n".join(out) + "\n"


def diagram_dot(diagram, *, max_depth: int = DIAGRAM_DEPTH) -> str:
    """The Graphviz text of a Diagram (normalised, see normalise_dot), at a depth that shows every block of
    build_diagram with its port names."""
    return normalise_dot(diagram.GetGraphvizString(max_depth=max_depth, options=DIAGRAM_OPTIONS))


def graphviz_available() -> bool:
    return shutil.which("dot") is not None


@dataclass
class DiagramFiles:
    """The files `render_diagram` wrote (None: not written) and a message when Graphviz was missing or failed."""

    dot: Path
    svg: Path | None = None
    png: Path | None = None
    message: str | None = None


def render_dot(dot_text: str, out_dir: str | Path, stem: str, formats: tuple[str, ...] = ("svg", "png")) \
        -> DiagramFiles:
    """Write STEM.dot into out_dir and, with Graphviz's `dot` (run through pydot), STEM.svg and STEM.png."""
    import pydot
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    dot_path = out_dir / f"{stem}.dot"
    dot_path.write_text(dot_text, encoding="utf-8")
    files = DiagramFiles(dot=dot_path)
    if not graphviz_available():
        files.message = GRAPHVIZ_MISSING
        return files
    for fmt in formats:
        target = out_dir / f"{stem}.{fmt}"
        try:
            _, err, proc = pydot.call_graphviz("dot", [f"-T{fmt}", "-o", target.name, dot_path.name], str(out_dir))
        except OSError as exc:
            files.message = f"{GRAPHVIZ_MISSING} ({exc})"
            return files
        if proc.returncode != 0 or not target.is_file():
            err = err.decode() if isinstance(err, bytes) else err
            files.message = f"Graphviz failed to render {target.name}: {err.strip() or proc.returncode}"
            continue
        setattr(files, fmt, target)
    return files


def render_diagram(diagram, out_dir: str | Path, stem: str, *, max_depth: int = DIAGRAM_DEPTH,
                   formats: tuple[str, ...] = ("svg", "png")) -> DiagramFiles:
    """`diagram_dot` of the Diagram, rendered by `render_dot`."""
    return render_dot(diagram_dot(diagram, max_depth=max_depth), out_dir, stem, formats)


# ---------------------------------------------------------------------------------------------------------------
# Command-line flags shared by `ffdrake run` and `ffdrake reproduce`


def add_view_arguments(p) -> None:
    """--html / --no-html (args.html: write the replays, by default), --meshcat, --meshcat-port, --meshcat-host."""
    p.add_argument("--html", action=argparse.BooleanOptionalAction, default=True,
                   help="write a 3D replay per run, by default (--no-html: none): NAME_replay.html, which loads "
                        "the viewer's script meshcat_viewer_*.js written once beside it, and opens in a browser "
                        "from the folder (no server, no network)")
    p.add_argument("--meshcat", action="store_true",
                   help="serve a Meshcat view while running: the initial pose at once, each run's replay as soon as "
                        "it is done (the URL is printed)")
    p.add_argument("--meshcat-port", type=int, default=DEFAULT_PORT,
                   help=f"port of the --meshcat view (default {DEFAULT_PORT}; a port in use is reported and another "
                        "taken; 0 = any free port)")
    p.add_argument("--meshcat-host", default=LOOPBACK,
                   help="address the --meshcat view listens on (default localhost: this machine only)")


def start_live_view(args, out: Path, first_scenario) -> LiveView | None:
    """The LiveView asked for by --meshcat (None without it)."""
    if not getattr(args, "meshcat", False):
        return None
    try:
        return LiveView(out, port=args.meshcat_port, host=args.meshcat_host, initial=first_scenario)
    except RuntimeError as exc:
        raise VisualizeError(f"--meshcat: {exc}. Try another --meshcat-port or --meshcat-host.") from None


def finish_live_view(live: LiveView | None) -> None:
    if live is None:
        return
    live.wait_idle()
    live.hold()
    live.close()
