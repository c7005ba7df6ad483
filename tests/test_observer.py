"""The momentum-aware observer (ffdrake.observer, ffdrake.systems.observer): the filter against an exact free-floating
motion, its momentum estimate under noise, and the closed loop with a slow, late camera.

The reference motion: prescribed smooth joint trajectories q(t) (any q(t) is feasible for a free-floating robot), the
base pose integrated from the conserved momentum h by scipy's DOP853 to rtol 1e-13, the camera sampled from it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ffdrake import layouts
from ffdrake import observer as ob
from ffdrake.conventions import rotation_from_rotation_vector, skew
from ffdrake.fast import FastModel
from ffdrake.fast import observer as fast_ob


@dataclass
class Motion:
    """An exact free-floating motion sampled at control ticks: q, qdot, R_TB, p_TB, h per tick; the base wrench
    (constant, in B at Bo); the joint terms."""

    dt: float
    q: np.ndarray
    qdot: np.ndarray
    R: np.ndarray
    p: np.ndarray
    h: np.ndarray
    F_b: np.ndarray
    terms: list
    terms_of: object  # q -> JointTerms


def exact_motion(model, q0, nu_b0, *, rate_hz: float, duration_s: float, seed: int = 1,
                 F_b: np.ndarray | None = None) -> Motion:
    terms_of = ob.fast_joint_terms(FastModel(model))
    n = model.n
    rng = np.random.default_rng(seed)
    A, w, ph = 0.05 * rng.uniform(-1, 1, n), rng.uniform(0.5, 1.5, n), rng.uniform(0, 6, n)

    def q_of(t):
        return q0 + A * np.sin(w * t + ph)

    def qd_of(t):
        return A * w * np.cos(w * t + ph)

    R0, p0 = rotation_from_rotation_vector(np.array([0.1, -0.2, 0.3])), np.array([0.5, -1.0, 2.0])
    t0 = terms_of(q_of(0.0))
    h0 = ob.momentum_about_target(R0, p0, np.linalg.inv(t0.Hb_inv) @ nu_b0 + t0.H_bm @ qd_of(0.0))
    F = np.zeros(6) if F_b is None else np.asarray(F_b, dtype=float)

    def rhs(t, y):  # y = [p_TB; R_TB; h]: h-dot = G(X_TB) F_b, the wrench moved to To in T
        R, h = y[3:12].reshape(3, 3), y[12:]
        tt = terms_of(q_of(t))
        nu = ob.base_twist_from_momentum(R, y[:3], h, tt.Hb_inv, tt.H_bm @ qd_of(t))
        f = R @ F[:3]
        return np.concatenate([R @ nu[:3], (R @ skew(nu[3:])).ravel(), f, R @ F[3:] + np.cross(y[:3], f)])

    dt = 1.0 / rate_hz
    t = np.arange(int(round(duration_s * rate_hz)) + 1) * dt
    sol = solve_ivp(rhs, (0, t[-1]), np.concatenate([p0, R0.ravel(), h0]), method="DOP853", rtol=1e-13,
                    atol=1e-15, max_step=0.01, t_eval=t)
    q = np.array([q_of(x) for x in t])
    return Motion(dt, q, np.array([qd_of(x) for x in t]), sol.y[3:12].T.reshape(-1, 3, 3), sol.y[:3].T,
                  sol.y[12:].T, F, [terms_of(x) for x in q], terms_of)


def camera_ticks(rate_hz: float, camera_hz: float, last: int) -> list[int]:
    """The ticks a camera at camera_hz triggered by the control clock takes frames at (the first tick at or after
    each frame time i / camera_hz)."""
    out, i = [], 0
    while (k := math.ceil(i * rate_hz / camera_hz - 1e-9)) <= last:
        out.append(k)
        i += 1
    return out


def run_filter(m: Motion, cfg: ob.Settings, *, camera_hz: float, latency: int, noise: dict | None = None,
               seed: int = 0, compiled: bool = True, tell_wrench: bool = True, last_only: bool = False) -> dict:
    """Feed the filter with the motion's joints (plus encoder noise), its base wrench (unless not `tell_wrench`)
    and its camera frames (pose, twist, noise) `latency` ticks late; returns per-tick arrays of the estimate (NaN
    before it is ready) and of the last frame's innovation. `compiled`: the compiled tick (fast.observer.step, else
    its numpy reference ob.step). `last_only`: read the estimate at the last tick only (the other rows stay NaN;
    the filter runs the same ticks)."""
    noise = noise or {}
    rng = np.random.default_rng(seed)
    n, K = m.q.shape[1], len(m.q)
    frames = {k + latency: (i, k) for i, k in enumerate(camera_ticks(1.0 / m.dt, camera_hz, K - 1))}
    x = ob.initial_vector(n, cfg.history)
    out_layout = layouts.observer_outputs(n, cfg.r)
    offsets = fast_ob.output_offsets(out_layout)
    out = {name: np.full((K,) + shape, np.nan) for name, shape in
           (("p_TB", (3,)), ("R_TB", (3, 3)), ("h", (6,)), ("P", (12, 12)), ("P_h", (6,)), ("p_TE", (3,)),
            ("nu_e", (6,)), ("innovation", (6,)), ("innovation_std", (6,)), ("y", (out_layout.size,)))}
    for k in range(K):
        q = m.q[k] + noise.get("q", 0.0) * rng.standard_normal(n)
        qd = m.qdot[k] + noise.get("qdot", 0.0) * rng.standard_normal(n)
        fr = None
        if k in frames:
            i, j = frames[k]
            t = m.terms[j]
            nu_b = ob.base_twist_from_momentum(m.R[j], m.p[j], m.h[j], t.Hb_inv, t.H_bm @ m.qdot[j])
            e = rng.standard_normal(12)
            R_TE = m.R[j] @ t.R_BE @ rotation_from_rotation_vector(noise.get("angle", 0.0) * e[3:6])
            p_TE = m.p[j] + m.R[j] @ t.p_BE + noise.get("position", 0.0) * e[:3]
            nu_e = t.J @ np.concatenate([nu_b, m.qdot[j]]) + np.repeat(noise.get("twist", (0.0, 0.0)), 3) * e[6:]
            fr = ob.Frame(i, j, R_TE, p_TE, nu_e)
        terms = m.terms_of(q) if noise.get("q") else m.terms[k]
        (fast_ob.step if compiled else ob.step)(x, cfg, k, q, qd, terms, fr, wrench=m.F_b if tell_wrench else None)
        if last_only and k < K - 1:
            continue
        c = ob.current(x, cfg)
        if c["ready"]:
            R_TE, p_TE, nu_e, _, _ = ob.estimate_outputs(c["R_TB"], c["p_TB"], c["h"], terms, qd)
            out["p_TB"][k], out["R_TB"][k], out["h"][k] = c["p_TB"], c["R_TB"], c["h"]
            out["P"][k], out["P_h"][k] = c["P"], np.diag(c["P"])[6:]
            out["innovation"][k], out["innovation_std"][k] = c["innovation"], c["innovation_std"]
            fast_ob.write_outputs(x, cfg, terms, out["y"][k], offsets)  # the compiled outputs, for comparison
            out["p_TE"][k], out["nu_e"][k] = p_TE, nu_e
    return out


@pytest.fixture(scope="module")
def sec7():
    from ffdrake.scenario import initial_state, load_scenario, scenario_robot_model
    s = load_scenario("paper_sec7")
    model = scenario_robot_model(s)
    return model, initial_state(s, model)


def settings(model, rate_hz: float, latency: int, **kw) -> ob.Settings:
    base = dict(position_std=0.0, angle_std=0.0, twist_std=(0.0, 0.0), q_std=0.0, qdot_std=0.0)
    base.update(kw)
    return ob.Settings(n=model.n, r=model.r, dt=1.0 / rate_hz, history=latency + 4, **base)


THRUST = np.array([6.0, -4.0, 9.0, 1.5, -2.0, 0.8])  # a base wrench [N; N m] in B at Bo, of the 10 N thrusters' order


SLOW = (pytest.mark.slow, pytest.mark.timeout(120))
EXACT_S = 0.5  # s: 1000 ticks at 2 kHz, 15 camera frames; each delayed frame re-propagates 100 ticks of history


@pytest.fixture(scope="module")
def exact_2khz(sec7):
    """The exact 2 kHz motions of test_exact_sensors_give_the_true_state, one per base wrench, each integrated once
    (the tests only read them)."""
    model, x0 = sec7
    motions = {}

    def motion(F_b):
        key = None if F_b is None else tuple(F_b)
        if key not in motions:
            motions[key] = exact_motion(model, x0.q, x0.nu_b, rate_hz=2000.0, duration_s=EXACT_S, F_b=F_b)
        return motions[key]
    return motion


@pytest.mark.parametrize("latency, F_b, compiled", [
    (0, None, True), (100, None, True), (100, THRUST, True), (100, THRUST, False),
    # the numpy reference on the two simpler cases: the same ticks as (100, THRUST, False) without the wrench/delay
    pytest.param(0, None, False, marks=SLOW), pytest.param(100, None, False, marks=SLOW)],
    ids=["no latency", "50 ms late", "50 ms late, thrusting", "50 ms late, thrusting, reference",
         "no latency, reference", "50 ms late, reference"])
def test_exact_sensors_give_the_true_state(sec7, exact_2khz, latency, F_b, compiled):
    """With exact joints and an exact camera (30 Hz), the estimate is the true state to 1e-9 at every tick from the
    first frame on, with or without latency (the delayed frame corrects the state at its own tick and the history
    is re-propagated), and with a base wrench, which h follows (h-dot = G(X_TB) F_b in the propagation). 1e-9:
    Heun's local error (~dt^3 |nu_b''|) over 1 s at 2 kHz is ~4e-10 here, so over the EXACT_S = 0.5 s simulated it
    is below that. The compiled tick or the numpy reference (test_compiled_filter_agrees_with_the_numpy_reference
    checks the two against each other on a noisy run)."""
    model, _ = sec7
    m = exact_2khz(F_b)
    _check_exact(m, run_filter(m, settings(model, 2000.0, latency), camera_hz=30.0, latency=latency,
                               compiled=compiled), latency)
    if F_b is not None and compiled:  # the check can fail: told nothing of the thrust, the filter's h is far off
        blind = run_filter(m, settings(model, 2000.0, latency), camera_hz=30.0, latency=latency, tell_wrench=False)
        assert np.abs(blind["h"][-1] - m.h[-1]).max() > 1e-2 * np.abs(m.h[-1]).max()


def _check_exact(m: Motion, est: dict, latency: int) -> None:
    ready = ~np.isnan(est["h"][:, 0])
    assert np.argmax(ready) == latency  # initialised when the first frame arrives
    k = np.nonzero(ready)[0]
    assert np.abs(est["p_TB"][k] - m.p[k]).max() < 1e-9
    assert np.abs(est["R_TB"][k] - m.R[k]).max() < 1e-9
    assert np.abs(est["h"][k] - m.h[k]).max() < 1e-9 * np.abs(m.h).max()
    nu_e = np.array([t.J @ np.concatenate([ob.base_twist_from_momentum(m.R[j], m.p[j], m.h[j], t.Hb_inv,
                                                                        t.H_bm @ m.qdot[j]), m.qdot[j]])
                     for j, t in zip(k, [m.terms[j] for j in k])])
    assert np.abs(est["nu_e"][k] - nu_e).max() < 1e-9


def test_exact_sensors_6dof_no_redundancy():
    """The 6-DoF arm (r = 0: N has no rows, v_n is empty): exact sensors, 50 ms late, give the true state to 1e-9."""
    from ffdrake.scenario import initial_state, load_scenario, scenario_robot_model
    s = load_scenario("paper_sec7_6dof")
    model = scenario_robot_model(s)
    assert model.r == 0
    x0 = initial_state(s, model)
    m = exact_motion(model, x0.q, x0.nu_b, rate_hz=2000.0, duration_s=0.5)
    cfg = settings(model, 2000.0, 100)
    est = run_filter(m, cfg, camera_hz=30.0, latency=100)
    k = ~np.isnan(est["h"][:, 0])
    assert np.abs(est["p_TB"][k] - m.p[k]).max() < 1e-9 and np.abs(est["h"][k] - m.h[k]).max() < 1e-9
    y = layouts.observer_outputs(model.n, model.r).unpack(est["y"][k].T)
    assert y["v_n"].shape[0] == 0 and np.abs(y["ee_pose"].T[:, :3] - est["p_TE"][k]).max() < 1e-12


CAMERA_NOISE = dict(position=1e-4, angle=np.deg2rad(0.05), twist=(3e-3, 2.6e-2), q=1e-5, qdot=3e-4)


def noisy_run(model, x0, latency: int, *, duration_s: float) -> tuple[Motion, ob.Settings]:
    """The exact 500 Hz motion with THRUST and the settings of a noisy run (CAMERA_NOISE, random walks on)."""
    m = exact_motion(model, x0.q, x0.nu_b, rate_hz=500.0, duration_s=duration_s, F_b=THRUST)
    return m, settings(model, 500.0, latency, position_std=CAMERA_NOISE["position"], angle_std=CAMERA_NOISE["angle"],
                       twist_std=CAMERA_NOISE["twist"], q_std=CAMERA_NOISE["q"], qdot_std=CAMERA_NOISE["qdot"],
                       pose_rw=(1e-5, 1e-5), momentum_rw=(1e-4, 1e-4))


def test_compiled_filter_agrees_with_the_numpy_reference(sec7):
    """ffdrake.fast.observer's tick against ffdrake.observer's numpy functions, on a noisy run (camera 30 Hz, 20 ms
    late, encoder noise, random walks on, a base wrench) at 500 Hz: the pose, h, P, the innovations and the outputs
    agree at every tick to 1e-12 relative (the same operations in another order: round-off, ~1e-15 a tick over 500
    ticks of a stable filter); the innovations relative to the pose they are differences of (~1 m, ~1 rad: a
    difference's round-off is that of its terms). test_exact_sensors_give_the_true_state checks both against the
    exact motion."""
    model, x0 = sec7
    latency = 10
    m, cfg = noisy_run(model, x0, latency, duration_s=1.0)
    fast, ref = (run_filter(m, cfg, camera_hz=30.0, latency=latency, noise=CAMERA_NOISE, seed=3, compiled=c)
                 for c in (True, False))
    k = ~np.isnan(ref["h"][:, 0])
    assert k.sum() > 0.9 * len(k)
    for name in ("p_TB", "R_TB", "h", "P", "innovation", "innovation_std"):
        a, b = fast[name][k], ref[name][k]
        scale = max(np.abs(b).max(), 1.0) if name == "innovation" else np.abs(b).max()
        assert np.abs(a - b).max() <= 1e-12 * scale, name
    # the compiled outputs (fast.observer.outputs) against estimate_outputs and the state, on the same state
    y = layouts.observer_outputs(model.n, model.r).unpack(np.where(np.isnan(fast["y"]), 0.0, fast["y"]).T)
    for name, want in (("h", ref["h"]), ("ee_twist", ref["nu_e"]), ("innovation", ref["innovation"]),
                       ("innovation_std", ref["innovation_std"]), ("h_std", np.sqrt(ref["P_h"]))):
        got = y[name].T[k]
        scale = max(np.abs(want[k]).max(), 1.0) if name == "innovation" else np.abs(want[k]).max()
        assert np.abs(got - want[k]).max() <= 1e-12 * scale, name
    assert np.abs(y["ee_pose"].T[k][:, :3] - ref["p_TE"][k]).max() <= 1e-12 * np.abs(ref["p_TE"][k]).max()
    assert np.all(y["ready"][0][k] == 1.0) and np.all(y["ready"][0][~k] == 0.0)
    # one compilation of each entry for every caller (a read-only or strided argument would add one: CI time)
    assert [len(f.signatures) for f in (fast_ob.advance, fast_ob.outputs, fast_ob.propagate_slots)] == [1, 1, 1]


def test_one_call_tick_is_the_compiled_step_bit_for_bit(sec7):
    """fast.observer.ObserverTick (the systems' tick: the joint terms at q, `advance` and the outputs in one call,
    the frame as its port carries it) against fast.observer.step with FastModel.joint_terms and write_outputs, on
    the noisy run of test_compiled_filter_agrees_with_the_numpy_reference: the filter's state and the outputs are
    equal at every tick (the same kernels on the same numbers), through the initialisation, delayed frames and
    the wrench; and a frame older than the history raises HistoryTooShort on this path too."""
    from ffdrake.systems.common import pose_to_port
    model, x0 = sec7
    rate, latency = 500.0, 10
    m, cfg = noisy_run(model, x0, latency, duration_s=0.5)
    fast = FastModel(model)
    terms_of = ob.fast_joint_terms(fast)
    offsets = fast_ob.output_offsets(layouts.observer_outputs(model.n, model.r))
    tick = fast_ob.ObserverTick(fast, cfg, offsets)
    rng = np.random.default_rng(5)
    n, K = model.n, len(m.q)
    frames = {k + latency: (i, k) for i, k in enumerate(camera_ticks(rate, 30.0, K - 1))}
    xa, xb = ob.initial_vector(n, cfg.history), ob.initial_vector(n, cfg.history)
    ya, yb = (np.zeros(layouts.observer_outputs(n, model.r).size) for _ in range(2))
    for k in range(K):
        q = m.q[k] + CAMERA_NOISE["q"] * rng.standard_normal(n)
        qd = m.qdot[k] + CAMERA_NOISE["qdot"] * rng.standard_normal(n)
        fr, vec = None, np.full(layouts.CAMERA_FRAME.size, -1.0)
        if k in frames:
            i, j = frames[k]
            R_TE = m.R[j] @ m.terms[j].R_BE @ rotation_from_rotation_vector(1e-3 * rng.standard_normal(3))
            p_TE, nu_e = m.p[j] + m.R[j] @ m.terms[j].p_BE + 1e-4 * rng.standard_normal(3), rng.standard_normal(6)
            vec = np.concatenate([[i, j], pose_to_port(R_TE, p_TE), nu_e])
            fr = ob.Frame(i, j, R_TE, p_TE, nu_e)
        terms = terms_of(q)
        fast_ob.step(xa, cfg, k, q, qd, terms, fr, wrench=THRUST)
        fast_ob.write_outputs(xa, cfg, terms, ya, offsets)
        tick(xb, yb, k, q, qd, vec, THRUST)
        assert np.array_equal(xa, xb) and np.array_equal(ya, yb), k
    assert ob.current(xb, cfg)["ready"] and len(fast_ob.observer_tick.signatures) == 1
    with pytest.raises(ob.HistoryTooShort, match="history"):
        tick(xb, yb, K, m.q[-1], m.qdot[-1], np.concatenate([[len(frames) + 1, K - 1 - cfg.history], vec[2:]]))


def test_history_too_short_is_named_by_both_paths(sec7):
    """A frame older than the history raises HistoryTooShort naming the remedy, compiled or not."""
    model, x0 = sec7
    m = exact_motion(model, x0.q, x0.nu_b, rate_hz=500.0, duration_s=0.2)
    cfg = ob.Settings(n=model.n, r=model.r, dt=1.0 / 500.0, history=5, position_std=0.0, angle_std=0.0,
                      twist_std=(0.0, 0.0), q_std=0.0, qdot_std=0.0)
    for compiled in (True, False):
        with pytest.raises(ob.HistoryTooShort, match="history"):
            run_filter(m, cfg, camera_hz=30.0, latency=8, compiled=compiled)


def test_momentum_estimate_is_unbiased_under_noise(sec7):
    """Camera at 30 Hz, 50 ms late, noise 0.1 mm / 0.05 deg (twist 3 mm/s, 0.026 rad/s at initialisation), encoders
    1e-5 rad and 3e-4 rad/s, at a 500 Hz tick (cheaper than 2 kHz; the filter's math is the same). Over 12 seeds
    the final h error has a mean within 3 standard errors of zero in every component (a bias of the kind of the
    static map (46), quadratic in the noise, would show), and its spread agrees with the filter's own covariance
    within a factor 2.5 (a filter that mis-scaled its noise by 10 would fail)."""
    model, x0 = sec7
    rate, latency = 500.0, 25
    m = exact_motion(model, x0.q, x0.nu_b, rate_hz=rate, duration_s=2.0)
    cfg = settings(model, rate, latency, position_std=CAMERA_NOISE["position"], angle_std=CAMERA_NOISE["angle"],
                   twist_std=CAMERA_NOISE["twist"], q_std=CAMERA_NOISE["q"], qdot_std=CAMERA_NOISE["qdot"])
    runs = [run_filter(m, cfg, camera_hz=30.0, latency=latency, noise=CAMERA_NOISE, seed=seed, last_only=True)
            for seed in range(12)]
    err = np.array([r["h"][-1] - m.h[-1] for r in runs])
    se = err.std(axis=0, ddof=1) / np.sqrt(len(err))
    assert np.all(np.abs(err.mean(axis=0)) < 3 * se), (err.mean(axis=0), se)
    ratio = err.std(axis=0, ddof=1) / np.sqrt(np.mean([r["P_h"][-1] for r in runs], axis=0))
    assert np.all((ratio > 1 / 2.5) & (ratio < 2.5)), ratio
    assert np.median(np.linalg.norm(err, axis=1)) < 0.02 * np.linalg.norm(m.h[-1])


@pytest.fixture(scope="module")
def camera_runs():
    """The packaged scenario paper_sec7_camera30hz with the decoupling control (until it leaves Q) and PD (12 s)."""
    from ffdrake.scenario import load_scenario, with_changes
    from ffdrake.simulation import simulate
    s = load_scenario("paper_sec7_camera30hz")
    return {"decoupling": simulate(s, progress=False),
            "pd": simulate(with_changes(s, controller="pd", duration_s=12.0), progress=False)}


def _rms_after(traces, t0: float) -> float:
    e = traces["ee_position_error_norm"][:, 0]
    return float(np.sqrt(np.mean(e[traces.t >= t0] ** 2)))


@pytest.mark.slow
def test_camera30hz_decoupling_holds_below_0p1mm_and_pd_is_10x_worse(camera_runs):
    """The observer's claims on the packaged scenario: the decoupling control with the observer holds the EE error below
    0.1 mm RMS from 10 s until it leaves Q, PD with the same observer stays at >= 10 times that over 10-12 s."""
    dec, pd = camera_runs["decoupling"], camera_runs["pd"]
    assert dec.t[-1] > 15.0 and dec.stop_reason.startswith(("left Q", "duration"))
    assert _rms_after(dec, 10.0) < 1e-4
    assert _rms_after(pd, 10.0) >= 10 * _rms_after(dec, 10.0)


@pytest.mark.slow
def test_camera30hz_momentum_estimate_within_1pc_by_5s(camera_runs):
    """The observer's h is within 1 % of the true momentum from 5 s on (relative to |h|), and before the first frame
    arrives (50 ms) it outputs nothing (h = 0)."""
    tr = camera_runs["decoupling"]
    h, ht = tr["h_est"], tr["h_true"]
    rel = np.linalg.norm(h - ht, axis=1) / np.linalg.norm(ht, axis=1)
    assert rel[tr.t >= 5.0].max() < 0.01
    assert np.all(h[tr.t < 0.05 - 1e-9] == 0) and np.all(tr["observer_ready"][tr.t >= 0.05 + 1e-9] == 1)


def _observed(name: str, **changes):
    """The packaged scenario `name` with paper_sec7_camera30hz's camera, encoders and observer, and `changes`."""
    import dataclasses
    from ffdrake.scenario import load_scenario, with_changes
    c = load_scenario("paper_sec7_camera30hz")
    return with_changes(load_scenario(name), camera=dataclasses.asdict(c.camera),
                        joint_sensors=dataclasses.asdict(c.joint_sensors), observer=dataclasses.asdict(c.observer),
                        **changes)


@pytest.mark.slow
def test_6dof_with_the_observer_converges():
    """The 6-DoF arm (no redundancy) with the observer and paper_sec7_camera30hz's sensors: h within 1 % of the
    true momentum from 5 s on, and the decoupling control holds the EE error below 0.3 mm RMS over 10-12 s (0.14 mm
    measured; PD gives 1.2 mm there, docs/observer.md)."""
    from ffdrake.simulation import simulate
    tr = simulate(_observed("paper_sec7_6dof", duration_s=12.0), progress=False)
    assert tr.stop_reason.startswith("duration")
    rel = np.linalg.norm(tr["h_est"] - tr["h_true"], axis=1) / np.linalg.norm(tr["h_true"], axis=1)
    assert rel[tr.t >= 5.0].max() < 0.01
    assert _rms_after(tr, 10.0) < 3e-4


@pytest.mark.slow
def test_observer_momentum_follows_the_thrust():
    """paper_sec7_camera30hz with the thrusters of paper_sec7_thrusters firing from 1 s: they take out over half of
    the momentum by 5 s, and the observer's h (propagated with the thrusters' wrench, corrected by the camera) stays
    within 1 % of |h(0)| of the true momentum from 4 s on. (Told nothing of the thrust, its error would be the
    momentum taken out: test_exact_sensors_give_the_true_state checks that the filter without the wrench misses.)"""
    import dataclasses
    from ffdrake.scenario import load_scenario
    from ffdrake.simulation import simulate
    th = dataclasses.asdict(load_scenario("paper_sec7_thrusters").thrusters)
    tr = simulate(_observed("paper_sec7_camera30hz", duration_s=5.0, thrusters={**th, "start_s": 1.0}),
                  progress=False)
    h, ht = tr["h_est"], tr["h_true"]
    h0 = np.linalg.norm(ht[0])
    assert np.linalg.norm(ht[-1] - ht[np.searchsorted(tr.t, 1.0)]) > 0.5 * h0
    assert (np.linalg.norm(h - ht, axis=1)[tr.t >= 4.0] / h0).max() < 0.01


def test_camera_loop_check():
    """The sampling-stability check extended to the camera: a 30 Hz camera 50 ms late read directly by the 2 kHz
    loop cannot be stable (the EE roll behind 167 samples of delay) and warns, naming the observer; through the
    observer the roll loop has no delay (d = 0) and nothing is said; sensors at the control rate with no delay
    (d = 1, radius sqrt(a) = 1, marginal: the comparison's `sampled` level) are not refused either."""
    import warnings
    from ffdrake.scenario import build_diagram, camera_loop_delay_ticks, load_scenario, with_changes
    s = load_scenario("paper_sec7_camera30hz")
    assert camera_loop_delay_ticks(s) == 0
    raw = with_changes(s, observer={"enabled": False}, camera={"delay_s": 1 / 30})
    assert camera_loop_delay_ticks(raw) == math.ceil(2000 * 2 / 30)
    with pytest.warns(UserWarning, match="cannot be stable.*observer.enabled"):
        build_diagram(raw)
    sampled = with_changes(load_scenario("paper_sec7"), camera={"sample_rate_hz": 2000.0},
                           joint_sensors={"sample_rate_hz": 2000.0})
    assert camera_loop_delay_ticks(sampled) == 1
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        build_diagram(s)
        build_diagram(sampled)


def test_observer_scenario_refusals():
    """A latency that is not a whole number of control periods, a camera faster than the control, or encoders with
    their own sampling are refused with the key named."""
    from ffdrake.errors import ScenarioError
    from ffdrake.scenario import load_scenario, with_changes
    s = load_scenario("paper_sec7_camera30hz")
    for changes, key in (({"camera": {"delay_s": 0.00025}}, "camera.delay_s"),
                         ({"camera": {"sample_rate_hz": 4000.0}}, "camera.sample_rate_hz"),
                         ({"joint_sensors": {"sample_rate_hz": 500.0}}, "joint_sensors"),
                         ({"control_rate_hz": 0.0}, "control_rate_hz")):
        with pytest.raises(ScenarioError, match=key.replace(".", r"\.")):
            with_changes(s, **changes)


@pytest.mark.parametrize("camera_hz, latency", [(30.0, 0), (30.0, 1), (30.0, 100), (700.0, 7)])
def test_camera_frames_give_at_each_tick_the_newest_frame_arrived(camera_hz, latency):
    """CameraFrames in a Diagram, read as the observer reads it (a discrete update at each control tick): at tick k
    its frame is the newest one taken at a tick j with j + latency <= k (the camera's frame ticks, `camera_ticks`,
    counted independently of frame_index), with the index, the tick j and the measurement at j; index -1 before
    the first. The measurement is a distinct vector per tick, so a frame from a wrong tick cannot match."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem

    from ffdrake.systems.observer import CameraFrames

    rate, ticks = 2000.0, 300
    size = layouts.CAMERA_FRAME.size

    class Measurement(LeafSystem):  # the pose and twist "measured" at tick k: k + 0.01 * (entry index)
        def __init__(self, n: int):
            super().__init__()
            self.DeclareVectorOutputPort("y", n, lambda c, o: o.SetFromVector(
                round(c.get_time() * rate) + 0.01 * np.arange(n)), prerequisites_of_calc={self.time_ticket()})

    class Probe(LeafSystem):  # the frame input at each tick, kept per tick
        def __init__(self):
            super().__init__()
            self.u = self.DeclareVectorInputPort("frame", size)
            self.x = self.DeclareDiscreteState(BasicVector(np.zeros(ticks * size)))
            self.DeclarePeriodicDiscreteUpdateEvent(1 / rate, 0.0, self._update)

        def _update(self, context, state):
            k = round(context.get_time() * rate)
            if k < ticks:
                state.get_mutable_value(self.x)[k * size:(k + 1) * size] = self.u.Eval(context)

    b = DiagramBuilder()
    frames = b.AddSystem(CameraFrames(rate, camera_hz, latency))
    for name, n in (("ee_pose", layouts.POSE.size), ("ee_twist", 6)):
        b.Connect(b.AddSystem(Measurement(n)).get_output_port(0), frames.GetInputPort(name))
    probe = b.AddSystem(Probe())
    b.Connect(frames.GetOutputPort("frame"), probe.u)
    sim = Simulator(b.Build())
    sim.AdvanceTo((ticks - 0.5) / rate)
    got = probe.GetMyContextFromRoot(sim.get_context()).get_discrete_state(probe.x).get_value().reshape(ticks, size)
    taken = camera_ticks(rate, camera_hz, ticks - 1)
    for k in range(ticks):
        arrived = [i for i, j in enumerate(taken) if j + latency <= k]
        if not arrived:
            assert np.all(got[k] == -1.0), k
            continue
        i = arrived[-1]
        want = np.concatenate([[i, taken[i]], taken[i] + 0.01 * np.arange(layouts.POSE.size),
                               taken[i] + 0.01 * np.arange(6)])
        assert np.array_equal(got[k], want), k
