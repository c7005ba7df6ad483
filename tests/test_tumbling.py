"""The tumbling target: its model and torque-free motion against Drake, the relative measurement and the
feedforward against Drake and finite differences, and the moving-reference laws (identical to the paper's for a
still target; the closed loop (31) with the relative twist, checked against Drake's forward dynamics)."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from ffdrake import controllers as ctl
from ffdrake import dynamics as dy
from ffdrake import tracking as trk
from ffdrake.conventions import pose_error, representation_jacobian, rotation_from_quaternion
from ffdrake.models import (MODELS_DIR, TargetSpec, packaged_models, packaged_targets, target_path,
                            target_sdf)
from ffdrake.plant import PaperState, add_free_floating_plant, paper_state_to_vector, robot_model
from ffdrake.target import euler_acceleration, grasp_momentum_W, grasp_motion, propagate, start_state, target_body

PAPER_GAINS = ctl.Gains.diagonal(165.0, 20.0, 175.0, 20.0, 40.0, 1)
NON_PRINCIPAL_AXIS = (1.0, 0.6, 0.3)  # in the target's body frame


# ---------------------------------------------------------------------------------------------------------------
# Helpers: the robot and the target in one plant, at a generic state.


def combined_plant(model: str = "free_floating_7dof"):
    builder = DiagramBuilder()
    ffp = add_free_floating_plant(builder, model, target="target_satellite")
    diagram = builder.Build()
    return ffp, diagram


def generic_robot_state(model: dy.RobotModel, seed: int) -> PaperState:
    rng = np.random.default_rng(seed)
    q = np.deg2rad([0.0, 60.0, 0.0, -60.0, 0.0, 30.0, 0.0][:model.n]) + 0.2 * rng.standard_normal(model.n)
    R = RollPitchYaw(0.3 * rng.standard_normal(3)).ToRotationMatrix().matrix()
    nu_b = np.concatenate([0.05 * rng.standard_normal(3), 0.05 * rng.standard_normal(3)])
    return PaperState(R_WB=R, p_WB=0.2 * rng.standard_normal(3), nu_b=nu_b, q=q, qdot=0.1 * rng.standard_normal(model.n))


def setup_state(model_name: str = "free_floating_7dof", seed: int = 0, rate_deg_s: float = 4.0):
    """The combined plant at a generic state: the robot moving, G 5 cm and a few degrees off the EE, tumbling."""
    ffp, diagram = combined_plant(model_name)
    plant = ffp.plant
    ctx = diagram.CreateDefaultContext()
    pctx = plant.GetMyMutableContextFromRoot(ctx)
    model = robot_model(ffp)
    s = generic_robot_state(model, seed)
    plant.SetPositionsAndVelocities(pctx, ffp.instance, paper_state_to_vector(s))
    body = target_body(target_path())
    X_WE = plant.GetFrameByName(ffp.ee_frame, ffp.instance).CalcPoseInWorld(pctx)
    X_EG = RigidTransform(RollPitchYaw([0.04, -0.05, 0.03]), [0.03, -0.02, 0.04])
    X_WG = X_WE @ X_EG
    x_t = start_state(body, X_WG.rotation().matrix(), X_WG.translation(), rate_deg_s, NON_PRINCIPAL_AXIS,
                       v_cm_W=(0.01, -0.02, 0.005))
    plant.SetPositionsAndVelocities(pctx, ffp.target, x_t)
    plant.get_actuation_input_port().FixValue(pctx, np.zeros(model.n))
    return ffp, diagram, ctx, pctx, model, body, s


def relative_measurements(ffp, pctx):
    """(Measurements of E relative to G, from Drake's frames; G's pose in W; Drake's E and G frames)."""
    plant = ffp.plant
    E = plant.GetFrameByName(ffp.ee_frame, ffp.instance)
    G = plant.GetFrameByName("grasp", ffp.target)
    X_GE = E.CalcPose(pctx, G)
    V_GE_E = E.CalcSpatialVelocity(pctx, G, E)  # E's velocity measured in G, expressed in E (angular first)
    x = plant.GetPositionsAndVelocities(pctx, ffp.instance)
    n = plant.num_positions(ffp.instance) - 7
    m = ctl.Measurements(q=x[7:7 + n], qdot=x[13 + n:], R_TE=X_GE.rotation().matrix(), p_TE=X_GE.translation(),
                         nu_e=np.concatenate([V_GE_E.translational(), V_GE_E.rotational()]))
    return m, E, G


def body_components_rate(R_WF, V_WF, A_WF) -> np.ndarray:
    """d/dt of F's body twist components [R^T v; R^T w] from Drake's spatial velocity and acceleration in W."""
    w_F = R_WF.T @ V_WF.rotational()
    v_F = R_WF.T @ V_WF.translational()
    return np.concatenate([R_WF.T @ A_WF.translational() - np.cross(w_F, v_F), R_WF.T @ A_WF.rotational()])


# ---------------------------------------------------------------------------------------------------------------
# The target model.


def test_committed_target_sdf_equals_generator_output_and_is_not_a_robot():
    path = MODELS_DIR / "target_satellite.sdf"
    assert path.read_text() == target_sdf(TargetSpec()), "regenerate it with ffdrake.models.write_models()"
    assert target_path("target_satellite").read_text() == path.read_text()
    assert "target_satellite" in packaged_targets() and "target_satellite" not in packaged_models()


def test_target_body_is_the_spec_parsed_by_drake():
    spec = TargetSpec()
    body = target_body(target_path())
    assert body.mass == spec.mass
    np.testing.assert_allclose(body.I_B, np.diag(spec.principal_moments()), rtol=1e-12)
    assert len(set(spec.principal_moments())) == 3  # unequal principal moments: a non-principal tumble nutates
    np.testing.assert_allclose(body.p_BG, [0.0, 0.0, -spec.grasp_offset()], atol=1e-15)
    np.testing.assert_allclose(body.R_BG, np.eye(3), atol=1e-15)


def test_grasp_twist_and_acceleration_match_drake():
    """V_G and A_G of `grasp_motion` against Drake's frame G (spatial velocity, and the spatial acceleration of
    Drake's forward dynamics with no force on the target), for a nutating tumble with a drifting CoM."""
    ffp, diagram, ctx, pctx, model, body, _ = setup_state(rate_deg_s=4.0)
    plant = ffp.plant
    G = plant.GetFrameByName("grasp", ffp.target)
    R_WG, p_WG, V_G, A_G = grasp_motion(body, plant.GetPositionsAndVelocities(pctx, ffp.target))
    X = G.CalcPoseInWorld(pctx)
    np.testing.assert_allclose(R_WG, X.rotation().matrix(), atol=1e-14)
    np.testing.assert_allclose(p_WG, X.translation(), atol=1e-14)
    V = G.CalcSpatialVelocityInWorld(pctx)
    np.testing.assert_allclose(V_G, np.concatenate([R_WG.T @ V.translational(), R_WG.T @ V.rotational()]),
                               atol=1e-15)
    A_drake = body_components_rate(R_WG, V, G.CalcSpatialAccelerationInWorld(pctx))
    # the gyroscopic acceleration is ~ |w|^2 |I| / I_min ~ 5e-3 rad/s^2 at 4 deg/s; agreement to rounding
    np.testing.assert_allclose(A_G, A_drake, rtol=0, atol=1e-14)
    assert np.linalg.norm(A_G[3:]) > 1e-5  # the non-principal tumble has a nonzero Euler acceleration


def test_propagated_tumble_matches_drake_and_nutates():
    """`propagate` (scipy, Euler's equations) against Drake simulating the free target for 30 s; the nutation of a
    non-principal tumble, none about a principal axis; angular momentum and energy conserved."""
    builder = DiagramBuilder()
    ffp = add_free_floating_plant(builder, "free_floating_7dof", target="target_satellite")
    diagram = builder.Build()
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    pctx = ffp.plant.GetMyMutableContextFromRoot(ctx)
    ffp.plant.get_actuation_input_port().FixValue(pctx, np.zeros(7))
    body = target_body(target_path())
    x0 = start_state(body, RotationMatrix(RollPitchYaw([0.2, -0.4, 0.5])).matrix(), np.array([1.0, 2.0, 0.5]),
                      4.0, NON_PRINCIPAL_AXIS, v_cm_W=(0.01, 0.0, -0.02))
    ffp.plant.SetPositionsAndVelocities(pctx, ffp.target, x0)
    sim.get_mutable_integrator().set_target_accuracy(1e-12)
    sim.AdvanceTo(30.0)
    x_drake = ffp.plant.GetPositionsAndVelocities(pctx, ffp.target)
    xs = propagate(body, x0, np.linspace(0.0, 30.0, 61))
    R_d = rotation_from_quaternion(x_drake[0:4])
    R_p = rotation_from_quaternion(xs[-1, 0:4])
    assert np.linalg.norm(R_d.T @ R_p - np.eye(3)) < 1e-8
    np.testing.assert_allclose(xs[-1, 4:], x_drake[4:], atol=1e-8)
    # nutation: the body-frame angular velocity turns (a principal-axis tumble keeps it fixed)
    w_B = np.array([rotation_from_quaternion(x[0:4]).T @ x[7:10] for x in xs])
    turn = np.degrees(np.arccos(np.clip(w_B @ w_B[0] / np.linalg.norm(w_B, axis=1) / np.linalg.norm(w_B[0]), -1, 1)))
    assert turn.max() > 1.0
    np.testing.assert_allclose(euler_acceleration(body.I_B, np.array([0.0, 0.0, 0.07])), 0.0, atol=1e-18)
    I_W = [rotation_from_quaternion(x[0:4]) @ body.I_B @ rotation_from_quaternion(x[0:4]).T for x in xs]
    L = np.array([I @ x[7:10] for I, x in zip(I_W, xs)])
    energy = np.array([x[7:10] @ I @ x[7:10] for I, x in zip(I_W, xs)])
    assert np.abs(L - L[0]).max() < 1e-9 * np.linalg.norm(L[0])
    assert np.abs(energy - energy[0]).max() < 1e-9 * energy[0]


# ---------------------------------------------------------------------------------------------------------------
# The relative measurement and the feedforward.


def test_relative_twist_is_inertial_twist_minus_reference_twist():
    """Drake's velocity of E measured in G (in E) = E's inertial body twist - Ad_{X_EG} V_G."""
    ffp, diagram, ctx, pctx, model, body, s = setup_state(seed=1)
    m, E, G = relative_measurements(ffp, pctx)
    _, _, V_G, _ = grasp_motion(body, ffp.plant.GetPositionsAndVelocities(pctx, ffp.target))
    V_WE = E.CalcSpatialVelocityInWorld(pctx)
    R_WE = E.CalcPoseInWorld(pctx).rotation().matrix()
    nu_e = np.concatenate([R_WE.T @ V_WE.translational(), R_WE.T @ V_WE.rotational()])
    nu_f = trk.reference_twist(m.R_TE, m.p_TE, V_G)
    np.testing.assert_allclose(m.nu_e, nu_e - nu_f, atol=1e-14)
    assert np.linalg.norm(nu_f) > 1e-2  # the target's motion matters at E


def _pose_at(t, R0, p0, w1, w2, v1, v2):
    R = R0 @ RotationMatrix(RollPitchYaw(t * w1 + t * t * w2)).matrix()
    return R, p0 + t * v1 + t * t * v2


def _body_twist(pose, t, dt=1e-5):
    """The body twist [R^T p'; vee(R^T R')] of a pose curve, by central differences."""
    (R0, p0), (Rm, pm), (Rp, pp) = pose(t), pose(t - dt), pose(t + dt)
    Rd = (Rp - Rm) / (2 * dt)
    W = R0.T @ Rd
    return np.concatenate([R0.T @ (pp - pm) / (2 * dt), [W[2, 1], W[0, 2], W[1, 0]]])


def test_reference_acceleration_is_the_derivative_of_the_reference_twist():
    """a_f = Ad_{X_EG} A_G - ad(nu_r) nu_f against central differences of nu_f(t) = Ad_{X_EG(t)} V_G(t) along
    closed-form curves of G and E (twists from the curves by differences too, independent of the formulas)."""
    rng = np.random.default_rng(3)
    cG = [RollPitchYaw(rng.standard_normal(3)).ToRotationMatrix().matrix(), rng.standard_normal(3)] + \
        [0.3 * rng.standard_normal(3) for _ in range(4)]
    cE = [RollPitchYaw(rng.standard_normal(3)).ToRotationMatrix().matrix(), rng.standard_normal(3)] + \
        [0.3 * rng.standard_normal(3) for _ in range(4)]
    pose_G = lambda t: _pose_at(t, *cG)  # noqa: E731
    pose_E = lambda t: _pose_at(t, *cE)  # noqa: E731

    def relative(t):
        (RG, pG), (RE, pE) = pose_G(t), pose_E(t)
        return RG.T @ RE, RG.T @ (pE - pG)

    def nu_f(t):
        R_GE, p_GE = relative(t)
        return trk.reference_twist(R_GE, p_GE, _body_twist(pose_G, t))

    dt = 1e-4
    A_G = (_body_twist(pose_G, dt) - _body_twist(pose_G, -dt)) / (2 * dt)
    R_GE, p_GE = relative(0.0)
    nu_r = _body_twist(relative, 0.0)
    a_f = trk.reference_acceleration(R_GE, p_GE, nu_r, nu_f(0.0), A_G)
    a_fd = (nu_f(dt) - nu_f(-dt)) / (2 * dt)
    # central differences: truncation ~ dt^2 |f'''| ~ 1e-8, rounding ~ eps / dt^2 ~ 1e-8 for the nested ones
    np.testing.assert_allclose(a_f, a_fd, atol=1e-6)
    assert np.linalg.norm(trk.twist_ad(nu_r) @ nu_f(0.0)) > 1e-2  # the bracket term is exercised


# ---------------------------------------------------------------------------------------------------------------
# The laws.


@pytest.mark.parametrize("model_name", ["free_floating_7dof", "free_floating_6dof"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_still_target_gives_the_papers_laws_exactly(model_name, seed):
    """With V_G = A_G = 0 the moving-reference laws are (26), (29), (30), (49) and the feedback linearization of
    ffdrake.controllers: bit for bit for the decoupling law, the estimator and FL; to 1e-12 for the PD law (whose
    Jhat_m the fixed law takes at the identity base pose)."""
    ffp, diagram = combined_plant(model_name)
    model = robot_model(ffp)
    s = generic_robot_state(model, seed)
    kin = model.kinematics(RotationMatrix(RollPitchYaw([0.1, 0.2, -0.3])).matrix(), np.array([0.1, -0.2, 0.3]),
                           s.q, s.v)
    m = ctl.Measurements(q=s.q, qdot=s.qdot, R_TE=kin.R_RE, p_TE=kin.p_RE, nu_e=dy.ee_jacobian(kin) @ s.v)
    g = trk.GraspMotion.still()
    gains = ctl.Gains.diagonal(165.0, 20.0, 175.0, 20.0, 40.0, model.r)
    h, v_n, nu_b = ctl.estimate(model, m)
    for a, b in zip(trk.estimate(model, m, g), (h, v_n, nu_b)):
        assert np.array_equal(a, b)
    ours, paper = trk.decoupling_tracking_torque(model, m, g, h, v_n, gains), ctl.decoupling_torque(model, m, h,
                                                                                                      v_n, gains)
    for field in ("tau", "f_e", "f_n"):
        assert np.array_equal(getattr(ours, field), getattr(paper, field)), field
    target = ctl.LinearTarget.at(model, m, gains)
    fl = trk.feedback_linearization_tracking_torque(model, m, g, h, v_n, gains, target)
    assert np.array_equal(fl.tau, ctl.feedback_linearization_torque(model, m, h, v_n, gains, target).tau)
    pd, pd_paper = trk.pd_tracking_torque(model, m, g, gains), ctl.pd_torque(model, m, gains)
    np.testing.assert_allclose(pd, pd_paper, rtol=0, atol=1e-12 * np.abs(pd_paper).max())


def _closed_loop_residuals(law: str, seed: int):
    """The tracking law on Drake's combined plant at a generic state: (31a) with nu_r, its terms' scale, and
    the estimator's h and v_n against the truth."""
    ffp, diagram, ctx, pctx, model, body, s = setup_state(seed=seed)
    plant = ffp.plant
    m, E, G = relative_measurements(ffp, pctx)
    _, _, V_G, A_G = grasp_motion(body, plant.GetPositionsAndVelocities(pctx, ffp.target))
    g = trk.GraspMotion(V_G=V_G, A_G=A_G)
    gains = ctl.Gains.diagonal(165.0, 20.0, 175.0, 20.0, 40.0, model.r)
    h, v_n, _ = trk.estimate(model, m, g)
    if law == "decoupling":
        tau = trk.decoupling_tracking_torque(model, m, g, h, v_n, gains).tau
    else:
        target = ctl.LinearTarget.at(model, m, gains)
        tau = trk.feedback_linearization_tracking_torque(model, m, g, h, v_n, gains, target).tau
    plant.get_actuation_input_port().FixValue(pctx, tau)
    # nu_r' from Drake's acceleration of E measured in G, expressed in E (independent of a_f): the components'
    # rate is [a - w_r x v_r; alpha] (the derivative in G, expressed in the rotating E)
    A_GE_E = E.CalcSpatialAcceleration(pctx, G, E)
    nu_r_dot = np.concatenate([A_GE_E.translational() - np.cross(m.nu_e[3:], m.nu_e[:3]), A_GE_E.rotational()])
    # the dynamics in the inertial frame that coincides with G now (X_GB from Drake)
    X_GB = plant.GetFrameByName("base", ffp.instance).CalcPose(pctx, G)
    t = dy.evaluate(model, X_GB.rotation().matrix(), X_GB.translation(), s.q, s.v)
    b = t.blocks()
    x = pose_error(m.R_TE, m.p_TE)
    terms = [b["M_e"] @ nu_r_dot, b["C_e"] @ m.nu_e, gains.D @ m.nu_e, representation_jacobian(m.R_TE).T @ gains.K @ x]
    h_true, v_n_true = t.L @ s.v, t.N @ s.v
    return m, nu_r_dot, terms, (h, h_true), (v_n, v_n_true), x, gains, b


@pytest.mark.parametrize("seed", [0, 1])
def test_decoupling_tracking_law_gives_the_papers_closed_loop_in_relative_coordinates(seed):
    """Drake's forward dynamics under the moving-reference decoupling law satisfy (31a) with the relative twist:
    M_e nu_r' + C_e nu_r + D nu_r + J_x~nu^T K x~ = 0, with nu_r' Drake's relative acceleration of E in G (no
    formula of ffdrake.tracking in the check). The estimator's h and v_n
    (from the relative measurements and V_G) are the true ones about G's current frame."""
    m, nu_r_dot, terms, (h, h_true), (v_n, v_n_true), *_ = _closed_loop_residuals("decoupling", seed)
    residual = sum(terms)
    scale = max(np.linalg.norm(term) for term in terms)
    assert scale > 1.0  # a real test: the terms are large (N, N m) and cancel
    assert np.linalg.norm(residual) < 1e-9 * scale
    np.testing.assert_allclose(h, h_true, rtol=0, atol=1e-10 * np.linalg.norm(h_true))
    np.testing.assert_allclose(v_n, v_n_true, rtol=0, atol=1e-12)


def test_feedback_linearization_tracking_imposes_the_linear_relative_error_dynamics():
    """Under the FL tracking law, Drake's EE acceleration gives nu_r' = J^-1 (x~''_d - J' nu_r) exactly."""
    m, nu_r_dot, terms, _, _, x, gains, b = _closed_loop_residuals("fl", 0)
    target = ctl.LinearTarget.at(robot_model(combined_plant()[0]), m, gains)
    Jx = representation_jacobian(m.R_TE)
    xdd_d = -np.linalg.solve(target.Lambda_x, target.D_x @ (Jx @ m.nu_e) + gains.K @ x)
    xdd = Jx @ nu_r_dot + ctl.representation_jacobian_dot(m.R_TE, m.nu_e[3:]) @ m.nu_e
    np.testing.assert_allclose(xdd, xdd_d, rtol=0, atol=1e-9 * np.abs(xdd_d).max())


# ---------------------------------------------------------------------------------------------------------------
# The synchronization window (ffdrake.synchronization).


def _paper_start():
    from ffdrake.scenario import initial_state, load_scenario, target_pose
    s = load_scenario("paper_sec7")
    ffp, _ = combined_plant()
    model = robot_model(ffp)
    x0 = initial_state(s, model)
    return s, model, x0, target_pose(s, model, x0)


def test_held_motion_holds_E_on_the_moving_G():
    """v = T^# [Ad_{X_EG} V_G; h_W]: J v is G's twist at E, L_W v = h_W, N v = 0; and the base pose the prediction
    derives from q and G's pose moves with the base twist of v (finite differences along the motion)."""
    from ffdrake.synchronization import held_motion, robot_momentum_W
    s, model, x0, X_WT = _paper_start()
    body = target_body(target_path())
    h_W = robot_momentum_W(model, x0.R_WB, x0.p_WB, x0.q, x0.v)
    xt = start_state(body, X_WT.rotation().matrix(), X_WT.translation(), 2.0, NON_PRINCIPAL_AXIS)
    R_GE, p_GE = RollPitchYaw([0.01, 0.02, -0.01]).ToRotationMatrix().matrix(), np.array([0.02, -0.01, 0.03])

    def at(dt):
        x = propagate(body, xt, np.array([0.0, abs(dt)]))[-1] if dt else xt
        if dt < 0:  # backwards: the torque-free motion reversed
            xr = xt.copy()
            xr[7:] = -xt[7:]
            x = propagate(body, xr, np.array([0.0, -dt]))[-1]
            x[7:] = -x[7:]
        R_WG, p_WG, V_G, _ = grasp_motion(body, x)
        return R_WG, p_WG, V_G

    R_WG, p_WG, V_G = at(0.0)
    m = held_motion(model, x0.q, R_WG, p_WG, V_G, R_GE, p_GE, h_W)
    t = dy.evaluate(model, m.R_WB, m.p_WB, x0.q, m.v)
    np.testing.assert_allclose(t.J @ m.v, trk.reference_twist(R_GE, p_GE, V_G), atol=1e-12)
    np.testing.assert_allclose(t.L @ m.v, h_W, atol=1e-10 * np.linalg.norm(h_W))
    np.testing.assert_allclose(t.N @ m.v, 0.0, atol=1e-12)
    dt = 1e-4
    poses = [held_motion(model, x0.q + k * dt * m.v[6:], *at(k * dt), R_GE, p_GE, h_W) for k in (-1, 1)]
    p_dot = (poses[1].p_WB - poses[0].p_WB) / (2 * dt)
    W = m.R_WB.T @ (poses[1].R_WB - poses[0].R_WB) / (2 * dt)
    np.testing.assert_allclose(m.R_WB.T @ p_dot, m.v[:3], atol=1e-7)  # central differences, O(dt^2)
    np.testing.assert_allclose([W[2, 1], W[0, 2], W[1, 0]], m.v[3:6], atol=1e-7)


@pytest.mark.parametrize("sigma_0", [0.3, pytest.param(None, marks=(pytest.mark.slow, pytest.mark.timeout(120)))],
                         ids=["sigma_0 0.3", "paper sigma_0"])
def test_window_of_a_still_target_is_the_papers_drift_prediction(sigma_0):
    """A still target (rate 0) held at the start's offset: predict_window (scipy's DOP853 on q alone) and
    analysis.predict_drift (its own Dormand-Prince on q and the base pose) leave Q at the same time. With the
    paper's sigma_0 (slow: ~19 s of drift, ~400 evaluations each) they also agree on the joint that reaches its
    limit first (at ~17 s) and when; the fast case raises sigma_0 to 0.3 (sigma_min(q0) = 0.33), leaving Q after a
    few seconds of the same motion, by the same event detection."""
    from ffdrake.analysis import predict_drift
    from ffdrake.synchronization import predict_window, robot_momentum_W
    s, model, x0, X_WT = _paper_start()
    sigma_0 = s.sigma_0 if sigma_0 is None else sigma_0
    body = target_body(target_path())
    R_WT, p_WT = X_WT.rotation().matrix(), X_WT.translation()
    R_BE, p_BE = model.ee_pose_in_base(x0.q)
    R_GE, p_GE = R_WT.T @ R_BE, R_WT.T @ (p_BE - p_WT)  # the base at the origin, unrotated (initial_state)
    xt = start_state(body, R_WT, p_WT, 0.0, NON_PRINCIPAL_AXIS)
    w = predict_window(model, body, x0.q, xt, R_GE, p_GE, robot_momentum_W(model, x0.R_WB, x0.p_WB, x0.q, x0.v),
                       sigma_0, horizon_s=60.0)
    R_TB, p_TB = R_WT.T, -R_WT.T @ p_WT
    h_T = dy.momentum_matrix_direct(model.kinematics(R_TB, p_TB, x0.q, x0.v)) @ x0.v
    d = predict_drift(model, x0.q, R_TB, p_TB, h_T, sigma_0, horizon_s=60.0)
    assert w.t_leave_Q is not None and d.t_leave_Q is not None
    assert abs(w.t_leave_Q - d.t_leave_Q) < 1e-5 * d.t_leave_Q  # both integrate to rtol ~1e-8; events to 1e-6 s
    assert w.joint_at_limit == d.joint_at_limit
    if sigma_0 == s.sigma_0:
        assert d.joint_at_limit is not None and abs(w.t_joint_limit - d.t_joint_limit) < 1e-4


# ---------------------------------------------------------------------------------------------------------------
# The systems: compiled and reference evaluations agree; the camera sees what Drake sees.


def _fix(system, ctx, values: dict):
    for name, v in values.items():
        system.GetInputPort(name).FixValue(ctx, np.asarray(v, dtype=float))


def test_tracking_systems_compiled_and_reference_agree_and_the_camera_sees_drakes_relative_motion():
    """GraspCamera, TrackingEstimator and TrackingController (decoupling, pd, fl) with the compiled terms against
    the reference functions at a generic state; the camera's outputs against Drake's frames."""
    from ffdrake.systems.common import pose_to_port
    from ffdrake.systems.target import GraspCamera, TargetStateSensor, TrackingController, TrackingEstimator
    ffp, diagram, ctx, pctx, model, body, s = setup_state(seed=2)
    plant = ffp.plant
    x = plant.GetPositionsAndVelocities(pctx, ffp.instance)
    xt = plant.GetPositionsAndVelocities(pctx, ffp.target)
    m, E, G = relative_measurements(ffp, pctx)
    outs = {}
    for fast in (True, False):
        cam = GraspCamera(model, body, fast=fast)
        c = cam.CreateDefaultContext()
        _fix(cam, c, {"plant_state": x, "target_state": xt})
        outs[fast] = [cam.GetOutputPort("ee_pose").Eval(c), cam.GetOutputPort("ee_twist").Eval(c)]
    np.testing.assert_allclose(outs[True][0], pose_to_port(m.R_TE, m.p_TE), atol=1e-13)
    np.testing.assert_allclose(outs[True][1], m.nu_e, atol=1e-13)
    np.testing.assert_allclose(outs[False][1], outs[True][1], atol=1e-13)
    sensor = TargetStateSensor(body)
    sc = sensor.CreateDefaultContext()
    sensor.GetInputPort("target_state").FixValue(sc, xt)
    inputs = {"q": m.q, "qdot": m.qdot, "ee_pose": outs[True][0], "ee_twist": outs[True][1],
              **{k: sensor.GetOutputPort(k).Eval(sc) for k in ("grasp_pose", "grasp_twist", "grasp_acceleration")}}
    est = {}
    for fast in (True, False):
        e = TrackingEstimator(model, fast=fast)
        ec = e.CreateDefaultContext()
        _fix(e, ec, inputs)
        est[fast] = (e.GetOutputPort("h").Eval(ec), e.GetOutputPort("v_n").Eval(ec))
    np.testing.assert_allclose(est[True][0], est[False][0], rtol=0, atol=1e-10 * np.linalg.norm(est[False][0]))
    np.testing.assert_allclose(est[True][1], est[False][1], atol=1e-12)
    gains = ctl.Gains.diagonal(165.0, 20.0, 175.0, 20.0, 40.0, model.r)
    target = ctl.LinearTarget.at(model, m, gains)
    for law in ("decoupling", "pd", "fl"):
        tau = {}
        for fast in (True, False):
            sys_ = TrackingController(model, gains, law, target=target, fast=fast)
            cc = sys_.CreateDefaultContext()
            _fix(sys_, cc, {**inputs, **({} if law == "pd" else {"h": est[False][0], "v_n": est[False][1]})})
            tau[fast] = sys_.GetOutputPort("tau").Eval(cc)
        assert np.abs(tau[False]).max() > 1.0  # N m: not a zero torque
        np.testing.assert_allclose(tau[True], tau[False], rtol=0, atol=1e-9 * np.abs(tau[False]).max(), err_msg=law)


# ---------------------------------------------------------------------------------------------------------------
# Closed-loop runs (slow).


@pytest.mark.slow
def test_still_target_body_gives_the_papers_run():
    """tumbling_target at 0 deg/s (the target a free body at rest, G at the paper's T) and paper_sec7 are the same
    run: the moving-reference law reduces to the paper's, the relative camera to the fixed one (2 s; the two
    Diagrams compute X_TE by different float operations, so to 1e-9 rad, not bit for bit)."""
    from ffdrake.scenario import load_scenario, with_changes
    from ffdrake.simulation import simulate
    still = simulate(with_changes(load_scenario("tumbling_target"), duration_s=2.0, target={"rate_deg_s": 0.0}),
                     progress=False)
    paper = simulate(with_changes(load_scenario("paper_sec7"), duration_s=2.0), progress=False)
    assert still.target_sdf and not paper.target_sdf
    np.testing.assert_allclose(still.robot_state, paper.state, rtol=0, atol=1e-9)
    np.testing.assert_allclose(still["ee_position_error_norm"], paper["ee_position_error_norm"], rtol=0, atol=1e-12)
    assert np.abs(still.target_state[:, 7:]).max() < 1e-12  # the target stays at rest


@pytest.fixture(scope="module")
def tumbling_run():
    from ffdrake.scenario import build_diagram, load_scenario
    from ffdrake.simulation import simulate
    s = load_scenario("tumbling_target")
    setup = build_diagram(s)
    return s, setup, simulate(s, setup=setup, progress=False)


@pytest.mark.slow
def test_packaged_tumbling_run_holds_the_grasp_point_until_it_leaves_Q(tumbling_run):
    """The synchronization criteria on the packaged 60 s run at 2 deg/s: E's error relative to G falls below 0.1 mm and
    0.01 deg and stays there until the run leaves Q (or ends); each body's momentum about Wo is conserved to 1e-8
    relative; the window predicted from the converged state is within 5 % of the simulated one."""
    from ffdrake.window_study import tumbling_summary
    s, setup, tr = tumbling_run
    out = tumbling_summary(tr, setup.plant_model, setup.target, s.sigma_0)
    # below the bounds from these times until the run ends (left Q or reached its duration), within 10 s
    assert out["t_position_below_s"] is not None and out["t_position_below_s"] < 10.0
    assert out["t_angle_below_s"] is not None and out["t_angle_below_s"] < 10.0
    assert out["momentum_drift_rel_robot"] < 1e-8 and out["momentum_drift_rel_target"] < 1e-8
    assert np.linalg.norm(tr["target_momentum_W"][0, 3:]) > 1.0  # the target's angular momentum is not nothing
    if out["window_simulated_s"] is not None:
        assert out["window_rel_error"] < 0.05
    else:
        assert tr.t_stop == pytest.approx(s.duration_s)


@pytest.mark.slow
def test_tumbling_traces_load_into_a_plant_with_both_bodies(tumbling_run, tmp_path):
    """Traces.save/load keep target_sdf, grasp_frame and the full state: a plant parsed from model_sdf and
    target_sdf at state[k] puts E relative to G where the truth monitor logged it."""
    from ffdrake.traces import Traces
    s, setup, tr = tumbling_run
    back = Traces.load(tr.save(tmp_path / "t.npz"))
    assert back.grasp_frame == "grasp" and back.target_sdf == tr.target_sdf
    builder = DiagramBuilder()
    ffp = add_free_floating_plant(builder, model_text=back.model_sdf, target_text=back.target_sdf)
    ctx = ffp.plant.CreateDefaultContext()
    E = ffp.plant.GetFrameByName(back.ee_frame, ffp.instance)
    G = ffp.plant.GetFrameByName(back.grasp_frame, ffp.target)
    for k in (0, len(back.t) // 2, len(back.t) - 1):
        ffp.plant.SetPositionsAndVelocities(ctx, back.state[k])
        X_WG = G.CalcPoseInWorld(ctx)
        p_err = E.CalcPoseInWorld(ctx).translation() - X_WG.translation()
        np.testing.assert_allclose(p_err, back["ee_position_error"][k], atol=1e-12)


@pytest.mark.slow
def test_replay_shows_both_bodies(tumbling_run):
    """The 3D replay of a tumbling run draws the robot and the target from the traces, the EE where the truth
    monitor logged it (relative to the moving G: p_WG + the logged error)."""
    from ffdrake.target import grasp_motion
    from ffdrake.visualize import offline_meshcat, record_replay
    s, setup, tr = tumbling_run
    meshcat = offline_meshcat()
    rep = record_replay(tr, meshcat)
    for path in ("/drake/robot/free_floating_7dof/base", "/drake/robot/target_satellite/body"):
        assert meshcat.HasPath(path), path
    p_WG = np.array([grasp_motion(setup.target, x)[1] for x in tr.target_state])
    np.testing.assert_allclose(rep.ee_path.T, p_WG + tr["ee_position_error"], atol=1e-9)


@pytest.mark.parametrize("change, key", [({"model": "no_such_target"}, "target.model"),
                                         ({"axis": [1.0, 0.0]}, "target.axis"),
                                         ({"rate_deg_s": 2.0, "axis": [0.0, 0.0, 0.0]}, "target.axis"),
                                         ({"sensor": {"delay_s": 0.01}}, "target.sensor.delay_s"),
                                         ({"sensor": {"angular_velocity": -1.0}}, "target.sensor.angular_velocity")])
def test_bad_target_fields_are_refused_naming_the_key(change, key):
    from ffdrake.errors import ScenarioError
    from ffdrake.scenario import load_scenario, with_changes
    with pytest.raises(ScenarioError, match=f"'{key}'"):
        with_changes(load_scenario("tumbling_target"), target=change)


def test_target_state_sensor_noise_and_bias():
    """The target-state input with noise: its error against the truth has the given standard deviations per axis
    (2000 draws: the sample std is within 10 % at 5 sigma of its own spread, ~3 %), the bias as its mean; the
    same seed and time give the same reading; the pose is left exact."""
    from ffdrake.systems.target import TargetStateSensor
    body = target_body(target_path())
    xt = start_state(body, np.eye(3), np.zeros(3), 2.0, NON_PRINCIPAL_AXIS)
    _, _, V_G, A_G = grasp_motion(body, xt)
    std = (1e-3, 2e-3, 3e-3, 4e-3)
    bias = np.array([1e-2, 0.0, 0.0, 0.0, 0.0, -1e-2])
    sensor = TargetStateSensor(body, noise_linear_velocity=std[0], noise_angular_velocity=std[1],
                               noise_linear_acceleration=std[2], noise_angular_acceleration=std[3], bias_twist=bias,
                               noise_period=1e-3, seed=7)
    ctx = sensor.CreateDefaultContext()
    sensor.GetInputPort("target_state").FixValue(ctx, xt)
    errors = []
    for k in range(2000):
        ctx.SetTime(k * 1e-3)
        errors.append(np.concatenate([sensor.GetOutputPort("grasp_twist").Eval(ctx) - V_G - bias,
                                      sensor.GetOutputPort("grasp_acceleration").Eval(ctx) - A_G]))
        if k == 5:
            first = (sensor.GetOutputPort("grasp_pose").Eval(ctx).copy(),
                     sensor.GetOutputPort("grasp_twist").Eval(ctx).copy())
    errors = np.array(errors)
    np.testing.assert_allclose(errors.std(axis=0), np.repeat(std, 3), rtol=0.1)
    assert np.all(np.abs(errors.mean(axis=0)) < 5 * np.repeat(std, 3) / np.sqrt(2000))  # zero mean: 5 sigma
    ctx.SetTime(5e-3)
    fresh = sensor.CreateDefaultContext()  # the same seed and time, another context: the same reading
    sensor.GetInputPort("target_state").FixValue(fresh, xt)
    fresh.SetTime(5e-3)
    np.testing.assert_array_equal(sensor.GetOutputPort("grasp_twist").Eval(fresh), first[1])
    _, p_WG, _, _ = grasp_motion(body, xt)
    np.testing.assert_array_equal(first[0][:3], p_WG)


def test_grasp_momentum_from_g_equals_drakes_spatial_momentum():
    """target.grasp_momentum_W from G's pose and V_G (what the laws read) against Drake's spatial momentum of the
    target's free body about Wo in W at the same state (1e-10 absolute, momenta of order 1e3)."""
    body = target_body(target_path("target_satellite"))
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModels(str(target_path("target_satellite")))
    plant.Finalize()
    ctx = plant.CreateDefaultContext()
    rng = np.random.default_rng(5)
    for _ in range(5):
        R_WG = RollPitchYaw(*rng.uniform(-3, 3, 3)).ToRotationMatrix().matrix()
        x = start_state(body, R_WG, rng.normal(size=3), 3.0 * rng.normal(), rng.normal(size=3), rng.normal(size=3))
        plant.SetPositionsAndVelocities(ctx, x)
        L = plant.CalcSpatialMomentumInWorldAboutPoint(ctx, np.zeros(3))
        R, p, V_G, _ = grasp_motion(body, x)
        np.testing.assert_allclose(grasp_momentum_W(body, R, p, V_G),
                                   np.concatenate([L.translational(), L.rotational()]), atol=1e-10)
