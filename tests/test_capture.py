"""The capture: the switch at the grasp (systems.capture), the whole scenario's structure, and a short capture run
(slow layer)."""

from __future__ import annotations

import re

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from ffdrake.errors import ScenarioError
from ffdrake.layouts import GRIPPER_STATUS
from ffdrake.scenario import build_diagram, load_scenario, with_changes
from ffdrake.scenario.stages import grasp_load_exceeded
from ffdrake.capture_summary import DETUMBLED_REL, REST_SPEED_M_S, rest_bounds
from ffdrake.conventions import cross
from ffdrake.dynamics import world_to_frame
from ffdrake.fast import joined as fj
from ffdrake.models import target_path
from ffdrake.momentum_management import wrench_to_target
from ffdrake.systems.capture import BaseWrench, JoinedMomentumEstimate, LatchAtGrasp, add_grasp_switch
from ffdrake.systems.common import pose_to_port
from ffdrake.target import grasp_momentum_W, target_body

CLOSED = GRIPPER_STATUS.start("closed")


def _status(closed: float) -> np.ndarray:
    x = np.zeros(GRIPPER_STATUS.size)
    x[CLOSED] = closed
    return x


@pytest.mark.parametrize("closed", [0.0, 1.0])
def test_switch_passes_before_until_closed_then_after(closed):
    b = DiagramBuilder()
    status = b.AddSystem(ConstantVectorSource(_status(closed))).get_output_port()
    before = b.AddSystem(ConstantVectorSource(np.array([1.0, 2.0]))).get_output_port()
    after = b.AddSystem(ConstantVectorSource(np.array([3.0, 4.0]))).get_output_port()
    out = add_grasp_switch(b, "switch", status, CLOSED, before, after)
    b.ExportOutput(out, "y")
    d = b.Build()
    y = d.GetOutputPort("y").Eval(d.CreateDefaultContext())
    np.testing.assert_array_equal(y, [3.0, 4.0] if closed else [1.0, 2.0])


def test_latch_holds_the_value_at_the_first_update_after_closing():
    """The latch reads a ramp r(t) = t; the status closes at 0.25 s: the output is the ramp until the first update
    at or after the closing (0.3 s at 10 Hz), its value then from then on."""
    b = DiagramBuilder()
    ramp = b.AddSystem(TrajectorySource(PiecewisePolynomial.FirstOrderHold([0.0, 2.0], np.array([[0.0, 2.0]]))))
    times = [0.0, 0.25, 2.0]
    steps = np.array([_status(0.0), _status(1.0), _status(1.0)]).T
    status = b.AddSystem(TrajectorySource(PiecewisePolynomial.ZeroOrderHold(times, steps)))
    latch = b.AddSystem(LatchAtGrasp(1, GRIPPER_STATUS.size, CLOSED, 10.0))
    b.Connect(ramp.get_output_port(), latch.GetInputPort("value"))
    b.Connect(status.get_output_port(), latch.GetInputPort("status"))
    d = b.Build()
    sim = Simulator(d)
    context = latch.GetMyContextFromRoot(sim.get_mutable_context())
    seen = []
    for t in (0.1, 0.29, 0.31, 1.0, 1.9):
        sim.AdvanceTo(t)
        seen.append(latch.GetOutputPort("value").Eval(context)[0])
    np.testing.assert_allclose(seen, [0.1, 0.29, 0.3, 0.3, 0.3], atol=1e-12)


@pytest.mark.parametrize("tau, thrust", [(0.0, True), (0.5, False)], ids=["dead reckoning", "correction"])
def test_joined_estimate_adds_the_thrust_and_forgets_its_angular_error_about_the_com(tau, thrust):
    """After the closing, per tick h += dt G(X_TB) F_b, and the angular momentum about the joined CoM C moves towards
    (J2)'s by dt / tau of the difference. The rigid model held at h_0 + [dP; dL], the estimate latched at h_0: with
    tau = 0 and a constant thrust, after k ticks h = h_0 + k dt G F_b; with tau = 0.5 s and no thrust the linear part
    stays h_0's (dP never enters: nothing measures it) and the angular error about C, (L_J2 - c x P_J2) - (L - c x
    P), is (1 - dt / tau)^k of the first. The update's own arithmetic, so 1e-9."""
    rate, k = 100.0, 80
    s = load_scenario("capture_tumbling")
    body = target_body(target_path(s.target.model), s.target.grasp_frame)
    est = JoinedMomentumEstimate(body, RigidTransform(), GRIPPER_STATUS.size, CLOSED, rate, tau)
    ctx = est.CreateDefaultContext()
    h0 = np.array([1.0, -2.0, 3.0, 4.0, -5.0, 6.0])
    dP, dL, com = np.array([0.3, 0.1, -0.2]), np.array([-0.5, 0.4, 0.2]), np.array([0.7, -0.3, 1.1])
    R_TB, p_TB = RollPitchYaw(0.1, -0.2, 0.3).ToRotationMatrix().matrix(), np.array([0.2, 0.0, -0.1])
    F_b = np.array([2.0, 0.0, -1.0, 0.3, 0.2, -0.1]) if thrust else np.zeros(6)
    for name, value in (("status", _status(1.0)), ("h", h0), ("grasp_pose", pose_to_port(np.eye(3), np.zeros(3))),
                        ("grasp_twist", np.zeros(6)), ("base_pose", pose_to_port(R_TB, p_TB)), ("wrench", F_b),
                        ("h_rigid", h0 + np.concatenate([dP, dL])), ("com", com)):
        est.GetInputPort(name).FixValue(ctx, value)
    ctx.SetDiscreteState(np.concatenate([[1.0], h0]))  # latched at the closing with h_0
    sim = Simulator(est, ctx)
    sim.AdvanceTo((k - 0.5) / rate)  # the updates at 0, 1/rate, ..., (k - 1)/rate
    h = est.GetOutputPort("h").Eval(sim.get_context())
    if thrust:
        np.testing.assert_allclose(h, h0 + k / rate * (wrench_to_target(R_TB, p_TB) @ F_b), atol=1e-9)
        return
    np.testing.assert_allclose(h[:3], h0[:3], atol=1e-12)
    error = (h0[3:] + dL - cross(com, h0[:3] + dP)) - (h[3:] - cross(com, h[:3]))
    np.testing.assert_allclose(error, (1 - 1 / (rate * tau)) ** k * (dL - cross(com, dP)), atol=1e-9)


# COMPILED: fast.joined against the numpy formulas it replaces: the same products in another order, ~1e-16
#   relative each over a handful of terms: 1e-12.
COMPILED = 1e-12


def _rel(actual, expected) -> float:
    return float(np.linalg.norm(np.asarray(actual) - expected) / np.linalg.norm(expected))


def test_joined_estimate_updates_match_the_numpy_formulas():
    """fast.joined's estimate_before = h + world_to_frame(X_WT) grasp_momentum_W(...) and estimate_after = the
    correction towards (J2) then the thrust's dt G(X_TB) F_b, against numpy (seeded random inputs), to 1e-12
    relative."""
    rng = np.random.default_rng(3)
    s = load_scenario("capture_tumbling")
    body = target_body(target_path(s.target.model), s.target.grasp_frame)
    R_WT, p_WT = RollPitchYaw(*rng.normal(size=3)).ToRotationMatrix().matrix(), rng.normal(size=3)
    to_T = world_to_frame(R_WT, p_WT)
    prm = np.concatenate([fj.body_parameters(body.mass, body.R_BG, body.p_BG, body.com_B, body.I_B), to_T.ravel()])
    scratch = np.zeros(fj.SCRATCH)
    for _ in range(3):
        R_WG, p_WG = RollPitchYaw(*rng.normal(size=3)).ToRotationMatrix().matrix(), rng.normal(size=3)
        h, V_G = rng.normal(size=6), rng.normal(scale=0.1, size=6)
        x = np.zeros(7)
        fj.estimate_before(x, h, pose_to_port(R_WG, p_WG), V_G, prm, scratch)
        assert _rel(x[1:], h + to_T @ grasp_momentum_W(body, R_WG, p_WG, V_G)) < COMPILED
        R_TB, p_TB = RollPitchYaw(*rng.normal(size=3)).ToRotationMatrix().matrix(), rng.normal(size=3)
        F_b, h_rigid, com = rng.normal(size=6), x[1:] + rng.normal(size=6), rng.normal(size=3)
        for gain in (0.0, 0.01):
            expected = x[1:].copy()
            e = h_rigid - expected
            expected[3:] += gain * (e[3:] - cross(com, e[:3]))
            expected += 5e-4 * (wrench_to_target(R_TB, p_TB) @ F_b)
            y = x.copy()
            fj.estimate_after(y, pose_to_port(R_TB, p_TB), F_b, h_rigid, com, gain, 5e-4, scratch)
            assert _rel(y[1:], expected) < COMPILED


@pytest.mark.parametrize("loaded", [False, True], ids=["no grasp load", "grasp load"])
def test_base_wrench_matches_the_reference_formula(robot7, loaded):
    """BaseWrench (compiled X_BE) = F_b + [R_BE f; R_BE t + p_BE x R_BE f] with RobotModel.ee_pose_in_base, to
    1e-12 relative; exactly F_b with no load on E."""
    rng = np.random.default_rng(5)
    system = BaseWrench(robot7.model)
    ctx = system.CreateDefaultContext()
    q, F_b = rng.normal(scale=0.5, size=robot7.n), rng.normal(size=6)
    F_E = rng.normal(scale=20.0, size=6) if loaded else np.zeros(6)
    for name, value in (("q", q), ("thrust", F_b), ("ee_wrench", F_E)):
        system.GetInputPort(name).FixValue(ctx, value)
    y = system.GetOutputPort("wrench").Eval(ctx)
    if not loaded:
        np.testing.assert_array_equal(y, F_b)
        return
    R_BE, p_BE = robot7.model.ee_pose_in_base(q)
    f = R_BE @ F_E[:3]
    assert _rel(y, F_b + np.concatenate([f, R_BE @ F_E[3:] + cross(p_BE, f)])) < COMPILED


@pytest.mark.parametrize("P0", [0.0, 5.0, 50.0])
def test_rest_bounds_are_relative_with_a_speed_floor_for_the_linear_part(P0):
    """|P| at rest below max(1 % of |P| at the grasp, the joined mass times REST_SPEED_M_S) (a nil momentum at the
    grasp gives the floor, not 0); |L_cm| below 1 % of its value at the grasp."""
    mass, k0 = 1200.0, 1
    m = {"P": np.array([[9.0, 9.0, 9.0], [P0, 0.0, 0.0]]), "L_cm": np.array([[1.0, 0.0, 0.0], [0.0, 30.0, 40.0]]),
         "mass": mass}
    b = rest_bounds(m, k0)
    assert b["P"] == max(DETUMBLED_REL * P0, mass * REST_SPEED_M_S) and b["P"] > 0
    assert b["L_cm"] == pytest.approx(DETUMBLED_REL * 50.0)


def test_grasp_load_check_names_the_limit_exceeded():
    status = np.zeros(GRIPPER_STATUS.size)
    status[GRIPPER_STATUS.start("peak_force")], status[GRIPPER_STATUS.start("peak_torque")] = 12.0, 6.0
    assert grasp_load_exceeded(status, 0.0, 0.0) is None  # no limits
    assert grasp_load_exceeded(status, 12.0, 6.0) is None  # at the limits
    assert grasp_load_exceeded(status, 10.0, 0.0) == "|f| = 12 N > gripper.max_force_N = 10 N"
    assert grasp_load_exceeded(status, 0.0, 5.0) == "|t| = 6 N m > gripper.max_torque_Nm = 5 N m"


def test_capture_scenario_is_composed_of_the_stages():
    """capture_tumbling: the navigation (not the observer) and the target filter read the sensors, the camera
    reaches the filter alone, the gripper's forces and the thrusters' share the plant's applied-force input, and
    the law, the momentum manager's h and h_cmd switch at the grasp."""
    st = build_diagram(load_scenario("capture_tumbling"))
    d = st.diagram
    names = {d.GetSubsystemByName(n).get_name() for n in
             ("navigation", "star_tracker", "gyro", "target_filter", "grasp_measured", "gripper",
              "detumble_controller", "joined_momentum", "law_at_grasp", "manager_momentum", "manager_command",
              "applied_forces", "base_wrench", "wrist_sensor")}
    assert len(names) == 14
    for absent in ("observer", "estimator", "target_sensor"):
        with pytest.raises(RuntimeError):
            d.GetSubsystemByName(absent)
    for name in ("gripper", "grasp_wrench", "target_filter", "grasp_pose_est", "navigation", "joined_momentum"):
        assert name in st.loggers


@pytest.mark.parametrize("changes, key", [
    ({"navigation": {"enabled": False}}, "target_filter.enabled"),
    ({"gripper": {"enabled": False}}, "detumble.enabled"),
    ({"thrusters": {"enabled": False}}, "detumble.enabled"),
    ({"navigation": {"enabled": False}, "target_filter": {"enabled": False}, "camera": {"delay_s": 0.0}},
     "detumble.enabled"),
    ({"observer": {"enabled": True}}, "navigation.enabled"),
    ({"target": {"model": ""}, "target_filter": {"enabled": False}, "detumble": {"enabled": False},
      "camera": {"delay_s": 0.0}}, "gripper.enabled"),
    ({"gripper": {"max_force_N": -1.0}}, "gripper.max_force_N"),
    ({"gripper": {"max_torque_Nm": float("nan")}}, "gripper.max_torque_Nm"),
    ({"detumble": {"correction_time_s": 1e-4}}, "detumble.correction_time_s"),  # below the 0.5 ms period
    ({"detumble": {"correction_time_s": -1.0}}, "detumble.correction_time_s"),
])
def test_combinations_that_cannot_work_are_refused_naming_the_key(changes, key):
    with pytest.raises(ScenarioError, match=re.escape(f"'{key}'")):
        with_changes(load_scenario("capture_tumbling"), **changes)


def test_a_gripper_under_continuous_control_builds():
    """The gripper alone (no detumbling) with continuous control: its wrist reading is the continuous one."""
    s = with_changes(load_scenario("capture_tumbling"), control_rate_hz=0.0, detumble={"enabled": False},
                     navigation={"enabled": False}, target_filter={"enabled": False}, thrusters={"enabled": False},
                     camera={"sample_rate_hz": 0.0, "delay_s": 0.0}, fixed_step=False, duration_s=0.01)
    st = build_diagram(s)
    with pytest.raises(RuntimeError):
        st.diagram.GetSubsystemByName("wrist_sensor")
    assert st.diagram.GetSubsystemByName("gripper").get_name() == "gripper"
