"""The region Q (32), the steady drift (45a)-(45b), its prediction, the maps and `ffdrake singularity`.

Tolerances, and why:
* Round-off (1e-9 relative and tighter): two algebraically equal forms of the same quantity, e.g. T^# [0; h] and
  (45a)-(45b); both cost a few 6x6 / 13x13 solves with condition numbers below 1e4 at the states drawn.
* Integration (1e-6): the drift predictor's error control (solve_ivp, rtol 1e-8, atol 1e-10) on paths of ~1 rad.
* Against the simulation: see the two tests at the end (agreement measured, bound stated there).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from pydrake.common.yaml import yaml_dump_typed
from pydrake.systems.framework import DiagramBuilder

import ffdrake.models
from ffdrake import analysis as an
from ffdrake import drift_study as ds
from ffdrake import dynamics as dy
from ffdrake.cli import main as cli_main
from ffdrake.plant import add_free_floating_plant, robot_model
from ffdrake.scenario import build_diagram, load_scenario, scenario_robot_model, with_changes

SIGMA_0 = 0.02  # the paper's scenario's bound


@pytest.fixture(scope="module")
def paper():
    """The paper's scenario, its 7-DoF model and its start in the target frame with h at momentum scale 1."""
    s = load_scenario("paper_sec7")
    model = scenario_robot_model(s)
    q0, R_TB, p_TB, ((_, h),) = ds.start_in_target(s, model, [1.0])
    return dict(scenario=s, model=model, q0=q0, R_TB=R_TB, p_TB=p_TB, h=h)


@pytest.fixture(scope="module")
def preflight(paper):
    """The drift from the paper's q(0), EE held at its initial pose, with the paper's momentum."""
    return an.predict_drift(paper["model"], paper["q0"], paper["R_TB"], paper["p_TB"], paper["h"], SIGMA_0)


def _direct_sigma_min(model, q, R=np.eye(3), p=np.zeros(3)):
    kin = model.kinematics(R, p, q, np.zeros(6 + model.n))
    return dy.sigma_min(dy.generalized_jacobian(dy.ee_jacobian(kin), dy.mass_matrix(kin)))


# ---------------------------------------------------------------------------------------------------------------
# The region Q.


def test_dynamic_singularity_where_theory_puts_one(robot7):
    """With the arm axis through the base CoM, the stretched arm (q = 0) lies on a line through the system's CoM:
    the EE is at its farthest from the CoM and cannot move radially. sigma_min must vanish to round-off (it is
    ~1e-20; 1e-9 is the floor `dynamics.evaluate` treats as singular), and the radial EE direction u (along the arm,
    E's z axis) must be a left null vector of Jhat_m. With the packaged mount (arm axis 0.61 m off the base CoM)
    the same stretched arm can move radially (|Jhat_m^T u| = 0.21): only the on-line arm is radially singular.
    (The packaged arm at q = 0 is singular all the same, for a kinematic reason: its four roll axes are collinear,
    so the roll columns of Jhat_m span only two directions and the rank is 5.)"""
    spec = ffdrake.models.ChainSpec(mount_xyz=(0.0, ffdrake.models.BASE_SIDE / 2, 0.0))
    ffp = add_free_floating_plant(DiagramBuilder(), model_text=ffdrake.models.chain_sdf(spec))
    online = robot_model(ffp)
    q = np.zeros(online.n)
    assert an.sigma_min_at(online, q) < 1e-9
    assert not an.in_Q(online, q, SIGMA_0)
    u = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    R_BE, _ = online.ee_pose_in_base(q)
    assert np.allclose(R_BE[:, 2], [0.0, 1.0, 0.0])  # E's z is the arm axis, base +y
    for model, radial_ok in ((online, False), (robot7.model, True)):
        kin = model.kinematics(np.eye(3), np.zeros(3), q, np.zeros(6 + model.n))
        Jh = dy.generalized_jacobian(dy.ee_jacobian(kin), dy.mass_matrix(kin))
        gain = np.linalg.norm(Jh.T @ u)
        assert (gain > 0.1) if radial_ok else (gain < 1e-9), gain


def test_paper_initial_configuration_is_in_Q(paper):
    model, q0 = paper["model"], paper["q0"]
    assert np.allclose(np.rad2deg(q0), [0, 60, 0, -60, 0, 30, 0])
    s = an.sigma_min_at(model, q0)
    assert s == pytest.approx(_direct_sigma_min(model, q0), rel=1e-12)
    assert s > SIGMA_0 and an.in_Q(model, q0, SIGMA_0)
    assert an.sigma_margin(model, q0, SIGMA_0) == pytest.approx(s - SIGMA_0)
    assert s == pytest.approx(0.3261, abs=1e-4)  # as docs/measurements/singularity/summary.json records


def test_joint_limit_distance(paper):
    model = paper["model"]
    q = np.deg2rad([0, 60, 0, -60, 0, 30, 0])
    d = an.joint_limit_distance(model, q)
    assert np.allclose(np.rad2deg(d), [170, 60, 170, 60, 170, 90, 170])
    dist, j = an.joint_limit_margin(model, q)
    assert j == 1 and np.rad2deg(dist) == pytest.approx(60.0)
    q[4] = np.deg2rad(175.0)  # beyond roll joint 5's 170 deg
    assert np.rad2deg(an.joint_limit_distance(model, q)[4]) == pytest.approx(-5.0)


def test_margins_along_configurations(paper, draw):
    model = paper["model"]
    qs = np.array([draw.state(model)[2] for _ in range(4)])
    m = an.margins_along(model, qs, SIGMA_0)
    for k, q in enumerate(qs):
        assert m.sigma_min[k] == pytest.approx(_direct_sigma_min(model, q), rel=1e-12)
        assert np.allclose(m.joint_limit_distance[k], an.joint_limit_distance(model, q))
    assert np.allclose(m.margin, m.sigma_min - SIGMA_0)
    assert m.first_outside_Q() is None  # random states are drawn with sigma_min > 0.05


# ---------------------------------------------------------------------------------------------------------------
# The steady drift.


def test_steady_drift_is_T_pinv_and_equals_45ab(robot, draw, rng):
    """v = T^# [0; h] holds the EE still (J v = 0), carries the momentum (L v = h) and has no null-space motion
    (N v = 0); it equals (45a)-(45b) as printed, to round-off. For both packaged robots (r = 1 and r = 0)."""
    model = robot.model
    for _ in range(5):
        R, p, q, _ = draw.state(model)
        h = np.concatenate([rng.normal(scale=20.0, size=3), rng.normal(scale=30.0, size=3)])
        d = an.steady_drift(model, q, R, p, h)
        f = an.steady_drift_formula(model, q, R, p, h)
        scale = np.abs(d.v).max()
        assert np.abs(d.v - f.v).max() <= 1e-9 * scale
        kin = model.kinematics(R, p, q, d.v)
        J, H, L = dy.ee_jacobian(kin), dy.mass_matrix(kin), dy.momentum_matrix_direct(kin)
        assert np.abs(J @ d.v).max() <= 1e-9 * scale
        assert np.abs(L @ d.v - h).max() <= 1e-9 * np.abs(h).max()
        if model.r:
            N = dy.nullspace_matrix(dy.nullspace_basis(dy.transformation(J, L), model.redundant), H)
            assert np.abs(N @ d.v).max() <= 1e-9 * scale
        # Appendix A's explicit T^# (50), as in dynamics, gives the same v.
        Z = dy.nullspace_basis(dy.transformation(J, L), model.redundant)
        Tinv = dy.T_N_inverse_explicit(J, H, kin.R_RE, kin.p_RE, Z)
        assert np.abs(Tinv[:, 6:12] @ h - d.v).max() <= 1e-9 * scale


def test_the_drift_has_no_null_space_motion_whichever_joints_are_redundant(robot7, draw, rng):
    """v = T^# [0; h] has v_n = N v = 0 (N of (23)) for every choice of the redundant joint (footnote 3's T_r, which
    sets the null-space basis Z): the steady drift (45a)-(45b) is the same motion whatever `redundant_joints` says,
    so the region-Q predictions do not depend on it (the simulation does: the controller damps v_n)."""
    model = robot7.model
    for _ in range(3):
        R, p, q, _ = draw.state(model)
        h = np.concatenate([rng.normal(scale=20.0, size=3), rng.normal(scale=30.0, size=3)])
        d = an.steady_drift(model, q, R, p, h)
        kin = model.kinematics(R, p, q, d.v)
        J, H, L = dy.ee_jacobian(kin), dy.mass_matrix(kin), dy.momentum_matrix_direct(kin)
        for redundant in ((0,), (2,), (4,), (6,)):
            N = dy.nullspace_matrix(dy.nullspace_basis(dy.transformation(J, L), redundant), H)
            assert np.abs(N @ d.v).max() <= 1e-9 * np.abs(d.v).max(), redundant


def test_scenario_robot_model_is_the_simulations():
    """`scenario_robot_model` honours `redundant_joints` (1-based in the scenario) and gives the model the
    simulation's diagram is built with (the same inertias, bit for bit, and the same null-space basis)."""
    default = load_scenario("paper_sec7")
    s = with_changes(default, redundant_joints=[5])
    m = scenario_robot_model(s)
    assert m.redundant == (4,) and scenario_robot_model(default).redundant == (2,)
    assert scenario_robot_model(s) is m  # built once per process
    sim = build_diagram(s).plant_model
    assert sim.redundant == m.redundant
    q = np.deg2rad(s.q0_deg)
    kin, kin_sim = (x.kinematics(np.eye(3), np.zeros(3), q, np.zeros(13)) for x in (m, sim))
    assert np.array_equal(dy.mass_matrix(kin), dy.mass_matrix(kin_sim))
    T = dy.transformation(dy.ee_jacobian(kin), dy.momentum_matrix_direct(kin))
    assert np.array_equal(dy.nullspace_basis(T, m.redundant), dy.nullspace_basis(T, sim.redundant))
    with pytest.raises(ValueError, match="'plant' or 'controller'"):
        scenario_robot_model(s, "estimator")


def test_zero_momentum_does_not_drift(paper):
    model = paper["model"]
    d = an.steady_drift(model, paper["q0"], paper["R_TB"], paper["p_TB"], np.zeros(6))
    assert not np.any(d.v)  # T^# 0 = 0 exactly
    pr = an.predict_drift(model, paper["q0"], paper["R_TB"], paper["p_TB"], np.zeros(6), SIGMA_0)
    assert pr.stop_reason == "no drift"
    assert pr.t_leave_Q is None and pr.t_joint_limit is None and pr.q_leave_Q is None
    assert np.array_equal(pr.q[-1], paper["q0"]) and pr.t[-1] == pr.horizon_s


def test_predicted_drift_holds_the_ee_and_moves_the_com_with_p(paper):
    """Along the predicted drift (a short stretch), the EE pose computed from the integrated base pose (45a) and
    q (45b) stays at its start (integration error only), and the system's CoM moves with p / m (the linear
    momentum), a check of the base-pose integration that does not use the EE."""
    model, h = paper["model"], paper["h"]
    pr = an.predict_drift(model, paper["q0"], paper["R_TB"], paper["p_TB"], h, SIGMA_0, horizon_s=4.0)
    assert pr.stop_reason == "horizon" and pr.t[-1] == pytest.approx(4.0)
    assert pr.ee_drift_m < 1e-6 and pr.ee_drift_rad < 1e-6
    c0 = an.system_com(model, pr.q[0], pr.R_TB[0], pr.p_TB[0])
    for k in range(0, len(pr.t), max(1, len(pr.t) // 6)):
        c = an.system_com(model, pr.q[k], pr.R_TB[k], pr.p_TB[k])
        assert np.abs(c - c0 - h[:3] / model.total_mass * pr.t[k]).max() < 1e-6
    assert np.max(np.abs(pr.q[-1] - pr.q[0])) > 0.05  # it did move


def test_preflight_prediction_of_the_paper(paper, preflight):
    """From q(0), EE held at its initial pose: the arm leaves Q after 19.18 s; joint 5 passes its 170 deg limit
    first (16.65 s). The event configurations are where the events say."""
    model = paper["model"]
    pr = preflight
    assert pr.stop_reason == "left Q"
    assert pr.t_leave_Q == pytest.approx(19.178, abs=2e-3)
    assert an.sigma_min_at(model, pr.q_leave_Q) == pytest.approx(SIGMA_0, abs=1e-6)
    assert pr.joint_at_limit == 4 and pr.t_joint_limit == pytest.approx(16.646, abs=2e-3)
    assert np.rad2deg(pr.q_joint_limit[4]) == pytest.approx(170.0, abs=1e-4)
    assert np.all(pr.sigma_min[:-1] > SIGMA_0)
    assert pr.summary()["joint_at_limit"] == 5 and pr.summary()["joint_at_limit_name"] == "joint5"


@pytest.mark.slow
def test_prediction_scales_inversely_with_momentum_and_converges(paper, preflight):
    """(45b) is linear in h, so twice the momentum follows the same path in half the time: the time to leave Q
    halves (the paper's "sooner for larger momentum", exactly). Another method (DOP853, order 8) at tolerances 1e4
    tighter changes the event times by < 1e-6 s (measured 2e-7 s)."""
    model = paper["model"]
    args = (model, paper["q0"], paper["R_TB"], paper["p_TB"])
    double = an.predict_drift(*args, 2.0 * paper["h"], SIGMA_0)
    assert double.t_leave_Q == pytest.approx(preflight.t_leave_Q / 2, rel=1e-6)
    assert np.allclose(double.q_leave_Q, preflight.q_leave_Q, atol=1e-6)
    tight = an.predict_drift(*args, paper["h"], SIGMA_0, method="DOP853", rtol=1e-12, atol=1e-14)
    assert tight.t_leave_Q == pytest.approx(preflight.t_leave_Q, abs=1e-6)
    assert tight.t_joint_limit == pytest.approx(preflight.t_joint_limit, abs=1e-6)


def _rk4_crossings(f, gs, q0: np.ndarray, dt: float) -> list[tuple[float, np.ndarray]]:
    """(t, q) at the first zero of each g(q(t)) of `gs` (all > 0 at q0) along qdot = f(q), by classical RK4 with
    fixed steps dt, the step of a crossing cut by bisection on its own length (an RK4 step of length tau
    approximates q(t + tau) to O(tau^5))."""
    def step(q, tau):
        k1 = f(q)
        k2 = f(q + tau / 2 * k1)
        k3 = f(q + tau / 2 * k2)
        return q + tau / 6 * (k1 + 2 * k2 + 2 * k3 + f(q + tau * k3))
    found: dict[int, tuple[float, np.ndarray]] = {}
    t, q = 0.0, q0
    while len(found) < len(gs):
        q_new = step(q, dt)
        for k, g in enumerate(gs):
            if k not in found and g(q_new) <= 0:
                lo, hi = 0.0, dt
                for _ in range(30):
                    lo, hi = ((lo + hi) / 2, hi) if g(step(q, (lo + hi) / 2)) > 0 else (lo, (lo + hi) / 2)
                found[k] = (t + hi, step(q, hi))
        t, q = t + dt, q_new
    return [found[k] for k in range(len(gs))]


@pytest.mark.slow
def test_event_times_match_a_fixed_step_integration(paper):
    """solve_ivp's event times against an independent integration of (45b) (q's rates depend on q alone): RK4 with
    200 fixed steps of 10 ms and bisection on the last one, for the paper's path at 10x its momentum (the same path
    in a tenth of the time, so that 200 steps cover it). Leaving Q (sigma_min = sigma_0) and joint 5 reaching its
    170 deg limit: measured 3e-7 s apart (RK4's own error: 4e-8 s with 5 ms steps), on times of ~2 s; bound 2e-6 s.
    The configurations there: 5e-5 rad apart (the roll joints 3 and 5 turn at 27 rad/s where the arm leaves Q, so
    that is 2e-6 s of their motion); bound 2e-4 rad."""
    model, h = paper["model"], 10.0 * paper["h"]
    pr = an.predict_drift(model, paper["q0"], paper["R_TB"], paper["p_TB"], h, SIGMA_0)
    R_TE, p_TE = an.ee_pose(model, paper["q0"], paper["R_TB"], paper["p_TB"])

    def f(q):  # (45b) with the EE held at (R_TE, p_TE): the base pose follows from q
        R_BE, p_BE = model.ee_pose_in_base(q)
        R_TB = R_TE @ R_BE.T
        return an.steady_drift(model, q, R_TB, p_TE - R_TB @ p_BE, h).qdot
    (t_Q, q_Q), (t_J, q_J) = _rk4_crossings(f, [lambda q: an.sigma_min_at(model, q) - SIGMA_0,
                                                 lambda q: model.q_upper[4] - q[4]], paper["q0"], 0.01)
    assert pr.stop_reason == "left Q" and pr.joint_at_limit == 4
    assert abs(pr.t_leave_Q - t_Q) < 2e-6 and abs(pr.t_joint_limit - t_J) < 2e-6
    assert np.abs(pr.q_leave_Q - q_Q).max() < 2e-4 and np.abs(pr.q_joint_limit - q_J).max() < 2e-4


def test_momentum_split_about_the_com(paper):
    model = paper["model"]
    parts = an.split_momentum(model, paper["q0"], paper["R_TB"], paper["p_TB"], paper["h"])
    assert np.allclose(parts["linear"] + parts["angular"], paper["h"], atol=1e-12)
    assert np.array_equal(parts["angular"][:3], np.zeros(3))
    c = an.system_com(model, paper["q0"], paper["R_TB"], paper["p_TB"])
    # "linear" has no angular momentum about the CoM: L_c = L_To - c x p = 0
    assert np.allclose(parts["linear"][3:] - np.cross(c, parts["linear"][:3]), 0.0, atol=1e-12)


@pytest.mark.slow
def test_momentum_sweep_shows_the_papers_claims(paper):
    """A small sweep (the full one is in docs/region-q.md): no momentum never drifts; linear momentum leaves Q,
    sooner for larger momentum; angular momentum alone runs a joint into its limit before it (here) leaves Q."""
    model = paper["model"]
    s = paper["scenario"]
    q0, R, p, momenta = ds.start_in_target(s, model, [0.0, 1.0, 2.0])
    assert np.allclose(momenta[1][1], paper["h"]) and np.allclose(momenta[2][1], 2 * paper["h"])
    rows = an.momentum_sweep(model, q0, R, p, momenta, SIGMA_0, kinds=("linear", "angular"))
    got = {(r["scale"], r["kind"]): r for r in rows}
    for kind in ("linear", "angular"):
        assert got[0.0, kind]["t_leave_Q_predicted"] is None and got[0.0, kind]["stop_reason"] == "no drift"
    t1, t2 = got[1.0, "linear"]["t_leave_Q_predicted"], got[2.0, "linear"]["t_leave_Q_predicted"]
    assert t1 is not None and t2 == pytest.approx(t1 / 2, rel=1e-6)
    ang = got[1.0, "angular"]
    assert ang["t_joint_limit_predicted"] is not None
    assert ang["t_leave_Q_predicted"] is None or ang["t_joint_limit_predicted"] < ang["t_leave_Q_predicted"]


# ---------------------------------------------------------------------------------------------------------------
# Maps.


def test_slice_values_equal_direct_evaluation(paper, rng):
    model, q_ref = paper["model"], paper["q0"]
    joints = (1, 3)
    vi, vj = an.joint_grid(model, joints[0], 7), an.joint_grid(model, joints[1], 5)
    S = an.sigma_min_slice(model, q_ref, joints, vi, vj)
    assert S.shape == (7, 5)
    R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    R *= np.sign(np.linalg.det(R))
    for a, b in ((0, 0), (6, 4), (3, 2), (2, 1)):
        q = q_ref.copy()
        q[joints[0]], q[joints[1]] = vi[a], vj[b]
        # direct: any base pose (H and J do not depend on it), through the dynamics module
        assert S[a, b] == pytest.approx(_direct_sigma_min(model, q, R, rng.normal(size=3)), rel=1e-9, abs=1e-12)
    assert vi[0] == model.q_lower[1] and vi[-1] == model.q_upper[1]


def test_default_slice_joints_show_the_singularity(paper, preflight):
    """sigma_min is most sensitive to the elbow (joint 4) where the drift leaves Q: the arm is stretching."""
    assert an.slice_joints(paper["model"], preflight) == (1, 3)
    assert an.most_moving_joints(preflight.q) == (2, 4)


# ---------------------------------------------------------------------------------------------------------------
# Bad input.


def test_bad_input_is_refused(paper):
    model, q0, R, p, h = paper["model"], paper["q0"], paper["R_TB"], paper["p_TB"], paper["h"]
    with pytest.raises(ValueError, match="the model has 7 joints"):
        an.sigma_min_at(model, q0[:6])
    with pytest.raises(ValueError, match="the model has 7 joints"):
        an.steady_drift(model, np.zeros(8), R, p, h)
    with pytest.raises(ValueError, match="the model has 7 joints"):
        an.predict_drift(model, q0[:6], R, p, h, SIGMA_0)
    for bad in (0.0, -0.1, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="sigma_0 .* must be a positive number"):
            an.predict_drift(model, q0, R, p, h, bad)
        with pytest.raises(ValueError, match="sigma_0"):
            an.in_Q(model, q0, bad)
    with pytest.raises(ValueError, match="no points"):
        an.momentum_sweep(model, q0, R, p, [], SIGMA_0)
    with pytest.raises(ValueError, match="no points"):
        ds.start_in_target(paper["scenario"], model, [])
    with pytest.raises(ValueError, match="unknown"):
        an.momentum_sweep(model, q0, R, p, [(1.0, h)], SIGMA_0, kinds=("rotational",))
    with pytest.raises(ValueError, match="no points"):
        an.sigma_min_slice(model, q0, (1, 3), [], [0.0])
    with pytest.raises(ValueError, match="must differ"):
        an.sigma_min_slice(model, q0, (2, 2), [0.0], [0.0])
    with pytest.raises(ValueError, match="0..6"):
        an.sigma_min_slice(model, q0, (1, 7), [0.0], [0.0])
    with pytest.raises(ValueError, match="6 finite components"):
        an.steady_drift(model, q0, R, p, h[:3])
    with pytest.raises(ValueError, match="horizon"):
        an.predict_drift(model, q0, R, p, h, SIGMA_0, horizon_s=0.0)


def test_prediction_outside_Q_says_so(paper):
    """A start outside Q is refused with the reason, not integrated: here sigma_0 above sigma_min(q0) = 0.326,
    and the stretched (singular) arm."""
    model, R, p, h = paper["model"], paper["R_TB"], paper["p_TB"], paper["h"]
    with pytest.raises(ValueError, match=r"starts outside Q: sigma_min\(Jhat_m\(q0\)\) = 0.3261 <= sigma_0 = 0.5"):
        an.predict_drift(model, paper["q0"], R, p, h, 0.5)
    with pytest.raises(ValueError, match="starts outside Q"):
        an.predict_drift(model, np.zeros(7), R, p, h, SIGMA_0)


# ---------------------------------------------------------------------------------------------------------------
# The command line without a simulation (fast).


@pytest.mark.slow
def test_cli_without_simulation(tmp_path, capsys):
    out = tmp_path / "sing"
    rc = cli_main(["singularity", "--scenario", "paper_sec7", "--out", str(out), "--no-simulation",
                   "--grid", "6", "--scales", "0", "1"])
    assert rc == 0
    s = json.loads((out / "summary.json").read_text())
    for key in ("sigma_min_initial", "sigma_0", "t_leave_Q_predicted", "t_leave_Q_simulated",
                "t_joint_limit_predicted", "sweep"):
        assert key in s
    assert s["sigma_0"] == SIGMA_0 and s["sigma_min_initial"] == pytest.approx(0.3261, abs=1e-4)
    assert s["t_leave_Q_simulated"] is None
    assert s["t_leave_Q_predicted"] == pytest.approx(19.178, abs=2e-3)  # the pre-flight prediction
    assert len(s["sweep"]) == 6 and set(s["sweep"][0]) >= {"scale", "kind", "t_leave_Q_predicted"}
    assert [r["t_leave_Q_predicted"] for r in s["sweep"] if r["scale"] == 0.0] == [None, None, None]
    for f in ("sigma_min_slice.png", "leave_Q_sweep.png", "sigma_min_time.png", "sigma_min_slice.json",
              "leave_Q_sweep.json", "drift_prediction.json"):
        assert (out / f).stat().st_size > 0
    sl = json.loads((out / "sigma_min_slice.json").read_text())
    assert sl["joints"] == [2, 4] and np.array(sl["sigma_min"]).shape == (6, 6)
    # refused: an existing folder without --overwrite, equal joints
    assert cli_main(["singularity", "--scenario", "paper_sec7", "--out", str(out), "--no-simulation"]) == 2
    assert cli_main(["singularity", "--scenario", "paper_sec7", "--out", str(tmp_path / "x"), "--no-simulation",
                     "--joints", "3", "3"]) == 2
    assert "two different joints" in capsys.readouterr().err


def test_cli_dumping_option_writes_its_files(tmp_path, capsys):
    """--dumping F1,F2: dumping.json has one row per level, in order, and the figure is written. The horizon (1 s)
    ends before the drift leaves Q (19 s pre-flight), so every start keeps the arm in Q and each row says so rather
    than inventing a latest start. Malformed levels are refused naming the option."""
    out = tmp_path / "sing"
    rc = cli_main(["singularity", "--scenario", "paper_sec7", "--out", str(out), "--no-simulation", "--grid", "3",
                   "--scales", "0", "--horizon", "1", "--dumping", "5,20"])
    assert rc == 0
    d = json.loads((out / "dumping.json").read_text())
    assert [r["f_max_N"] for r in d["levels"]] == [5.0, 20.0]
    assert d["t_start_s"] == 0.0 and d["t_leave_Q_without_s"] is None
    assert all(r["latest_start_s"] is None and "any start" in r["note"] for r in d["levels"])
    assert (out / "dumping.png").stat().st_size > 0
    assert json.loads((out / "summary.json").read_text())["files"]["dumping_json"] == "dumping.json"
    for bad in ("0,5", "5,x", ""):
        assert cli_main(["singularity", "--scenario", "paper_sec7", "--out", str(tmp_path / "bad"),
                         "--no-simulation", "--dumping", bad]) == 2
        assert "--dumping" in capsys.readouterr().err


@pytest.mark.slow
def test_cli_uses_the_scenarios_redundant_joints(tmp_path, monkeypatch, preflight):
    """`ffdrake singularity` predicts with the scenario's model, redundant_joints included (it used to build the
    model with the default joint 3); its numbers are those of the default scenario, as the drift does not depend on
    the choice (the test above)."""
    path = tmp_path / "redundant5.yaml"
    path.write_text(yaml_dump_typed(with_changes(load_scenario("paper_sec7"), redundant_joints=[5])))
    seen = []
    predict = an.predict_drift

    def recording(model, *args, **kwargs):
        seen.append(model.redundant)
        return predict(model, *args, **kwargs)
    monkeypatch.setattr(an, "predict_drift", recording)
    rc = cli_main(["singularity", "--scenario", str(path), "--out", str(tmp_path / "sing"), "--no-simulation",
                   "--grid", "3", "--scales", "0"])
    assert rc == 0 and seen and set(seen) == {(4,)}
    s = json.loads((tmp_path / "sing" / "summary.json").read_text())
    assert s["t_leave_Q_predicted"] == pytest.approx(preflight.t_leave_Q, rel=1e-12)


# ---------------------------------------------------------------------------------------------------------------
# Against the simulation of the paper's scenario, paper["scenario"] (simulated once for the session, by
# conftest's paper_sec7_run).


@pytest.fixture(scope="module")
def paper_run(paper_sec7_run):
    return paper_sec7_run


@pytest.mark.slow
def test_simulated_run_leaves_Q_and_trace_margins(paper, paper_run):
    tr = paper_run
    assert tr.stop_reason.startswith("left Q")
    t, m = an.trace_margins(tr, paper["model"], SIGMA_0, every=50)
    assert np.allclose(m.sigma_min, np.asarray(tr["sigma_min"])[::50, 0], rtol=1e-9)  # the truth monitor's
    assert m.first_outside_Q() is None or t[m.first_outside_Q()] >= tr.t_stop - 0.011


@pytest.mark.slow
def test_simulated_joint_rates_match_45b_after_convergence(paper, paper_run):
    """From the convergence (EE error below 0.05 mm from then on, t = 5.65 s) to the stop, the simulated joint
    rates equal (45b) with the run's true h and simulated base pose. Measured: 2.5e-3 relative at the convergence
    instant (the EE still moves there at ~2e-4 m/s while it settles), 8e-6 in the median, 8e-4 just before the
    stop (near the singularity the controller loses authority and the EE error grows to 6 um). Bound: 1 %."""
    model = paper["model"]
    k = ds.converged_index(paper_run)
    assert k is not None and 4.0 < paper_run.t[k] < 8.0
    agree = an.joint_rate_agreement(paper_run, model, k, stride=10)
    assert agree["max_rel_error"] < 1e-2
    assert agree["median_rel_error"] < 1e-4


@pytest.mark.slow
def test_predicted_time_of_leaving_Q_matches_the_simulation(paper, paper_run):
    """The drift predicted from the converged state (t_c = 5.65 s) with the run's h_true leaves Q at 18.118 s;
    the simulation stops at 18.117 s (its stop check runs every 1 ms). Measured difference 1 ms = 8e-5 of the
    drift's 12.5 s. Bound: 0.5 % of the drift's duration (~60 ms), well inside "a few percent" and loose enough
    for a change of the simulator's integrator or stop-check period. The first joint limit: to one logging
    period (10 ms; the logged sample comes at or after the crossing)."""
    s = ds.leave_Q_summary(paper_run, paper["model"], SIGMA_0)
    assert {"t_leave_Q_predicted", "t_leave_Q_simulated"} <= set(s)
    assert s["t_leave_Q_simulated"] == pytest.approx(paper_run.t_stop)
    drift = s["t_leave_Q_simulated"] - s["t_converged"]
    assert abs(s["t_leave_Q_predicted"] - s["t_leave_Q_simulated"]) < 5e-3 * drift
    assert abs(s["rel_error_of_drift"]) < 5e-3
    assert s["joint_rate_rel_error_max"] < 1e-2
    # joint 5 passes its 170 deg limit at 16.003 s (predicted) and at the 16.01 s sample (logged every 10 ms)
    assert s["joint_at_limit"] == s["joint_at_limit_simulated"] == 5
    assert 0.0 <= s["t_joint_limit_simulated"] - s["t_joint_limit_predicted"] <= 0.02


@pytest.mark.slow
def test_cli_with_a_simulated_run(tmp_path, paper_run):
    run_file = paper_run.save(tmp_path / "run.npz")
    out = tmp_path / "sing"
    rc = cli_main(["singularity", "--scenario", "paper_sec7", "--out", str(out), "--traces", str(run_file),
                   "--grid", "5", "--scales", "1"])
    assert rc == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["t_leave_Q_simulated"] == pytest.approx(paper_run.t_stop)
    assert abs(s["t_leave_Q_predicted"] - s["t_leave_Q_simulated"]) < 0.06
    assert s["t_joint_limit_predicted"] is not None and s["joint_at_limit"] == 5
    assert s["check"]["joint_rate_agreement"]["max_rel_error"] < 1e-2
