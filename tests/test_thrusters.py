"""Base thrusters: the layout and its allocation, the momentum-management law, the compensated arm law
derived from (28) with h-dot != 0, checked against Drake's own dynamics, and the closed-loop scenario.

Conventions: F_b = [force; torque about Bo] in B (paper, linear first); h about To in T; Drake's velocities
[w_WB_W; v_WBo_W; qdot] (angular first, world), mapped by conventions.base_velocity_map.
"""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import Propeller
from pydrake.systems.framework import DiagramBuilder

from ffdrake import controllers as ctl
from ffdrake import dynamics as dy
from ffdrake import layouts
from ffdrake.conventions import base_velocity_map, rotation_from_quaternion
from ffdrake.momentum_management import MomentumGains, dumping_thrusts, momentum_rate_command, wrench_to_target
from ffdrake.plant import PaperState, add_free_floating_plant, base_cube_side, paper_state_to_vector
from ffdrake.systems.common import pose_to_port
from ffdrake.systems.thrusters import MomentumManager, ThrustCompensation, propeller_infos
from ffdrake.thrusters import allocate, faces12

LAYOUT = faces12()


# ---------------------------------------------------------------------------------------------------------------
# Layout and allocation.


def test_layout_spans_the_wrench_space_positively():
    """Every wrench direction is a non-negative combination: +-e_k (small) is met exactly, and the largest force and
    torque on their own are 2 f_max and 2 f_max lever (two thrusters of one axis)."""
    B = LAYOUT.wrench_matrix()
    assert np.linalg.matrix_rank(B) == 6
    for k in range(6):
        for s in (1.0, -1.0):
            w = np.zeros(6)
            w[k] = 0.3 * s
            f = allocate(B, w, LAYOUT.f_max)
            np.testing.assert_allclose(B @ f, w, atol=1e-8)  # the |f| weight's bias is ~1e-10 relative
    lever = 0.4 * base_cube_side("free_floating_7dof")  # faces12's default base is the packaged models'
    np.testing.assert_allclose(LAYOUT.max_wrench(), [20, 20, 20] + [20 * lever] * 3, rtol=1e-6)


def test_allocation_respects_bounds_and_never_opposes_the_command(rng):
    """Large commands saturate: 0 <= f <= f_max, and the achieved wrench is the (weighted) projection of the command
    onto the achievable set, so (W w).(W B f) >= |W B f|^2 (to the fuel term's bias); small ones are met."""
    B = LAYOUT.wrench_matrix()
    for _ in range(20):
        W = np.eye(6) + 0.3 * rng.normal(size=(6, 6))
        w = rng.normal(size=6) * 100.0
        f = allocate(B, w, LAYOUT.f_max, weight=W)
        assert f.min() >= 0.0 and f.max() <= LAYOUT.f_max
        a = W @ (B @ f)
        assert (W @ w) @ a >= a @ a * (1 - 1e-6)
        small = 1e-2 * rng.normal(size=6)
        np.testing.assert_allclose(B @ allocate(B, small, LAYOUT.f_max, weight=W), small, atol=1e-8)


def test_momentum_law_decreases_V_under_saturation(rng):
    """V = (1/2) e^T K_h e, e = h - h_cmd: dV/dt = e^T K_h G B f <= -|G B f|^2 for commands far beyond the thrusters
    (saturated), and G B f = -K_h e exactly where they can give it."""
    gains = MomentumGains(k_linear=1.0, k_angular=0.5)
    K = gains.matrix()
    for _ in range(10):
        R = RotationMatrix.MakeXRotation(rng.normal()) @ RotationMatrix.MakeZRotation(rng.normal())
        R_TB, p_TB = R.matrix(), rng.normal(size=3)
        h_cmd = rng.normal(size=6)
        for scale in (50.0, 1e-3):
            e = scale * rng.normal(size=6)
            f, F_b = dumping_thrusts(LAYOUT, R_TB, p_TB, h_cmd + e, h_cmd, gains)
            hdot = wrench_to_target(R_TB, p_TB) @ F_b
            assert 0.0 <= f.min() and f.max() <= LAYOUT.f_max
            assert e @ K @ hdot <= -(hdot @ hdot) * (1 - 1e-6)
            if scale < 1:
                np.testing.assert_allclose(hdot, momentum_rate_command(h_cmd + e, h_cmd, gains), atol=1e-8)


# ---------------------------------------------------------------------------------------------------------------
# The thrust terms of (28), against Drake.


class ThrusterPlant:
    """A Drake plant with the thrusters (Propeller into applied_spatial_force), thrusts and torques fixed: its
    state derivatives and spatial momentum are Drake's, independent of ffdrake.dynamics."""

    def __init__(self, name: str):
        builder = DiagramBuilder()
        self.ffp = add_free_floating_plant(builder, name)
        plant = self.ffp.plant
        prop = builder.AddSystem(Propeller(propeller_infos(self.ffp, LAYOUT)))
        builder.Connect(plant.get_body_poses_output_port(), prop.get_body_poses_input_port())
        builder.Connect(prop.get_spatial_forces_output_port(), plant.get_applied_spatial_force_input_port())
        builder.ExportInput(prop.get_command_input_port(), "thrust")
        builder.ExportInput(plant.get_actuation_input_port(), "tau")
        self.diagram = builder.Build()
        self.context = self.diagram.CreateDefaultContext()
        self.plant_context = plant.GetMyMutableContextFromRoot(self.context)
        self.n = self.ffp.n

    def xdot(self, x, f, tau) -> np.ndarray:
        self.ffp.plant.SetPositionsAndVelocities(self.plant_context, x)
        self.diagram.GetInputPort("thrust").FixValue(self.context, f)
        self.diagram.GetInputPort("tau").FixValue(self.context, tau)
        return self.diagram.EvalTimeDerivatives(self.context).CopyToVector()

    def momentum_T(self, x, X_WT: RigidTransform) -> np.ndarray:
        """Drake's spatial momentum about To, as the paper's [linear; angular] in T."""
        self.ffp.plant.SetPositionsAndVelocities(self.plant_context, x)
        L = self.ffp.plant.CalcSpatialMomentumInWorldAboutPoint(self.plant_context, X_WT.translation())
        R = X_WT.rotation().matrix()
        return np.concatenate([R.T @ L.translational(), R.T @ L.rotational()])


_PLANTS: dict[str, ThrusterPlant] = {}


@pytest.fixture
def thruster_plant(robot) -> ThrusterPlant:
    """The ThrusterPlant of the `robot` fixture's model (built once per model)."""
    if robot.name not in _PLANTS:
        _PLANTS[robot.name] = ThrusterPlant(robot.name)
    return _PLANTS[robot.name]


def _state(draw, model):
    R_WB, p_WB, q, v = draw.state(model)
    x = paper_state_to_vector(PaperState(R_WB=R_WB, p_WB=p_WB, nu_b=v[:6], q=q, qdot=v[6:]))
    X_WT = RigidTransform(RotationMatrix(draw.rotation()), draw.rng.normal(size=3))
    R_TB = X_WT.rotation().matrix().T @ R_WB
    p_TB = X_WT.rotation().matrix().T @ (p_WB - X_WT.translation())
    return x, X_WT, R_TB, p_TB, q, v


def test_momentum_rate_is_the_thruster_wrench_moved_to_To(thruster_plant, robot, draw):
    """dh/dt of Drake's spatial momentum about To (central difference along Drake's own state derivative) equals
    G(X_TB) B f, the thrusters' wrench moved to To in T, whatever the joint torques (they are internal). Tolerance
    1e-8 of |h-dot|: the difference's truncation (O(eps^2), eps = 1e-5 s) and rounding (1e-16 |h| / eps) are
    ~1e-9 of it."""
    tp, model = thruster_plant, robot.model
    x, X_WT, R_TB, p_TB, q, v = _state(draw, model)
    f = draw.rng.uniform(0, LAYOUT.f_max, size=LAYOUT.m)
    tau = draw.rng.normal(scale=5.0, size=tp.n)
    xd = tp.xdot(x, f, tau)
    eps = 1e-5
    hdot = (tp.momentum_T(x + eps * xd, X_WT) - tp.momentum_T(x - eps * xd, X_WT)) / (2 * eps)
    expected = wrench_to_target(R_TB, p_TB) @ LAYOUT.wrench_matrix() @ f
    np.testing.assert_allclose(hdot, expected, rtol=0, atol=1e-8 * np.abs(expected).max())


def test_compensated_law_removes_the_thrust_from_ee_and_nullspace(thruster_plant, robot, draw):
    """Drake's accelerations with the thrust f and tau + tau_c differ from those without thrust and with tau by a
    delta that moves neither the end effector (J delta = 0) nor the null space (N delta = 0) and changes h by
    G B f: (31a)-(31b) hold as without thrust. The naive law (tau alone) does disturb the end effector. Tolerance
    1e-9 relative (rounding in two forward dynamics)."""
    tp, model = thruster_plant, robot.model
    x, X_WT, R_TB, p_TB, q, v = _state(draw, model)
    f = draw.rng.uniform(0, LAYOUT.f_max, size=LAYOUT.m)
    F_b = LAYOUT.wrench_matrix() @ f
    tau = draw.rng.normal(scale=5.0, size=tp.n)
    tau_c = ctl.thrust_compensation_torque(model, q, F_b)
    at = layouts.plant_state(tp.n)
    P = base_velocity_map(rotation_from_quaternion(x[at.slices["base_quaternion"]]), tp.n)  # Drake's v -> the paper's
    nq = at.span("base_quaternion", "q").stop
    a0 = P @ tp.xdot(x, np.zeros(LAYOUT.m), tau)[nq:]
    a1 = P @ tp.xdot(x, f, tau + tau_c)[nq:]
    a_naive = P @ tp.xdot(x, f, tau)[nq:]
    t = dy.evaluate(model, R_TB, p_TB, q, v)
    d, d_naive = t.T_N @ (a1 - a0), t.T_N @ (a_naive - a0)
    scale = np.abs(d).max()
    np.testing.assert_allclose(d[0:6], 0.0, atol=1e-9 * scale)
    np.testing.assert_allclose(d[12:], 0.0, atol=1e-9 * scale)
    np.testing.assert_allclose(d[6:12], wrench_to_target(R_TB, p_TB) @ F_b, atol=1e-9 * scale)
    assert np.abs(d_naive[0:6]).max() > 1e-3 * scale  # without the terms, the thrust reaches the end effector


def test_two_forms_of_the_compensation_agree_and_vanish_without_thrust(robot, draw):
    """tau_c from the (28) blocks at the state (any X_TB, any velocity) equals Gamma(q) F_b computed in B from q
    alone; with F_b = 0 the compensated law is the paper's, bit for bit."""
    model = robot.model
    R_TB, p_TB, q, v = draw.state(model)
    F_b = draw.rng.normal(size=6) * [10, 10, 10, 5, 5, 5]
    c = ctl.thrust_compensation(dy.evaluate(model, R_TB, p_TB, q, v), R_TB, p_TB, F_b)
    tau_q = ctl.thrust_compensation_torque(model, q, F_b)
    np.testing.assert_allclose(c.tau, tau_q, atol=1e-10 * np.abs(tau_q).max())
    kin = model.kinematics(R_TB, p_TB, q, v)
    m = ctl.Measurements(q=q, qdot=v[6:], R_TE=kin.R_RE, p_TE=kin.p_RE, nu_e=dy.ee_jacobian(kin) @ v)
    gains = ctl.Gains.diagonal(165, 20, 175, 20, 40, model.r)
    h, v_n, _ = ctl.estimate(model, m)
    paper = ctl.decoupling_torque(model, m, h, v_n, gains)
    zero = ctl.compensated_decoupling_torque(model, m, h, v_n, gains, np.zeros(6))
    assert np.array_equal(paper.tau, zero.tau) and np.array_equal(paper.f_e, zero.f_e)
    full = ctl.compensated_decoupling_torque(model, m, h, v_n, gains, F_b)
    np.testing.assert_allclose(full.tau - paper.tau, tau_q, atol=1e-10 * np.abs(tau_q).max())


# ---------------------------------------------------------------------------------------------------------------
# The systems.


def test_thrust_compensation_system_matches_the_reference(robot, draw):
    """The system's compiled path gives the reference tau_c (1e-10 relative) and exact zeros for F_b = 0."""
    model = robot.model
    _, _, q, _ = draw.state(model)
    F_b = draw.rng.normal(size=6)
    for fast in (True, False):
        sys = ThrustCompensation(model, fast=fast)
        ctx = sys.CreateDefaultContext()
        sys.GetInputPort("q").FixValue(ctx, q)
        sys.GetInputPort("wrench").FixValue(ctx, F_b)
        ref = ctl.thrust_compensation_torque(model, q, F_b)
        np.testing.assert_allclose(sys.GetOutputPort("tau").Eval(ctx), ref, atol=1e-10 * np.abs(ref).max())
        sys.GetInputPort("wrench").FixValue(ctx, np.zeros(6))
        assert not sys.GetOutputPort("tau").Eval(ctx).any()


def test_compiled_compensation_matches_the_numpy_product(robot, draw):
    """fast.joined's COMPENSATION (one solve with T_N) = thrust_compensation_matrix(H, T_N_inv) @ F_b on FastModel's
    terms in B (T_N^-1 formed), to 1e-12 relative: the same T_N to rounding, ~1e-16 times its condition (~1e2-1e3
    here)."""
    from ffdrake.fast import OK, FastModel
    from ffdrake.fast import joined as fj
    model, z1 = robot.model, np.zeros(0)
    fast = FastModel(model)
    for _ in range(3):
        _, _, q, _ = draw.state(model)
        F_b = draw.rng.normal(size=6)
        t = fast.terms(np.eye(3), np.zeros(3), q, np.zeros(6 + model.n))
        ref = ctl.thrust_compensation_matrix(t["H"], t["T_N_inv"]) @ F_b
        y = np.empty(model.n)
        assert fj.evaluate(fj.MODE_COMPENSATION, *fast.kernel_args, q, z1, z1, z1, F_b, z1, z1, z1, y) == OK
        assert np.linalg.norm(y - ref) < 1e-12 * np.linalg.norm(ref)


def test_momentum_manager_waits_for_its_start_then_follows_the_law(robot, draw):
    """No thrust before start_s; from the first sample after it, the thrusts of dumping_thrusts at the base pose
    that q and the EE pose give, and the wrench output B f."""
    model = robot.model
    R_TB, p_TB, q, v = draw.state(model)
    kin = model.kinematics(R_TB, p_TB, q, v)
    h = draw.rng.normal(size=6) * 20
    gains = MomentumGains()
    sys = MomentumManager(model, LAYOUT, gains, start_s=1.0, rate_hz=10.0)
    ctx = sys.CreateDefaultContext()
    sys.GetInputPort("q").FixValue(ctx, q)
    sys.GetInputPort("ee_pose").FixValue(ctx, pose_to_port(kin.R_RE, kin.p_RE))
    sys.GetInputPort("h").FixValue(ctx, h)
    update = sys.EvalUniquePeriodicDiscreteUpdate(ctx)
    assert not update.get_vector().value().any()
    ctx.SetTime(1.0)
    f = sys.EvalUniquePeriodicDiscreteUpdate(ctx).get_vector().value().copy()
    f_ref, F_ref = dumping_thrusts(LAYOUT, R_TB, p_TB, h, np.zeros(6), gains)
    np.testing.assert_allclose(f, f_ref, atol=1e-9)
    ctx.SetDiscreteState(f)
    np.testing.assert_allclose(sys.GetOutputPort("wrench").Eval(ctx), F_ref, atol=1e-9)


# ---------------------------------------------------------------------------------------------------------------
# The scenario fields.


@pytest.mark.parametrize("changes, key", [
    ({"f_max_N": 0.0}, "thrusters.f_max_N"), ({"start_s": -1.0}, "thrusters.start_s"),
    ({"lever_m": 0.7}, "thrusters.lever_m"), ({"layout": "hex"}, "thrusters.layout"),
    ({"h_cmd": [0.0, 1.0]}, "thrusters.h_cmd"), ({"isp_s": float("nan")}, "thrusters.isp_s"),
])
def test_bad_thruster_fields_are_refused_naming_the_key(changes, key):
    """Refused before anything runs: by validation, or (a lever on the model's own base size) when the layout is
    made from the model."""
    from ffdrake.errors import ScenarioError
    from ffdrake.scenario import Scenario, build_diagram, with_changes
    with pytest.raises(ScenarioError, match=key.replace(".", r"\.")):
        build_diagram(with_changes(Scenario(), thrusters={"enabled": True, **changes}))


def test_pd_with_thrusters_is_the_baseline_under_the_same_actuation():
    """PD (49) ignores h: with thrusters it gets no thrust compensation, the plant still feels the thrust."""
    from ffdrake.scenario import Scenario, build_diagram, with_changes
    names = lambda s: {system.get_name() for system in build_diagram(s).diagram.GetSystems()}  # noqa: E731
    pd = names(with_changes(Scenario(), controller="pd", thrusters={"enabled": True}))
    decoupling = names(with_changes(Scenario(), thrusters={"enabled": True}))
    assert {"thrusters", "momentum_manager"} <= pd
    assert "thrust_compensation" in decoupling and "thrust_compensation" not in pd


def test_wrench_in_target_compiled_path_matches_the_reference(robot, draw):
    """WrenchInTarget (compiled) = G(X_TB) F_b of the reference (numpy, conventions.rotation_from_quaternion), to
    rounding (1e-13 relative), and exactly zero without thrust."""
    from ffdrake.systems.thrusters import WrenchInTarget, wrench_in_target
    x, X_WT, _, _, _, _ = _state(draw, robot.model)
    F_b = draw.rng.normal(size=6)
    sys = WrenchInTarget(robot.n, X_WT)
    ctx = sys.CreateDefaultContext()
    sys.GetInputPort("plant_state").FixValue(ctx, x)
    sys.GetInputPort("wrench").FixValue(ctx, F_b)
    ref = wrench_in_target(x, X_WT, F_b)
    np.testing.assert_allclose(sys.GetOutputPort("wrench_T").Eval(ctx), ref, atol=1e-13 * np.abs(ref).max())
    sys.GetInputPort("wrench").FixValue(ctx, np.zeros(6))  # no thrust: exactly zero
    np.testing.assert_array_equal(sys.GetOutputPort("wrench_T").Eval(ctx), np.zeros(6))


# ---------------------------------------------------------------------------------------------------------------
# Closed loop (slow): the packaged scenario paper_sec7_thrusters: the arm stays in Q while the thrusters dump the
# momentum, and the momentum changes by their impulse alone.


@pytest.fixture(scope="module")
def paper_run(paper_sec7_run):
    """The paper's run without thrusters, until it leaves Q (~18 s)."""
    return paper_sec7_run


@pytest.fixture(scope="module")
def thruster_runs(paper_run):
    """The packaged run (compensated, 120 s), the naive variant until the disturbance has died out (20 s), and the
    paper's run without thrusters."""
    from ffdrake.scenario import load_scenario, with_changes
    from ffdrake.simulation import simulate
    s = load_scenario("paper_sec7_thrusters")
    return {
        "scenario": s,
        "compensated": simulate(s, progress=False),
        "naive": simulate(with_changes(s, duration_s=20.0, thrusters={"compensate": False}), progress=False),
        "none": paper_run,
    }


@pytest.mark.slow
@pytest.mark.xdist_group("test_thrusters.py::dumping")  # the tests of thruster_runs, on one worker
def test_dumping_keeps_the_arm_in_Q_for_120_s(thruster_runs):
    """The momentum falls below 1 % of its initial norm (linear and angular), the run reaches 120 s with sigma_min
    above 5 sigma_0 (the paper's run leaves Q at ~18 s), and the EE error stays below 0.05 mm from convergence."""
    from ffdrake.metrics import thruster_summary
    s, tr = thruster_runs["scenario"], thruster_runs["compensated"]
    summary = thruster_summary(tr, s.thrusters.isp_s, s.thrusters.start_s)
    assert tr.stop_reason == "duration reached" and tr.t_stop == pytest.approx(120.0)
    assert thruster_runs["none"].stop_reason.startswith("left Q")
    assert summary["momentum_left_linear_rel"] < 0.01 and summary["momentum_left_angular_rel"] < 0.01
    assert summary["t_linear_dumped_s"] < 60 and summary["t_angular_dumped_s"] < 60
    assert summary["sigma_min_min"] > 5 * s.sigma_0
    assert summary["max_error_mm_after_converged"] < 0.05


@pytest.mark.slow
@pytest.mark.xdist_group("test_thrusters.py::dumping")  # the tests of thruster_runs, on one worker
def test_momentum_changes_exactly_by_the_thrusters_impulse(thruster_runs):
    """h(t) - h(0) = integral of the thrusters' wrench about To (1e-8 of |h(0)|: both integrated by one RK3 step
    sequence), so the arm's torques put in no momentum; the plant's h (ffdrake.dynamics) is Drake's
    (CalcSpatialMomentumInWorldAboutPoint) at the end. The total impulse bounds the linear momentum removed."""
    from ffdrake.metrics import thruster_summary
    s, tr = thruster_runs["scenario"], thruster_runs["compensated"]
    summary = thruster_summary(tr, s.thrusters.isp_s, s.thrusters.start_s)
    assert summary["momentum_balance_rel"] < 1e-8
    h = tr["h_true"]
    assert np.linalg.norm(h[-1] - h[0]) > 0.99 * np.linalg.norm(h[0])  # the balance is not trivially met
    assert summary["total_impulse_Ns"] >= np.linalg.norm(h[-1, :3] - h[0, :3])
    tp = ThrusterPlant("free_floating_7dof")
    X_WT = RigidTransform(tr.X_WT)
    np.testing.assert_allclose(tp.momentum_T(tr.state[1000], X_WT), h[1000], atol=1e-9 * np.linalg.norm(h[0]))


@pytest.mark.slow
@pytest.mark.xdist_group("test_thrusters.py::dumping")  # the tests of thruster_runs, on one worker
def test_compensation_keeps_the_converged_error_naive_law_does_not(thruster_runs):
    """Against the run without thrusters (same law, same start), the compensated dumping raises the converged EE
    error by less than 0.05 mm (in fact by ~1e-6 mm: the sampling of the law at 2 kHz); the naive law (h-dot = 0
    assumed) is pushed off by more than 0.5 mm."""
    comp, naive, none = thruster_runs["compensated"], thruster_runs["naive"], thruster_runs["none"]
    t_conv = 5.65  # paper_sec7's t_converged_0p05mm
    k = (none.t >= t_conv)
    e_none = none["ee_position_error_norm"][k, 0]
    n = len(e_none)
    sel = (comp.t >= t_conv)
    raised = comp["ee_position_error_norm"][sel, 0][:n] - e_none
    assert np.abs(raised).max() < 0.05e-3
    peak_naive = naive["ee_position_error_norm"][naive.t >= t_conv, 0].max()
    assert peak_naive > 0.5e-3


@pytest.mark.slow
def test_estimator_follows_the_changing_momentum():
    """(46)-(48) are kinematic: under thrust (h changing by most of itself) the estimate equals the true h to
    rounding (1e-9 of |h(0)|), with continuous control (sampled, the estimate would lag by the control period)."""
    from ffdrake.scenario import load_scenario, with_changes
    from ffdrake.simulation import simulate
    s = with_changes(load_scenario("paper_sec7_thrusters"), duration_s=3.0, control_rate_hz=0.0, fixed_step=False,
                     max_step_s=0.01, thrusters={"start_s": 0.5})
    tr = simulate(s, progress=False)
    h, h_est = tr["h_true"], tr["h_est"]
    assert np.linalg.norm(h[-1] - h[0]) > 0.5 * np.linalg.norm(h[0])
    assert np.abs(h_est - h).max() < 1e-9 * np.linalg.norm(h[0])


@pytest.mark.slow
def test_ee_at_rest_feels_no_thrust_with_the_compensated_law():
    """The EE at rest on the target (no step, no momentum) while the thrusters push the base at their limit (a
    commanded momentum far beyond reach): with the compensated law (continuous) the EE stays put to integrator
    accuracy (1e-9 m); with the naive law it is pushed off by more than 0.1 mm."""
    from ffdrake.scenario import load_scenario, with_changes
    from ffdrake.simulation import simulate
    base = with_changes(load_scenario("paper_sec7_thrusters"), duration_s=2.0, control_rate_hz=0.0,
                        fixed_step=False, max_step_s=0.01, momentum_scale=0.0, target_dp_cm=[0.0, 0.0, 0.0],
                        target_dphi_deg=[0.0, 0.0, 0.0],
                        thrusters={"start_s": 0.0, "h_cmd": [0.0, 0.0, 1e3, 0.0, 1e3, 0.0]})
    comp = simulate(base, progress=False)
    naive = simulate(with_changes(base, thrusters={"compensate": False}), progress=False)
    assert comp.stop_reason == "duration reached"
    assert np.abs(comp["thruster_wrench"][-1]).max() > 5.0  # the base really is pushed
    assert comp["ee_position_error_norm"].max() < 1e-9
    assert naive["ee_position_error_norm"].max() > 1e-4


def _converged_start(run, model):
    """The state of a run at its convergence: (t_c, q, R_TB, p_TB, h_true), as `ffdrake singularity` predicts."""
    from ffdrake import analysis as an
    from ffdrake.drift_study import converged_index
    k = converged_index(run)
    q, R_TB, p_TB, _ = an.state_in_target(run.state[k], run.X_WT, model.n)
    return float(run.t[k]), q, R_TB, p_TB, run["h_true"][k]


@pytest.mark.slow
@pytest.mark.xdist_group("test_thrusters.py::latest_dump_start")  # its own unit of work (two dumps of ~35 s)
@pytest.mark.parametrize("f_max", [10.0])  # the packaged level; each further level costs ~30 s of simulation
def test_latest_dump_start_predicted_is_checked_by_simulation(paper_run, f_max):
    """analysis.latest_dump_start from the converged state of the paper's run, at the packaged 10 N (as
    `ffdrake singularity --dumping` predicts it): a simulated dump starting 5 % earlier (of the time from the run's
    start) keeps the arm in Q, one starting 5 % later leaves Q. So the prediction is within 5 % of the simulated
    latest start; the simulation samples the law at 10 Hz from the first sample at or after start_s, the
    prediction is continuous."""
    from ffdrake import analysis as an
    from ffdrake.momentum_management import momentum_rate
    from ffdrake.scenario import load_scenario, scenario_layout, scenario_robot_model, with_changes
    from ffdrake.simulation import simulate
    s = with_changes(load_scenario("paper_sec7_thrusters"), thrusters={"f_max_N": f_max})
    model = scenario_robot_model(s)
    t_c, q, R_TB, p_TB, h = _converged_start(paper_run, model)
    rate = momentum_rate(scenario_layout(s), MomentumGains(s.thrusters.k_linear, s.thrusters.k_angular))
    plan = an.latest_dump_start(model, q, R_TB, p_TB, h, s.sigma_0, rate, horizon_s=60.0, tol_s=0.02)
    latest = t_c + plan["latest_start_s"]
    assert t_c < latest < paper_run.t_stop
    for factor, leaves in ((0.95, False), (1.05, True)):
        start = factor * latest
        tr = simulate(with_changes(s, duration_s=start + 20.0, thrusters={"start_s": start}), progress=False)
        assert tr.stop_reason.startswith("left Q") == leaves, (start, tr.stop_reason)


@pytest.mark.slow
@pytest.mark.xdist_group("test_thrusters.py::dumping")  # the tests of thruster_runs, on one worker
def test_predicted_sigma_min_of_the_packaged_dump_is_the_simulated(thruster_runs):
    """The smallest sigma_min that analysis.predict_with_dumping predicts for the packaged run's dump (from 6 s,
    from the converged state of the paper's run) is the simulated one within 1 %."""
    from ffdrake import analysis as an
    from ffdrake.momentum_management import momentum_rate
    from ffdrake.scenario import scenario_robot_model
    s = thruster_runs["scenario"]
    model = scenario_robot_model(s)
    t_c, q, R_TB, p_TB, h = _converged_start(thruster_runs["none"], model)
    rate = momentum_rate(LAYOUT, MomentumGains(s.thrusters.k_linear, s.thrusters.k_angular))
    outcome = an.predict_with_dumping(model, q, R_TB, p_TB, h, s.sigma_0, s.thrusters.start_s - t_c, rate,
                                      horizon_s=60.0)
    simulated = thruster_runs["compensated"]["sigma_min"][:, 0].min()
    assert outcome.sigma_min_min == pytest.approx(simulated, rel=0.01)


# ---------------------------------------------------------------------------------------------------------------
# Robustness campaigns with the thrusters on (Fig. 6's uncertain models).


def test_thruster_blocks_use_the_controllers_model_the_plant_the_nominal():
    """With a perturbed controller model (a campaign member), the thrust compensation computes with that model, as
    the law and the estimator do, while the plant keeps the nominal one: fed q and a wrench, it gives tau_c of the
    perturbed model, not of the nominal one. The momentum manager gives the reference thrusts at the base pose its
    model's kinematics put under the measured EE pose (a perturbation of masses, inertias and CoMs leaves the
    kinematics, so the base pose, as it is; the h it dumps is the estimate, computed with the perturbed model)."""
    from ffdrake.campaign.perturbation import perturbed_robot_model
    from ffdrake.scenario import build_diagram, load_scenario
    s = load_scenario("paper_sec7_thrusters")
    setup = build_diagram(s, controller_model=perturbed_robot_model(s, 3).model)
    model, nominal = setup.controller_model, setup.plant_model
    rng = np.random.default_rng(7)
    q = np.deg2rad(np.asarray(s.q0_deg)) + 0.1 * rng.normal(size=model.n)
    R_TB, p_TB = RotationMatrix.MakeYRotation(0.3).matrix(), np.array([0.2, -0.1, 1.5])
    kin = nominal.kinematics(R_TB, p_TB, q, np.zeros(6 + model.n))
    assert not np.allclose(model.kinematics(R_TB, p_TB, q, np.zeros(6 + model.n)).masses, kin.masses)
    R_TE, p_TE = kin.R_RE, kin.p_RE
    h, F_b = 5.0 * rng.normal(size=6), rng.normal(size=6)
    manager = setup.diagram.GetSubsystemByName("momentum_manager")
    compensation = setup.diagram.GetSubsystemByName("thrust_compensation")
    ctx = manager.CreateDefaultContext()
    for name, value in (("q", q), ("ee_pose", pose_to_port(R_TE, p_TE)), ("h", h)):
        manager.GetInputPort(name).FixValue(ctx, value)
    ctx.SetTime(s.thrusters.start_s)
    f = manager.EvalUniquePeriodicDiscreteUpdate(ctx).get_vector().value()
    gains = MomentumGains(s.thrusters.k_linear, s.thrusters.k_angular)
    R, p = ctl.base_pose_in_target(model, q, R_TE, p_TE)
    np.testing.assert_allclose(R, R_TB, atol=1e-12)
    np.testing.assert_allclose(f, dumping_thrusts(LAYOUT, R, p, h, np.zeros(6), gains)[0], atol=1e-9)
    assert f.any()
    ctx = compensation.CreateDefaultContext()
    compensation.GetInputPort("q").FixValue(ctx, q)
    compensation.GetInputPort("wrench").FixValue(ctx, F_b)
    tau = compensation.GetOutputPort("tau").Eval(ctx)
    for m, same in ((model, True), (nominal, False)):
        ref = ctl.thrust_compensation_torque(m, q, F_b)
        assert np.allclose(tau, ref, rtol=0, atol=1e-10 * np.abs(ref).max()) == same


@pytest.mark.slow
def test_campaign_on_the_thruster_scenario(tmp_path):
    """`ffdrake montecarlo --scenario paper_sec7_thrusters` with 2 members over 8 s (the dump starts at 6 s): every
    record is written and ran to the end, and each member's deviation from the nominal response is finite and
    below the paper's worst (3.5 mm, Fig. 6). After the dump starts, the deviation stays below the naive law's push
    (0.5 mm, test_compensation_keeps_the_converged_error_naive_law_does_not): a compensation computed with a model
    40 % off still removes most of the thrust from the end effector."""
    import json

    from ffdrake.cli import main as cli_main
    from ffdrake.metrics import deviation_mm
    out = tmp_path / "camp"
    assert cli_main(["montecarlo", "--scenario", "paper_sec7_thrusters", "--n", "2", "--duration", "8",
                     "--workers", "2", "--quiet", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["members_done"] == 2 and summary["failed"] == 0 and summary["duration_s"] == 8.0
    assert np.isfinite(summary["worst_deviation_mm"]) and 0 < summary["worst_deviation_mm"] < 3.5
    records = {p.stem: json.loads(p.read_text()) for p in (out / "members").glob("*.json")}
    assert set(records) == {"nominal", "member_0000", "member_0001"}
    nominal = records.pop("nominal")
    t0, e0 = np.asarray(nominal["t"]), np.asarray(nominal["error_norm_m"])
    after = t0 >= 6.0
    for rec in records.values():
        t, e = np.asarray(rec["t"]), np.asarray(rec["error_norm_m"])
        assert rec["status"] == "ok" and t[-1] == pytest.approx(8.0)
        late = deviation_mm(t[t >= 6.0], e[t >= 6.0], t0[after], e0[after])
        assert late is not None and late < 0.5
