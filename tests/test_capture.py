"""The capture: the switch at the grasp (systems.capture), the whole scenario's structure, and a short capture run
(slow layer)."""

from __future__ import annotations

import re

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from ffdrake.errors import ScenarioError
from ffdrake.layouts import GRIPPER_STATUS
from ffdrake.scenario import build_diagram, load_scenario, with_changes
from ffdrake.systems.capture import LatchAtGrasp, add_grasp_switch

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
