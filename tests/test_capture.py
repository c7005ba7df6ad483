"""The capture: the switch at the grasp (systems.capture), the whole scenario's structure, and a short capture run
(slow layer)."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from ffdrake.layouts import GRIPPER_STATUS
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
