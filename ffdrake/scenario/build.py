"""build_diagram: the plant, then the stages (ffdrake.scenario.stages), into the Setup a run starts from."""

from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform
from pydrake.systems.framework import Diagram, DiagramBuilder

from ffdrake import dynamics as dy
from ffdrake.layouts import traced_signals
from ffdrake.plant import FreeFloatingPlant, add_free_floating_plant, paper_state_to_vector
from ffdrake.scenario.checks import check_capture, check_sampling, check_start, validate
from ffdrake.scenario.schema import Scenario
from ffdrake.scenario.stages import Wiring, check_hold_state, run_stages
from ffdrake.scenario.start import initial_target_state, model_options, scenario_start
from ffdrake.target import TargetBody


@dataclass
class Setup:
    """What `build_diagram` made: the diagram, its plant, the initial plant state and named handles. `loggers`:
    name -> VectorLogSink; `signals`: logger name -> the named signals it records, [(name, first entry, size)].
    x0: the robot's initial state; with a tumbling target, x0_target its initial state and target its TargetBody
    (X_WT is then G's initial pose). stop_checks: the stages' reasons to stop a run (stages.StopCheck)."""

    diagram: Diagram
    ffp: FreeFloatingPlant
    plant_model: dy.RobotModel
    controller_model: dy.RobotModel
    x0: np.ndarray
    X_WT: RigidTransform
    loggers: dict
    signals: dict
    scenario: Scenario
    x0_target: np.ndarray | None = None
    target: TargetBody | None = None
    stop_checks: tuple = ()


def build_diagram(s: Scenario, *, controller_model: dy.RobotModel | None = None,
                  sample_state: bool | None = None, target_model_text: str | None = None) -> Setup:
    """The Diagram of a scenario: the plant (continuous, zero gravity, with the tumbling target where there is
    one), then the stages reference, sensing, law, actuation and logging (ffdrake.scenario.stages; Setup.signals
    says what each logger records).

    `controller_model` overrides the controller's, estimator's and observer's numeric model (robustness studies:
    ffdrake.campaign.perturbation.perturbed_robot_model); the plant keeps the scenario's. `sample_state`: sample
    the plant state rather than hold the torque (see `holds_state`; None = where they are the same loop; True on
    request, for a test of their agreement). `target_model_text`: the plant's
    target (SDF text) instead of s.target.model's, e.g. with a perturbed inertia; the target filter and the laws
    keep s.target.model's body."""
    validate(s)
    if target_model_text is not None and not s.target.model:
        raise ValueError("build_diagram: target_model_text needs a scenario with a target (target.model).")
    builder = DiagramBuilder()
    ffp = add_free_floating_plant(builder, s.model, ee_frame=s.ee_frame, target=s.target.model or None,
                                  target_text=target_model_text, options=model_options(s))
    plant = ffp.plant
    plant.set_name("plant")
    start = scenario_start(s, controller_model=controller_model)
    check_start(s, start.x0)
    x0_target = initial_target_state(s, start.body, start.X_WT) if s.target.model else None
    check_capture(s, ffp, paper_state_to_vector(start.x0), x0_target, start.X_WT)
    check_sampling(s, start.controller_model, start.x0, start.gains)
    hold_state = holds_state(s) if sample_state is None else sample_state
    check_hold_state(s, hold_state)
    w = Wiring(builder=builder, s=s, ffp=ffp, start=start, hold_state=hold_state)
    w.ports["plant_state"] = plant.get_state_output_port()
    w.ports["robot_state"] = ffp.robot_state_port()
    if s.target.model:
        w.ports["target_state"] = plant.get_state_output_port(ffp.target)
    run_stages(w)
    n, r = start.plant_model.n, start.plant_model.r
    m = w.ports["thrust"].size() if s.thrusters.enabled else 0
    signals = traced_signals(n, r, thrusters=m, observer=s.observer.enabled, target=bool(s.target.model),
                             navigation=s.navigation.enabled, target_filter=s.target_filter.enabled,
                             gripper=s.gripper.enabled, detumble=s.detumble.enabled)
    diagram = builder.Build()
    diagram.set_name(f"ffdrake_{s.controller}" + ("_tumbling" if s.target.model else ""))
    return Setup(diagram=diagram, ffp=ffp, plant_model=start.plant_model, controller_model=start.controller_model,
                 x0=paper_state_to_vector(start.x0), X_WT=start.X_WT, loggers=w.loggers, signals=signals,
                 scenario=s, x0_target=x0_target, target=start.body, stop_checks=tuple(w.stop_checks))


def holds_state(s: Scenario) -> bool:
    """Whether build_diagram samples the plant state at the control rate (a ZeroOrderHold `state_sampler` in front
    of the sensors, the torque driving the plant directly) instead of holding the torque (`torque_hold`).

    Both are the same sampled-data loop, tau(t) = law(x(t_k)) on [t_k, t_k+1), when every measurement is a
    time-invariant function of the plant state: sensors without their own sampling, delay or noise (biases are
    fine), and the momentum from the estimator (or the PD law); a test checks that their traces agree. Holding the
    state is cheaper: the integrator's stages change the continuous state 3 times a step, and with the sensors
    downstream of the hold they no longer invalidate the whole measurement chain (Drake's dependency tracking).
    Never with the observer (it reads the plant at the control ticks itself) or a tumbling target (the camera reads
    the target's state too)."""
    if s.control_rate_hz <= 0 or s.observer.enabled or s.target.model:
        return False
    js, c = s.joint_sensors, s.camera
    noise = (js.q, js.qdot, c.position, c.angle, c.linear_velocity, c.angular_velocity)
    return (not js.sample_rate_hz and not c.sample_rate_hz and not any(noise)
            and (s.controller == "pd" or s.momentum_source == "estimator"))
