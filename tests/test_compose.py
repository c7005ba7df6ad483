"""Every feature composes: a tumbling target, the camera and observer, and the base thrusters, in every
combination, with the decoupling law and with PD (49).

Structure first (each of the 16 Diagrams builds from its stages, holds the systems its features need and renders),
then the physics of each run: the total momentum of robot and target, recomputed from the plant state with Drake's
CalcSpatialMomentumInWorldAboutPoint, is conserved without thrust and changes by exactly the integrated thrust
wrench with it; and the end effector's convergence over 20 s.

The combinations start from the packaged tumbling_target_camera30hz (the thrusters fire from 0 s here). Without the
observer the camera is ideal and continuous (as in paper_sec7 and tumbling_target): a 30 Hz camera read directly
by the 2 kHz loop cannot be stable (scenario.check_camera_loop), which is what the observer is for.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from ffdrake.dynamics import adjoint_inverse_transpose
from ffdrake.scenario import STAGES, Scenario, Wiring, build_diagram, load_scenario, with_changes
from ffdrake.scenario.stages import Stage, run_stages
from ffdrake.visualize import diagram_dot

COMBINATIONS = [dict(target=t, observer=o, thrusters=th, controller=c)
                for t, o, th, c in itertools.product((False, True), (False, True), (False, True), ("decoupling", "pd"))]
IDS = ["{controller}{0}{1}{2}".format("+target" * c["target"], "+observer" * c["observer"],
                                      "+thrusters" * c["thrusters"], **c) for c in COMBINATIONS]
IDEAL_SENSORS = dict(camera={"sample_rate_hz": 0.0, "delay_s": 0.0, "position": 0.0, "angle": 0.0,
                             "linear_velocity": 0.0, "angular_velocity": 0.0}, joint_sensors={"q": 0.0, "qdot": 0.0})
# Momentum balance, relative to the initial momentum (linear and angular apart). The integrator's steps are fixed
# (RK3 at the 0.5 ms control period) and the plant's dynamics conserve the momentum exactly, so what remains is the
# rounding of ~1e5 steps: ~1e-13 measured; the thrusters' impulse (up to ~30 kg m/s, ~1e2 of the momentum) is
# integrated by the same steps.
MOMENTUM_RTOL = 1e-8
HOLD_FROM_S, HOLD_M = 8.0, 1e-4  # the EE below 0.1 mm from 8 s on (the decoupling law, every combination)
RUN_S = 20.0
CHECK_S = 1.0  # the momentum is also checked at 1 s (the thrusters fire from 0 s: ~6 kg m/s by then)


def combination(target: bool, observer: bool, thrusters: bool, controller: str, **changes) -> Scenario:
    """tumbling_target_camera30hz with the features switched as asked (thrusters firing from 0 s)."""
    ch = dict(controller=controller, observer={"enabled": observer}, thrusters={"enabled": thrusters, "start_s": 0.0})
    if not target:
        ch["target"] = {"model": ""}
    if not observer:
        ch.update(IDEAL_SENSORS)
    return with_changes(load_scenario("tumbling_target_camera30hz"), **ch, **changes)


# The combinations built in the fast layer (the rest in the slow one): each feature on and off, and each wiring
# that depends on two or three of them (thrust compensation, frames into T, the tracking estimate into T) present
# and absent, under both laws.
FAST_COMBINATIONS = {"decoupling", "decoupling+target", "decoupling+target+thrusters",
                     "decoupling+target+observer+thrusters", "pd+observer", "pd+thrusters",
                     "pd+target+observer+thrusters"}


@pytest.mark.parametrize("features", [
    pytest.param(c, id=i, marks=() if i in FAST_COMBINATIONS else (pytest.mark.slow, pytest.mark.timeout(120)))
    for c, i in zip(COMBINATIONS, IDS)])
def test_every_combination_builds_from_its_stages(features):
    st = build_diagram(combination(**features))
    names = {system.get_name() for system in st.diagram.GetSystems()}
    assert ("target_sensor" in names) == features["target"]
    assert ({"camera_frames", "observer"} <= names) == features["observer"]
    assert ("estimator" in names) == (not features["observer"])
    assert ({"momentum_manager", "thrusters", "thruster_momentum"} <= names) == features["thrusters"]
    assert ("thrust_compensation" in names) == (features["thrusters"] and features["controller"] != "pd")
    # the observer works in the fixed T: with a moving G, frames go into T and the estimate comes back to G
    assert ({"frame_in_target", "estimate_in_grasp"} <= names) == (features["target"] and features["observer"])
    # the manager works in T too: without the observer the tracking estimate is moved into T for it
    assert ("estimate_in_target" in names) == (features["target"] and features["thrusters"]
                                               and not features["observer"])
    plant, actuation = st.ffp.plant, st.ffp.plant.get_actuation_input_port().get_index()
    assert any(system is plant and i == actuation for system, i in st.diagram.connection_map())
    assert "digraph" in diagram_dot(st.diagram)


def test_feedback_linearization_composes_too():
    """FL with every feature: the tracking law's FL variant, compensated for the thrust like decoupling."""
    names = {system.get_name() for system in build_diagram(combination(True, True, True, "fl")).diagram.GetSystems()}
    assert {"target_sensor", "observer", "estimate_in_grasp", "thrust_compensation", "controller"} <= names


def test_a_stage_that_needs_what_no_stage_provided_names_both():
    s = combination(False, False, False, "decoupling")
    early_law = (next(x for x in STAGES if x.name == "law"),)
    with pytest.raises(RuntimeError, match=r"stage 'law' needs \['q', 'qdot', 'ee_pose', 'ee_twist', 'h', 'v_n'\]"):
        run_stages(Wiring(builder=None, s=s, ffp=None, start=None, hold_state=False), early_law)
    lazy = Stage("lazy", lambda s: (), lambda s: ("tau",), lambda w: None)
    with pytest.raises(RuntimeError, match=r"stage 'lazy' did not provide \['tau'\]"):
        run_stages(Wiring(builder=None, s=s, ffp=None, start=None, hold_state=False), (lazy,))


def _total_momentum(st, context, *, x0) -> np.ndarray:
    """[p; L about Wo] in W of robot and target at their Drake states x0 = (robot, target or None) (Drake)."""
    plant = st.ffp.plant
    pc = plant.GetMyMutableContextFromRoot(context)
    plant.SetPositionsAndVelocities(pc, st.ffp.instance, x0[0])
    instances = [st.ffp.instance]
    if st.ffp.target is not None:
        plant.SetPositionsAndVelocities(pc, st.ffp.target, x0[1])
        instances.append(st.ffp.target)
    h = plant.CalcSpatialMomentumInWorldAboutPoint(pc, instances, np.zeros(3))
    return np.concatenate([h.translational(), h.rotational()])


def run_combination(features: dict) -> dict:
    """20 s of one combination (or to its stop): the momentum balance at 1 s and at the last logged instant,
    relative to the initial momentum ([linear, angular, |impulse|]), and the EE error."""
    from ffdrake.simulation import simulate

    s = combination(**features, duration_s=RUN_S)
    st = build_diagram(s)
    plant = st.ffp.plant
    instances = [st.ffp.instance] + ([st.ffp.target] if st.ffp.target is not None else [])
    seen = {}  # the total momentum after every step, by time in 0.1 ms

    def on_step(plant_context):
        h = plant.CalcSpatialMomentumInWorldAboutPoint(plant_context, instances, np.zeros(3))
        seen[round(plant_context.get_time() * 1e4)] = np.concatenate([h.translational(), h.rotational()])

    traces = simulate(s, setup=st, on_step=on_step)
    # the thrust wrench's integral about To in T, logged: T is fixed, so moving it to Wo in W commutes with the integral
    G_WT = adjoint_inverse_transpose(st.X_WT.rotation().matrix(), st.X_WT.translation())
    impulse = traces["thrust_momentum"] @ G_WT.T if s.thrusters.enabled else np.zeros((len(traces.t), 6))
    h0 = _total_momentum(st, st.diagram.CreateDefaultContext(), x0=(st.x0, st.x0_target))
    residual = []
    steps = [k for k, t in enumerate(traces.t) if round(t * 1e4) in seen]  # the logged instants that ended a step
    for k in (int(np.searchsorted(traces.t, CHECK_S - 1e-9)), steps[-1]):
        d = seen[round(traces.t[k] * 1e4)] - h0 - impulse[k]
        residual.append((np.linalg.norm(d[:3]) / np.linalg.norm(h0[:3]), np.linalg.norm(d[3:]) / np.linalg.norm(h0[3:]),
                         float(np.linalg.norm(impulse[k]))))
    after = traces.t >= HOLD_FROM_S
    return dict(residual=residual, stop=traces.stop_reason, t_end=float(traces.t[-1]),
                worst_after_m=float(traces["ee_position_error_norm"][after, 0].max()) if after.any() else None,
                final_m=float(traces["ee_position_error_norm"][-1, 0]))


def run_packaged() -> dict:
    """The packaged tumbling_target_camera30hz (60 s): where it ends, and the EE's errors relative to G from 8 s on
    and from 20 s on (worst and RMS, position [m] and attitude [deg])."""
    from ffdrake.metrics import thruster_summary
    from ffdrake.simulation import simulate

    s = load_scenario("tumbling_target_camera30hz")
    traces = simulate(s)
    position = traces["ee_position_error_norm"][:, 0]
    angle = np.rad2deg(np.linalg.norm(traces["ee_orientation_error"], axis=1))
    thrusters = thruster_summary(traces, s.thrusters.isp_s, s.thrusters.start_s)
    out = dict(stop=traces.stop_reason, t_end=float(traces.t[-1]), balance=thrusters["momentum_balance_rel"])
    for start in (HOLD_FROM_S, 20.0):
        after = traces.t >= start
        out[start] = dict(position_max=float(position[after].max()), angle_max=float(angle[after].max()),
                          angle_rms=float(np.sqrt(np.mean(angle[after] ** 2))))
    return out


@pytest.fixture(scope="session")
def runs(shared):
    """runs(name): the run of one combination (by its id) or, for "packaged", the packaged composed run; each
    simulated once in the session, on the xdist worker whose test asks first (tests/conftest.py's `shared`): the
    tests of the combinations are units of work of their own, spread over the workers."""
    def get(name: str) -> dict:
        if name == "packaged":
            return shared("compose-packaged", run_packaged)
        return shared(f"compose-{name}", lambda: run_combination(COMBINATIONS[IDS.index(name)]))
    return get


@pytest.mark.slow
@pytest.mark.parametrize("name", [pytest.param(i, marks=pytest.mark.xdist_group(f"test_compose.py::{i}"))
                                  for i in IDS])
def test_momentum_is_conserved_or_changed_exactly_by_the_thrust(runs, name):
    run = runs(name)
    assert run["residual"], f"{name} stopped before {CHECK_S} s: {run['stop']}"
    for linear, angular, impulse in run["residual"]:
        assert linear < MOMENTUM_RTOL and angular < MOMENTUM_RTOL, (name, linear, angular)
    if "+thrusters" in name:
        assert run["residual"][0][2] > 1.0  # the thrusters did fire (N s): the balance is not trivially zero


@pytest.mark.slow
@pytest.mark.xdist_group("test_compose.py::every_combination")  # after the combinations' own: their runs are read
def test_the_decoupling_law_holds_in_every_combination_and_pd_does_not(runs):
    """Decoupling: below 0.1 mm from 8 s on until the run ends; without thrust the momentum carries the arm out of Q
    before 20 s, and the stop says so; with thrust it stays in Q for the 20 s. PD without thrust drifts (the
    momentum term (49) leaves uncompensated): 10 times the decoupling error at the end, at least; the thrusters,
    dumping the momentum, take that drift away: PD with thrust ends 10 times closer than PD without."""
    combinations = {name: runs(name) for name in IDS}
    summary = {name: (run["stop"], run["t_end"], run["worst_after_m"]) for name, run in combinations.items()}
    for name, run in combinations.items():
        if run["t_end"] < RUN_S - 1e-9:
            assert run["stop"].startswith("left Q"), (name, run["stop"])
        if name.startswith("decoupling"):
            assert run["worst_after_m"] is not None and run["worst_after_m"] < HOLD_M, (name, summary[name])
            assert (run["t_end"] < RUN_S - 1e-9) != ("+thrusters" in name), (name, summary[name])
        elif "+thrusters" not in name:
            assert run["final_m"] > 10 * combinations["decoupling" + name[len("pd"):]]["final_m"], (name, summary[name])
            assert run["final_m"] > 10 * combinations[name + "+thrusters"]["final_m"], (name, summary[name])


@pytest.mark.slow
@pytest.mark.xdist_group("test_compose.py::packaged")
def test_the_composed_scenario_holds_the_grasp_frame_for_a_minute(runs):
    """tumbling_target_camera30hz: the servicer's momentum managed by the thrusters keeps the arm in Q for the 60 s,
    and E holds G within 0.1 mm from 8 s on. The run's own momentum balance (the truth monitor's momentum about Wo,
    moved to T, against the thrust's integral) holds to 1e-8, as Drake's does in the combinations above. The
    attitude error is the camera's 0.05 deg noise averaged by the observer: below 0.01 deg from 20 s on and in RMS
    from 8 s on, its worst from 8 s on below 0.015 deg."""
    run = runs("packaged")
    assert run["stop"] == "duration reached" and run["t_end"] == pytest.approx(60.0), run
    assert run["balance"] < MOMENTUM_RTOL, run
    assert run[HOLD_FROM_S]["position_max"] < HOLD_M, run
    assert run[20.0]["angle_max"] < 0.01 and run[HOLD_FROM_S]["angle_rms"] < 0.01, run
    assert run[HOLD_FROM_S]["angle_max"] < 0.015, run
