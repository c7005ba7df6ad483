"""Closed-loop behaviour of Section VII: the claims of the paper, checked on simulated runs."""

import numpy as np
import pytest
from pydrake.math import RigidTransform

from ffdrake import controllers as ctl
from ffdrake import dynamics as dy
from ffdrake.metrics import estimator_error_rel, first_time_below, momentum_drift_rel
from ffdrake.plant import X_TB_from_world, paper_state_from_vector
from ffdrake.scenario import build_diagram, load_scenario, scenario_gains, with_changes
from ffdrake.simulation import simulate
from ffdrake.conventions import pose_error, representation_jacobian

pytestmark = pytest.mark.slow  # every test here simulates the closed loop for seconds

CONVERGED_M = 0.05e-3  # the convergence level: 0.05 mm


def _run(name, *, sample_state=None, **changes):
    s = with_changes(load_scenario(name), **changes)
    st = build_diagram(s, sample_state=sample_state)
    return st, simulate(s, setup=st, progress=False)


@pytest.fixture(scope="module")
def paper(paper_sec7_run):
    """The paper's scenario with the decoupling control, run until it leaves Q (or 30 s): a setup of it and its run
    (simulated once for the session, by conftest's paper_sec7_run, from a setup built the same way)."""
    return build_diagram(load_scenario("paper_sec7")), paper_sec7_run


@pytest.fixture(scope="module")
def paper_pd():
    return _run("paper_sec7_pd", duration_s=15.0)


def _e(tr):
    return tr["ee_position_error_norm"][:, 0]


def test_decoupling_converges_and_stays_until_it_leaves_Q(paper):
    _, tr = paper
    at10 = tr.at(10.0)["ee_position_error_norm"][0]
    assert at10 < CONVERGED_M, f"error at 10 s is {at10 * 1e3:.4f} mm"
    after = tr.t >= 10.0
    assert _e(tr)[after].max() < CONVERGED_M, "the error rose above 0.05 mm after 10 s"
    # Sec. VI-A: with linear momentum the arm must reach a singularity; the run stops there cleanly.
    assert tr.stop_reason.startswith("left Q"), tr.stop_reason
    assert 10.0 < tr.t_stop < 30.0
    assert np.all(np.isfinite(tr.state))


def test_pd_keeps_a_time_varying_deviation(paper, paper_pd):
    _, tr = paper
    _, pd = paper_pd
    e_pd10 = pd.at(10.0)["ee_position_error_norm"][0]
    e_dec10 = tr.at(10.0)["ee_position_error_norm"][0]
    assert e_pd10 > 20 * e_dec10, (e_pd10, e_dec10)
    window = (pd.t >= 5.0) & (pd.t <= 15.0)
    e = _e(pd)[window]
    # time-varying: the deviation changes by more than 10 % of its mean over the window, and never converges
    assert e.max() - e.min() > 0.1 * e.mean(), (e.min(), e.max())
    assert e.min() > CONVERGED_M


def test_momentum_conserved_and_estimated_exactly(paper, paper_pd):
    for _, tr in (paper, paper_pd):
        # The controllers apply joint torques only; the error-controlled integrator (accuracy 1e-8) conserves
        # the momentum to ~1e-11 relative over the run, so 1e-8 leaves margin without hiding a real leak
        # (a wrong base wrench would show at ~1e-2).
        assert momentum_drift_rel(tr) < 1e-8
        # (46)-(48) from q, qdot and the EE measurements only: exact up to rounding (condition of J_b ~1e2).
        assert estimator_error_rel(tr) < 1e-8


def test_nullspace_velocity_estimated_and_decays():
    # with the torque held, the logger evaluates the estimator on the state the truth sees (with the state held,
    # the logged estimate is the one in effect, from the sample before: see test_held_state_and_held_torque_agree)
    st, tr = _run("paper_sec7_nullspace", duration_s=10.0, sample_state=False)
    vn, vt = tr["v_n"][:, 0], tr["v_n_true"][:, 0]
    scale = np.abs(vt).max()
    assert scale > 1e-3  # the scenario does start with a null-space motion
    assert np.abs(vn - vt).max() < 1e-8 * scale + 1e-12
    assert abs(vt[-1]) < 0.05 * scale, "v_n did not decay (Fig. 5)"


@pytest.mark.parametrize("name", ["paper_sec7", "paper_sec7_pd", "paper_sec7_6dof"])
def test_held_state_and_held_torque_agree(name):
    """Sampling the plant state at the control rate (sensors behind the hold, the default where every measurement
    is a function of the state) is the same sampled-data loop as holding the torque: the same states and torques.
    They are the same floating-point operations in the same order, so the bound (1e-12 of the signal) is
    rounding-level; a one-sample shift of the torque (the mistake of sampling both) would show at ~1e-3."""
    s = with_changes(load_scenario(name), duration_s=1.0)
    held_state, held_torque = (build_diagram(s, sample_state=flag) for flag in (True, False))
    names = {sys.get_name() for sys in held_state.diagram.GetSystems()}
    assert "state_sampler" in names and "torque_hold" not in names
    a = simulate(s, setup=held_state, progress=False)
    b = simulate(s, setup=held_torque, progress=False)
    np.testing.assert_allclose(a.state, b.state, rtol=0, atol=1e-12 * np.abs(b.state).max())
    np.testing.assert_allclose(a["tau"], b["tau"], rtol=0, atol=1e-12 * np.abs(b["tau"]).max())


def test_zero_momentum_both_converge_and_the_decoupling_control_brings_everything_to_rest():
    """Sec. VI: with h = 0 both laws converge; the proposed one (which damps v_n) brings base and joints to rest.
    The PD (49) does not damp the null space of the redundant arm: what keeps moving is a pure null-space motion."""
    for controller in ("decoupling", "pd"):
        st, tr = _run("zero_momentum", controller=controller, duration_s=12.0)
        assert tr.stop_reason == "duration reached"
        assert _e(tr)[-1] < CONVERGED_M, (controller, _e(tr)[-1])
        m = st.plant_model
        s = paper_state_from_vector(tr.state[-1], m.n)
        R_TB, p_TB = X_TB_from_world(RigidTransform(tr.X_WT), s.R_WB, s.p_WB)
        t = dy.evaluate(m, R_TB, p_TB, s.q, s.v)
        if controller == "decoupling":
            # 1e-4 m/s, rad/s: the transient started at ~1e-2 and its slowest mode (M_n / D_n ~ 2 s) has decayed
            # by more than 100x at 12 s
            assert np.abs(s.v).max() < 1e-4, np.abs(s.v).max()
        else:
            v_null = t.Z.T @ (t.N @ s.v)
            assert np.linalg.norm(s.v - v_null) < 1e-3 * np.linalg.norm(s.v), "PD's residual motion is not null-space"
            assert np.linalg.norm(t.N @ s.v) > 1e-5  # and it is there


def test_6dof_decoupling_converges_until_it_leaves_Q():
    _, tr = _run("paper_sec7_6dof")
    assert tr.stop_reason.startswith("left Q"), tr.stop_reason
    t_conv = first_time_below(tr.t, _e(tr), CONVERGED_M)
    assert t_conv is not None and t_conv < tr.t_stop - 1.0, (t_conv, tr.t_stop)


def test_6dof_with_zero_momentum_decoupling_equals_pd():
    """(15) with h = 0 is the PD law (49): the torques agree to rounding at random states."""
    s = load_scenario("paper_sec7_6dof")
    st = build_diagram(s)
    m = st.controller_model
    gains = scenario_gains(s, 0)
    rng = np.random.default_rng(7)
    for _ in range(5):
        q = np.deg2rad(s.q0_deg) + 0.2 * rng.normal(size=6)
        v = np.concatenate([0.02 * rng.normal(size=6), 0.05 * rng.normal(size=6)])
        kin = m.kinematics(np.eye(3), 0.1 * rng.normal(size=3), q, v)
        meas = ctl.Measurements(q=q, qdot=v[6:], R_TE=kin.R_RE, p_TE=kin.p_RE, nu_e=dy.ee_jacobian(kin) @ v)
        tau_dec = ctl.decoupling_torque(m, meas, np.zeros(6), np.zeros(0), gains).tau
        tau_pd = ctl.pd_torque(m, meas, gains)
        np.testing.assert_allclose(tau_dec, tau_pd, rtol=1e-12, atol=1e-12 * np.abs(tau_pd).max())


def test_decoupled_closed_loop_31a_holds_along_the_trajectory(paper):
    """M_e nu_e-dot + C_e nu_e + D nu_e + J^T K x~ = 0 (31a) at logged states of the closed loop, with the
    accelerations of the plant under the law's torque; the residual is rounding next to the terms."""
    st, tr = paper
    m = st.plant_model
    X_WT = RigidTransform(tr.X_WT)
    gains = scenario_gains(st.scenario, m.r)
    for k in np.linspace(5, len(tr.t) - 5, 6).astype(int):
        s = paper_state_from_vector(tr.state[k], m.n)
        R_TB, p_TB = X_TB_from_world(X_WT, s.R_WB, s.p_WB)
        t = dy.evaluate(m, R_TB, p_TB, s.q, s.v)
        R_TE, p_TE = t.kin.R_RE, t.kin.p_RE
        nu_e = t.J @ s.v
        meas = ctl.Measurements(q=s.q, qdot=s.qdot, R_TE=R_TE, p_TE=p_TE, nu_e=nu_e)
        tau = ctl.decoupling_torque(m, meas, t.L @ s.v, t.N @ s.v, gains).tau
        vdot = np.linalg.solve(t.H, np.concatenate([np.zeros(6), tau]) - t.S @ s.v)
        nu_e_dot = t.J @ vdot + t.J_dot @ s.v
        b = t.blocks()
        terms = [b["M_e"] @ nu_e_dot, b["C_e"] @ nu_e, gains.D @ nu_e,
                 representation_jacobian(R_TE).T @ gains.K @ pose_error(R_TE, p_TE)]
        residual = np.linalg.norm(sum(terms))
        scale = max(np.linalg.norm(x) for x in terms)
        assert residual < 1e-8 * scale, (tr.t[k], residual, scale)
