"""The stages of a scenario's Diagram. build_diagram adds the plant, then runs STAGES in their order: each adds its
systems to the builder, connects them to the named ports that earlier stages provided and provides its own.

- reference: the target pose X_WT is data; a tumbling target adds the target-state input (G's pose, twist and
  acceleration, with its noise, sampling and delay), unless the target's filter estimates them;
- sensing: the joint sensors and the camera (E in T, or E relative to G), then the estimator (46)-(48), the
  camera's frames and the observer, or the servicer's navigation (star tracker, gyro, encoders) with the target's
  filter reading the camera; the truth monitor;
- law: decoupling (26), (29), (30), PD (49) or feedback linearization, with a fixed or a moving reference;
- capture: the gripper and, after the grasp, the post-capture law and the joined momentum;
- actuation: the base thrusters where enabled (the momentum manager in the fixed T, the thrust compensation), the
  switch to the post-capture law at the grasp, the torque hold of sampled control, the plant's actuation and its
  applied forces;
- logging: one logger per traced port.

A stage's `needs` and `provides` (port names, for a scenario) are data: build_diagram checks them, so a stage that
reads a port no earlier stage provided fails at once, naming both. A combination that cannot work is refused by
ffdrake.scenario.checks before any stage runs, never by a missing branch here.

Port names: `plant_state` (the whole plant's Drake state), `robot_state` (the robot's own), `target_state`; the
law's measurements `q`, `qdot`, `ee_pose`, `ee_twist` (E in T, or E relative to G) and momentum `h`, `v_n` (about
To in T, or about Go in G); `h_est`, `v_n_est` (the estimate, logged whatever the law reads); `ee_pose_T`, `h_T`
(in the fixed T, for the momentum manager, where there are thrusters); `base_pose`, `base_twist` (the navigation's
X_TB and nu_b); `truth`, `h_true`, `v_n_true`; `grasp_pose`, `grasp_twist`, `grasp_acceleration` (as the laws read
them) and `grasp_pose_now`, `grasp_twist_now` (unsampled: G at the instant a camera frame is taken);
`target_estimate` (the target's filter); `estimate_all` (the observer's or the navigation's outputs); `tau_law`,
`tau`; `thrust`, `thruster_wrench`, `thruster_impulse`, `thrust_momentum`; `gripper_status`, `grasp_wrench`,
`gripper_forces`, `ee_wrench`; `tau_detumble`, `joined_momentum` (about To in T, from the grasp: the thrust, the
angular part corrected by (J2)), `joined_momentum_rigid` ((J2), the rigid model's), `h_manager`, `h_cmd` (what the
momentum manager reads, switched at the grasp). An input port that a later stage must feed waits in
`Wiring.open_inputs` under the name of what feeds it: `wrench` (the thrust: the post-capture law's) and
`base_wrench` (the thrust and the grasp's pull: the observer's and the navigation's). A stage's reason to stop a run
(the gripper's load limits) is a `StopCheck` in `Wiring.stop_checks`.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from pydrake.multibody.plant import ExternallyAppliedSpatialForceMultiplexer
from pydrake.systems.framework import Context, DiagramBuilder, InputPort, OutputPort
from pydrake.systems.primitives import Adder, ConstantVectorSource, LogVectorOutput, ZeroOrderHold

from ffdrake.errors import ScenarioError
from ffdrake.fast import FastModel
from ffdrake.layouts import GRASP_MOTION, GRIPPER_STATUS
from ffdrake.momentum_management import MomentumGains
from ffdrake.plant import FreeFloatingPlant, paper_state_to_vector
from ffdrake.scenario.schema import Scenario
from ffdrake.scenario.start import (Start, detumble_gains, detumble_torque_limits, gripper_settings,
                                    initial_target_state, linear_target, navigation_settings, observer_settings,
                                    scenario_layout, target_filter_settings)
from ffdrake.systems import (EndEffectorCamera, FeedbackLinearizationController, GeneralizedJacobianPD,
                             JointSensors, MomentumDecouplingController, MomentumEstimator, TruthMonitor,
                             add_sampling_and_delay)
from ffdrake.systems.capture import BaseWrench, JoinedMomentumEstimate, LatchAtGrasp, add_grasp_switch
from ffdrake.systems.common import split
from ffdrake.systems.detumble import DetumbleController, JoinedMomentum, joint_torque_limits
from ffdrake.systems.frames import GraspFrameChange, MeasuredGrasp
from ffdrake.systems.gripper import Gripper
from ffdrake.systems.navigation import BaseNavigation, Gyro, StarTracker
from ffdrake.systems.observer import CameraFrames, MomentumObserver
from ffdrake.systems.target_filter import TargetFilter
from ffdrake.systems.target import (GraspCamera, TargetStateSensor, TrackingController, TrackingEstimator,
                                    TrackingTruthMonitor)
from ffdrake.systems.thrusters import ThrustCompensation, add_thrusters

MEASUREMENTS = ("q", "qdot", "ee_pose", "ee_twist")
GRASP = tuple(name for name, _ in GRASP_MOTION.fields)
THRUSTER_PORTS = ("thrust", "thruster_wrench", "thruster_impulse", "thrust_momentum")


@dataclass(frozen=True)
class StopCheck:
    """A reason to stop a run that a stage adds: check(root_context) -> what happened (one line) or None. simulate
    reads it at its own stop checks (every 1 to 10 ms of simulated time), the stop reason "KIND: WHAT at t = T s"."""

    kind: str
    check: Callable[[Context], str | None]


def grasp_load_exceeded(status: np.ndarray, max_force_N: float, max_torque_Nm: float) -> str | None:
    """What exceeds the gripper's limits in its status (layouts.GRIPPER_STATUS: the peak loads since the closing),
    or None; a limit of 0 is none."""
    force, torque = status[GRIPPER_STATUS.start("peak_force")], status[GRIPPER_STATUS.start("peak_torque")]
    if max_force_N and force > max_force_N:
        return f"|f| = {force:.4g} N > gripper.max_force_N = {max_force_N:g} N"
    if max_torque_Nm and torque > max_torque_Nm:
        return f"|t| = {torque:.4g} N m > gripper.max_torque_Nm = {max_torque_Nm:g} N m"
    return None


@dataclass
class Wiring:
    """What the stages share while a Diagram is built: the builder, the scenario, its plant and start, whether the
    plant state is held at the control rate (`hold_state`), the named ports provided so far, the input ports a
    later stage must connect, the loggers, and the estimator's workspace (the FastModel of the controller model
    that the MomentumEstimator runs on, given to the momentum law of the same model: ffdrake.fast.memo)."""

    builder: DiagramBuilder
    s: Scenario
    ffp: FreeFloatingPlant
    start: Start
    hold_state: bool
    ports: dict[str, OutputPort] = field(default_factory=dict)
    open_inputs: dict[str, list[InputPort]] = field(default_factory=dict)
    loggers: dict = field(default_factory=dict)
    stop_checks: list[StopCheck] = field(default_factory=list)
    estimator_workspace: FastModel | None = None

    def port(self, name: str) -> OutputPort:
        return self.ports[name]

    def connect(self, name: str, system, input_name: str | None = None) -> None:
        """Connect the provided port `name` to `system`'s input `input_name` (default: the same name)."""
        self.builder.Connect(self.ports[name], system.GetInputPort(input_name or name))

    def add(self, name: str, system):
        return self.builder.AddNamedSystem(name, system)

    def wait_for(self, name: str, port: InputPort) -> None:
        """Leave `port` for a later stage to connect to the port it provides as `name`."""
        self.open_inputs.setdefault(name, []).append(port)

    def feed(self, name: str, port: OutputPort) -> None:
        """Connect `port` to every input left waiting for `name`."""
        for waiting in self.open_inputs.pop(name, []):
            self.builder.Connect(port, waiting)


@dataclass(frozen=True)
class Stage:
    """One stage: its name, the ports it needs and provides for a scenario, and the function that adds it."""

    name: str
    needs: Callable[[Scenario], tuple[str, ...]]
    provides: Callable[[Scenario], tuple[str, ...]]
    add: Callable[[Wiring], None]


def _sampled(w: Wiring, system, names: tuple[str, ...], cfg, *, rate_hz: float | None = None) -> dict:
    """{name: the output port `name` of `system` behind cfg's sampling and delay (add_sampling_and_delay; rate_hz
    overrides cfg.sample_rate_hz)}."""
    rate = cfg.sample_rate_hz if rate_hz is None else rate_hz
    return {name: add_sampling_and_delay(w.builder, system.GetOutputPort(name), f"{name}_sensor", rate_hz=rate,
                                         delay_s=cfg.delay_s) for name in names}


def _noise_period(cfg) -> float:
    """The period of a sensor's noise draws [s]: its sample period where it samples, else cfg.period."""
    return 1.0 / cfg.sample_rate_hz if cfg.sample_rate_hz else cfg.period


# --- reference --------------------------------------------------------------------------------------------------

def _reference_needs(s: Scenario) -> tuple[str, ...]:
    return ("target_state",) if s.target.model else ()


def _reference_provides(s: Scenario) -> tuple[str, ...]:
    return GRASP + ("grasp_pose_now", "grasp_twist_now") if s.target.model and not s.target_filter.enabled else ()


def _add_reference(w: Wiring) -> None:
    """A tumbling target's target-state input (TargetStateSensor "target_sensor"), sampled and delayed as
    target.sensor says; with the observer or the navigation it is read at the control ticks at least (the laws'
    inputs are then held between ticks, as the estimates are). With the target's filter G's motion is estimated in
    the sensing stage instead."""
    s = w.s
    if not _reference_provides(s):
        return
    ts = s.target.sensor
    sensor = w.add("target_sensor", TargetStateSensor(
        w.start.body, noise_linear_velocity=ts.linear_velocity, noise_angular_velocity=ts.angular_velocity,
        noise_linear_acceleration=ts.linear_acceleration, noise_angular_acceleration=ts.angular_acceleration,
        bias_twist=ts.bias_twist, noise_period=_noise_period(ts), seed=s.seed))
    w.connect("target_state", sensor)
    rate = ts.sample_rate_hz or (s.control_rate_hz if s.observer.enabled or s.navigation.enabled else 0.0)
    w.ports.update(_sampled(w, sensor, GRASP, ts, rate_hz=rate))
    w.ports["grasp_pose_now"] = sensor.GetOutputPort("grasp_pose")
    w.ports["grasp_twist_now"] = sensor.GetOutputPort("grasp_twist")


# --- sensing ----------------------------------------------------------------------------------------------------

def _sensing_needs(s: Scenario) -> tuple[str, ...]:
    return ("plant_state", "robot_state") + (_reference_provides(s) + ("target_state",) if s.target.model else ())


def _sensing_provides(s: Scenario) -> tuple[str, ...]:
    estimate = ("estimate_all",) if s.observer.enabled or s.navigation.enabled else ()
    base = ("base_pose", "base_twist") if s.navigation.enabled else ()
    in_T = ("ee_pose_T", "h_T") if s.thrusters.enabled else ()
    target = GRASP + ("target_estimate",) if s.target_filter.enabled else ()
    return (MEASUREMENTS + ("h", "v_n", "h_est", "v_n_est", "truth", "h_true", "v_n_true") + estimate + base + in_T
            + target)


def _joint_sensors(w: Wiring, noise_period: float):
    js = w.s.joint_sensors
    return w.add("joint_sensors", JointSensors(
        w.start.plant_model.n, noise_q=js.q, noise_qdot=js.qdot, bias_q=js.bias_q, bias_qdot=js.bias_qdot,
        noise_period=noise_period, seed=w.s.seed))


def _camera(w: Wiring, noise_period: float):
    """The tip camera: E in T (EndEffectorCamera), or E relative to G (GraspCamera, with `target_state`)."""
    c = w.s.camera
    noise = dict(noise_position=c.position, noise_angle=c.angle, noise_linear_velocity=c.linear_velocity,
                 noise_angular_velocity=c.angular_velocity, bias_position=c.bias_position, bias_angle=c.bias_angle,
                 bias_twist=c.bias_twist, noise_period=noise_period, seed=w.s.seed)
    model = w.start.plant_model
    if w.s.target.model:
        camera = w.add("camera", GraspCamera(model, w.start.body, **noise))
        w.connect("target_state", camera)
        return camera
    return w.add("camera", EndEffectorCamera(model, w.start.X_WT, **noise))


def _add_sensing(w: Wiring) -> None:
    s = w.s
    w.ports.update(_navigated(w) if s.navigation.enabled else _observed(w) if s.observer.enabled else _estimated(w))
    model, target = w.start.plant_model, s.target.model
    truth = w.add("truth", TrackingTruthMonitor(model, w.start.body) if target else TruthMonitor(model, w.start.X_WT))
    w.connect("robot_state", truth, "plant_state")
    if target:
        w.connect("target_state", truth)
    w.ports.update(truth=truth.GetOutputPort("all"), h_true=truth.GetOutputPort("h_true"),
                   v_n_true=truth.GetOutputPort("v_n_true"))
    truth_source = s.momentum_source == "truth" and s.controller != "pd"
    w.ports["h"] = w.ports["h_true"] if truth_source else w.ports["h_est"]
    w.ports["v_n"] = w.ports["v_n_true"] if truth_source else w.ports["v_n_est"]
    if target and s.thrusters.enabled and not (s.observer.enabled or s.navigation.enabled):  # in the fixed T
        to_T = w.add("estimate_in_target", GraspFrameChange(w.start.X_WT, to="T", twist=False))
        w.connect("grasp_pose", to_T)
        w.connect("ee_pose", to_T)
        w.connect("h_est", to_T, "h")
        w.ports.update(ee_pose_T=to_T.GetOutputPort("ee_pose"), h_T=to_T.GetOutputPort("h"))
    elif not target and s.thrusters.enabled:
        w.ports.update(ee_pose_T=w.ports["ee_pose"], h_T=w.ports["h_est"])


def _estimated(w: Wiring):
    """The sensors (sampled and delayed as configured, behind a state hold where `hold_state`) and the estimator
    (46)-(48) (TrackingEstimator with a target): {port name: port}."""
    s, start = w.s, w.start
    sensed = w.port("robot_state")
    if w.hold_state:
        sampler = w.add("state_sampler", ZeroOrderHold(1.0 / s.control_rate_hz, sensed.size()))
        w.builder.Connect(sensed, sampler.get_input_port())
        sensed = sampler.get_output_port()
    joints = _joint_sensors(w, _noise_period(s.joint_sensors))
    camera = _camera(w, _noise_period(s.camera))
    measured = {**_sampled(w, joints, ("q", "qdot"), s.joint_sensors),
                **_sampled(w, camera, ("ee_pose", "ee_twist"), s.camera)}
    if s.target.model:
        estimator = w.add("estimator", TrackingEstimator(start.controller_model))
        for name in GRASP:
            w.connect(name, estimator)
    else:
        estimator = w.add("estimator", MomentumEstimator(start.controller_model))
        w.estimator_workspace = estimator.workspace
    for name, port in measured.items():
        w.builder.Connect(port, estimator.GetInputPort(name))
    for system in (joints, camera):
        w.builder.Connect(sensed, system.GetInputPort("plant_state"))
    return {**measured, "h_est": estimator.GetOutputPort("h"), "v_n_est": estimator.GetOutputPort("v_n")}


def _observed(w: Wiring):
    """The observer's chain: the encoders read at every control tick, the camera's frames at camera.sample_rate_hz
    arriving camera.delay_s late (CameraFrames), the observer (MomentumObserver, the controller's model) in the
    fixed T. With a tumbling target the camera sees E relative to G: each frame is moved into T with G's pose and
    twist at the instant it is taken (GraspFrameChange "frame_in_target", before CameraFrames), so a late frame is
    a frame of the fixed T and is re-propagated as one; the observer's estimate is moved back to G at each tick for
    the laws ("estimate_in_grasp", with G's motion as the laws read it). {port name: port}."""
    s, start = w.s, w.start
    c, f = s.camera, s.control_rate_hz
    joints = _joint_sensors(w, 1.0 / f)
    camera = _camera(w, 1.0 / c.sample_rate_hz)
    frames = w.add("camera_frames", CameraFrames(f, c.sample_rate_hz, int(round(c.delay_s * f))))
    observer = w.add("observer", MomentumObserver(start.controller_model,
                                                  observer_settings(s, start.controller_model),
                                                  wrench=_external_wrench(s)))
    for system in (joints, camera):
        w.connect("robot_state", system, "plant_state")
    frame = {name: camera.GetOutputPort(name) for name in ("ee_pose", "ee_twist")}
    if s.target.model:
        to_T = w.add("frame_in_target", GraspFrameChange(start.X_WT, to="T", momentum=False))
        w.connect("grasp_pose_now", to_T, "grasp_pose")
        w.connect("grasp_twist_now", to_T, "grasp_twist")
        for name, port in frame.items():
            w.builder.Connect(port, to_T.GetInputPort(name))
        frame = {name: to_T.GetOutputPort(name) for name in frame}
    for name, port in frame.items():
        w.builder.Connect(port, frames.GetInputPort(name))
    w.builder.Connect(frames.GetOutputPort("frame"), observer.GetInputPort("frame"))
    for name in ("q", "qdot"):
        w.builder.Connect(joints.GetOutputPort(name), observer.GetInputPort(name))
    if _external_wrench(s):  # h follows the thrust (and the grasp's pull) in the observer's propagation
        w.wait_for("base_wrench", observer.GetInputPort("wrench"))
    out = {name: observer.GetOutputPort(name) for name in MEASUREMENTS}
    out.update(h_est=observer.GetOutputPort("h"), v_n_est=observer.GetOutputPort("v_n"),
               estimate_all=observer.GetOutputPort("all"))
    if s.thrusters.enabled:  # the manager works in the fixed T, as the observer does
        out.update(ee_pose_T=out["ee_pose"], h_T=out["h_est"])
    if s.target.model:
        _estimate_in_grasp(w, out, observer.GetOutputPort("ready"))
    return out


def _external_wrench(s: Scenario) -> bool:
    """Whether a wrench from outside acts on the servicer (the thrusters', the grasp's): the observer and the
    navigation then read it (`base_wrench`)."""
    return s.thrusters.enabled or s.gripper.enabled


def _estimate_in_grasp(w: Wiring, out: dict, ready: OutputPort) -> None:
    """Move the estimate in T (`out`'s ee_pose, ee_twist, h_est) to G's current frame for the laws, with G's motion
    as the laws read it ("estimate_in_grasp"; E at G at rest and h = 0 while `ready` is 0)."""
    to_G = w.add("estimate_in_grasp", GraspFrameChange(w.start.X_WT, to="G", ready=True))
    for name in ("grasp_pose", "grasp_twist"):
        w.connect(name, to_G)
    for name in ("ee_pose", "ee_twist"):
        w.builder.Connect(out[name], to_G.GetInputPort(name))
    w.builder.Connect(out["h_est"], to_G.GetInputPort("h"))
    w.builder.Connect(ready, to_G.GetInputPort("ready"))
    out.update(ee_pose=to_G.GetOutputPort("ee_pose"), ee_twist=to_G.GetOutputPort("ee_twist"),
               h_est=to_G.GetOutputPort("h"))


def _navigated(w: Wiring):
    """The servicer's navigation (BaseNavigation: a star tracker and a gyro on the base, the encoders, the thrust)
    in the fixed T, at the control rate; with a tumbling target the estimate is moved to G for the laws, G's motion
    from the target's filter (`_target_filter`, the camera's only reader) or from the target-state input. The
    camera is not read by the servicer's estimate. {port name: port}."""
    s, start = w.s, w.start
    f, nv, n = s.control_rate_hz, s.navigation, start.plant_model.n
    st, gy = nv.star_tracker, nv.gyro
    joints = _joint_sensors(w, 1.0 / f)
    star = w.add("star_tracker", StarTracker(n, f, st.sample_rate_hz, int(round(st.delay_s * f)),
                                             noise_angle=st.angle, seed=s.seed))
    gyro = w.add("gyro", Gyro(n, noise=gy.angular_velocity, bias=gy.bias, noise_period=1.0 / f, seed=s.seed))
    navigation = w.add("navigation", BaseNavigation(start.controller_model, navigation_settings(s, start), start.X_WT,
                                                    paper_state_to_vector(start.x0), wrench=_external_wrench(s)))
    for system in (joints, star, gyro):
        w.connect("robot_state", system, "plant_state")
    for name in ("q", "qdot"):
        w.builder.Connect(joints.GetOutputPort(name), navigation.GetInputPort(name))
    w.builder.Connect(star.GetOutputPort("star_frame"), navigation.GetInputPort("star_frame"))
    w.builder.Connect(gyro.GetOutputPort("w_B"), navigation.GetInputPort("gyro"))
    if _external_wrench(s):  # h follows the thrust (and the grasp's pull) in the dead reckoning
        w.wait_for("base_wrench", navigation.GetInputPort("wrench"))
    out = {name: navigation.GetOutputPort(name) for name in MEASUREMENTS + ("base_pose", "base_twist")}
    out.update(h_est=navigation.GetOutputPort("h"), v_n_est=navigation.GetOutputPort("v_n"),
               estimate_all=navigation.GetOutputPort("all"))
    if s.thrusters.enabled:
        out.update(ee_pose_T=out["ee_pose"], h_T=out["h_est"])
    if not s.target.model:
        return out
    ready = navigation.GetOutputPort("ready")
    if s.target_filter.enabled:
        grasp = _target_filter(w, out["ee_pose"])
        w.ports.update(grasp)
        out.update(grasp)
        ready = grasp["target_ready"]
    _estimate_in_grasp(w, out, ready)
    return out


def _target_filter(w: Wiring, ee_pose_T: OutputPort) -> dict:
    """The target's filter: the camera's frames of E in G (GraspCamera) composed with the navigation's E in T into G's
    measured pose in W at the instant each is taken ("grasp_measured"), delayed as frames (CameraFrames), and the EKF
    of the target's torque-free motion (TargetFilter). {port name: port}: G's estimated motion (GRASP), its ready flag
    and the filter's estimate for logging."""
    s, start = w.s, w.start
    c, f = s.camera, s.control_rate_hz
    camera = _camera(w, 1.0 / c.sample_rate_hz)
    w.connect("robot_state", camera, "plant_state")
    measured = w.add("grasp_measured", MeasuredGrasp(start.X_WT))
    w.builder.Connect(ee_pose_T, measured.GetInputPort("ee_pose_T"))
    w.builder.Connect(camera.GetOutputPort("ee_pose"), measured.GetInputPort("ee_pose_G"))
    frames = w.add("camera_frames", CameraFrames(f, c.sample_rate_hz, int(round(c.delay_s * f))))
    w.builder.Connect(measured.GetOutputPort("grasp_pose"), frames.GetInputPort("ee_pose"))
    w.builder.Connect(camera.GetOutputPort("ee_twist"), frames.GetInputPort("ee_twist"))
    tf = w.add("target_filter", TargetFilter(start.body, target_filter_settings(s),
                                             initial_target_state(s, start.body, start.X_WT)))
    w.builder.Connect(frames.GetOutputPort("frame"), tf.GetInputPort("frame"))
    out = {name: tf.GetOutputPort(name) for name in GRASP}
    out.update(target_ready=tf.GetOutputPort("ready"), target_estimate=tf.GetOutputPort("estimate"))
    return out


# --- law --------------------------------------------------------------------------------------------------------

def _law_needs(s: Scenario) -> tuple[str, ...]:
    return MEASUREMENTS + (() if s.controller == "pd" else ("h", "v_n")) + (GRASP if s.target.model else ())


def _add_law(w: Wiring) -> None:
    s, start = w.s, w.start
    model, gains = start.controller_model, start.gains
    target = linear_target(model, start.x0, start.X_WT, gains) if s.controller == "fl" else None
    # the estimator's workspace where it is of the law's model: the law starts from the estimator's terms
    shared = w.estimator_workspace
    shared = shared if shared is not None and shared.model is model else None
    if s.target.model:
        law = TrackingController(model, gains, s.controller, target=target)
    elif s.controller == "decoupling":
        law = MomentumDecouplingController(model, gains, workspace=shared)
    elif s.controller == "fl":
        law = FeedbackLinearizationController(model, gains, target, workspace=shared)
    else:
        law = GeneralizedJacobianPD(model, gains)
    controller = w.add("controller", law)
    for name in _law_needs(s):
        w.connect(name, controller)
    w.ports["tau_law"] = controller.GetOutputPort("tau")


# --- capture ----------------------------------------------------------------------------------------------------

def _capture_needs(s: Scenario) -> tuple[str, ...]:
    return ("q", "qdot", "base_pose", "base_twist", "h_T", "grasp_pose", "grasp_twist") if s.detumble.enabled else ()


def _capture_provides(s: Scenario) -> tuple[str, ...]:
    gripper = ("gripper_status", "grasp_wrench", "gripper_forces", "ee_wrench") if s.gripper.enabled else ()
    return gripper + (("tau_detumble", "h_manager", "h_cmd", "joined_momentum", "joined_momentum_rigid")
                      if s.detumble.enabled else ())


def _add_capture(w: Wiring) -> None:
    """The gripper (its forces go to the plant beside the thrusters', in the actuation stage) and, with detumble,
    the post-capture law (DetumbleController: the joints held where they were at the grasp, LatchAtGrasp) and the
    joined momentum, with the switches the actuation stage reads: the momentum manager's h and h_cmd become the
    joined momentum and zero at the grasp ("manager_momentum", "manager_command")."""
    s, start = w.s, w.start
    if not s.gripper.enabled:
        return
    plant, n = w.ffp.plant, start.plant_model.n
    gripper = w.add("gripper", Gripper(w.ffp, start.plant_model,
                                       plant.GetFrameByName(s.target.grasp_frame, w.ffp.target),
                                       gripper_settings(s)))
    w.builder.Connect(plant.get_state_output_port(), gripper.GetInputPort("plant_state"))
    status = gripper.GetOutputPort("status")
    g = s.gripper
    if g.max_force_N or g.max_torque_Nm:
        w.stop_checks.append(StopCheck("grasp load", lambda root: grasp_load_exceeded(
            status.Eval(gripper.GetMyContextFromRoot(root)), g.max_force_N, g.max_torque_Nm)))
    w.ports.update(gripper_status=status, grasp_wrench=gripper.GetOutputPort("grasp_wrench"),
                   gripper_forces=gripper.GetOutputPort("spatial_forces"))
    w.ports["ee_wrench"] = gripper.GetOutputPort("ee_wrench")
    if s.control_rate_hz > 0:  # the wrist sensor read at the control ticks
        wrist = w.add("wrist_sensor", ZeroOrderHold(1.0 / s.control_rate_hz, 6))
        w.connect("ee_wrench", wrist, "u")
        w.ports["ee_wrench"] = wrist.get_output_port()
    if "base_wrench" in w.open_inputs:  # the grasp's pull on the servicer, for its estimate
        on_base = w.add("base_wrench", BaseWrench(start.controller_model))
        w.connect("q", on_base)
        w.connect("ee_wrench", on_base)
        if s.thrusters.enabled:
            w.wait_for("wrench", on_base.GetInputPort("thrust"))
        else:
            no_thrust = w.add("no_thrust", ConstantVectorSource(np.zeros(6)))
            w.builder.Connect(no_thrust.get_output_port(), on_base.GetInputPort("thrust"))
        w.feed("base_wrench", on_base.GetOutputPort("wrench"))
    if not s.detumble.enabled:
        return
    closed = GRIPPER_STATUS.start("closed")
    grasp = w.add("gripper_status_parts", split("status", list(GRIPPER_STATUS.fields)))
    w.builder.Connect(status, grasp.GetInputPort("status"))
    hold = w.add("joints_at_grasp", LatchAtGrasp(n, status.size(), closed, s.control_rate_hz))
    w.connect("q", hold, "value")
    w.builder.Connect(status, hold.GetInputPort("status"))
    model = start.controller_model
    law = w.add("detumble_controller", DetumbleController(
        model, detumble_torque_limits(s, joint_torque_limits(w.ffp)), detumble_gains(s)))
    rigid = w.add("joined_momentum_rigid", JoinedMomentum(model, start.body))  # (J2), logged beside the estimate
    for name in ("q", "qdot", "base_pose", "base_twist"):
        w.connect(name, law)
        w.connect(name, rigid)
    w.builder.Connect(grasp.GetOutputPort("pose_at_close"), rigid.GetInputPort("grasp"))
    joined = w.add("joined_momentum", JoinedMomentumEstimate(start.body, start.X_WT, status.size(), closed,
                                                             s.control_rate_hz, s.detumble.correction_time_s))
    w.builder.Connect(status, joined.GetInputPort("status"))
    w.builder.Connect(rigid.GetOutputPort("h"), joined.GetInputPort("h_rigid"))
    w.builder.Connect(rigid.GetOutputPort("com"), joined.GetInputPort("com"))
    for name, port in (("h", "h_T"), ("grasp_pose", "grasp_pose"), ("grasp_twist", "grasp_twist"),
                       ("base_pose", "base_pose")):
        w.connect(port, joined, name)
    w.wait_for("wrench", joined.GetInputPort("wrench"))
    w.connect("ee_wrench", law)
    w.builder.Connect(hold.GetOutputPort("value"), law.GetInputPort("q_hold"))
    w.wait_for("wrench", law.GetInputPort("wrench"))
    h_cmd = s.thrusters.h_cmd or [0.0] * 6
    before = w.add("servicer_momentum_command", ConstantVectorSource(np.asarray(h_cmd, dtype=float)))
    after = w.add("joined_momentum_command", ConstantVectorSource(np.zeros(6)))
    w.ports.update(
        tau_detumble=law.GetOutputPort("tau"), joined_momentum=joined.GetOutputPort("h"),
        joined_momentum_rigid=rigid.GetOutputPort("h"),
        h_manager=add_grasp_switch(w.builder, "manager_momentum", status, closed, w.port("h_T"),
                                   joined.GetOutputPort("h")),
        h_cmd=add_grasp_switch(w.builder, "manager_command", status, closed, before.get_output_port(),
                               after.get_output_port()))


# --- actuation --------------------------------------------------------------------------------------------------

def _actuation_needs(s: Scenario) -> tuple[str, ...]:
    return ("tau_law",) + (("q", "ee_pose_T", "h_T") if s.thrusters.enabled else ())


def _actuation_provides(s: Scenario) -> tuple[str, ...]:
    return ("tau",) + (THRUSTER_PORTS if s.thrusters.enabled else ())


def _add_actuation(w: Wiring) -> None:
    """The thrusters (their manager on the measurements in the fixed T, or on what the capture stage's switches
    pass), the thrust compensation of the laws with momentum, the switch to the post-capture law at the grasp, the
    torque hold (sampled control, unless the state is held or the estimate is), the plant's actuation input and
    its applied forces (the thrusters' and the gripper's)."""
    s, start, n = w.s, w.start, w.start.plant_model.n
    tau = w.port("tau_law")
    forces = [w.port("gripper_forces")] if "gripper_forces" in w.ports else []
    if s.thrusters.enabled:
        th = s.thrusters
        commanded = "h_cmd" in w.ports
        ports = add_thrusters(w.builder, w.ffp, start.controller_model, scenario_layout(s),
                              MomentumGains(k_linear=th.k_linear, k_angular=th.k_angular), start.X_WT,
                              h_cmd=th.h_cmd or (0.0,) * 6, start_s=th.start_s, rate_hz=th.rate_hz,
                              h_cmd_port=commanded)
        h = "h_manager" if "h_manager" in w.ports else "h_T"
        for name, port in (("q", "q"), ("ee_pose", "ee_pose_T"), ("h", h)) + ((("h_cmd", "h_cmd"),) if commanded
                                                                            else ()):
            w.connect(port, ports.manager, name)
        forces.insert(0, ports.spatial_forces)
        w.feed("wrench", ports.wrench)
        w.feed("base_wrench", ports.wrench)  # no grasp: the thrust is all that acts on the servicer
        w.ports.update(thrust=ports.thrust, thruster_wrench=ports.wrench, thruster_impulse=ports.impulse,
                       thrust_momentum=ports.thrust_momentum)
        if th.compensate and s.controller != "pd":
            compensation = w.add("thrust_compensation", ThrustCompensation(start.controller_model))
            w.connect("q", compensation)
            w.builder.Connect(ports.wrench, compensation.GetInputPort("wrench"))
            total = w.add("torque_sum", Adder(2, n))
            w.builder.Connect(tau, total.get_input_port(0))
            w.builder.Connect(compensation.GetOutputPort("tau"), total.get_input_port(1))
            tau = total.get_output_port()
    if "tau_detumble" in w.ports:
        tau = add_grasp_switch(w.builder, "law_at_grasp", w.port("gripper_status"), GRIPPER_STATUS.start("closed"),
                               tau, w.port("tau_detumble"))
    if len(forces) > 1:
        mux = w.add("applied_forces", ExternallyAppliedSpatialForceMultiplexer(len(forces)))
        for i, port in enumerate(forces):
            w.builder.Connect(port, mux.get_input_port(i))
        forces = [mux.get_output_port()]
    if forces:
        w.builder.Connect(forces[0], w.ffp.plant.get_applied_spatial_force_input_port())
    if s.control_rate_hz > 0 and not w.hold_state and not (s.observer.enabled or s.navigation.enabled):
        hold = w.add("torque_hold", ZeroOrderHold(1.0 / s.control_rate_hz, n))
        w.builder.Connect(tau, hold.get_input_port())
        tau = hold.get_output_port()
    w.builder.Connect(tau, w.ffp.plant.get_actuation_input_port())
    w.ports["tau"] = tau


# --- logging ----------------------------------------------------------------------------------------------------

def logged_ports(s: Scenario) -> tuple[tuple[str, str], ...]:
    """(logger name, port name) of every logger, in order (layouts.logged_signals gives their layouts)."""
    out = (("state", "plant_state"), ("truth", "truth"), ("h_est", "h_est"), ("v_n", "v_n_est"), ("tau", "tau"))
    if s.observer.enabled:
        out += (("observer", "estimate_all"),)
    if s.navigation.enabled:
        out += (("navigation", "estimate_all"),)
    if s.target_filter.enabled:
        out += (("target_filter", "target_estimate"), ("grasp_pose_est", "grasp_pose"))
    if s.thrusters.enabled:
        out += tuple((name, name) for name in THRUSTER_PORTS)
    if s.gripper.enabled:
        out += (("gripper", "gripper_status"), ("grasp_wrench", "grasp_wrench"))
    if s.detumble.enabled:
        out += (("joined_momentum", "joined_momentum"), ("joined_momentum_rigid", "joined_momentum_rigid"))
    return out


def _add_logging(w: Wiring) -> None:
    """One LogVectorOutput ("log_NAME") per logged port, at publish_period_s."""
    for name, port in logged_ports(w.s):
        w.loggers[name] = LogVectorOutput(w.port(port), w.builder, w.s.publish_period_s)
        w.loggers[name].set_name(f"log_{name}")


STAGES = (
    Stage("reference", _reference_needs, _reference_provides, _add_reference),
    Stage("sensing", _sensing_needs, _sensing_provides, _add_sensing),
    Stage("law", _law_needs, lambda s: ("tau_law",), _add_law),
    Stage("capture", _capture_needs, _capture_provides, _add_capture),
    Stage("actuation", _actuation_needs, _actuation_provides, _add_actuation),
    Stage("logging", lambda s: tuple(port for _, port in logged_ports(s)), lambda s: (), _add_logging),
)


def run_stages(w: Wiring, stages=STAGES) -> None:
    """Run the stages in order, checking that each finds what it needs and provides what it declares, and that no
    input port is left open at the end (a wiring bug: it names the stage and the ports)."""
    for stage in stages:
        missing = [name for name in stage.needs(w.s) if name not in w.ports]
        if missing:
            raise RuntimeError(f"stage {stage.name!r} needs {missing}, which no earlier stage provided")
        stage.add(w)
        absent = [name for name in stage.provides(w.s) if name not in w.ports]
        if absent:
            raise RuntimeError(f"stage {stage.name!r} did not provide {absent}")
    if w.open_inputs:
        raise RuntimeError(f"input ports left unconnected after the stages: {sorted(w.open_inputs)}")


def check_hold_state(s: Scenario, hold_state: bool) -> None:
    """Refuse a held plant state where the sensors cannot read one."""
    if not hold_state:
        return
    if s.control_rate_hz <= 0:
        raise ScenarioError("scenario: the plant state can be held only with control_rate_hz > 0.")
    if s.observer.enabled:
        raise ScenarioError("scenario: with observer.enabled the sensors read the plant at the control ticks; the "
                            "plant state is not held.")
    if s.target.model:
        raise ScenarioError("scenario: with a tumbling target (target.model) the torque is held, not the plant "
                            "state (the camera reads the target's state too).")
