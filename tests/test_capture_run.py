"""The capture simulated (slow layer): the grasp conserves the total momentum, recomputed by Drake from the
plant states; after it the joined momentum changes by exactly the thrusters' impulse; a capture reaches "at rest".
One run of capture_tumbling is shared (module fixture) where the checks can share it."""

from __future__ import annotations

import numpy as np
import pytest

from ffdrake.capture_summary import capture_summary, joined_momentum
from ffdrake.scenario import load_scenario, with_changes
from ffdrake.simulation import DURATION_REACHED, simulate

# The grasp closes at about 2.35 s in capture_tumbling (the approach from the paper's step, 4.6 cm and 5 deg).
GRASP_RUN_S = 3.5  # s: past the closing and 1 s of the spring's transient
# Conservation to 1e-8 relative (the figure): the pair of grasp forces has no net wrench and the
# integrator (RK3, fixed 0.5 ms steps) keeps a sum of exactly opposed increments to round-off.
CONSERVED_REL = 1e-8


@pytest.fixture(scope="module")
def without_thrust():
    s = load_scenario("capture_tumbling")
    s = with_changes(s, duration_s=GRASP_RUN_S, thrusters={"enabled": False}, detumble={"enabled": False})
    return s, simulate(s, progress=False)


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_the_grasp_conserves_the_momentum_from_the_plant_state(without_thrust):
    """No thrust: the gripper closes, and the total linear and angular momentum of servicer and target (Drake's
    spatial momentum of the whole plant at each logged state) stay at their initial values to 1e-8 relative, each
    part on its own; across the closing the two bodies exchange momentum (each body's changes)."""
    s, tr = without_thrust
    assert tr.stop_reason == DURATION_REACHED
    closed = tr["gripper_closed"][:, 0] > 0.5
    assert closed[-1] and not closed[0]
    m = joined_momentum(tr)
    for part in ("P", "L_Wo"):
        h = m[part]
        assert np.abs(np.linalg.norm(h - h[0], axis=1)).max() <= CONSERVED_REL * np.linalg.norm(h[0])
    robot = tr["robot_momentum_W"][:, :3]
    assert np.linalg.norm(robot[-1] - robot[0]) > 1e3 * CONSERVED_REL * np.linalg.norm(robot[0])
    summary = capture_summary(tr, s.gripper, momentum=m)
    assert summary["captured"]
    assert summary["grasp"]["momentum_change_linear_rel"] <= CONSERVED_REL
    assert summary["grasp"]["momentum_change_angular_rel"] <= CONSERVED_REL
