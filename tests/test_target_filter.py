"""The target filter (ffdrake.target_filter, systems.target_filter): against the torque-free truth (target.propagate,
DOP853) with exact and with noisy late frames, its consistency over seeds (mean error and NEES), the compiled tick
(ffdrake.fast.target_filter) and the Drake system against the numpy reference, late frames against frames without
latency."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource
from scipy.linalg import expm

from ffdrake import layouts
from ffdrake import target_filter as tf
from ffdrake.fast import target_filter as fast_tf
from ffdrake.conventions import rotation_from_quaternion, rotation_from_rotation_vector
from ffdrake.models import target_path
from ffdrake.observer import log_so3
from ffdrake.systems.common import pose_from_port, pose_to_port
from ffdrake.systems.observer import CameraFrames, frame_index
from ffdrake.systems.target_filter import TargetFilter
from ffdrake.target import grasp_motion, propagate, start_state, target_body

AXIS = (1.0, 0.6, 0.3)  # the packaged scenario's non-principal tumble axis, in B
RATE_DEG_S = 2.0
CONTROL_HZ, CAMERA_HZ, LATENCY = 2000.0, 30.0, 100  # 50 ms late at 2 kHz: 1-2 frames in flight
POSITION_STD, ANGLE_STD = 1e-4, np.deg2rad(0.05)  # the packaged camera's: 0.1 mm, 0.05 deg per frame


@pytest.fixture(scope="module")
def body():
    return target_body(target_path())


def initial_target_state(body):
    """G 1.2 m from Wo, turned, tumbling at 2 deg/s about AXIS; the CoM drifting at a few cm/s."""
    R_WG = rotation_from_rotation_vector(np.array([0.3, -0.2, 0.5]))
    return start_state(body, R_WG, np.array([1.0, 0.4, 0.6]), RATE_DEG_S, AXIS, v_cm_W=(0.01, -0.02, 0.005))


def body_state(body, x):
    """(R_WB, w_B, p_cm, v_cm) of a target Drake state."""
    f = layouts.TARGET_STATE.unpack(x)
    R = rotation_from_quaternion(f["target_quaternion"])
    w_W = f["target_angular_velocity"]
    c_W = R @ body.com_B
    return R, R.T @ w_W, f["target_position"] + c_W, f["target_linear_velocity"] + np.cross(w_W, c_W)


def measured(body, x, rng=None, position_std=POSITION_STD, angle_std=ANGLE_STD):
    """X_WG_meas: G's true pose with the camera's noise (position in W, angle a rotation vector in G)."""
    R_WG, p_WG, _, _ = grasp_motion(body, x)
    if rng is None:
        return R_WG, p_WG
    return (R_WG @ rotation_from_rotation_vector(angle_std * rng.standard_normal(3)),
            p_WG + position_std * rng.standard_normal(3))


def settings(dt, latency, **kw):
    base = dict(dt=dt, history=latency + 3, position_std=POSITION_STD, angle_std=ANGLE_STD)
    return tf.Settings(**{**base, **kw})


def run(cfg, m, frames, latency, ticks, on_tick=None):
    """The numpy reference over ticks 0..ticks-1 with frames {tick taken: (R_WG, p_WG)} used `latency` ticks late
    (as CameraFrames: at each tick the newest frame that has arrived). on_tick(k, x) after each tick."""
    x = tf.initial_vector(cfg.history)
    taken = sorted(frames)
    index = {k: i for i, k in enumerate(taken)}
    j = -1
    for k in range(ticks):
        while j + 1 < len(taken) and taken[j + 1] + latency <= k:
            j += 1
        frame = None if j < 0 else tf.Frame(j, taken[j], *frames[taken[j]])
        assert j < 0 or index[taken[j]] == j
        tf.step(x, cfg, m, k, frame)
        if on_tick is not None:
            on_tick(k, x)
    return x


def frame_ticks(ticks, control_hz=CONTROL_HZ, camera_hz=CAMERA_HZ):
    return [k for k in range(ticks) if frame_index(k, control_hz / camera_hz) is not None]


def truth_at(body, ticks, dt):
    """The target's Drake state at the given ticks (an array, rows in the order of `ticks`, increasing)."""
    return propagate(body, initial_target_state(body), np.asarray(ticks) * dt)


def error_state(body, est, x_true):
    """[dtheta (R_true = R^ exp([dtheta]^)); dw_B; dp_cm; dv_cm] of the estimate `est` (tf.current)."""
    R, w, p, v = body_state(body, x_true)
    return np.concatenate([log_so3(est["R_WB"].T @ R), w - est["w_B"], p - est["p_cm"], v - est["v_cm"]])


# ---------------------------------------------------------------------------------------------------------------
# The model pieces.


def test_van_loan_series_is_scipy_expm(body):
    """The covariance's exponential (a 6th-power series on pieces turning <= PIECE_TURN) equals scipy's expm at
    the longest piece allowed (h = 1.4 s at 2 deg/s): the first power left out, M^7 / 7!, holds at most one factor h
    of the blocks [[0, I], [0, 0]] (they square to zero) and six of |w| h <= PIECE_TURN: 7 h PIECE_TURN^6 / 7! ~
    3e-11, hence 1e-10."""
    m = tf.model(body)
    w = np.deg2rad(RATE_DEG_S) * np.array(AXIS) / np.linalg.norm(AXIS)
    J = tf.rotation_error_dynamics(body, w)[3:, 3:]
    h = tf.PIECE_TURN / max(np.linalg.norm(w), np.abs(J).sum(axis=0).max())
    M = np.zeros((12, 12))
    F = tf.rotation_error_dynamics(body, w) * h
    M[:6, :6], M[6:, 6:], M[3:6, 9:12] = -F, F.T, 1e-4 * h * np.eye(3)
    assert np.allclose(tf.van_loan(M), expm(M), rtol=0.0, atol=1e-10)
    # and the covariance of the pure prediction: Phi P Phi^T with Phi = expm(F T) over one frame period
    cfg = settings(1 / CONTROL_HZ, LATENCY)
    P0 = np.diag(np.linspace(1.0, 2.0, 12)) * 1e-6
    T = 1 / CAMERA_HZ
    P = tf.propagate_covariance(m, w, P0, T, cfg)
    wd = tf.euler_rate(m, *w)
    w_mid = np.array(tf.rate_step(m, tuple(w), wd, T / 2))
    Phi = np.eye(12)
    Phi[:6, :6] = expm(tf.rotation_error_dynamics(body, w_mid) * T)
    Phi[6:9, 9:12] = T * np.eye(3)
    assert np.allclose(P, Phi @ P0 @ Phi.T, rtol=1e-10, atol=0.0)


def test_frame_residual_jacobian_is_the_derivative(body):
    """H of the frame residual against central differences of the residual in the error state (1e-8 relative:
    the differences' truncation at a step of 1e-5), at a frame whose angle agrees with the estimate (H is the
    derivative at a zero angle residual; its position off by a few mm)."""
    x = initial_target_state(body)
    R, w, p, v = body_state(body, x)
    R_WG, p_WG = measured(body, x, np.random.default_rng(3), 3e-3, 0.0)
    _, H = tf.frame_residual(body, R, p, R_WG, p_WG)
    e, D = 1e-5, np.zeros((6, 12))
    for i in range(12):
        ys = []
        for s in (1.0, -1.0):
            d = np.zeros(12)
            d[i] = s * e
            ys.append(tf.frame_residual(body, R @ rotation_from_rotation_vector(d[:3]), p + d[6:9], R_WG, p_WG)[0])
        D[:, i] = -(ys[0] - ys[1]) / (2 * e)  # y = meas - pred: H is the derivative of the prediction
    assert np.allclose(D, H, rtol=0.0, atol=1e-8 * np.abs(H).max())


# ---------------------------------------------------------------------------------------------------------------
# Against the truth.


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_started_at_the_truth_with_exact_frames_it_follows_the_truth(body):
    """20 s of a 2 deg/s tumble about a non-principal axis at 2 kHz, exact frames 50 ms late: w_B, G's pose and V_G
    within 1e-9 of the DOP853 truth (rtol 1e-11) at every 100th tick. The mean's integration error (RK4 and the
    4th-order Magnus step) is ~ dt^4 |w|^5 t ~ 1e-19 here: what remains is round-off and the truth's tolerance."""
    dt, ticks = 1 / CONTROL_HZ, int(20.0 * CONTROL_HZ) + 1
    shots = frame_ticks(ticks)
    checks = list(range(0, ticks, 100))
    when = sorted(set(shots) | set(checks))
    X = dict(zip(when, truth_at(body, when, dt)))
    _, w0, _, v0 = body_state(body, X[0])
    cfg = settings(dt, LATENCY, w_prior=tuple(w0), w_prior_std=np.deg2rad(1.0), v_prior=tuple(v0), v_prior_std=0.01)
    m = tf.model(body)
    worst = np.zeros(4)
    y = np.zeros(layouts.TARGET_FILTER_OUTPUTS.size)
    out = layouts.TARGET_FILTER_OUTPUTS.unpack(y)

    def check(k, x):
        if k not in checks or k < LATENCY:
            return
        tf.write_outputs(x, cfg, body, out)
        R_WG, p_WG, V_G, _ = grasp_motion(body, X[k])
        R_est, p_est = pose_from_port(out["grasp_pose"])
        _, w_true, _, _ = body_state(body, X[k])
        worst[:] = np.maximum(worst, [np.abs(tf.current(x, cfg)["w_B"] - w_true).max(),
                                      np.abs(p_est - p_WG).max(), np.abs(log_so3(R_est.T @ R_WG)).max(),
                                      np.abs(out["grasp_twist"] - V_G).max()])

    run(cfg, m, {k: measured(body, X[k]) for k in shots}, LATENCY, ticks, check)
    assert worst.max() < 1e-9, worst


@pytest.mark.slow
@pytest.mark.timeout(300)
@pytest.mark.parametrize("noisy", [False, True], ids=["exact frames", "noisy frames"])
def test_from_a_wrong_rate_it_converges(body, noisy):
    """A 1 deg/s error of the prior w_B (and v_cm unknown: prior 0 +- 5 cm/s against a few cm/s), frames at 30 Hz,
    50 ms late, the filter tuned for 0.1 mm and 0.05 deg noise. The filter is linear in its error to first order,
    so its error is the initial error's response plus the noise's. Exact frames give the first alone: from 10 s on
    (checked to 12 s) the error of w_B is below 1e-3 deg/s (norm), the 1000-fold reduction. Noisy frames add the
    second, whose size is the information of the frames: from 10 s the filter's standard deviation of w_B is below
    1e-3 deg/s per axis and the error within 4 of them per axis (the error's norm itself is ~1.6e-3 deg/s, 1 sigma,
    there; the covariance is consistent: test_consistent_over_seeds)."""
    dt, ticks = 1 / CONTROL_HZ, int(12.0 * CONTROL_HZ) + 1
    shots = frame_ticks(ticks)
    checks = list(range(int(10.0 * CONTROL_HZ), ticks, 100))
    when = sorted(set(shots) | set(checks))
    X = dict(zip(when, truth_at(body, when, dt)))
    _, w0, _, _ = body_state(body, X[0])
    err0 = np.deg2rad(1.0) * np.array([0.6, -0.48, 0.64])  # 1 deg/s
    cfg = settings(dt, LATENCY, w_prior=tuple(w0 + err0), w_prior_std=np.deg2rad(1.0), v_prior_std=0.05)
    rng = np.random.default_rng(11) if noisy else None
    frames = {k: measured(body, X[k], rng) for k in shots}
    errors = []

    def check(k, x):
        if k in checks:
            est = tf.current(x, cfg)
            errors.append((error_state(body, est, X[k])[3:6], np.sqrt(np.diag(est["P"])[3:6])))

    run(cfg, tf.model(body), frames, LATENCY, ticks, check)
    assert len(errors) == len(checks)
    for e, s in errors:
        if noisy:
            assert np.all(np.rad2deg(s) < 1e-3)
            assert np.all(np.abs(e) < 4 * s)
        else:
            assert np.rad2deg(np.linalg.norm(e)) < 1e-3, np.rad2deg(np.linalg.norm(e))


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_consistent_over_seeds(body):
    """100 seeds at the camera rate (the filter's tick = a frame period, frames 2 ticks late: the same mean step,
    covariance and update as at 2 kHz), the priors drawn about the truth: at 2 s the mean error state is within
    3 standard errors of zero, and the NEES averaged over the seeds lies in its two-sided 95 % chi-square band
    (12 x 100 degrees of freedom)."""
    dt, latency, seeds = 1 / CAMERA_HZ, 2, 100
    ticks = int(2.0 * CAMERA_HZ) + 1
    X = truth_at(body, range(ticks), dt)
    _, w0, _, v0 = body_state(body, X[0])
    sw, sv = np.deg2rad(0.2), 0.01
    m = tf.model(body)
    errors, nees = [], []
    for seed in range(seeds):
        rng = np.random.default_rng(1000 + seed)
        cfg = settings(dt, latency, w_prior=tuple(w0 + sw * rng.standard_normal(3)), w_prior_std=sw,
                       v_prior=tuple(v0 + sv * rng.standard_normal(3)), v_prior_std=sv)
        frames = {k: measured(body, X[k], rng) for k in range(ticks)}
        x = run(cfg, m, frames, latency, ticks + latency)  # the last frame used: that of tick `ticks` - 1
        head, sl = tf.state_views(x, cfg.history)
        k = int(head["anchor_tick"][0])
        assert k == ticks - 1
        row = sl[k % cfg.history]
        est = {"R_WB": row[tf.SLOT.slice("R")].reshape(3, 3), "w_B": row[tf.SLOT.slice("w")],
               "p_cm": row[tf.SLOT.slice("p")], "v_cm": row[tf.SLOT.slice("v")]}
        e = error_state(body, est, X[k])
        P = head["P"].reshape(12, 12)
        errors.append(e)
        nees.append(e @ np.linalg.solve(P, e))
    errors = np.array(errors)
    se = errors.std(axis=0, ddof=1) / np.sqrt(seeds)
    assert np.all(np.abs(errors.mean(axis=0)) < 3 * se), errors.mean(axis=0) / se
    from scipy.stats import chi2  # here: its import costs the fast layer half a second

    lo, hi = chi2.ppf([0.025, 0.975], 12 * seeds) / seeds
    assert lo < np.mean(nees) < hi, (lo, np.mean(nees), hi)


# ---------------------------------------------------------------------------------------------------------------
# The compiled tick against the numpy reference.


def _fields(x, y, cfg):
    """{name: values} of the filter's state x (header fields, slot fields over the whole ring buffer) and of its
    outputs y (layouts.TARGET_FILTER_OUTPUTS)."""
    head, sl = tf.state_views(x, cfg.history)
    out = {f"header {name}": v for name, v in head.items()}
    out.update({f"slot {name}": sl[:, k] for name, k in tf.SLOT.slices.items()})
    outputs = layouts.TARGET_FILTER_OUTPUTS.unpack(y)
    out.update({f"output {name}": v for name, v in outputs.items() if name != "estimate"})
    out.update({f"estimate {name}": v for name, v in layouts.TARGET_ESTIMATE.unpack(outputs["estimate"]).items()})
    return out


def test_compiled_tick_is_the_reference(body):
    """1 s at 2 kHz, 30 Hz frames late by 40 to 100 ticks at random (arriving in order, so that some arrive
    together and the older is skipped), none for 0.2 s (that covariance propagation in 5 pieces), process noise on,
    now and then a tick stepped twice: at every tick the compiled filter's state and outputs equal the numpy
    reference's, each field to 1e-12 of its largest entry (round-off of the same arithmetic in another order: the
    matrix products, the LU solve instead of LAPACK's, the SVD), the innovations to 1e-12 absolute (differences of
    positions of ~1 m and of rotations, whose round-off they carry). Slot ticks, the frame used and ready exactly."""
    dt, ticks = 1 / CONTROL_HZ, 2000
    shots = [k for k in frame_ticks(ticks) if not 800 <= k < 1200]
    X = truth_at(body, shots, dt)
    rng = np.random.default_rng(7)
    frames, arrive, a = [], [], 0
    for j, k in enumerate(shots):
        a = max(a, k + int(rng.integers(40, LATENCY + 1)))
        arrive.append(a)
        frames.append(tf.Frame(j, k, *measured(body, X[j], rng)))
    _, w0, _, _ = body_state(body, X[0])
    cfg = settings(dt, LATENCY, w_prior=tuple(w0 + np.deg2rad(0.5)), w_prior_std=np.deg2rad(1.0), v_prior_std=0.05,
                   angular_acceleration_noise=1e-4, com_acceleration_noise=1e-4)
    m, d = tf.model(body), fast_tf.kernel_data(cfg, body)
    xr, xc = tf.initial_vector(cfg.history), tf.initial_vector(cfg.history)
    yr, yc = np.zeros(layouts.TARGET_FILTER_OUTPUTS.size), np.zeros(layouts.TARGET_FILTER_OUTPUTS.size)
    out = layouts.TARGET_FILTER_OUTPUTS.unpack(yr)
    exact = ("header tick", "header ready", "header frame", "header anchor_tick", "slot tick", "output ready")
    absolute = ("header innovation", "estimate innovation")
    worst, j, compared = {}, -1, 0
    for k in range(ticks):
        while j + 1 < len(frames) and arrive[j + 1] <= k:
            j += 1
        frame = frames[j] if j >= 0 else None
        for _ in range(2 if k % 97 == 0 else 1):
            tf.step(xr, cfg, m, k, frame)
            fast_tf.step(xc, cfg, m, d, k, frame)
        if not tf.current(xr, cfg)["ready"]:
            continue
        tf.write_outputs(xr, cfg, body, out)
        fast_tf.write_outputs(xc, d, yc)
        compared += 1
        got = _fields(xc, yc, cfg)
        for name, r in _fields(xr, yr, cfg).items():
            e = np.abs(got[name] - r).max()
            if name in exact:
                assert e == 0.0, (k, name)
                continue
            scale = 1.0 if name in absolute else max(np.abs(r).max(), 1e-300)  # 0 only where both are
            worst[name] = max(worst.get(name, 0.0), e / scale)
    assert frames[-1].index == xr[tf.HEADER.start("frame")] and compared > ticks - 2 * LATENCY
    assert max(worst.values()) < 1e-12, worst


def test_compiled_tick_raises_as_the_reference(body):
    """A frame older than the history and a tick left out raise HistoryTooShort in both, with the same message."""
    cfg = settings(1 / CONTROL_HZ, 10)
    x0 = initial_target_state(body)
    R_WG, p_WG = measured(body, x0)
    first, late = tf.Frame(0, 5, R_WG, p_WG), tf.Frame(1, 10, R_WG, p_WG)
    m, d = tf.model(body), fast_tf.kernel_data(cfg, body)
    for bad in ((21, late), (22, None)):
        messages = []
        for step in (lambda x, k, f: tf.step(x, cfg, m, k, f), lambda x, k, f: fast_tf.step(x, cfg, m, d, k, f)):
            x = tf.initial_vector(cfg.history)
            for k in range(20):
                step(x, k, first if k >= 8 else None)
            with pytest.raises(tf.HistoryTooShort) as info:
                step(x, *bad)
            messages.append(str(info.value))
        assert messages[0] == messages[1]


# ---------------------------------------------------------------------------------------------------------------
# The Drake system.


class _MeasuredGrasp(LeafSystem):
    """X_WG_meas as a pose port at each control tick: the truth with the camera's noise, precomputed per tick."""

    def __init__(self, poses: np.ndarray, dt: float):
        super().__init__()
        self._poses, self._dt = poses, dt
        self.DeclareVectorOutputPort("pose", layouts.POSE.size, self._calc, prerequisites_of_calc={self.time_ticket()})

    def _calc(self, context, output):
        output.SetFromVector(self._poses[int(round(context.get_time() / self._dt))])


def filter_diagram(body, cfg, poses, latency):
    b = DiagramBuilder()
    src = b.AddSystem(_MeasuredGrasp(poses, cfg.dt))
    cam = b.AddSystem(CameraFrames(1 / cfg.dt, CAMERA_HZ, latency))
    twist = b.AddSystem(ConstantVectorSource(np.zeros(6)))
    filt = b.AddSystem(TargetFilter(body, cfg, initial_target_state(body)))
    b.Connect(src.get_output_port(0), cam.GetInputPort("ee_pose"))
    b.Connect(twist.get_output_port(0), cam.GetInputPort("ee_twist"))
    b.Connect(cam.GetOutputPort("frame"), filt.GetInputPort("frame"))
    return b.Build(), filt


@pytest.fixture(scope="module")
def system_run(body):
    """The Diagram (CameraFrames fed by X_WG_meas, the TargetFilter, 50 ms late) for 0.6 s at 2 kHz, its outputs
    at every tick, and the frames it was given."""
    dt, ticks = 1 / CONTROL_HZ, int(0.6 * CONTROL_HZ)
    X = truth_at(body, range(ticks), dt)
    rng = np.random.default_rng(5)
    poses = np.array([pose_to_port(*measured(body, X[k], rng)) for k in range(ticks)])
    _, w0, _, _ = body_state(body, X[0])
    cfg = settings(dt, LATENCY, w_prior=tuple(w0 + np.deg2rad(0.5)), w_prior_std=np.deg2rad(1.0), v_prior_std=0.05)
    diagram, filt = filter_diagram(body, cfg, poses, LATENCY)
    sim = Simulator(diagram)
    ctx = filt.GetMyContextFromRoot(sim.get_mutable_context())
    out = np.zeros((ticks, layouts.TARGET_FILTER_OUTPUTS.size))
    sim.Initialize()
    for k in range(ticks):
        sim.AdvanceTo((k + 0.5) * dt)  # the update of tick k done
        out[k] = np.concatenate([filt.GetOutputPort(name).Eval(ctx) for name in layouts.TARGET_FILTER_OUTPUTS.names])
    frames = {k: pose_from_port(poses[k]) for k in frame_ticks(ticks)}
    return cfg, frames, out


def test_system_matches_the_reference(body, system_run):
    """At every tick the system's outputs equal the numpy reference's on the same frames (G's motion there by
    target.grasp_motion_at, in the system by the compiled kernel of TargetStateSensor): 1e-12 absolute, round-off
    of the two computations on outputs of order 1. Before the first frame arrives the outputs are the nominal
    state's G motion with ready = 0."""
    cfg, frames, out = system_run
    ticks = len(out)
    ref = np.zeros_like(out)
    y = np.zeros(layouts.TARGET_FILTER_OUTPUTS.size)
    fields = layouts.TARGET_FILTER_OUTPUTS.unpack(y)
    R_WG, p_WG, V_G, A_G = grasp_motion(body, initial_target_state(body))
    nominal = np.concatenate([pose_to_port(R_WG, p_WG), V_G, A_G])

    def record(k, x):
        if tf.current(x, cfg)["ready"]:
            tf.write_outputs(x, cfg, body, fields)
            ref[k] = y
        else:
            ref[k] = np.nan

    run(cfg, tf.model(body), frames, LATENCY, ticks, record)
    ready = out[:, layouts.TARGET_FILTER_OUTPUTS.slice("ready")][:, 0]
    assert np.all(ready[:LATENCY] == 0.0) and np.all(ready[LATENCY:] == 1.0)
    assert np.allclose(out[:LATENCY, :layouts.GRASP_MOTION.size], nominal, rtol=0, atol=1e-12)
    assert np.allclose(out[LATENCY:], ref[LATENCY:], rtol=0.0, atol=1e-12)


def test_late_frames_are_used_at_their_tick(body, system_run):
    """Where frame j arrives (tick k_j + 100) the late system's outputs equal those of a filter without latency
    given frames 0..j only (at that tick both have used the same frames, each at its own tick, and re-propagated
    with the same steps): 1e-12. Its first frame's tick is one a no-latency run would have gone on from."""
    cfg, frames, out = system_run
    taken = sorted(frames)
    y = np.zeros(layouts.TARGET_FILTER_OUTPUTS.size)
    fields = layouts.TARGET_FILTER_OUTPUTS.unpack(y)
    compared = 0
    for j in (3, len([k for k in taken if k + LATENCY < len(out)]) - 1):
        arrive = taken[j] + LATENCY
        now = settings(cfg.dt, 0, **{f: getattr(cfg, f) for f in ("w_prior", "w_prior_std", "v_prior_std")})
        x = run(now, tf.model(body), {k: frames[k] for k in taken[:j + 1]}, 0, arrive + 1)
        tf.write_outputs(x, now, body, fields)
        assert np.allclose(out[arrive], y, rtol=0.0, atol=1e-12)
        compared += 1
    assert compared == 2
