"""The servicer's own navigation (ffdrake.navigation, ffdrake.systems.navigation): star tracker, gyro and encoders
against the plant's truth, on paper_sec7's servicer free-floating with its momentum while a joint PD moves the arm.

The truth is Drake's: the plant's state logged at every control tick (X_TB and nu_b by plant.paper_state_from_vector,
h by (4)-(5) at the true state with the reference dynamics), independent of the filter's arithmetic.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from ffdrake import dynamics as dy
from ffdrake import layouts
from ffdrake import navigation as nav
from ffdrake.conventions import rotation_from_quaternion, rotation_from_rotation_vector
from ffdrake.fast import FastModel
from ffdrake.fast import navigation as fast_nav
from ffdrake.observer import fast_joint_terms, log_so3
from ffdrake.plant import X_TB_from_world, add_free_floating_plant, paper_state_from_vector, paper_state_to_vector
from ffdrake.systems.common import pose_from_port, pose_to_port
from ffdrake.systems.navigation import BaseNavigation, Gyro, StarTracker, _NavigationLeaf
from ffdrake.systems.sensors import STREAMS, Draws

RATE = 2000.0  # Hz: the control rate
STAR_HZ = 10.0


@functools.lru_cache(maxsize=1)
def sec7():
    from ffdrake.scenario import load_scenario, scenario_start
    s = load_scenario("paper_sec7")
    return s, scenario_start(s)


def settings(model, latency: int = 0, **kw) -> nav.Settings:
    base = dict(star_std=0.0, gyro_std=0.0, attitude_std0=1e-3, bias_std0=0.0)
    base.update(kw)
    return nav.Settings(n=model.n, r=model.r, dt=1.0 / RATE, history=latency + 4, mass=model.total_mass, **base)


class JointPD(LeafSystem):
    """tau = Kp (q_d(t) - q) - Kd qdot with q_d = q0 + A sin(w t): the arm moves, the base reacts."""

    def __init__(self, n: int, q0: np.ndarray):
        super().__init__()
        self._q, self._qd = layouts.plant_state(n).slice("q"), layouts.plant_state(n).slice("qdot")
        self._q0, self._A, self._w = q0, 0.3 * np.cos(np.arange(n)), 2 * np.pi * (0.2 + 0.05 * np.arange(n))
        self._x = self.DeclareVectorInputPort("plant_state", layouts.plant_state(n).size)
        self.DeclareVectorOutputPort("tau", n, self._calc)

    def _calc(self, context, output):
        x, t = self._x.Eval(context), context.get_time()
        q_d = self._q0 + self._A * np.sin(self._w * t)
        output.SetFromVector(20.0 * (q_d - x[self._q]) - 5.0 * x[self._qd])


class BaseWrench(LeafSystem):
    """A constant wrench F_b = [force; torque about Bo] in B on the base, as Drake's ExternallyAppliedSpatialForce
    (in W, at Bo)."""

    def __init__(self, n: int, body_index, F_b: np.ndarray):
        super().__init__()
        self._quat, self._body, self._F = layouts.plant_state(n).slice("base_quaternion"), body_index, F_b
        self._x = self.DeclareVectorInputPort("plant_state", layouts.plant_state(n).size)
        self.DeclareAbstractOutputPort("spatial_forces", lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]),
                                       self._calc)

    def _calc(self, context, output):
        R = rotation_from_quaternion(self._x.Eval(context)[self._quat])
        f = ExternallyAppliedSpatialForce()
        f.body_index, f.p_BoBq_B = self._body, np.zeros(3)
        f.F_Bq_W = SpatialForce(R @ self._F[3:], R @ self._F[:3])
        output.set_value([f])


@dataclass
class Run:
    """Per control tick k: the true state (Drake's vector) and the navigation's outputs of that tick."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    layout: layouts.Layout
    model: dy.RobotModel
    X_WT: RigidTransform
    seconds: float


def simulate(duration_s: float, cfg: nav.Settings, *, latency: int = 0, star_noise: float = 0.0,
             gyro_noise: float = 0.0, gyro_bias=(0.0, 0.0, 0.0), F_b=None, seed: int = 3) -> Run:
    import time
    s, st = sec7()
    model = st.plant_model
    n = model.n
    b = DiagramBuilder()
    ffp = add_free_floating_plant(b, s.model)
    x0 = paper_state_to_vector(st.x0)
    state = ffp.robot_state_port()
    pd = b.AddSystem(JointPD(n, st.x0.q))
    star = b.AddSystem(StarTracker(n, RATE, STAR_HZ, latency, noise_angle=star_noise, seed=seed))
    gyro = b.AddSystem(Gyro(n, noise=gyro_noise, bias=gyro_bias, noise_period=1.0 / RATE, seed=seed))
    navi = b.AddSystem(BaseNavigation(model, cfg, st.X_WT, x0, wrench=F_b is not None))
    for sys in (pd, star, gyro):
        b.Connect(state, sys.GetInputPort("plant_state"))
    b.Connect(pd.get_output_port(), ffp.plant.get_actuation_input_port())
    b.Connect(star.GetOutputPort("star_frame"), navi.GetInputPort("star_frame"))
    b.Connect(gyro.GetOutputPort("w_B"), navi.GetInputPort("gyro"))
    for name in ("q", "qdot"):  # exact encoders
        sel = b.AddSystem(_select(n, name))
        b.Connect(state, sel.get_input_port())
        b.Connect(sel.get_output_port(), navi.GetInputPort(name))
    if F_b is not None:
        force = b.AddSystem(BaseWrench(n, ffp.base_body().index(), np.asarray(F_b, dtype=float)))
        b.Connect(state, force.get_input_port())
        b.Connect(force.get_output_port(), ffp.plant.get_applied_spatial_force_input_port())
        b.Connect(b.AddSystem(ConstantVectorSource(np.asarray(F_b, dtype=float))).get_output_port(),
                  navi.GetInputPort("wrench"))
    log_x = LogVectorOutput(state, b, 1.0 / RATE)
    log_y = LogVectorOutput(navi.GetOutputPort("all"), b, 1.0 / RATE)
    diagram = b.Build()
    sim = Simulator(diagram)
    ffp.plant.SetPositionsAndVelocities(ffp.plant.GetMyMutableContextFromRoot(sim.get_mutable_context()),
                                        ffp.instance, x0)
    ResetIntegratorFromFlags(sim, "runge_kutta3", 1.0 / RATE).set_fixed_step_mode(True)
    t0 = time.perf_counter()
    sim.AdvanceTo(duration_s)
    seconds = time.perf_counter() - t0
    ctx = sim.get_context()
    lx, ly = log_x.FindLog(ctx), log_y.FindLog(ctx)
    # A logger publishes at t_k before the discrete updates of t_k: its sample k holds the plant at t_k and the
    # navigation's output of tick k-1. Align them: truth of tick k with the estimate of tick k.
    return Run(lx.sample_times()[:-1], lx.data().T[:-1], ly.data().T[1:], layouts.navigation_outputs(n, model.r),
               model, st.X_WT, seconds)


def _select(n: int, name: str):
    from pydrake.systems.primitives import MatrixGain
    sl = layouts.plant_state(n).slice(name)
    D = np.eye(layouts.plant_state(n).size)[sl]
    return MatrixGain(D)


def truth(run: Run) -> dict[str, np.ndarray]:
    """R_TB, p_TB, nu_b (in B) from the logged plant state and h (about To in T, linear first) from Drake's
    CalcSpatialMomentumInWorldAboutPoint, at each logged tick."""
    s, _ = sec7()
    b = DiagramBuilder()
    ffp = add_free_floating_plant(b, s.model)
    ctx = ffp.plant.CreateDefaultContext()
    R_WT, p_WT = run.X_WT.rotation().matrix(), run.X_WT.translation()
    out = {k: [] for k in ("R_TB", "p_TB", "nu_b", "h")}
    for x in run.x:
        st = paper_state_from_vector(x, run.model.n)
        R, p = X_TB_from_world(run.X_WT, st.R_WB, st.p_WB)
        ffp.plant.SetPositionsAndVelocities(ctx, ffp.instance, x)
        L = ffp.plant.CalcSpatialMomentumInWorldAboutPoint(ctx, [ffp.instance], p_WT)
        out["R_TB"].append(R), out["p_TB"].append(p), out["nu_b"].append(st.nu_b)
        out["h"].append(np.concatenate([R_WT.T @ L.translational(), R_WT.T @ L.rotational()]))
    return {k: np.array(v) for k, v in out.items()}


def estimates(run: Run) -> dict[str, np.ndarray]:
    y = run.layout.unpack(run.y.T)
    poses = [pose_from_port(v) for v in y["base_pose"].T]
    return {"R_TB": np.array([R for R, _ in poses]), "p_TB": np.array([p for _, p in poses]),
            **{k: v.T for k, v in y.items() if k != "base_pose"}}


def errors(run: Run) -> dict[str, np.ndarray]:
    """Per tick: the attitude error log(R^_TB^T R_TB) (in B), |dp_TB|, |d nu_b| and |dh| (max over entries)."""
    tr, es = truth(run), estimates(run)
    return {"attitude": np.array([log_so3(a.T @ b) for a, b in zip(es["R_TB"], tr["R_TB"])]),
            "p_TB": np.abs(es["p_TB"] - tr["p_TB"]).max(axis=1),
            "nu_b": np.abs(es["base_twist"] - tr["nu_b"]).max(axis=1),
            "h": np.abs(es["h"] - tr["h"]).max(axis=1), "h_true": tr["h"], "est": es}


# ---------------------------------------------------------------------------------------------------------------
# The filter alone (numpy): the initial state against Drake, late samples, refusals.


def test_initial_state_is_drakes_com_and_momentum():
    """navigation.initial_state's CoM (from H_b's linear rows, com_in_base) and linear momentum (P = R_TB (H_b
    nu_b + H_bm qdot)[:3]) against Drake's CalcCenterOfMassPositionInWorld and CalcSpatialMomentumInWorldAboutPoint
    at paper_sec7's initial state, in T: agreement to 1e-12 (round-off of the two computations)."""
    s, st = sec7()
    model = st.plant_model
    b = DiagramBuilder()
    ffp = add_free_floating_plant(b, s.model)
    ctx = ffp.plant.CreateDefaultContext()
    x0 = paper_state_to_vector(st.x0)
    ffp.plant.SetPositionsAndVelocities(ctx, ffp.instance, x0)
    p_WC = ffp.plant.CalcCenterOfMassPositionInWorld(ctx, [ffp.instance])
    L_W = ffp.plant.CalcSpatialMomentumInWorldAboutPoint(ctx, [ffp.instance], p_WC).translational()
    R_WT, p_WT = st.X_WT.rotation().matrix(), st.X_WT.translation()
    cfg = settings(model)
    R_TB, P, c, cov = nav.initial_state(x0, R_WT, p_WT, fast_joint_terms(FastModel(model))(st.x0.q), cfg)
    assert np.abs(c - R_WT.T @ (p_WC - p_WT)).max() < 1e-12
    assert np.abs(P - R_WT.T @ L_W).max() < 1e-12 * max(1.0, np.abs(L_W).max())
    assert np.abs(P).max() > 1.0  # paper_sec7 has linear momentum: the check compares something
    assert np.allclose(R_TB, R_WT.T) and np.allclose(np.diag(cov), [1e-6] * 3 + [0.0] * 3)


def _synthetic_inputs(K: int, dt: float, seed: int = 5):
    """A gyro record (a smooth rate, a bias and white noise, in B) and noisy attitudes R_TB at each tick."""
    rng = np.random.default_rng(seed)
    t = np.arange(K) * dt
    w = np.stack([0.05 * np.sin(1.3 * t), 0.03 * np.cos(0.7 * t), 0.02 + 0.01 * np.sin(2.1 * t)], axis=1)
    R = [np.eye(3)]
    for k in range(1, K):
        R.append(R[-1] @ rotation_from_rotation_vector(nav.rotation_increment(w[k - 1], w[k], dt)))
    gyro = w + np.array([2e-4, -1e-4, 3e-4]) + 1e-4 * rng.standard_normal((K, 3))
    meas = [Rk @ rotation_from_rotation_vector(2.4e-5 * rng.standard_normal(3)) for Rk in R]
    return gyro, meas


def test_late_samples_are_reprocessed_without_loss():
    """The same gyro, wrench and star-tracker samples given on time and 30 ticks late (history 34): at every tick a
    late sample arrives, the late filter's state (attitude, bias, covariance, P, c) is the on-time filter's to 1e-12
    (the update is made at the sample's tick and the history re-propagated: the same operations, so round-off);
    between arrivals it lacks the newest sample and differs (the comparison can fail)."""
    s, st = sec7()
    model = st.plant_model
    L, K, every = 30, 1200, 100
    gyro, meas = _synthetic_inputs(K, 1.0 / RATE)
    F_b = np.array([6.0, -4.0, 9.0, 1.5, -2.0, 0.8])
    x0 = paper_state_to_vector(st.x0)
    R_WT, p_WT = np.eye(3), np.zeros(3)
    runs = {}
    for lat in (0, L):
        cfg = settings(model, L, star_std=2.4e-5, gyro_std=1e-4, bias_std0=1e-3)
        x = nav.initial_vector(cfg, *nav.initial_state(x0, R_WT, p_WT, fast_joint_terms(FastModel(model))(st.x0.q),
                                                       cfg))
        states = []
        for k in range(K):
            j = k - lat  # the newest sample that has arrived: taken at the last multiple of `every` up to j
            sample = nav.StarSample(j // every, j // every * every, meas[j // every * every]) if j >= 0 else None
            nav.step(x, cfg, k, gyro[k], sample, R_WT, wrench=F_b)
            states.append(x.copy())
        runs[lat] = (cfg, states)
    arrivals = [k for k in range(L, K) if (k - L) % every == 0]
    for k in range(K):
        a, b = (nav.current(runs[lat][1][k], runs[lat][0]) for lat in (0, L))
        diff = max(np.abs(a[f] - b[f]).max() / max(1.0, np.abs(a[f]).max())
                   for f in ("R_TB", "bias", "cov", "momentum", "com"))
        if k in arrivals:
            assert diff < 1e-12, k
        elif k >= every and k % every < L:  # the on-time filter has a sample the late one has not yet
            assert diff > 1e-9, k


def test_refusals():
    """Bad settings are refused by name; a sample older than the history raises NavigationHistoryTooShort; settings
    for another model are refused by BaseNavigation."""
    s, st = sec7()
    model = st.plant_model
    with pytest.raises(ValueError, match="star_std"):
        settings(model, star_std=-1.0)
    with pytest.raises(ValueError, match="history"):
        nav.Settings(n=7, r=1, dt=5e-4, history=1, mass=1.0, star_std=0.0, gyro_std=0.0)
    cfg = settings(model, 0)  # history 4
    x0 = paper_state_to_vector(st.x0)
    for step in (nav.step, nav.compiled_step):  # the numpy reference and the compiled tick
        x = nav.initial_vector(cfg, *nav.initial_state(x0, np.eye(3), np.zeros(3), fast_joint_terms(FastModel(
            model))(st.x0.q), cfg))
        for k in range(10):
            step(x, cfg, k, np.zeros(3), None, np.eye(3))
        with pytest.raises(nav.NavigationHistoryTooShort, match="history of 4 ticks"):
            step(x, cfg, 10, np.zeros(3), nav.StarSample(0, 2, np.eye(3)), np.eye(3))
    other = nav.Settings(n=model.n, r=model.r, dt=5e-4, history=4, mass=2 * model.total_mass, star_std=0.0,
                         gyro_std=0.0)
    with pytest.raises(ValueError, match="mass"):
        BaseNavigation(model, other, st.X_WT, x0)


def _reference_outputs(e: nav.Estimate, c: dict, q: np.ndarray, qdot: np.ndarray, layout: layouts.Layout):
    """The navigation's packed output (layouts.navigation_outputs) from ffdrake.navigation's Estimate and current."""
    y, s = np.zeros(layout.size), layout.slices
    y[s["q"]], y[s["qdot"]] = q, qdot
    y[s["ee_pose"]], y[s["ee_twist"]] = pose_to_port(e.R_TE, e.p_TE), e.nu_e
    y[s["h"]], y[s["v_n"]], y[s["ready"]] = e.h, e.v_n, 1.0
    y[s["base_pose"]], y[s["base_twist"]] = pose_to_port(e.R_TB, e.p_TB), e.nu_b
    y[s["attitude_innovation"]], y[s["attitude_innovation_std"]] = c["innovation"], c["innovation_std"]
    y[s["attitude_std"]], y[s["gyro_bias"]] = np.sqrt(np.diag(c["cov"])[:3]), c["bias"]
    return y


def test_compiled_tick_agrees_with_the_numpy_reference():
    """ffdrake.fast.navigation's kernels (navigation.compiled_step and compiled_outputs) and BaseNavigation's
    filter block (its compiled `tick` on the packed input) against ffdrake.navigation's numpy step and
    current_estimate, over 1200 ticks of moving joints, a varying base wrench, star-tracker samples every 100 ticks
    arriving 30 ticks late (history 32), gyro and bias noise, initial errors and a rotated T: every field of the
    filter's state and of the outputs agrees at every tick to 1e-12 of the field's largest entry (the same
    operations in another order: round-off, ~1e-15 a tick, the filter being stable; the largest, ~4e-13, is the
    bias of the filter block, a small quantity fed by the innovation's round-off: R_WT^T R_WB is formed in the
    kernel, in numpy by the reference)."""
    s, st = sec7()
    model = st.plant_model
    n, dt, L, every, K = model.n, 1.0 / RATE, 30, 100, 1200
    cfg = nav.Settings(n=n, r=model.r, dt=dt, history=L + 2, mass=model.total_mass, star_std=2.4e-5, gyro_std=1e-4,
                       bias_rw=1e-5, attitude_std0=1e-3, bias_std0=1e-3, attitude_error0=(1e-3, -5e-4, 2e-4),
                       com_error0=(1e-3, 0.0, -2e-3), momentum_error0=(0.05, -0.02, 0.01))
    gyro, meas = _synthetic_inputs(K, dt)
    X_WT = RigidTransform(RotationMatrix(rotation_from_rotation_vector(np.array([0.3, -0.2, 0.5]))), [1.0, -2.0, 0.5])
    R_WT = X_WT.rotation().matrix()
    x0 = paper_state_to_vector(st.x0)
    fast = FastModel(model)
    leaf = _NavigationLeaf(model, cfg, X_WT, x0, wrench=True)
    ctx = leaf.CreateDefaultContext()
    u_in, out = layouts.navigation_inputs(n, wrench=True), layouts.navigation_outputs(n, model.r)
    x_ref = ctx.get_discrete_state(leaf._filter).get_value().copy()
    x_fast = x_ref.copy()
    offsets = fast_nav.output_offsets(out)
    y_fast = np.zeros(out.size)
    t = np.arange(K) * dt
    amp, w = 0.2 * np.cos(np.arange(n)), 2 * np.pi * (0.5 + 0.1 * np.arange(n))
    rows = {name: [] for name in ("ref", "fast", "leaf", "x_ref", "x_fast", "x_leaf")}
    for k in range(K):
        q, qdot = st.x0.q + amp * np.sin(w * t[k]), amp * w * np.cos(w * t[k])
        F_b = np.array([6.0, -4.0, 9.0, 1.5, -2.0, 0.8]) * np.cos(3.0 * t[k])
        j = k - L  # the newest sample that has arrived: taken at the last multiple of `every` up to j
        sample = None if j < 0 else nav.StarSample(j // every, j // every * every, R_WT @ meas[j // every * every])
        nav.step(x_ref, cfg, k, gyro[k], sample, R_WT, wrench=F_b)
        e, c = nav.current_estimate(x_ref, cfg, fast_joint_terms(fast)(q), qdot)
        nav.compiled_step(x_fast, cfg, k, gyro[k], sample, R_WT, wrench=F_b)
        nav.compiled_outputs(x_fast, cfg, *fast.joint_terms(q), q, qdot, y_fast, offsets)
        frame = -np.ones(layouts.STAR_FRAME.size)
        if sample is not None:
            frame[:2], frame[2:2 + layouts.POSE.size] = (sample.index, sample.tick), pose_to_port(sample.R_WB,
                                                                                                  np.zeros(3))
        u = np.zeros(u_in.size)
        for name, value in (("q", q), ("qdot", qdot), ("star_frame", frame), ("gyro", gyro[k]), ("wrench", F_b)):
            u[u_in.slice(name)] = value
        leaf.GetInputPort("u").FixValue(ctx, u)
        ctx.SetTime(t[k])
        ctx.SetDiscreteState(leaf.EvalUniquePeriodicDiscreteUpdate(ctx))
        rows["ref"].append(_reference_outputs(e, c, q, qdot, out))
        rows["fast"].append(y_fast.copy())
        rows["leaf"].append(ctx.get_discrete_state(leaf._est).get_value().copy())
        rows["x_ref"].append(x_ref.copy()), rows["x_fast"].append(x_fast.copy())
        rows["x_leaf"].append(ctx.get_discrete_state(leaf._filter).get_value().copy())
    rows = {name: np.array(v) for name, v in rows.items()}
    head, _ = nav.state_views(x_ref, cfg.history)
    assert head["frame"][0] == (K - 1 - L) // every  # every sample was processed
    fields = [(name, a, b) for name, a, b, _ in nav._layout(cfg.history)[0] + nav._layout(cfg.history)[1]]
    for name, a, b in fields:
        want = rows["x_ref"][:, a:b]
        for path in ("x_fast", "x_leaf"):
            assert np.abs(rows[path][:, a:b] - want).max() <= 1e-12 * np.abs(want).max(), (path, name)
    for name, a, size in out:
        want = rows["ref"][:, a:a + size]
        assert np.abs(want).max() > 0, name  # every output is exercised
        for path in ("fast", "leaf"):
            assert np.abs(rows[path][:, a:a + size] - want).max() <= 1e-12 * np.abs(want).max(), (path, name)
    # one compilation of each entry for every caller (a read-only or strided argument would add one: CI time)
    assert [len(f.signatures) for f in (fast_nav.advance, fast_nav.outputs, fast_nav.tick)] == [1, 1, 1]


def test_gyro_and_star_tracker_measure_as_their_formulas():
    """Gyro's w_B = R_WB^T w_WB_W + bias + sigma e and the star tracker's R_WB exp([sigma e]^) (their compiled
    calcs) against the formulas in numpy with Drake's quaternion (conventions.rotation_from_quaternion) and the same
    draws e (systems.sensors.Draws), at random states and times: agreement to 1e-15 (rounding of the rotation)."""
    from ffdrake.systems.navigation import _Attitude
    n, period, seed = 7, 5e-4, 4
    at = layouts.plant_state(n)
    rng = np.random.default_rng(2)
    bias = np.array([1e-3, -2e-3, 5e-4])
    gyro, att = Gyro(n, noise=1e-2, bias=bias, noise_period=period, seed=seed), _Attitude(n, 1e-3, period, seed)
    exact = Gyro(n, bias=bias)
    draws_g, draws_a = Draws(seed, STREAMS["gyro"], period, 3), Draws(seed, STREAMS["star_tracker"], period, 3)
    for _ in range(20):
        x = rng.standard_normal(at.size)
        t = rng.uniform(0.0, 1.0)
        R_WB, w = rotation_from_quaternion(x[at.slice("base_quaternion")]), x[at.slice("base_angular_velocity")]
        got = {}
        for name, system in (("gyro", gyro), ("exact", exact), ("attitude", att)):
            c = system.CreateDefaultContext()
            c.SetTime(t)
            system.GetInputPort("plant_state").FixValue(c, x)
            got[name] = system.get_output_port(0).Eval(c)
        assert np.abs(got["exact"] - (R_WB.T @ w + bias)).max() <= 1e-15 * max(1.0, np.abs(w).max())
        assert np.abs(got["gyro"] - (R_WB.T @ w + bias + 1e-2 * draws_g(t))).max() <= 1e-15 * max(1.0, np.abs(w).max())
        R_meas = R_WB @ rotation_from_rotation_vector(1e-3 * draws_a(t))
        assert np.abs(got["attitude"] - pose_to_port(R_meas, np.zeros(3))).max() <= 1e-15


# ---------------------------------------------------------------------------------------------------------------
# The Drake systems against the plant's truth.


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_exact_sensors_give_the_true_state():
    """Exact star tracker (10 Hz, on time), exact gyro and encoders, 10 s of free floating with the arm moving:
    X_TB, nu_b and h agree with Drake's state at every tick. Tolerances: the gyro's two-sample integration has a
    local error dt^3 |w''| / 12 and the plant's RK3 steps of 0.5 ms one of the same order; told the gyro is exact
    (no process noise) the filter averages the samples, so the attitude error is that drift accumulated, ~3e-10
    rad/s (2.7e-9 rad over the run measured); the CoM and P are exact up to the plant's own momentum drift (RK3).
    Bounds: attitude 1e-8 rad, p_TB 5e-9 m, nu_b 1e-9 (m/s, rad/s), and h 5e-9 relative to |h| (dh ~ |dp_TB| |P|
    + |dtheta| |h|)."""
    s, st = sec7()
    run = simulate(10.0, settings(st.plant_model))
    e = errors(run)
    assert np.linalg.norm(e["attitude"], axis=1).max() < 1e-8
    assert e["p_TB"].max() < 5e-9 and e["nu_b"].max() < 1e-9
    assert e["h"].max() < 5e-9 * np.abs(e["h_true"]).max()
    q = run.x[:, layouts.plant_state(run.model.n).slice("q")]
    moved = np.abs(q - q[0]).max()  # the arm and base moved: the check is not trivial
    assert moved > 0.1 and np.abs(e["h_true"][-1, 3:] - e["h_true"][0, 3:]).max() < 1e-6 * np.abs(e["h_true"]).max()
    print(f"exact run: 10 s in {run.seconds:.1f} s")


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_late_star_tracker_with_an_initial_attitude_error():
    """The star tracker 20 ticks (10 ms) late, exact gyro, the filter started 1 mrad off in attitude: the error is
    the initial one until the first sample arrives and then is gone, as on time: from the arrival on, X_TB, nu_b
    and h agree with the truth to the bounds of test_exact_sensors_give_the_true_state (the late sample corrected
    the tick it was taken at and the 20 ticks since were re-propagated)."""
    s, st = sec7()
    L = 20
    cfg = settings(st.plant_model, L, attitude_error0=(1e-3, -5e-4, 2e-4))
    run = simulate(3.0, cfg, latency=L)
    e = errors(run)
    err = np.linalg.norm(e["attitude"], axis=1)
    assert err[:L].min() > 9e-4  # the initial error, until the first sample (taken at tick 0) arrives at tick L
    assert err[L:].max() < 1e-8 and e["p_TB"][L:].max() < 5e-9 and e["nu_b"][L:].max() < 1e-9
    assert e["h"][L:].max() < 5e-9 * np.abs(e["h_true"]).max()


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_noisy_sensors_are_within_the_filters_covariance_and_the_bias_converges():
    """Star tracker 10 Hz, 5 arcsec (2.4e-5 rad) per axis, 20 ticks late; gyro white noise 1e-4 rad/s per 2 kHz
    sample and a bias of (2, -1, 3) 1e-4 rad/s unknown to the filter (bias_std0 1e-3 rad/s); 20 s. Criterion: from
    1 s on, the attitude error is within 3 sigma of the filter's own covariance on every axis at >= 95 % of the
    ticks (a consistent filter: 99.2 %), and the normalised error e^T P^-1 e averages between 1 and 9 (3 for a
    consistent filter; 9: a covariance sqrt(3) too small in standard deviation). One run's average has few
    independent samples (the error is correlated over the filter's time constant, seconds, not one star period):
    over seeds 0-3 it measured 2.6, 3.4, 5.2 and 4.9, and 97-100 % within 3 sigma. The bias estimate, zero at the start,
    ends within 5 % of |b| of the true bias (a slope fit of 200 samples of 2.4e-5 rad over 20 s: ~1e-6
    rad/s, 0.3 % of |b|)."""
    s, st = sec7()
    L = 20
    bias = np.array([2e-4, -1e-4, 3e-4])
    cfg = settings(st.plant_model, L, star_std=2.4e-5, gyro_std=1e-4, bias_std0=1e-3, attitude_std0=1e-4)
    run = simulate(20.0, cfg, latency=L, star_noise=2.4e-5, gyro_noise=1e-4, gyro_bias=bias)
    e = errors(run)
    est = e["est"]
    k = run.t >= 1.0
    sig = est["attitude_std"][k]
    within = np.all(np.abs(e["attitude"][k]) <= 3 * sig, axis=1).mean()
    nees = (np.sum((e["attitude"][k] / sig) ** 2, axis=1)).mean()  # diagonal approximation of e^T P^-1 e
    print(f"noisy run: {within:.4f} within 3 sigma, mean NEES {nees:.2f}, bias error "
          f"{est['gyro_bias'][-1] - bias}, {run.seconds:.1f} s")
    assert within >= 0.95 and 1.0 < nees < 9.0
    b_err = np.abs(est["gyro_bias"][-1] - bias)
    assert b_err.max() < 0.05 * np.linalg.norm(bias)
    assert np.abs(est["gyro_bias"][0] - bias).min() > 0.5 * np.abs(bias).min()  # it started at zero


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_dead_reckoned_momentum_follows_the_thrust():
    """A constant base wrench F_b (in B at Bo; an ExternallyAppliedSpatialForce on the base) told to the navigation
    as its `wrench`; exact sensors, 3 s: the linear momentum P (= h's linear part) follows Drake's (the momentum
    balance P-dot = R_TB f, trapezoidal: its error over a period is dt^3 |d2(R f)/dt2| / 12, ~1e-12 N s here,
    ~1e-8 N s over the run) to 1e-8 of the momentum the thrust put in (30 N s), and X_TB and h follow the truth
    to the bounds of the exact test."""
    s, st = sec7()
    F_b = np.array([6.0, -4.0, 9.0, 1.5, -2.0, 0.8])
    run = simulate(3.0, settings(st.plant_model), F_b=F_b)
    e = errors(run)
    P_est, P_true = e["est"]["h"][:, :3], e["h_true"][:, :3]
    gained = np.abs(P_true[-1] - P_true[0]).max()
    assert gained > 10.0  # N s: the thrust changed P by far more than the bound
    assert np.abs(P_est - P_true).max() < 1e-8 * gained
    assert e["p_TB"].max() < 5e-9 and np.linalg.norm(e["attitude"], axis=1).max() < 1e-8
    assert e["h"].max() < 5e-9 * np.abs(e["h_true"]).max()
