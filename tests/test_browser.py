"""The report page and the 3D replay in a real browser: headless Chromium (Debian's `chromium` package) takes a
screenshot of each; the test checks that the page drew what it should (the figures; the robot on the WebGL
canvas) and that it fetched nothing from the network.

Network: Chromium runs with every host name unresolvable (--host-resolver-rules) and writes a net log; every
request the page started (initiator other than the browser itself) must be file: or data:. A control page that
does fetch from the web shows that the check sees such requests."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from matplotlib import image as mpimg
from pydrake.common.yaml import yaml_dump_typed

from ffdrake.cli import main as cli
from ffdrake.scenario import load_scenario, with_changes

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="Chromium is not installed (Debian: apt-get install "
                                "chromium); CI installs it for this test")
BROWSER_ITSELF = "not an origin"  # the net log's initiator of the browser's own requests (update checks etc.)


def chromium(url: str, tmp: Path, name: str, *, size=(1000, 700), budget_ms: int = 3000) -> tuple[Path, Path]:
    """Load `url` in headless Chromium; returns (screenshot PNG, net log JSON)."""
    shot, netlog = tmp / f"{name}.png", tmp / f"{name}.netlog.json"
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
           "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-extensions",
           "--disable-dev-shm-usage", "--hide-scrollbars", "--mute-audio", f"--user-data-dir={tmp / (name + '.prof')}",
           # WebGL without a GPU: ANGLE on SwiftShader (software)
           "--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
           '--host-resolver-rules=MAP * ~NOTFOUND', f"--log-net-log={netlog}",
           f"--window-size={size[0]},{size[1]}", f"--virtual-time-budget={budget_ms}", f"--screenshot={shot}", url]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert shot.is_file(), f"no screenshot (exit {res.returncode}): {res.stderr[-2000:]}"
    return shot, netlog


def page_requests(netlog: Path) -> list[tuple[str, str]]:
    """(initiator, url) of every request in the net log that the browser did not start itself."""
    text = netlog.read_text()
    try:
        log = json.loads(text)
    except json.JSONDecodeError:  # a log cut short at exit lacks its closing brackets
        log = json.loads(text.rstrip().rstrip(",") + "]}")
    names = {v: k for k, v in log["constants"]["logEventTypes"].items()}
    out = []
    for e in log["events"]:
        p = e.get("params") or {}
        if names.get(e["type"]) == "URL_REQUEST_START_JOB" and "url" in p and p.get("initiator") != BROWSER_ITSELF:
            out.append((p.get("initiator", "?"), p["url"]))
    return out


def assert_offline(netlog: Path) -> None:
    fetched = [(i, u) for i, u in page_requests(netlog) if not u.startswith(("file:", "data:"))]
    assert fetched == [], f"the page fetched from the network: {fetched}"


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


def test_the_network_check_sees_a_page_that_fetches(tmp_path):
    page = tmp_path / "fetches.html"
    page.write_text('<html><body><img src="http://example.com/x.png">'
                    '<script>fetch("https://cdn.example.org/lib.js").catch(() => {});</script></body></html>')
    _, netlog = chromium(page.as_uri(), tmp_path, "control", size=(300, 200), budget_ms=1500)
    urls = {u for _, u in page_requests(netlog)}
    assert {"http://example.com/x.png", "https://cdn.example.org/lib.js"} <= urls
    with pytest.raises(AssertionError, match="fetched from the network"):
        assert_offline(netlog)


def test_report_page_shows_its_figures_offline(run_folder, tmp_path):
    shot, netlog = chromium((run_folder / "index.html").as_uri(), tmp_path, "report", size=(1200, 2400))
    rgb = mpimg.imread(shot)[..., :3]
    assert fraction((rgb < 0.9).any(axis=-1)) > 0.01, "the page is blank"
    # matplotlib's first line colour (C0, #1f77b4) is in every figure: the PNGs were loaded and drawn
    c0 = np.array([0x1F, 0x77, 0xB4]) / 255.0
    assert (np.abs(rgb - c0).max(axis=-1) < 0.08).sum() > 300, "no figure drawn"
    assert_offline(netlog)


def test_replay_shows_the_robot_offline(run_folder, tmp_path):
    """The Meshcat replay (StaticHtml) on its WebGL canvas: the base (yellow box) and the arm (blue cylinders)
    are drawn over the grey background."""
    shot, netlog = chromium((run_folder / "short_replay.html").as_uri(), tmp_path, "replay", budget_ms=4000)
    rgb = mpimg.imread(shot)[..., :3]
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    yellow = (r > b + 0.25) & (g > b + 0.15)  # the base, lit or shaded
    blue = (b > r + 0.2) & (b > g + 0.1)  # the links
    assert fraction(yellow) > 0.01, "no base on the canvas"
    assert fraction(blue) > 0.002, "no arm on the canvas"
    assert_offline(netlog)
