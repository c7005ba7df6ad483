"""Scenarios as data (YAML through `yaml_load_typed`) and the Diagram that runs one."""


import dataclasses
import functools
import math
import warnings
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np
from pydrake.common.yaml import yaml_dump, yaml_load, yaml_load_typed
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.systems.analysis import GetIntegrationSchemes
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import Adder, LogVectorOutput, ZeroOrderHold

from ffdrake import dynamics as dy
from ffdrake.controllers import Gains, LinearTarget, Measurements
from ffdrake.errors import ModelError, ScenarioError
from ffdrake.layouts import traced_signals
from ffdrake.models import absolute_model, model_path, target_path
from ffdrake.momentum_management import MomentumGains
from ffdrake.sampled_loop import roll_loop_radius, sampling_stability_ratio
from ffdrake.plant import FreeFloatingPlant, PaperState, add_free_floating_plant, paper_state_to_vector, robot_model
from ffdrake.systems import (EndEffectorCamera, FeedbackLinearizationController, GeneralizedJacobianPD,
                             JointSensors, MomentumDecouplingController, MomentumEstimator, TruthMonitor,
                             add_sampling_and_delay)
from ffdrake.systems.thrusters import ThrusterPorts, ThrustCompensation, add_thrusters
from ffdrake.thrusters import LAYOUTS, ThrusterLayout, layout_named

MODEL_KEYS = ("model", "controller_model")  # the scenario's model files ("" for controller_model = the plant's)
CONTROLLERS = ("decoupling", "pd", "fl")
MOMENTUM_SOURCES = ("estimator", "truth")
# Bounds on dt * lambda_max(M^-1 D) of a sampled loop: refused at or above MAX (1 kHz with the paper's D_r gives
# 2.0 and diverges), warned above WARN (2 kHz gives 1.0 and is clean).
MAX_SAMPLING_RATIO = 1.5
WARN_SAMPLING_RATIO = 1.05
# Drake's schemes without an error estimate: they take fixed steps of max_step_s (no target accuracy).
FIXED_STEP_INTEGRATORS = ("explicit_euler", "runge_kutta2", "semi_explicit_euler")


@dataclass
class GainsConfig:
    """Gains of (17)/(30)/(49). Args:
        K_t: translational stiffness [N/m]. K_r: rotational stiffness [N m/rad].
        D_t: translational damping [N s/m]. D_r: rotational damping [N m s/rad].
        D_n: null-space damping [N m s/rad] on v_n (the redundant joints' rate, see dynamics.nullspace_basis).
    """

    K_t: float = 165.0  # N/m
    K_r: float = 20.0  # N m/rad
    D_t: float = 175.0  # N s/m
    D_r: float = 20.0  # N m s/rad
    D_n: float = 40.0  # N m s/rad


@dataclass
class CameraConfig:
    """The end-effector camera: white Gaussian noise (per axis), bias, sampling and transport delay. Args:
        position [m], angle [rad], linear_velocity [m/s], angular_velocity [rad/s]: noise standard deviations.
        bias_position [m] (in T), bias_angle [rad] (rotation vector in E), bias_twist [m/s, rad/s] (6): biases.
        sample_rate_hz: 0 = continuous; else a zero-order hold at that rate (and the noise is drawn per sample).
        delay_s: transport delay [s], a whole number of samples. period: noise sample period when continuous [s].
    """

    position: float = 0.0  # m
    angle: float = 0.0  # rad
    linear_velocity: float = 0.0  # m/s
    angular_velocity: float = 0.0  # rad/s
    bias_position: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # m
    bias_angle: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # rad
    bias_twist: list[float] = field(default_factory=lambda: [0.0] * 6)  # m/s, rad/s
    sample_rate_hz: float = 0.0  # Hz
    delay_s: float = 0.0  # s
    period: float = 1e-3  # s


@dataclass
class JointSensorConfig:
    """The joint encoders and rate sensors. Args:
        q [rad], qdot [rad/s]: noise standard deviations. bias_q [rad], bias_qdot [rad/s]: biases (all joints).
        sample_rate_hz, delay_s, period: as CameraConfig.
    """

    q: float = 0.0  # rad
    qdot: float = 0.0  # rad/s
    bias_q: float = 0.0  # rad
    bias_qdot: float = 0.0  # rad/s
    sample_rate_hz: float = 0.0  # Hz
    delay_s: float = 0.0  # s
    period: float = 1e-3  # s


@dataclass
class TargetSensorConfig:
    """The target-state input: G's pose, twist and acceleration relative to the inertial frame as the controller
    reads them (the truth by default). White noise (standard deviations, per axis) on the twist V_G and the
    acceleration A_G (body frame G) and a bias on the twist; sampling and transport delay. Args:
        linear_velocity [m/s], angular_velocity [rad/s], linear_acceleration [m/s^2], angular_acceleration
        [rad/s^2]: noise. bias_twist [m/s, rad/s] (6): a bias on the twist. sample_rate_hz, delay_s, period: as
        CameraConfig.
    """

    linear_velocity: float = 0.0  # m/s
    angular_velocity: float = 0.0  # rad/s
    linear_acceleration: float = 0.0  # m/s^2
    angular_acceleration: float = 0.0  # rad/s^2
    bias_twist: list[float] = field(default_factory=lambda: [0.0] * 6)  # m/s, rad/s
    sample_rate_hz: float = 0.0  # Hz
    delay_s: float = 0.0  # s
    period: float = 1e-3  # s


@dataclass
class TargetConfig:
    """A tumbling target (issue 15): the target becomes a second free body whose grasp frame G the end effector
    must reach and hold; G starts at the paper's target pose (target_dp_cm, target_dphi_deg). Args:
        model: "" = no target body (T fixed in inertial space, as in the paper); else a packaged target
            (`target_satellite`) or an SDF file (in a scenario file, relative to its folder) of one link.
        grasp_frame: the name of G in the target's model.
        rate_deg_s: the initial tumble rate [deg/s]. axis: its axis in the target's body frame (normalised; a
            non-principal axis nutates). com_velocity_mm_s: the target CoM's initial velocity in W [mm/s].
        sensor: the target-state input's noise, bias, rate and delay (TargetSensorConfig).
    """

    model: str = ""
    grasp_frame: str = "grasp"
    rate_deg_s: float = 0.0  # deg/s
    axis: list[float] = field(default_factory=lambda: [1.0, 0.6, 0.3])  # in the target's body frame
    com_velocity_mm_s: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # mm/s
    sensor: TargetSensorConfig = field(default_factory=TargetSensorConfig)


@dataclass
class ThrusterConfig:
    """Base thrusters that dump the momentum (ffdrake.thrusters, ffdrake.momentum_management). Args:
        enabled: add the thrusters (off: the paper's free-floating plant).
        compensate: the arm's law cancels the thrust (controllers.thrust_compensation, from (28) with h-dot != 0);
            False: the naive variant, the paper's law unchanged (h-dot = 0 assumed).
        layout: the thruster layout (thrusters.LAYOUTS). size_m: the base cube's side [m] (Table I). lever_m: the
            thrusters' offset on a face [m] (0 = 0.4 size_m). f_max_N: the largest thrust of each [N].
        start_s: when the dumping starts [s] (the first command sample at or after it). rate_hz: the command rate.
        k_linear, k_angular: K_h of the momentum law [1/s]. h_cmd: the commanded momentum about To in T
            [kg m/s (3); kg m^2/s (3)] (empty = zero). isp_s: the specific impulse of the propellant [s].
    """

    enabled: bool = False
    compensate: bool = True
    layout: str = "faces12"
    size_m: float = 1.17  # m
    lever_m: float = 0.0  # m (0 = 0.4 size_m)
    f_max_N: float = 10.0  # N
    start_s: float = 0.0  # s
    rate_hz: float = 10.0  # Hz
    k_linear: float = 1.0  # 1/s
    k_angular: float = 1.0  # 1/s
    h_cmd: list[float] = field(default_factory=list)  # kg m/s, kg m^2/s
    isp_s: float = 220.0  # s (hydrazine)


@dataclass
class ObserverConfig:
    """The momentum-aware observer (ffdrake.observer; docs/observer.md): when enabled, the controllers read its
    estimate at the control rate instead of the sensors and (46)-(48). The camera's rate and latency are
    camera.sample_rate_hz and camera.delay_s (a whole number of control periods); the encoders are read at every
    control tick. Args:
        enabled: use the observer (needs control_rate_hz > 0 and camera.sample_rate_hz > 0).
        position_std [m], angle_std [rad]: the camera noise the filter assumes (0 = the camera's own, camera.position
            and camera.angle); the encoder and twist noise it assumes are the sensors' own.
        pose_random_walk: [position m/sqrt(s), angle rad/sqrt(s)]: process noise on the base pose (model error).
        momentum_random_walk: [linear kg m/s/sqrt(s), angular kg m^2/s/sqrt(s)]: process noise on h (0 = conserved).
        initial_momentum_std: [linear kg m/s, angular kg m^2/s]: added to h's initial covariance.
    """

    enabled: bool = False
    position_std: float = 0.0  # m
    angle_std: float = 0.0  # rad
    pose_random_walk: list[float] = field(default_factory=lambda: [0.0, 0.0])  # m/sqrt(s), rad/sqrt(s)
    momentum_random_walk: list[float] = field(default_factory=lambda: [0.0, 0.0])  # kg m/s/sqrt(s), kg m^2/s/sqrt(s)
    initial_momentum_std: list[float] = field(default_factory=lambda: [0.0, 0.0])  # kg m/s, kg m^2/s


@dataclass
class Scenario:
    """One run. Args:
        model: the plant's model: a packaged name (`free_floating_7dof` / `free_floating_6dof`) or an SDF or URDF
            file (in a scenario file, relative to that file's folder; load_scenario makes it absolute).
        controller_model: the same for the controller's and estimator's own model ("" = the plant's).
        q0_deg: initial joint angles [deg]. qdot0_deg_s: initial joint rates [deg/s] (empty = zero).
        base_linear_velocity_mm_s, base_angular_velocity_deg_s: initial base body twist [v_b; w_b] in B.
        base_momentum: if not empty, the initial momentum about B in B [h_bt (kg m/s); h_br (kg m^2/s)]; the
            base twist is then solved from (4) for the given joint rates (and the two fields above are ignored).
        momentum_scale: multiplies the initial base twist (or base_momentum) (0 = no momentum for zero rates).
        target_dp_cm: target position step from the initial EE position, in the world frame [cm].
        target_dphi_deg: target rotation step, roll-pitch-yaw about world axes through the EE [deg].
        gains: see GainsConfig. controller: "decoupling", "pd" (49) or "fl" (exact feedback linearization).
        momentum_source: where the decoupling (and fl) controller gets h and v_n: "estimator" (46)-(48) or "truth".
        control_rate_hz: 0 for continuous control, else the controller's sample rate (a zero-order hold on the plant
            state it measures, or on its torques: see holds_state).
        duration_s: simulated time [s]. accuracy: the error-controlled integrator's target accuracy.
        integrator: Drake integrator scheme (e.g. "runge_kutta3", "radau3"). max_step_s: its largest step [s].
        fixed_step: take steps of exactly max_step_s without error control (the accuracy is then unused; the
            schemes "runge_kutta2", "explicit_euler" always do). With sampled control and max_step_s the control
            period, RK3 takes one step per period either way; the packaged scenarios do so (the error control never
            shrank a step in their runs; tests/test_scenario.py, and docs/performance.md).
        publish_period_s: logging period [s]. sigma_0: the bound of the region Q (32); a run stops below it.
        redundant_joints: 1-based joints forming T_r of footnote 3 (empty = the model's default: joint 3).
        camera: the EE camera's noise, bias, rate, delay (CameraConfig). joint_sensors: the same for q, qdot
            (JointSensorConfig). The estimator and controllers see the measured signals, the analysis the true ones.
        seed: seeds every random draw of the run.
        target: a tumbling target (TargetConfig; none by default).
        thrusters: base thrusters that dump the momentum (ThrusterConfig; off by default).
        observer: the momentum-aware observer between the sensors and the controller (ObserverConfig).
    """

    model: str = "free_floating_7dof"
    controller_model: str = ""
    q0_deg: list[float] = field(default_factory=lambda: [0.0, 60.0, 0.0, -60.0, 0.0, 30.0, 0.0])  # deg
    qdot0_deg_s: list[float] = field(default_factory=list)  # deg/s
    base_linear_velocity_mm_s: list[float] = field(default_factory=lambda: [-2.0, 1.0, 53.0])  # mm/s
    base_angular_velocity_deg_s: list[float] = field(default_factory=lambda: [-0.2, -3.3, 0.2])  # deg/s
    base_momentum: list[float] = field(default_factory=list)  # kg m/s (3), kg m^2/s (3)
    momentum_scale: float = 1.0  # -
    target_dp_cm: list[float] = field(default_factory=lambda: [-3.5, 0.0, -3.0])  # cm
    target_dphi_deg: list[float] = field(default_factory=lambda: [0.0, 5.0, 0.0])  # deg
    gains: GainsConfig = field(default_factory=GainsConfig)
    controller: str = "decoupling"
    momentum_source: str = "estimator"
    control_rate_hz: float = 2000.0  # Hz (0 = continuous)
    duration_s: float = 30.0  # s
    accuracy: float = 1e-8  # -
    integrator: str = "runge_kutta3"
    max_step_s: float = 0.01  # s
    fixed_step: bool = False  # True: steps of exactly max_step_s, no error control
    publish_period_s: float = 0.01  # s
    sigma_0: float = 0.02  # -
    redundant_joints: list[int] = field(default_factory=list)  # 1-based
    camera: CameraConfig = field(default_factory=CameraConfig)
    joint_sensors: JointSensorConfig = field(default_factory=JointSensorConfig)
    seed: int = 0
    target: TargetConfig = field(default_factory=TargetConfig)
    thrusters: ThrusterConfig = field(default_factory=ThrusterConfig)
    observer: ObserverConfig = field(default_factory=ObserverConfig)


def load_scenario(path: str | Path) -> Scenario:
    """Read a scenario YAML file (a packaged name such as `paper_sec7` also works) and validate it. Model file
    paths in it are relative to its folder: the Scenario returned holds them absolute."""
    p = Path(path)
    if p.name == str(path) and not p.suffix and not p.exists():  # a bare name: a packaged scenario
        p = packaged_scenarios().get(p.name, p)
    if p.is_dir():
        raise ScenarioError(f"scenario file {p} is a folder; give a scenario YAML file or a packaged name "
                            f"({', '.join(sorted(packaged_scenarios()))}).")
    if not p.is_file():
        raise ScenarioError(f"scenario file {p} does not exist; give a YAML file or a packaged name "
                            f"({', '.join(sorted(packaged_scenarios()))}).")
    try:
        scenario = yaml_load_typed(schema=Scenario, filename=str(p))
    except Exception as exc:  # unknown keys name themselves; a wrong type does not: find its key
        raise ScenarioError(f"scenario file {p}: {_bad_key(p) or ''}{exc}") from None
    for key in MODEL_KEYS:
        setattr(scenario, key, absolute_model(getattr(scenario, key), p.parent))
    scenario.target.model = absolute_model(scenario.target.model, p.parent)
    validate(scenario, source=str(p))
    return scenario


def _bad_key(path: Path) -> str | None:
    """The first top-level key of a YAML file whose value does not fit the schema, as "'key': "."""
    try:
        raw = yaml_load(filename=str(path))
    except Exception:
        return None
    if not isinstance(raw, dict):
        return "the file must hold a mapping of keys to values; "
    for key, value in raw.items():
        try:
            yaml_load_typed(schema=Scenario, data=yaml_dump({key: value}))
        except Exception:
            return f"'{key}' = {value!r} has the wrong type: "
    return None


def packaged_scenarios() -> dict[str, Path]:
    """The scenario files shipped with the package, by name (the installed resources, importlib.resources)."""
    folder = resources.files("ffdrake") / "scenarios"
    return {Path(p).stem: Path(p) for p in sorted(folder.iterdir(), key=lambda p: p.name) if p.name.endswith(".yaml")}


def _fail(source: str, key: str, problem: str) -> None:
    raise ScenarioError(f"scenario {source}: '{key}' {problem}")


def validate(s: Scenario, *, source: str = "<scenario>") -> None:
    """Refuse a scenario that cannot run, naming the key and the problem (before anything is simulated)."""
    if s.controller not in CONTROLLERS:
        _fail(source, "controller", f"is {s.controller!r}; choose one of {CONTROLLERS}.")
    if s.momentum_source not in MOMENTUM_SOURCES:
        _fail(source, "momentum_source", f"is {s.momentum_source!r}; choose one of {MOMENTUM_SOURCES}.")
    for key in ("model",) + (("controller_model",) if s.controller_model else ()):
        try:
            model_path(getattr(s, key))
        except ModelError as exc:
            raise ScenarioError(f"scenario {source}: '{key}': {exc}") from None
    schemes = GetIntegrationSchemes()
    if s.integrator not in schemes:
        _fail(source, "integrator", f"is {s.integrator!r}; choose one of Drake's schemes {schemes}.")
    for key in ("duration_s", "accuracy", "max_step_s", "publish_period_s", "sigma_0"):
        v = getattr(s, key)
        if not (math.isfinite(v) and v > 0):
            _fail(source, key, f"is {v}; it must be a positive number.")
    if not (math.isfinite(s.control_rate_hz) and s.control_rate_hz >= 0):
        _fail(source, "control_rate_hz", f"is {s.control_rate_hz}; use 0 (continuous) or a positive rate.")
    for key in ("K_t", "K_r", "D_t", "D_r", "D_n"):
        v = getattr(s.gains, key)
        if not (math.isfinite(v) and v > 0):
            _fail(source, f"gains.{key}", f"is {v}; gains must be positive (K, D, D_n positive definite).")
    for key, size in (("base_linear_velocity_mm_s", 3), ("base_angular_velocity_deg_s", 3),
                      ("target_dp_cm", 3), ("target_dphi_deg", 3)):
        if len(getattr(s, key)) != size:
            _fail(source, key, f"has {len(getattr(s, key))} entries; give {size}.")
    if s.base_momentum and len(s.base_momentum) != 6:
        _fail(source, "base_momentum", f"has {len(s.base_momentum)} entries; give 6 ([h_bt; h_br]) or none.")
    if not all(math.isfinite(x) for x in s.q0_deg + s.qdot0_deg_s + s.base_momentum + [s.momentum_scale]):
        _fail(source, "q0_deg/qdot0_deg_s/base_momentum/momentum_scale", "hold a non-finite number.")
    for group, keys in (("camera", ("position", "angle", "linear_velocity", "angular_velocity")),
                        ("joint_sensors", ("q", "qdot"))):
        # with the observer the camera's latency counts control periods, not camera samples (_validate_observer)
        _validate_sensor(getattr(s, group), group, keys, source,
                         whole_samples=not (group == "camera" and s.observer.enabled))
    for key, size in (("bias_position", 3), ("bias_angle", 3), ("bias_twist", 6)):
        if len(getattr(s.camera, key)) != size:
            _fail(source, f"camera.{key}", f"has {len(getattr(s.camera, key))} entries; give {size}.")
    if s.target.model:
        _validate_target(s.target, source)
        if s.thrusters.enabled:
            _fail(source, "thrusters.enabled", "is true with a tumbling target (target.model); the thrusters are "
                  "not wired into the tumbling Diagram: use one or the other.")
        if s.observer.enabled:
            _fail(source, "observer.enabled", "is true with a tumbling target (target.model); the observer is not "
                  "wired into the tumbling Diagram: use one or the other.")
    _validate_thrusters(s, source)
    if s.observer.enabled:
        _validate_observer(s, source)


def _validate_thrusters(s: Scenario, source: str) -> None:
    th = s.thrusters
    if th.layout not in LAYOUTS:
        _fail(source, "thrusters.layout", f"is {th.layout!r}; choose one of {LAYOUTS}.")
    for key in ("size_m", "f_max_N", "rate_hz", "k_linear", "k_angular", "isp_s"):
        v = getattr(th, key)
        if not (math.isfinite(v) and v > 0):
            _fail(source, f"thrusters.{key}", f"is {v}; it must be a positive number.")
    for key in ("start_s", "lever_m"):
        if not (math.isfinite(getattr(th, key)) and getattr(th, key) >= 0):
            _fail(source, f"thrusters.{key}", f"is {getattr(th, key)}; it must be >= 0.")
    if th.lever_m > th.size_m / 2:
        _fail(source, "thrusters.lever_m", f"is {th.lever_m} m; the thrusters sit on a face: at most size_m / 2 = "
              f"{th.size_m / 2:g} m.")
    if th.h_cmd and (len(th.h_cmd) != 6 or not all(math.isfinite(x) for x in th.h_cmd)):
        _fail(source, "thrusters.h_cmd", f"has {len(th.h_cmd)} entries; give 6 finite numbers ([linear; angular "
              "about To] in T) or none (zero).")
    if th.enabled and s.controller != "decoupling":
        _fail(source, "thrusters.enabled", f"is true with controller {s.controller!r}; the thrusters fire only "
              "with the decoupling law (compensate: true for its thrust terms, false for the naive variant).")


def _validate_observer(s: Scenario, source: str) -> None:
    o, c, js, f = s.observer, s.camera, s.joint_sensors, s.control_rate_hz
    if not f > 0:
        _fail(source, "control_rate_hz", "must be > 0 with observer.enabled (the observer runs at the control rate).")
    if not 0 < c.sample_rate_hz <= f:
        _fail(source, "camera.sample_rate_hz", f"is {c.sample_rate_hz:g}; with observer.enabled give the camera's "
              f"frame rate, in (0, control_rate_hz = {f:g}] Hz.")
    if abs(c.delay_s * f - round(c.delay_s * f)) > 1e-6:
        _fail(source, "camera.delay_s", f"is {c.delay_s:g} s; with observer.enabled it must be a whole number of "
              f"control periods (1/{f:g} s).")
    if js.sample_rate_hz not in (0.0, f) or js.delay_s:
        _fail(source, "joint_sensors", "with observer.enabled the encoders are read at every control tick: give "
              "sample_rate_hz 0 (or control_rate_hz) and delay_s 0.")
    for key, size in (("pose_random_walk", 2), ("momentum_random_walk", 2), ("initial_momentum_std", 2)):
        v = getattr(o, key)
        if len(v) != size or not all(math.isfinite(x) and x >= 0 for x in v):
            _fail(source, f"observer.{key}", f"is {v}; give {size} numbers >= 0.")
    for key in ("position_std", "angle_std"):
        if not (math.isfinite(getattr(o, key)) and getattr(o, key) >= 0):
            _fail(source, f"observer.{key}", f"is {getattr(o, key)}; give a standard deviation >= 0 (0 = the "
                  "camera's).")


def _validate_target(t: TargetConfig, source: str) -> None:
    """Refuse a tumbling target that cannot run (see validate)."""
    try:
        target_path(t.model)
    except ModelError as exc:
        raise ScenarioError(f"scenario {source}: 'target.model': {exc}") from None
    for key, size in (("axis", 3), ("com_velocity_mm_s", 3)):
        x = getattr(t, key)
        if len(x) != size or not all(math.isfinite(v) for v in x):
            _fail(source, f"target.{key}", f"is {x}; give {size} finite numbers.")
    if not math.isfinite(t.rate_deg_s):
        _fail(source, "target.rate_deg_s", f"is {t.rate_deg_s}; give a finite rate [deg/s].")
    if t.rate_deg_s and not any(t.axis):
        _fail(source, "target.axis", "is zero; give the tumble axis in the target's body frame.")
    _validate_sensor(t.sensor, "target.sensor", ("linear_velocity", "angular_velocity", "linear_acceleration",
                                                 "angular_acceleration"), source)
    if len(t.sensor.bias_twist) != 6:
        _fail(source, "target.sensor.bias_twist", f"has {len(t.sensor.bias_twist)} entries; give 6.")


def _validate_sensor(cfg, group: str, noise_keys: tuple[str, ...], source: str, *,
                     whole_samples: bool = True) -> None:
    """Refuse a sensor whose noise levels, rate or period are negative, or (whole_samples) whose delay is not a
    whole number of samples."""
    for key in noise_keys + ("sample_rate_hz", "delay_s", "period"):
        v = getattr(cfg, key)
        if not (math.isfinite(v) and v >= 0) or (key == "period" and v <= 0):
            _fail(source, f"{group}.{key}", f"is {v}; it must be >= 0 (period > 0).")
    if cfg.delay_s > 0 and whole_samples:
        steps = cfg.delay_s * cfg.sample_rate_hz
        if cfg.sample_rate_hz == 0 or abs(steps - round(steps)) > 1e-6:
            _fail(source, f"{group}.delay_s", f"is {cfg.delay_s} s; a delay needs sample_rate_hz > 0 and must "
                  "be a whole number of samples.")


@dataclass
class Setup:
    """What `build_diagram` made: the diagram, its plant, the initial plant state and named handles. `loggers`:
    name -> VectorLogSink; `signals`: logger name -> the named signals it records, [(name, first entry, size)].
    x0: the robot's initial state; with a tumbling target, x0_target its initial state and target its TargetBody
    (X_WT is then G's initial pose)."""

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
    target: object = None


def initial_state(s: Scenario, model: dy.RobotModel) -> PaperState:
    """The initial state: base at the world origin (so B and W coincide at t = 0), q0, qdot0, and the base twist
    (or the base twist solved from base_momentum through (4)), times momentum_scale."""
    n = model.n
    q0 = np.deg2rad(np.asarray(s.q0_deg, dtype=float))
    qd0 = np.deg2rad(np.asarray(s.qdot0_deg_s, dtype=float)) if s.qdot0_deg_s else np.zeros(n)
    for key, x in (("q0_deg", q0), ("qdot0_deg_s", qd0)):
        if x.shape != (n,):
            raise ScenarioError(f"scenario: '{key}' has {x.size} entries; the model has {n} joints.")
    if s.base_momentum:
        kin = model.kinematics(np.eye(3), np.zeros(3), q0, np.zeros(6 + n))
        H = dy.mass_matrix(kin)
        hb = s.momentum_scale * np.asarray(s.base_momentum, dtype=float)
        nu_b = np.linalg.solve(H[:6, :6], hb - H[:6, 6:] @ qd0)
    else:
        nu_b = s.momentum_scale * np.concatenate([1e-3 * np.asarray(s.base_linear_velocity_mm_s, dtype=float),
                                                  np.deg2rad(np.asarray(s.base_angular_velocity_deg_s))])
    return PaperState(R_WB=np.eye(3), p_WB=np.zeros(3), nu_b=nu_b, q=q0, qdot=qd0)


def target_pose(s: Scenario, model: dy.RobotModel, x0: PaperState) -> RigidTransform:
    """X_WT: the initial EE pose stepped by target_dp_cm (world) and target_dphi_deg (world axes through E)."""
    R_BE, p_BE = model.ee_pose_in_base(x0.q)
    R_WE, p_WE = x0.R_WB @ R_BE, x0.p_WB + x0.R_WB @ p_BE
    R_step = RollPitchYaw(np.deg2rad(s.target_dphi_deg)).ToRotationMatrix().matrix()
    return RigidTransform(RotationMatrix(R_step @ R_WE), p_WE + 1e-2 * np.asarray(s.target_dp_cm))


def initial_target_state(s: Scenario, body, X_WT: RigidTransform) -> np.ndarray:
    """The target's initial Drake state (13, see ffdrake.target): G at X_WT (the paper's target pose), tumbling at
    s.target.rate_deg_s about s.target.axis (body frame), its CoM at s.target.com_velocity_mm_s."""
    from ffdrake.target import start_state
    t = s.target
    return start_state(body, X_WT.rotation().matrix(), X_WT.translation(), t.rate_deg_s, t.axis,
                       1e-3 * np.asarray(t.com_velocity_mm_s, dtype=float))


def scenario_robot_model(s: Scenario, which: str = "plant", *, model_text: str | None = None) -> dy.RobotModel:
    """The numeric model of a scenario's plant (`s.model`) or of its controller and estimator (which="controller":
    `s.controller_model`, else the plant's; `model_text`, SDF text, overrides it for robustness studies), with the
    scenario's `redundant_joints` (footnote 3). Built once per process for each model and choice of redundant
    joints; the models are shared, not modified."""
    if which not in ("plant", "controller"):
        raise ValueError(f"which = {which!r}: give 'plant' or 'controller'.")
    if model_text is not None and which != "controller":
        raise ValueError("model_text overrides the controller's model; give which='controller'.")
    redundant = tuple(j - 1 for j in s.redundant_joints) or None
    name = s.model if which == "plant" else (s.controller_model or s.model)
    return _robot_model(str(model_path(name).resolve()), model_text, redundant)


@functools.lru_cache(maxsize=32)
def _robot_model(model_file: str, model_text: str | None, redundant: tuple[int, ...] | None) -> dy.RobotModel:
    ffp = add_free_floating_plant(DiagramBuilder(), model_file, model_text=model_text)
    return robot_model(ffp, redundant=redundant)


def camera_loop_delay_ticks(s: Scenario) -> int | None:
    """The age, in control periods, of the camera measurement the fastest loop (the EE roll) acts on, at worst:
    0 through the observer (it closes on the encoders, read at the tick, and propagates the camera's correction);
    else, for a camera sampled at f_c with delay L read by a torque hold at f: 1 + L f for f_c = f (the two holds
    update at the same instants, campaign.roll_mode) and ceil((1 / f_c + L) f) for a slower camera (a frame is
    used until the next one arrives). None for continuous control or a continuous, undelayed camera."""
    f, c = s.control_rate_hz, s.camera
    if not f:
        return None
    if s.observer.enabled:
        return 0
    if not c.sample_rate_hz:
        return None if not c.delay_s else int(round(c.delay_s * f))
    if abs(c.sample_rate_hz - f) <= 1e-9 * f:
        return 1 + int(round(c.delay_s * f))
    return int(math.ceil((1.0 / c.sample_rate_hz + c.delay_s) * f - 1e-9))


def check_camera_loop(s: Scenario, a: float) -> None:
    """The sampling-stability check extended to the camera: the EE roll (a = dt lambda_max(M^-1 D), see
    sampling_stability_ratio) behind `camera_loop_delay_ticks` d of delay has the spectral radius
    sampled_loop.roll_loop_radius(a, d). With the observer d = 0 and the control-rate check is the whole
    condition (the camera's rate and latency only set how large the estimate's error grows between frames). Without
    it, a radius above 1 cannot be stable: a warning names the radius and the remedies (the observer, or D_r and
    K_r detuned until a < the limit for that delay); the comparison's delay levels are run to show exactly this."""
    d = camera_loop_delay_ticks(s)
    if d is None or s.observer.enabled:
        return
    rho = roll_loop_radius(a, d)
    if rho > 1.0 + 1e-6:
        c = s.camera
        warnings.warn(f"camera at {c.sample_rate_hz:g} Hz with delay {c.delay_s * 1e3:g} ms read directly by a "
                      f"{s.control_rate_hz:g} Hz loop: the end-effector roll (dt * lambda_max(M^-1 D) = {a:.2f}) "
                      f"behind {d} samples of delay has spectral radius {rho:.3g} > 1 and cannot be stable; enable "
                      "the observer (observer.enabled: true) or detune gains.D_r and gains.K_r.", stacklevel=3)


def linear_target(model: dy.RobotModel, x0: PaperState, X_WT: RigidTransform, gains: Gains) -> LinearTarget:
    """The linear closed loop that feedback linearization imposes, fixed at the initial state."""
    from ffdrake.plant import X_TB_from_world
    R_TB, p_TB = X_TB_from_world(X_WT, x0.R_WB, x0.p_WB)
    kin = model.kinematics(R_TB, p_TB, x0.q, x0.v)
    meas = Measurements(q=x0.q, qdot=x0.qdot, R_TE=kin.R_RE, p_TE=kin.p_RE, nu_e=dy.ee_jacobian(kin) @ x0.v)
    return LinearTarget.at(model, meas, gains)


def scenario_gains(s: Scenario, r: int) -> Gains:
    g = s.gains
    return Gains.diagonal(g.K_t, g.K_r, g.D_t, g.D_r, g.D_n, r)


def _check_sampling(s: Scenario, controller_model: dy.RobotModel, x0: PaperState, gains: Gains) -> None:
    """Refuse a control rate whose sampled damping diverges; warn near it, and for fixed steps without error control
    under continuous control."""
    ratio = sampling_stability_ratio(controller_model, x0.q, gains, s.control_rate_hz)
    if ratio >= MAX_SAMPLING_RATIO:
        raise ScenarioError(
            f"scenario: 'control_rate_hz' = {s.control_rate_hz:g} cannot be stable: dt * lambda_max(M^-1 D) = "
            f"{ratio:.2f} (the end-effector roll is carried by the last link alone; the sampled damping diverges "
            f"near 2). Use at least {math.ceil(ratio * s.control_rate_hz):d} Hz, 0 (continuous), or less damping.")
    if (s.fixed_step or s.integrator in FIXED_STEP_INTEGRATORS) and s.control_rate_hz == 0:
        warnings.warn(f"integrator {s.integrator!r} takes fixed steps of max_step_s = {s.max_step_s:g} s and nothing "
                      "bounds its error under continuous control; use error control (fixed_step: false, "
                      "an error-controlled scheme such as runge_kutta3).", stacklevel=3)
    if ratio > WARN_SAMPLING_RATIO:
        warnings.warn(f"control_rate_hz = {s.control_rate_hz:g}: dt * lambda_max(M^-1 D) = {ratio:.2f} is close to "
                      "the stability limit; expect chatter.", stacklevel=3)
    check_camera_loop(s, ratio)


def build_diagram(s: Scenario, *, controller_model_text: str | None = None,
                  sample_state: bool | None = None) -> Setup:
    """The Diagram of a scenario: plant (continuous, zero gravity), joint sensors, EE camera, momentum
    estimator, controller (continuous, or sampled: a zero-order hold on the plant state the sensors measure or on
    the torques, see holds_state), truth monitor, and loggers (Setup.signals says what each records).

    `controller_model_text` overrides the controller's and estimator's model (SDF text; robustness studies).
    `sample_state`: sample the plant state rather than hold the torque (see `holds_state`; None = where they are
    the same loop; True on request, for a test of their agreement)."""
    validate(s)
    builder = DiagramBuilder()
    ffp = add_free_floating_plant(builder, s.model, target=s.target.model or None)
    plant = ffp.plant
    plant.set_name("plant")
    plant_model = scenario_robot_model(s)
    if controller_model_text is not None or s.controller_model:
        controller_model = scenario_robot_model(s, "controller", model_text=controller_model_text)
        if controller_model.n != plant_model.n:
            raise ScenarioError(f"scenario: the controller model has {controller_model.n} joints, the plant "
                                f"{plant_model.n}.")
    else:
        controller_model = plant_model
    x0 = initial_state(s, plant_model)
    X_WT = target_pose(s, plant_model, x0)
    gains = scenario_gains(s, plant_model.r)
    n, r = plant_model.n, plant_model.r
    _check_sampling(s, controller_model, x0, gains)
    if s.target.model:
        return _build_tumbling_diagram(s, builder, ffp, plant_model, controller_model, x0, X_WT, gains)

    state = plant.get_state_output_port()
    if s.observer.enabled:
        if sample_state:
            raise ScenarioError("scenario: with observer.enabled the sensors read the plant at the control ticks; "
                                "the plant state is not held.")
        hold_state = False
        measured, estimator = add_observed_measurements(builder, s, plant_model, controller_model, X_WT, state)
    else:
        hold_state = holds_state(s) if sample_state is None else sample_state
        measured, estimator = _add_measurements(builder, s, plant_model, controller_model, X_WT, state, hold_state)
    truth = builder.AddNamedSystem("truth", TruthMonitor(plant_model, X_WT))
    builder.Connect(state, truth.GetInputPort("plant_state"))
    if s.controller in ("decoupling", "fl"):
        if s.controller == "decoupling":
            law = MomentumDecouplingController(controller_model, gains)
        else:
            law = FeedbackLinearizationController(controller_model, gains, linear_target(controller_model, x0, X_WT,
                                                                                          gains))
        controller = builder.AddNamedSystem("controller", law)
        src = estimator if s.momentum_source == "estimator" else truth
        builder.Connect(src.GetOutputPort("h" if src is estimator else "h_true"), controller.GetInputPort("h"))
        builder.Connect(src.GetOutputPort("v_n" if src is estimator else "v_n_true"), controller.GetInputPort("v_n"))
    else:
        controller = builder.AddNamedSystem("controller", GeneralizedJacobianPD(controller_model, gains))
    for name, port in measured.items():
        builder.Connect(port, controller.GetInputPort(name))
    tau = controller.GetOutputPort("tau")
    thrusters = add_scenario_thrusters(builder, s, plant, controller_model, X_WT, measured, estimator) \
        if s.thrusters.enabled else None
    if thrusters is not None and s.observer.enabled:  # h follows the thrust in the observer's propagation
        builder.Connect(thrusters.wrench, estimator.GetInputPort("wrench"))
    if thrusters is not None and s.thrusters.compensate:
        compensation = builder.AddNamedSystem("thrust_compensation", ThrustCompensation(controller_model))
        builder.Connect(measured["q"], compensation.GetInputPort("q"))
        builder.Connect(thrusters.wrench, compensation.GetInputPort("wrench"))
        total = builder.AddNamedSystem("torque_sum", Adder(2, n))
        builder.Connect(tau, total.get_input_port(0))
        builder.Connect(compensation.GetOutputPort("tau"), total.get_input_port(1))
        tau = total.get_output_port()
    if s.control_rate_hz > 0 and not hold_state and not s.observer.enabled:  # the observer's output is held
        tau = _hold_torque(builder, s, tau, n)
    builder.Connect(tau, plant.get_actuation_input_port())

    # One logger per port; `signals` says which named signals each one holds (layouts.traced_signals).
    m = thrusters.manager.layout.m if thrusters is not None else 0
    signals = traced_signals(n, r, thrusters=m, observer=s.observer.enabled)
    logged = [("state", state), ("truth", truth.GetOutputPort("all")), ("h_est", estimator.GetOutputPort("h")),
              ("v_n", estimator.GetOutputPort("v_n")), ("tau", tau)]
    if s.observer.enabled:
        logged.append(("observer", estimator.GetOutputPort("all")))
    if thrusters is not None:
        logged += [("thrust", thrusters.thrust), ("thruster_wrench", thrusters.wrench),
                   ("thruster_impulse", thrusters.impulse), ("thrust_momentum", thrusters.thrust_momentum)]
    loggers = _add_loggers(builder, s, logged)
    diagram = builder.Build()
    diagram.set_name(f"ffdrake_{s.controller}")
    return Setup(diagram=diagram, ffp=ffp, plant_model=plant_model, controller_model=controller_model,
                 x0=paper_state_to_vector(x0), X_WT=X_WT, loggers=loggers, signals=signals, scenario=s)


def _noise_period(cfg) -> float:
    """The period of a sensor's noise draws [s]: its sample period where it samples, else cfg.period."""
    return 1.0 / cfg.sample_rate_hz if cfg.sample_rate_hz else cfg.period


def _add_joint_sensors(builder: DiagramBuilder, s: Scenario, n: int, noise_period: float):
    """The joint sensors of s.joint_sensors (systems.JointSensors, named "joint_sensors")."""
    js = s.joint_sensors
    return builder.AddNamedSystem("joint_sensors", JointSensors(
        n, noise_q=js.q, noise_qdot=js.qdot, bias_q=js.bias_q, bias_qdot=js.bias_qdot, noise_period=noise_period,
        seed=s.seed))


def _camera_noise(s: Scenario, noise_period: float) -> dict:
    """The noise and bias arguments of a camera system (EndEffectorCamera, GraspCamera) from s.camera."""
    c = s.camera
    return dict(noise_position=c.position, noise_angle=c.angle, noise_linear_velocity=c.linear_velocity,
                noise_angular_velocity=c.angular_velocity, bias_position=c.bias_position, bias_angle=c.bias_angle,
                bias_twist=c.bias_twist, noise_period=noise_period, seed=s.seed)


def _sampled(builder: DiagramBuilder, system, names: tuple[str, ...], cfg) -> dict:
    """{name: the output port `name` of `system` behind cfg's sampling and delay (add_sampling_and_delay)}."""
    return {name: add_sampling_and_delay(builder, system.GetOutputPort(name), f"{name}_sensor",
                                         rate_hz=cfg.sample_rate_hz, delay_s=cfg.delay_s) for name in names}


def _hold_torque(builder: DiagramBuilder, s: Scenario, tau, n: int):
    """tau behind a zero-order hold at the control rate ("torque_hold")."""
    zoh = builder.AddNamedSystem("torque_hold", ZeroOrderHold(1.0 / s.control_rate_hz, n))
    builder.Connect(tau, zoh.get_input_port())
    return zoh.get_output_port()


def _add_loggers(builder: DiagramBuilder, s: Scenario, ports) -> dict:
    """One LogVectorOutput ("log_NAME") per (name, port), at s.publish_period_s: {name: logger}."""
    loggers = {}
    for name, port in ports:
        loggers[name] = LogVectorOutput(port, builder, s.publish_period_s)
        loggers[name].set_name(f"log_{name}")
    return loggers


def _add_measurements(builder: DiagramBuilder, s: Scenario, plant_model: dy.RobotModel,
                      controller_model: dy.RobotModel, X_WT: RigidTransform, state, hold_state: bool):
    """The sensors (sampled and delayed as configured, behind a state hold if hold_state) and the estimator
    (46)-(48): ({measurement name: port}, estimator)."""
    n = plant_model.n
    if hold_state and s.control_rate_hz <= 0:
        raise ScenarioError("scenario: the plant state can be held only with control_rate_hz > 0.")
    sensed = state
    if hold_state:
        sampler = builder.AddNamedSystem("state_sampler", ZeroOrderHold(1.0 / s.control_rate_hz, state.size()))
        builder.Connect(state, sampler.get_input_port())
        sensed = sampler.get_output_port()
    joints = _add_joint_sensors(builder, s, n, _noise_period(s.joint_sensors))
    camera = builder.AddNamedSystem("camera", EndEffectorCamera(plant_model, X_WT,
                                                                **_camera_noise(s, _noise_period(s.camera))))
    measured = {**_sampled(builder, joints, ("q", "qdot"), s.joint_sensors),
                **_sampled(builder, camera, ("ee_pose", "ee_twist"), s.camera)}
    estimator = builder.AddNamedSystem("estimator", MomentumEstimator(controller_model))
    for name, port in measured.items():
        builder.Connect(port, estimator.GetInputPort(name))
    for sys in (joints, camera):
        builder.Connect(sensed, sys.GetInputPort("plant_state"))
    return measured, estimator


def add_observed_measurements(builder: DiagramBuilder, s: Scenario, plant_model: dy.RobotModel,
                              controller_model: dy.RobotModel, X_WT: RigidTransform, state):
    """The observer's chain (observer.enabled): the encoders and the camera on the continuous plant state, the
    camera's frames at camera.sample_rate_hz arriving camera.delay_s late (CameraFrames), and the observer
    (MomentumObserver, on the controller's model) reading both at every control tick: ({name: port} of the
    controllers' measurement inputs, the observer, whose `h` and `v_n` replace the estimator's)."""
    from ffdrake.systems.observer import CameraFrames, MomentumObserver
    c = s.camera
    n, f = plant_model.n, s.control_rate_hz
    joints = _add_joint_sensors(builder, s, n, 1.0 / f)  # read at every control tick
    camera = builder.AddNamedSystem("camera", EndEffectorCamera(plant_model, X_WT,
                                                                **_camera_noise(s, 1.0 / c.sample_rate_hz)))
    latency = int(round(c.delay_s * f))
    frames = builder.AddNamedSystem("camera_frames", CameraFrames(f, c.sample_rate_hz, latency))
    observer = builder.AddNamedSystem("observer", MomentumObserver(controller_model, observer_settings(
        s, controller_model), wrench=s.thrusters.enabled))  # build_diagram connects the thrusters' wrench
    for sys in (joints, camera):
        builder.Connect(state, sys.GetInputPort("plant_state"))
    for name in ("ee_pose", "ee_twist"):
        builder.Connect(camera.GetOutputPort(name), frames.GetInputPort(name))
    builder.Connect(frames.GetOutputPort("frame"), observer.GetInputPort("frame"))
    for name in ("q", "qdot"):
        builder.Connect(joints.GetOutputPort(name), observer.GetInputPort(name))
    return {name: observer.GetOutputPort(name) for name in ("q", "qdot", "ee_pose", "ee_twist")}, observer


def observer_settings(s: Scenario, model: dy.RobotModel):
    """The filter's constants (ffdrake.observer.Settings) of a scenario with observer.enabled: its noise the
    sensors' (or observer.position_std / angle_std), its history the camera latency plus two ticks (a frame is
    processed at the tick it arrives, `latency` ticks after the one it was taken at)."""
    from ffdrake.observer import Settings
    o, c, js, f = s.observer, s.camera, s.joint_sensors, s.control_rate_hz
    latency = int(round(c.delay_s * f))
    return Settings(n=model.n, r=model.r, dt=1.0 / f, history=latency + 2,
                    position_std=o.position_std or c.position, angle_std=o.angle_std or c.angle,
                    twist_std=(c.linear_velocity, c.angular_velocity), q_std=js.q, qdot_std=js.qdot,
                    pose_rw=tuple(o.pose_random_walk), momentum_rw=tuple(o.momentum_random_walk),
                    momentum_std=tuple(o.initial_momentum_std))


def _build_tumbling_diagram(s: Scenario, builder: DiagramBuilder, ffp: FreeFloatingPlant, plant_model: dy.RobotModel,
                            controller_model: dy.RobotModel, x0: PaperState, X_WT: RigidTransform,
                            gains: Gains) -> Setup:
    """build_diagram's Diagram with a tumbling target (issue 15): the target a second free body whose grasp frame G
    starts at X_WT; the camera sees E relative to G (GraspCamera), the target-state input gives G's motion
    (TargetStateSensor, with its noise, sampling and delay), the estimator and the law track G (ffdrake.tracking),
    the truth monitor is relative to G. The torque is held at the control rate (the state is never sampled)."""
    from ffdrake.systems.target import (GraspCamera, TargetStateSensor, TrackingController, TrackingEstimator,
                                        TrackingTruthMonitor)
    from ffdrake.target import target_body
    plant = ffp.plant
    n, r = plant_model.n, plant_model.r
    body = target_body(target_path(s.target.model), s.target.grasp_frame)
    state, target_state = ffp.robot_state_port(), plant.get_state_output_port(ffp.target)
    ts = s.target.sensor
    joints = _add_joint_sensors(builder, s, n, _noise_period(s.joint_sensors))
    camera = builder.AddNamedSystem("camera", GraspCamera(plant_model, body,
                                                          **_camera_noise(s, _noise_period(s.camera))))
    grasp = builder.AddNamedSystem("target_sensor", TargetStateSensor(
        body, noise_linear_velocity=ts.linear_velocity, noise_angular_velocity=ts.angular_velocity,
        noise_linear_acceleration=ts.linear_acceleration, noise_angular_acceleration=ts.angular_acceleration,
        bias_twist=ts.bias_twist, noise_period=_noise_period(ts), seed=s.seed))
    builder.Connect(state, joints.GetInputPort("plant_state"))
    for sys in (camera, grasp):
        builder.Connect(target_state, sys.GetInputPort("target_state"))
    builder.Connect(state, camera.GetInputPort("plant_state"))
    measured = {**_sampled(builder, joints, ("q", "qdot"), s.joint_sensors),
                **_sampled(builder, camera, ("ee_pose", "ee_twist"), s.camera),
                **_sampled(builder, grasp, ("grasp_pose", "grasp_twist", "grasp_acceleration"), ts)}
    estimator = builder.AddNamedSystem("estimator", TrackingEstimator(controller_model))
    truth = builder.AddNamedSystem("truth", TrackingTruthMonitor(plant_model, body))
    builder.Connect(state, truth.GetInputPort("plant_state"))
    builder.Connect(target_state, truth.GetInputPort("target_state"))
    target = linear_target(controller_model, x0, X_WT, gains) if s.controller == "fl" else None
    controller = builder.AddNamedSystem("controller", TrackingController(controller_model, gains, s.controller,
                                                                         target=target))
    if s.controller != "pd":
        src = estimator if s.momentum_source == "estimator" else truth
        builder.Connect(src.GetOutputPort("h" if src is estimator else "h_true"), controller.GetInputPort("h"))
        builder.Connect(src.GetOutputPort("v_n" if src is estimator else "v_n_true"), controller.GetInputPort("v_n"))
    for sys in (estimator, controller):
        for name, port in measured.items():
            builder.Connect(port, sys.GetInputPort(name))
    tau = controller.GetOutputPort("tau")
    if s.control_rate_hz > 0:
        tau = _hold_torque(builder, s, tau, n)
    builder.Connect(tau, plant.get_actuation_input_port())
    signals = traced_signals(n, r, target=True)
    loggers = _add_loggers(builder, s, (("state", plant.get_state_output_port()),
                                        ("truth", truth.GetOutputPort("all")), ("h_est", estimator.GetOutputPort("h")),
                                        ("v_n", estimator.GetOutputPort("v_n")), ("tau", tau)))
    diagram = builder.Build()
    diagram.set_name(f"ffdrake_{s.controller}_tumbling")
    return Setup(diagram=diagram, ffp=ffp, plant_model=plant_model, controller_model=controller_model,
                 x0=paper_state_to_vector(x0), X_WT=X_WT, loggers=loggers, signals=signals, scenario=s,
                 x0_target=initial_target_state(s, body, X_WT), target=body)


def scenario_layout(s: Scenario) -> ThrusterLayout:
    """The thruster layout of s.thrusters."""
    th = s.thrusters
    return layout_named(th.layout, size_m=th.size_m, f_max=th.f_max_N, lever_m=th.lever_m or None)


def add_scenario_thrusters(builder: DiagramBuilder, s: Scenario, plant, model: dy.RobotModel, X_WT: RigidTransform,
                           measured: dict, estimator) -> ThrusterPorts:
    """The thrusters of s.thrusters (systems.thrusters.add_thrusters), the manager fed by the measurements and the
    estimated h."""
    th = s.thrusters
    ports = add_thrusters(builder, plant, model, scenario_layout(s),
                          MomentumGains(k_linear=th.k_linear, k_angular=th.k_angular), X_WT,
                          h_cmd=th.h_cmd or (0.0,) * 6, start_s=th.start_s, rate_hz=th.rate_hz)
    for name in ("q", "ee_pose"):
        builder.Connect(measured[name], ports.manager.GetInputPort(name))
    builder.Connect(estimator.GetOutputPort("h"), ports.manager.GetInputPort("h"))
    return ports


def holds_state(s: Scenario) -> bool:
    """Whether build_diagram samples the plant state at the control rate (a ZeroOrderHold `state_sampler` in front
    of the sensors, the torque driving the plant directly) instead of holding the torque (`torque_hold`).

    Both are the same sampled-data loop, tau(t) = law(x(t_k)) on [t_k, t_k+1), when every measurement is a
    time-invariant function of the plant state: sensors without their own sampling, delay or noise (biases are
    fine), and the momentum from the estimator (or the PD law); a test checks that their traces agree. Holding the
    state is cheaper: the integrator's stages change the continuous state 3 times a step, and with the sensors
    downstream of the hold they no longer invalidate the whole measurement chain (Drake's dependency tracking)."""
    if s.control_rate_hz <= 0:
        return False
    js, c = s.joint_sensors, s.camera
    noise = (js.q, js.qdot, c.position, c.angle, c.linear_velocity, c.angular_velocity)
    return (not js.sample_rate_hz and not c.sample_rate_hz and not any(noise)
            and (s.controller == "pd" or s.momentum_source == "estimator"))


def with_changes(s: Scenario, **changes) -> Scenario:
    """A copy of `s` with fields replaced (nested: gains={"D_n": 5.0}); validated."""
    for key in ("gains", "camera", "joint_sensors", "thrusters", "observer"):
        if isinstance(changes.get(key), dict):
            changes[key] = dataclasses.replace(getattr(s, key), **changes[key])
    if isinstance(changes.get("target"), dict):
        target = dict(changes["target"])
        if isinstance(target.get("sensor"), dict):
            target["sensor"] = dataclasses.replace(s.target.sensor, **target["sensor"])
        changes["target"] = dataclasses.replace(s.target, **target)
    out = dataclasses.replace(s, **changes)
    validate(out)
    return out
