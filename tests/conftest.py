"""Shared fixtures: the two packaged robots (built once per session), a seeded generator and random states.

Conventions in the tests (see ffdrake.conventions): Drake's generalized velocities are [w_WB_W; v_WBo_W; qdot];
the paper's are v = [v_b; w_b; qdot] with the base body twist in B.
"""

from __future__ import annotations

import fcntl
import pickle
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np
import pytest
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RotationMatrix
from pydrake.systems.framework import Context, DiagramBuilder

from ffdrake import dynamics as dyn
from ffdrake.plant import FreeFloatingPlant, add_free_floating_plant, robot_model

SEED = 20240611
MODEL_NAMES = ("free_floating_7dof", "free_floating_6dof")


@dataclass
class Robot:
    """A packaged robot: its plant (with the builder that owns it), numeric model and a scratch plant context."""

    name: str
    builder: DiagramBuilder  # owns the plant; kept alive with it
    ffp: FreeFloatingPlant
    model: dyn.RobotModel
    context: Context

    @property
    def n(self) -> int:
        return self.ffp.n


def build_robot(name: str) -> Robot:
    builder = DiagramBuilder()
    ffp = add_free_floating_plant(builder, name)
    return Robot(name, builder, ffp, robot_model(ffp), ffp.plant.CreateDefaultContext())


@pytest.fixture(scope="session")
def robot7() -> Robot:
    return build_robot("free_floating_7dof")


@pytest.fixture(scope="session")
def robot6() -> Robot:
    return build_robot("free_floating_6dof")


@pytest.fixture(scope="session", params=MODEL_NAMES, ids=("7dof", "6dof"))
def robot(request, robot7, robot6) -> Robot:
    """Both packaged robots, one after the other."""
    return robot7 if request.param == "free_floating_7dof" else robot6


@pytest.fixture(scope="session")
def T_s_zero(robot7) -> SimpleNamespace:
    """Where det T_s (T = [J; L] at the 7-DoF model's split columns, the base at the identity with twist 0.05
    everywhere) changes sign along q_6 from the paper's q(0): found on a grid of [-0.2, 0.2] rad, bisected 60
    times. .R, .p, .v, .at(x) (q(0) with q_6 = x), .T_s(x) and .root; skips if the grid has no sign change."""
    model = robot7.model
    R, p, v = np.eye(3), np.zeros(3), np.full(13, 0.05)
    sq, _ = dyn._split_columns(7, model.redundant)

    def at(x):
        q = np.deg2rad([0.0, 60.0, 0.0, -60.0, 0.0, 30.0, 0.0])
        q[5] = x
        return q

    def T_s(x):
        kin = model.kinematics(R, p, at(x), v)
        return np.vstack([dyn.ee_jacobian(kin), dyn.momentum_matrix_direct(kin)])[:, sq]

    grid = np.linspace(-0.2, 0.2, 41)
    dets = [np.linalg.det(T_s(x)) for x in grid]
    k = next((i for i in range(len(grid) - 1) if dets[i] * dets[i + 1] < 0), None)
    if k is None:
        pytest.skip("det T_s has no zero along q_6 near q(0) for this model")
    lo, hi = grid[k], grid[k + 1]
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if np.linalg.det(T_s(mid)) * np.linalg.det(T_s(lo)) <= 0 else (mid, hi)
    return SimpleNamespace(R=R, p=p, v=v, at=at, T_s=T_s, root=0.5 * (lo + hi))


@pytest.fixture
def rng() -> np.random.Generator:
    """A fresh seeded generator per test: every test draws the same numbers whatever the test order."""
    return np.random.default_rng(SEED)


# ---------------------------------------------------------------------------------------------------------------
# Random draws and motions, handed to the tests as fixtures (conftest modules are not meant to be imported).


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly distributed rotation matrix (normalised Gaussian quaternion, through Drake)."""
    quat = rng.normal(size=4)
    return RotationMatrix(Quaternion(quat / np.linalg.norm(quat))).matrix()


def random_state(rng: np.random.Generator, model: dyn.RobotModel, *, sigma_floor: float = 0.05):
    """(R_WB, p_WB, q, v) with v = [v_b; w_b; qdot] (paper order): a random base pose, q within 0.9 of the joint
    limits, and velocities of a realistic size (0.1 m/s, 0.3 rad/s, 0.5 rad/s). States closer to a singularity
    of the generalized Jacobian (sigma_min <= sigma_floor) or of T_s (cond > 1e6) are drawn again, so that the
    finite-difference tolerances of the tests are not spoilt by ill-conditioning."""
    n = model.n
    for _ in range(100):
        R = random_rotation(rng)
        p = rng.normal(scale=1.0, size=3)
        q = rng.uniform(0.9 * model.q_lower, 0.9 * model.q_upper)
        v = np.concatenate([rng.normal(scale=0.1, size=3), rng.normal(scale=0.3, size=3),
                            rng.normal(scale=0.5, size=n)])
        kin = model.kinematics(R, p, q, v)
        J, H = dyn.ee_jacobian(kin), dyn.mass_matrix(kin)
        if dyn.sigma_min(dyn.generalized_jacobian(J, H)) <= sigma_floor:
            continue
        if model.r:
            T = dyn.transformation(J, dyn.momentum_matrix_direct(kin))
            sq = [i for i in range(6 + n) if i - 6 not in model.redundant]  # T_s: T without the T_r columns
            if np.linalg.cond(T[:, sq]) > 1e6:
                continue
        return R, p, q, v
    raise RuntimeError("no non-singular random state found")


def rotation_exp(phi: np.ndarray) -> np.ndarray:
    """exp([phi]^) (Rodrigues), with Taylor coefficients for tiny angles."""
    th = float(np.linalg.norm(phi))
    K = _skew(phi)
    if th < 1e-4:
        a, b = 1.0 - th**2 / 6.0, 0.5 - th**2 / 24.0
    else:
        a, b = np.sin(th) / th, (1.0 - np.cos(th)) / th**2
    return np.eye(3) + a * K + b * (K @ K)


def se3_exp(nu: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """(R, p) of exp(t [nu]^) for a body twist nu = [v; w]: the relative pose reached after moving with the
    constant body twist nu for time t."""
    v, w = np.asarray(nu[:3], dtype=float) * t, np.asarray(nu[3:6], dtype=float) * t
    th = float(np.linalg.norm(w))
    K = _skew(w)
    if th < 1e-4:
        b, c = 0.5 - th**2 / 24.0, 1.0 / 6.0 - th**2 / 120.0
    else:
        b, c = (1.0 - np.cos(th)) / th**2, (th - np.sin(th)) / th**3
    V = np.eye(3) + b * K + c * (K @ K)
    return rotation_exp(w), V @ v


def advance(R: np.ndarray, p: np.ndarray, q: np.ndarray, v: np.ndarray, t: float):
    """The configuration reached from (R, p, q) after time t along the motion v = [nu_b; qdot] (constant base
    body twist, constant joint rates): X(t) = X exp(t [nu_b]^), q(t) = q + t qdot. Its time derivative at t = 0
    is exactly the state's velocity, which is all a central difference along the motion needs."""
    dR, dp = se3_exp(v[:6], t)
    return R @ dR, p + R @ dp, q + t * np.asarray(v[6:])


def _skew(w):
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


class Draw:
    """Random draws from one seeded generator (the `draw` fixture)."""

    def __init__(self, rng: np.random.Generator):
        self.rng = rng

    def rotation(self) -> np.ndarray:
        return random_rotation(self.rng)

    def state(self, model: dyn.RobotModel, **kw):
        return random_state(self.rng, model, **kw)


@pytest.fixture
def draw(rng) -> Draw:
    return Draw(rng)


@pytest.fixture(scope="module")
def module_draw() -> Draw:
    """Draws for a module-scoped fixture: one generator seeded once per module."""
    return Draw(np.random.default_rng(SEED))


@pytest.fixture(scope="session")
def motion() -> SimpleNamespace:
    """Helpers for motions: .advance(R, p, q, v, t), .se3_exp(nu, t), .rotation_exp(phi)."""
    return SimpleNamespace(advance=advance, se3_exp=se3_exp, rotation_exp=rotation_exp)


# ---------------------------------------------------------------------------------------------------------------
# Scheduling on the xdist workers (`--dist loadgroup`): a test module is one unit of work, run on one worker with its
# module fixtures built once, unless its tests name their own `xdist_group` (a long simulation split off its module,
# each combination of test_compose apart). The units are handed out in collection order (`--no-loadscope-reorder`),
# which ORDER sets: the longest first (as measured on the CI machine), so that no long one starts last while the
# other worker idles; then the rest ("*", each below ~15 s, in their modules' order); last the combinations of
# test_compose, ~10 s each, which even out the end (their shared check after them, reading their runs).

ORDER = (
    "test_thrusters.py::dumping",  # the packaged 120 s run with the thrusters, its naive variant and the paper's run
    "test_compose.py::packaged",  # the composed scenario for 60 s
    "test_capture_campaign.py",  # a reduced campaign on a pool of two processes
    "test_thrusters.py::latest_dump_start",  # two dumps of ~35 s each
    "test_systems.py",
    "test_fast.py",
    "test_closed_loop.py",
    "test_browser.py",
    "test_wheel.py",
    "test_thrusters.py",
    "test_analysis.py",
    "test_compare.py",
    "test_observer.py",
    "test_capture_run.py",
    "test_target_filter.py",
    "test_visualize.py",
    "test_tumbling.py",
    "test_campaign.py",
    "test_navigation.py",
    "*",
    "test_compose.py::*",
)


def xdist_group(item) -> str:
    """The unit of work of a test: its own xdist_group mark, else its module's file name."""
    mark = item.get_closest_marker("xdist_group")
    return mark.args[0] if mark is not None else item.path.name


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(item.path.name))

    def rank(group: str) -> int:
        if group in ORDER:
            return ORDER.index(group)
        prefixes = [k for k, first in enumerate(ORDER) if first.endswith("::*") and group.startswith(first[:-1])]
        return prefixes[0] if prefixes else ORDER.index("*")

    items[:] = sorted(items, key=lambda item: rank(xdist_group(item)))  # stable: the rest keep their order


@pytest.fixture(scope="session")
def shared(tmp_path_factory, worker_id):
    """`shared(key, compute)`: compute() once for the whole session, on whichever xdist worker asks first; the
    others wait for it and read its pickle (pytest-xdist's pattern for session data: a lock and a file in the
    session's common temporary folder). Without xdist, computed here. Kept in memory once read."""
    root = None if worker_id == "master" else tmp_path_factory.getbasetemp().parent / "shared"
    memo: dict = {}

    def get(key: str, compute):
        if key in memo:
            return memo[key]
        if root is None:
            memo[key] = compute()
            return memo[key]
        root.mkdir(exist_ok=True)
        path = root / f"{key}.pickle"
        with open(root / f"{key}.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes (or its process dies)
            if path.is_file():
                value = pickle.loads(path.read_bytes())
            else:
                value = compute()
                partial = path.with_suffix(".partial")
                partial.write_bytes(pickle.dumps(value))
                partial.replace(path)
        memo[key] = value
        return value

    return get


@pytest.fixture(scope="session")
def paper_sec7_run(shared):
    """The packaged paper_sec7 simulated to its end (it leaves Q at ~18 s), once for the session: test_analysis,
    test_closed_loop and test_thrusters check it."""
    def run():
        from ffdrake.scenario import load_scenario
        from ffdrake.simulation import simulate
        return simulate(load_scenario("paper_sec7"), progress=False)
    return shared("paper_sec7", run)
