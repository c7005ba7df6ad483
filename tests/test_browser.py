"""The report page and the 3D replay in a real browser: Debian's Chromium, driven over the DevTools protocol by
Playwright (no browser is downloaded). Each test waits for an explicit sign that the page drew (every image
loaded; every Meshcat command applied, the robot's meshes in the scene, the animation played and rendered), then
checks the pixels (the figures; the robot on the WebGL canvas) and that nothing but file: and data: was fetched.

Network: every request is routed through Playwright; any other than file: or data: is recorded and aborted, and
so is any WebSocket. Host names do not resolve either (--host-resolver-rules). A control page that fetches from
the web shows that the check sees such requests. On a failed step the screenshot and the console log are written
to the test's tmp_path and named in the message."""

from __future__ import annotations

import contextlib
import gc
import importlib.util
import json
import shutil
import sysconfig
import warnings
from pathlib import Path

import numpy as np
import pytest
from matplotlib import image as mpimg
from pydrake.common.yaml import yaml_dump_typed

from ffdrake.cli import main as cli
from ffdrake.scenario import load_scenario, with_changes
from ffdrake.traces import Traces

# Playwright is imported by the tests that use it (all slow), not when the fast layer collects this module
PLAYWRIGHT = importlib.util.find_spec("playwright") is not None

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
# Each Playwright step (launch, load, wait, screenshot) has STEP_MS; a test takes a few of them, and takes about
# 5 s here. The per-test timeout covers the test's body only (func_only): the run_folder fixture (a short
# simulation, numba compiling on a fresh clone) keeps the project's 600 s default.
STEP_MS = 30_000
TEST_TIMEOUT_S = 180
pytestmark = [
    pytest.mark.skipif(CHROMIUM is None, reason="Chromium is not installed (Debian: apt-get install chromium)"),
    pytest.mark.skipif(not PLAYWRIGHT, reason="Playwright is not installed (pip install -e '.[test]')"),
    pytest.mark.slow,
    pytest.mark.timeout(TEST_TIMEOUT_S, func_only=True),
]
FLAGS = ["--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-extensions",
         # WebGL without a GPU: ANGLE on SwiftShader (software)
         "--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
         "--host-resolver-rules=MAP * ~NOTFOUND"]
LOCAL = ("file:", "data:")
STEADY_FRAMES = 3  # a condition must hold on this many animation frames in a row: two frames after it held
# Counts the commands Meshcat's viewer applied (window.__meshcat_commands): wraps Viewer.handle_command as soon as
# the page's MeshCat bundle defines its global.
COUNT_MESHCAT_COMMANDS = """
(() => {
  let meshcat;
  window.__meshcat_commands = 0;
  Object.defineProperty(window, "MeshCat", {configurable: true, get: () => meshcat, set: (m) => {
    meshcat = m;
    const apply = m.Viewer.prototype.handle_command;
    m.Viewer.prototype.handle_command = function (cmd) {
      const out = apply.call(this, cmd);
      window.__meshcat_commands += 1;
      return out;
    };
  }});
})();
"""
# The replay drew: every command applied, the robot's meshes in the scene (arg.meshes: one per SDF visual), the
# recorded animation played to its end and the scene rendered since the last change.
REPLAY_DREW = """(arg) => {
  if (typeof viewer === "undefined" || window.__meshcat_commands !== arg.commands) return false;
  const robot = viewer.scene.getObjectByName("drake")?.getObjectByName("robot");
  let meshes = 0;
  robot?.traverse((o) => { if (o.isMesh) meshes += 1; });
  const a = viewer.animator;
  return meshes === arg.meshes && a.duration > 0 && !a.playing && !viewer.needs_render;
}"""
# Every command applied and each body named in arg.bodies holds a mesh under the robot (a mesh file of any format
# drawn: a .dae may hold several meshes, a file that failed to load none).
BODIES_DREW = """(arg) => {
  if (typeof viewer === "undefined" || window.__meshcat_commands !== arg.commands) return false;
  const robot = viewer.scene.getObjectByName("drake")?.getObjectByName("robot");
  const meshes = (name) => { let m = 0; robot?.getObjectByName(name)?.traverse((o) => { if (o.isMesh) m += 1; });
                             return m; };
  return arg.bodies.every((name) => meshes(name) > 0) && !viewer.needs_render;
}"""
# The report drew: it has images and every one of them loaded.
IMAGES_LOADED = """() => document.images.length > 0
  && Array.from(document.images).every((img) => img.complete && img.naturalWidth > 0)"""


def steady(condition: str) -> str:
    """A predicate (for wait_for_function, polled on every animation frame) true once the JS function
    `condition` held on STEADY_FRAMES frames in a row."""
    return f"""(arg) => {{
  window.__steady = ({condition})(arg) ? (window.__steady || 0) + 1 : 0;
  return window.__steady >= {STEADY_FRAMES};
}}"""


class Tab:
    """A page of the system Chromium with what it did: its console log and every request other than file: or
    data: (`fetched`: aborted by the route, or a WebSocket, which is not connected)."""

    def __init__(self, context, folder: Path, name: str):
        self.folder, self.name = folder, name
        self.console: list[str] = []
        self.fetched: list[str] = []
        context.route(lambda url: True, self._route)
        context.route_web_socket(lambda url: True, self._websocket)
        self.page = context.new_page()
        self.page.on("console", lambda m: self.console.append(f"console.{m.type}: {m.text}"))
        self.page.on("pageerror", lambda e: self.console.append(f"page error: {e}"))
        self.page.on("requestfailed", lambda r: self.console.append(f"request failed: {r.url} ({r.failure})"))

    def _route(self, route) -> None:
        url = route.request.url
        if url.startswith(LOCAL):
            route.continue_()
        else:
            self.fetched.append(url)
            route.abort("blockedbyclient")

    def _websocket(self, ws) -> None:
        self.fetched.append(ws.url)
        ws.close()

    @property
    def console_log(self) -> Path:
        return self.folder / f"{self.name}.console.log"

    def write_console_log(self) -> None:
        lines = self.console + [f"blocked: {url}" for url in self.fetched]
        self.console_log.write_text("".join(f"{line}\n" for line in lines))

    def evidence(self) -> str:
        """Write the screenshot and the console log; where they are, for an assertion message."""
        from playwright.sync_api import Error as PlaywrightError
        shot = self.folder / f"{self.name}.failed.png"
        try:
            self.page.screenshot(path=shot, timeout=STEP_MS)
            where = f"screenshot {shot}"
        except PlaywrightError as exc:
            where = f"no screenshot ({exc.message.splitlines()[0]})"
        self.write_console_log()
        return f"{where}, console log {self.console_log}"

    def step(self, what: str, action, *args, **kwargs):
        """Run one Playwright call (each has its timeout); a failure names the step and the evidence."""
        from playwright.sync_api import Error as PlaywrightError
        try:
            return action(*args, **kwargs)
        except PlaywrightError as exc:
            raise AssertionError(f"{what} failed: {exc.message.splitlines()[0]}; {self.evidence()}") from None

    def check(self, ok: bool, what: str) -> None:
        if not ok:
            raise AssertionError(f"{what}; {self.evidence()}")

    def goto(self, url: str) -> None:
        self.step(f"loading {url}", self.page.goto, url, wait_until="load", timeout=STEP_MS)

    def wait_drawn(self, condition: str, arg=None) -> None:
        self.step("waiting for the page to draw", self.page.wait_for_function, steady(condition), arg=arg,
                  polling="raf", timeout=STEP_MS)

    def screenshot_rgb(self, *, full_page: bool = False) -> np.ndarray:
        """The page's pixels (RGB in [0, 1]), also written to NAME.png."""
        shot = self.folder / f"{self.name}.png"
        self.step("the screenshot", self.page.screenshot, path=shot, full_page=full_page, timeout=STEP_MS)
        return mpimg.imread(shot)[..., :3]

    def assert_offline(self) -> None:
        fetched = [u for u in self.fetched if not u.startswith(LOCAL)]
        self.check(fetched == [], f"the page fetched from the network: {fetched}")


@pytest.fixture(scope="module")
def driver():
    """One Playwright driver for the module, its objects collected on the main thread when it stops.

    Why: Playwright's sync API runs on greenlets of the main thread, and a stopped driver leaves its objects in
    reference cycles. With a driver per test the process aborted once in 20 runs ("Fatal Python error: Aborted"
    in a garbage collection run by the thread that asyncio starts to watch the next driver, while the previous
    driver's objects were uncollected garbage). One start per module, and the collection done here, on the main
    thread, leave no such garbage for another thread."""
    from playwright.sync_api import sync_playwright
    manager = sync_playwright()
    pw = manager.start()
    try:
        yield pw
    finally:
        pw.stop()
        del pw, manager
        gc.collect()


@contextlib.contextmanager
def browser_tab(driver, folder: Path, name: str, size: tuple[int, int] = (1000, 700),
                init_script: str | None = None):
    """A Tab in a fresh headless Chromium (the system one); its console log is written at the end."""
    browser = driver.chromium.launch(executable_path=CHROMIUM, headless=True, args=FLAGS, timeout=STEP_MS)
    try:
        context = browser.new_context(viewport={"width": size[0], "height": size[1]}, service_workers="block")
        if init_script:
            context.add_init_script(init_script)
        tab = Tab(context, folder, name)
        try:
            yield tab
        finally:
            tab.write_console_log()
    finally:
        browser.close()


def fraction(mask: np.ndarray) -> float:
    return float(mask.sum()) / mask.size


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("browser")
    scenario = tmp / "short.yaml"
    scenario.write_text(yaml_dump_typed(with_changes(load_scenario("paper_sec7"), duration_s=0.3)))
    out = tmp / "out"
    assert cli(["run", str(scenario), "--out", str(out), "--html"]) == 0
    return out


def test_the_network_check_sees_a_page_that_fetches(driver, tmp_path):
    page = tmp_path / "fetches.html"
    page.write_text('<html><body><img src="http://example.com/x.png"><script>'
                    'fetch("https://cdn.example.org/lib.js").then(() => "loaded", () => "failed")'
                    '.then((r) => { window.fetchResult = r; });</script></body></html>')
    with browser_tab(driver, tmp_path, "control", size=(300, 200)) as tab:
        tab.goto(page.as_uri())
        tab.wait_drawn("() => document.images[0].complete && window.fetchResult !== undefined")
        assert {"http://example.com/x.png", "https://cdn.example.org/lib.js"} <= set(tab.fetched), tab.fetched
        assert tab.page.evaluate("() => [window.fetchResult, document.images[0].naturalWidth]") == ["failed", 0]
        with pytest.raises(AssertionError, match="fetched from the network"):
            tab.assert_offline()


def test_report_page_shows_its_figures_offline(driver, run_folder, tmp_path):
    figures = json.loads((run_folder / "summary.json").read_text())["figures"].values()
    with browser_tab(driver, tmp_path, "report", size=(1200, 900)) as tab:
        tab.goto((run_folder / "index.html").as_uri())
        tab.wait_drawn(IMAGES_LOADED)
        loaded = tab.page.evaluate("() => Array.from(document.images).map((img) => img.getAttribute('src'))")
        tab.check(set(figures) <= set(loaded), f"figures {sorted(figures)} not all among the images {loaded}")
        rgb = tab.screenshot_rgb(full_page=True)
        tab.check(fraction((rgb < 0.9).any(axis=-1)) > 0.01, "the page is blank")
        # matplotlib's first line colour (C0, #1f77b4) is in every figure: the PNGs were decoded and drawn
        c0 = np.array([0x1F, 0x77, 0xB4]) / 255.0
        tab.check((np.abs(rgb - c0).max(axis=-1) < 0.08).sum() > 300, "no figure drawn")
        tab.assert_offline()


def test_replay_shows_the_robot_offline(driver, run_folder, tmp_path):
    """The Meshcat replay (StaticHtml) on its WebGL canvas: the base (yellow box) and the arm (blue cylinders)
    are drawn over the grey background."""
    replay = run_folder / "short_replay.html"
    # the page applies one Meshcat command per inline `fetch("data:...")` ... handle_command_bytearray
    commands = replay.read_text().count("viewer.handle_command_bytearray(")
    visuals = Traces.load(run_folder / "short.npz").model_sdf.count("<visual")
    assert commands > 0 and visuals > 0, (commands, visuals)
    with browser_tab(driver, tmp_path, "replay", init_script=COUNT_MESHCAT_COMMANDS) as tab:
        tab.goto(replay.as_uri())
        tab.wait_drawn(REPLAY_DREW, {"commands": commands, "meshes": visuals})
        rgb = tab.screenshot_rgb()
        r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
        yellow = (r > b + 0.25) & (g > b + 0.15)  # the base, lit or shaded
        blue = (b > r + 0.2) & (b > g + 0.1)  # the links
        tab.check(fraction(yellow) > 0.01, "no base on the canvas")
        tab.check(fraction(blue) > 0.002, "no arm on the canvas")
        tab.assert_offline()


@pytest.fixture(scope="module")
def capture_replay(tmp_path_factory) -> tuple[Path, dict]:
    """A 3 s capture (the gripper closes near 2.35 s) and its replay page; the phases' starts."""
    from ffdrake.capture_summary import phase_times
    from ffdrake.simulation import simulate
    from ffdrake.visualize import save_replay_html
    tmp = tmp_path_factory.mktemp("capture")
    s = with_changes(load_scenario("capture_tumbling"), duration_s=3.0, detumble={"enabled": False},
                     thrusters={"enabled": False})
    tr = simulate(s, progress=False)
    return save_replay_html(tr, tmp / "capture_replay.html"), phase_times(tr)


def test_capture_replay_writes_the_phase_over_the_scene(driver, capture_replay, tmp_path):
    """The phase overlay of a capture's replay follows Meshcat's animation clock: seeked before the grasp it reads
    the phase then, seeked after the closing it reads "detumble"."""
    replay, phases = capture_replay
    commands = replay.read_text().count("viewer.handle_command_bytearray(")
    with browser_tab(driver, tmp_path, "capture_replay", init_script=COUNT_MESHCAT_COMMANDS) as tab:
        tab.goto(replay.as_uri())
        tab.wait_drawn("(n) => typeof viewer !== 'undefined' && window.__meshcat_commands === n"
                       " && viewer.animator.duration > 0", commands)
        for t, phase in ((0.5 * phases["synchronize"], "approach"), (phases["detumble"] + 0.3, "detumble")):
            tab.step("seeking the animation", tab.page.evaluate,
                     "t => { viewer.animator.seek(t); viewer.animator.pause(); }", t)
            shown = "document.getElementById('ffdrake-phase').textContent"
            tab.wait_drawn(f"() => {shown}.startsWith({json.dumps(phase)})")
        tab.assert_offline()


@pytest.fixture(scope="module")
def claims_page(tmp_path_factory) -> tuple[Path, dict]:
    """A reproduce page from the committed summary and figures, `converges` made to fail (test_report)."""
    from test_report import write_claims_page
    folder = tmp_path_factory.mktemp("claims")
    return folder, write_claims_page(folder)


def test_headline_is_above_the_fold_with_each_claims_value_bound_and_mark(driver, claims_page, tmp_path):
    """At 1280x800 the whole headline block is in the first screen; each claim's row shows the value, the bound
    and the mark that claims.evaluate gives, the failing one a cross."""
    from ffdrake.claims import evaluate
    from test_report import BROKEN
    folder, summary = claims_page
    with browser_tab(driver, tmp_path, "headline", size=(1280, 800)) as tab:
        tab.goto((folder / "index.html").as_uri())
        box = tab.step("the headline's box", tab.page.locator("#headline").bounding_box, timeout=STEP_MS)
        tab.check(box is not None and box["y"] >= 0 and box["y"] + box["height"] <= 800,
                  f"the headline is not within the first 800 px: {box}")
        for r in evaluate(summary):
            row = tab.page.locator(f'#headline tr[data-claim="{r.claim.id}"]')
            tab.check(row.is_visible(), f"claim {r.claim.id} not visible")
            shown = [tab.step(f"{r.claim.id}: {cell}", row.locator(f"td.{cell}").inner_text, timeout=STEP_MS)
                     for cell in ("value", "bound", "mark")]
            tab.check(shown == [r.value_text(), r.claim.bound_text(), r.mark],
                      f"claim {r.claim.id} shows {shown}, not {[r.value_text(), r.claim.bound_text(), r.mark]}")
        broken = tab.page.locator(f'#headline tr[data-claim="{BROKEN}"] td.mark').inner_text(timeout=STEP_MS)
        tab.check(broken == "✗", f"the failing claim {BROKEN} shows {broken!r}")
        tab.screenshot_rgb()
        tab.assert_offline()


def test_every_figure_of_the_reproduce_page_loads(driver, claims_page, tmp_path):
    folder, summary = claims_page
    with browser_tab(driver, tmp_path, "reproduce_figures", size=(1280, 800)) as tab:
        tab.goto((folder / "index.html").as_uri())
        tab.wait_drawn(IMAGES_LOADED)
        widths = tab.page.evaluate("() => Object.fromEntries(Array.from(document.images).map("
                                   "(img) => [img.getAttribute('src'), img.naturalWidth]))")
        missing = sorted(set(summary["figures"].values()) - {k for k, w in widths.items() if w > 0})
        tab.check(not missing, f"figures not loaded: {missing} (images: {widths})")
        tab.assert_offline()


# ---------------------------------------------------------------------------------------------------------------
# The replays of a reproduce folder: each loads the folder's one viewer script and draws its robot

REPRODUCE_S = 0.3  # s: every run of `reproduce`; a few frames each
# The visible pixels of a replay's canvas: the robot's base (yellow, lit or shaded), as in
# test_replay_shows_the_robot_offline.
BASE_FRACTION = 0.005


def replay_drawn_arg(folder: Path, name: str) -> dict:
    """REPLAY_DREW's argument for NAME_replay.html: its Meshcat commands and the robot's meshes (one per SDF visual,
    the robot's and a tumbling target's)."""
    tr = Traces.load(folder / f"{name}.npz")
    commands = (folder / f"{name}_replay.html").read_text().count("viewer.handle_command_bytearray(")
    return {"commands": commands, "meshes": tr.model_sdf.count("<visual") + tr.target_sdf.count("<visual")}


@pytest.fixture(scope="module")
def reproduce_folder(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("reproduce") / "out"
    # exit 1: the paper's claims (the error at 10 s, ...) cannot hold in 0.3 s; the folder is written all the same
    assert cli(["reproduce", "--duration", str(REPRODUCE_S), "--out", str(out)]) == 1
    return out


@pytest.mark.timeout(600, func_only=True)
def test_each_replay_of_a_folder_loads_the_shared_viewer_and_draws_the_robot(driver, reproduce_folder, tmp_path):
    """Every run's replay, written by default, opens from file:, runs the viewer's script from the folder's one
    meshcat_viewer_*.js (no inline copy), applies all its Meshcat commands, holds the robot's meshes and shows the
    base on its canvas; nothing is fetched but file: and data:."""
    folder = reproduce_folder
    runs = json.loads((folder / "summary.json").read_text())["runs"]
    [viewer] = folder.glob("meshcat_viewer_*.js")
    assert sorted(p.name for p in folder.glob("*_replay.html")) == sorted(f"{name}_replay.html" for name in runs)
    for name in runs:
        arg = replay_drawn_arg(folder, name)
        assert arg["commands"] > 0 and arg["meshes"] > 0, (name, arg)
        with browser_tab(driver, tmp_path, name, init_script=COUNT_MESHCAT_COMMANDS) as tab:
            tab.goto((folder / f"{name}_replay.html").as_uri())
            tab.wait_drawn(REPLAY_DREW, arg)
            scripts = tab.page.evaluate("() => Array.from(document.scripts).filter((s) => s.src).map((s) => s.src)")
            tab.check(scripts == [viewer.as_uri()], f"{name}: the page's scripts {scripts}, not {viewer.name}")
            rgb = tab.screenshot_rgb()
            r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
            tab.check(fraction((r > b + 0.25) & (g > b + 0.15)) > BASE_FRACTION, f"{name}: no base on the canvas")
            tab.assert_offline()


def test_a_replay_without_its_viewer_script_is_seen_not_to_draw(driver, reproduce_folder, tmp_path):
    """The control: a replay copied away from its meshcat_viewer_*.js opens blank (no MeshCat, no viewer), and the
    check of the test above sees that it did not draw."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeout
    name = next(iter(json.loads((reproduce_folder / "summary.json").read_text())["runs"]))
    alone = tmp_path / f"{name}_replay.html"
    shutil.copy(reproduce_folder / alone.name, alone)
    with browser_tab(driver, tmp_path, "alone", init_script=COUNT_MESHCAT_COMMANDS) as tab:
        tab.goto(alone.as_uri())
        with pytest.raises(PlaywrightTimeout):
            tab.page.wait_for_function(steady(REPLAY_DREW), arg=replay_drawn_arg(reproduce_folder, name),
                                       polling="raf", timeout=3_000)
        assert tab.page.evaluate("() => [typeof MeshCat, typeof viewer]") == ["undefined", "undefined"]
        assert any("meshcat_viewer_" in line for line in tab.console), tab.console


# ---------------------------------------------------------------------------------------------------------------
# A robot of one's own: its package:// meshes (.obj, .stl, .dae) drawn in its replay

ERD_SHARE = Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix" / "share" / "example-robot-data"
UR5_MESHES = "package://example-robot-data/robots/ur_description/meshes/ur5"
# link -> its visual: the test package's .obj, example-robot-data's UR5 .stl and .dae (a wheel's files, offline)
MESH_FORMATS = {"link2": f"{UR5_MESHES}/collision/upperarm.stl", "link3": f"{UR5_MESHES}/visual/forearm.dae"}


@pytest.mark.skipif(not ERD_SHARE.is_dir(), reason="example-robot-data is not installed (the extra ffdrake[robots])")
def test_the_replay_of_a_ros_arm_draws_its_obj_stl_and_dae_meshes(driver, tmp_path):
    """The ROS-style arm of test_own_robot with three of its links' visuals as .obj (its own package), .stl and
    .dae (example-robot-data's, through `packages:`): its replay applies every command and the robot's subtree
    holds a mesh under each of those links (and the others)."""
    from test_own_robot import CUBE_OBJ, PACKAGE, ros_urdf

    from ffdrake.simulation import simulate
    from ffdrake.visualize import save_replay_html
    root = tmp_path / PACKAGE
    (root / "meshes").mkdir(parents=True)
    (root / "urdf").mkdir()
    (root / "package.xml").write_text(f"<package format='2'><name>{PACKAGE}</name></package>\n")
    (root / "meshes" / "link.obj").write_text(CUBE_OBJ)
    text = ros_urdf()
    for link, uri in MESH_FORMATS.items():
        head, rest = text.split(f'<link name="{link}">', 1)
        body, tail = rest.split("</link>", 1)
        body = body.replace(f"package://{PACKAGE}/meshes/link.obj", uri).replace('scale="0.1 0.1 0.1"', 'scale="1 1 1"')
        text = f'{head}<link name="{link}">{body}</link>{tail}'
    (root / "urdf" / "arm.urdf").write_text(text)
    s = with_changes(load_scenario("paper_sec7_6dof"), model=str(root / "urdf" / "arm.urdf"), ee_frame="tool0",
                     drop_world_weld=True, packages={"example-robot-data": str(ERD_SHARE)}, duration_s=0.05)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the world weld's removal
        replay = save_replay_html(simulate(s, progress=False), tmp_path / "arm_replay.html")
    commands = replay.read_text().count("viewer.handle_command_bytearray(")
    bodies = ["base_link", *(f"link{k}" for k in range(1, 7))]
    assert all(f'<link name="{b}">' in text for b in bodies) and commands > 0
    with browser_tab(driver, tmp_path, "ros_meshes", init_script=COUNT_MESHCAT_COMMANDS) as tab:
        tab.goto(replay.as_uri())
        tab.wait_drawn(BODIES_DREW, {"commands": commands, "bodies": bodies})
        tab.assert_offline()
