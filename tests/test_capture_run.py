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
    assert summary["grasp"]["momentum_balance_linear_rel"] <= CONSERVED_REL
    assert summary["grasp"]["momentum_balance_angular_rel"] <= CONSERVED_REL


# capture_tumbling shortened: the thrusters from 2.5 s bring the joined momentum below 1 % by about 10 s.
DETUMBLE_RUN_S = 12.0  # s
# The balance of the joined momentum after the grasp against the thrusters' integrated wrench (1e-8, the issue's):
# the grasp's and the joints' forces are internal; both sides are integrated by the same RK3 steps.
BALANCE_REL = 1e-8


@pytest.fixture(scope="module")
def short_capture():
    s = with_changes(load_scenario("capture_tumbling"), duration_s=DETUMBLE_RUN_S)
    tr = simulate(s, progress=False)
    return s, tr, capture_summary(tr, s.gripper, isp_s=s.thrusters.isp_s)


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_a_short_capture_grasps_and_reaches_rest(short_capture):
    """Captured and at rest within the run: the joined linear momentum and the angular momentum about the joined CoM
    below 1 % of their values at the grasp from then on; E at G within the gripper's tolerances and moving
    relative to it by less than 1 mm/s at the end; the arm in Q throughout; the joint torques within their limits."""
    s, tr, c = short_capture
    assert tr.stop_reason == DURATION_REACHED
    assert c["captured"] and c["detumbled"]
    phases = c["phases"]
    assert phases["approach"] < phases["synchronize"] <= phases["grasp"] < phases["detumble"] < phases["at rest"]
    assert c["detumble"]["momentum_left_linear_rel"] < 0.01
    assert c["detumble"]["momentum_left_angular_rel"] < 0.01
    assert c["final_relative_speed_mm_s"] < 1.0
    assert c["final_error_mm"] < s.gripper.position_mm
    assert c["sigma_min_min"] > s.sigma_0
    assert max(c["detumble"]["peak_joint_torque_Nm"]) < 1e3  # far below the model's 1e6 N m efforts


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_after_the_grasp_the_momentum_changes_by_the_thrust_impulse(short_capture):
    """From the grasp on, the joined momentum about To in T (Drake, from the plant states) changes by the thrusters'
    integrated wrench about To, to 1e-8 of its value at the grasp; and the thrusters did change it (by most of it)."""
    s, tr, c = short_capture
    assert c["detumble"]["momentum_balance_rel"] <= BALANCE_REL
    m = joined_momentum(tr)
    k0 = int(np.searchsorted(tr.t, c["phases"]["detumble"]))
    given = tr["thrust_momentum"][-1] - tr["thrust_momentum"][k0]
    assert np.linalg.norm(given) > 0.9 * np.linalg.norm(m["h_T"][k0])


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_a_grasp_load_above_the_limit_stops_the_run_and_keeps_its_traces():
    """gripper.max_force_N of 1 N (the grasp of capture_tumbling loads it by several N): the run stops at the first
    stop check after the closing whose peak force exceeds it, "grasp load: |f| = F N > gripper.max_force_N = 1 N at
    t = T s", with F > 1 N the gripper's own peak, T after the closing and within 2 check periods (10 ms each far
    from Q's edge) of it, and the traces kept up to T."""
    s = with_changes(load_scenario("capture_tumbling"), duration_s=GRASP_RUN_S, gripper={"max_force_N": 1.0})
    tr = simulate(s, progress=False)
    assert tr.stop_reason.startswith("grasp load: |f| = ") and "> gripper.max_force_N = 1 N at t = " in tr.stop_reason
    force = float(tr.stop_reason.split("|f| = ")[1].split(" N")[0])
    assert force > 1.0
    t_close = float(tr["gripper_close_time"][-1, 0])
    assert t_close < tr.t_stop < t_close + 0.1
    assert tr.t[-1] <= tr.t_stop and tr.t[-1] > t_close - 0.1 and np.all(np.isfinite(tr["q"]))
