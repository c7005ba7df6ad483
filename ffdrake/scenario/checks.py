"""Every check of a scenario before anything is built: the fields one by one, the combinations of features, and
the stability of the sampled loop (the control rate against the damping, the camera's rate and latency)."""

import math
import warnings
from pathlib import Path

import numpy as np
from pydrake.math import RigidTransform
from pydrake.systems.analysis import GetIntegrationSchemes

from ffdrake import dynamics as dy
from ffdrake.controllers import Gains
from ffdrake.detumble import check_duration, minimum_duration
from ffdrake.dynamics import world_to_frame
from ffdrake.errors import GripperError, ModelError, ScenarioError
from ffdrake.gripper import check_resolvable, reduced_mass_and_inertia
from ffdrake.models import model_path, target_path
from ffdrake.plant import FreeFloatingPlant, ModelOptions, PaperState
from ffdrake.sampled_loop import roll_loop_radius, sampling_stability_ratio
from ffdrake.scenario.schema import Scenario
from ffdrake.scenario.start import gripper_settings, scenario_layout
from ffdrake.systems.gripper import grasp_mobility
from ffdrake.thrusters import LAYOUTS

MODEL_KEYS = ("model", "controller_model")  # the scenario's model files ("" for controller_model = the plant's)
CONTROLLERS = ("decoupling", "pd", "fl")
MOMENTUM_SOURCES = ("estimator", "truth")
# Bounds on dt * lambda_max(M^-1 D) of a sampled loop: refused at or above MAX (1 kHz with the paper's D_r gives
# 2.0 and diverges), warned above WARN (2 kHz gives 1.0 and is clean).
MAX_SAMPLING_RATIO = 1.5
WARN_SAMPLING_RATIO = 1.05
# Drake's schemes without an error estimate: they take fixed steps of max_step_s (no target accuracy).
FIXED_STEP_INTEGRATORS = ("explicit_euler", "runge_kutta2", "semi_explicit_euler")

# Bounds: what is physical on a servicing mission, or what the steps and the control rate can resolve. A value
# beyond one is refused naming the key, the value, the bound and what to do (docs/scenarios.md, "Bounds").
# A body turning at w moves w dt per control period or fixed step dt: the sampled laws feed G's twist forward
# through a zero-order hold and RK3 integrates the rotation explicitly, so w dt must stay small (tumbling_target,
# 0.5 ms: 0.05 rad per step runs clean, 0.1 rad diverges within 0.05 s, 17 rad ends in NaN).
MAX_ROTATION_PER_STEP_RAD = 0.05  # rad
# Capture targets tumble at a few deg/s and servicers and arms turn slower; 10 rev/s puts 400 g on a point 1 m from
# the axis, which no satellite structure (qualified to some 20 g) survives.
MAX_ANGULAR_RATE_DEG_S = 3600.0  # deg/s
# Proximity operations close at cm/s (< 0.1 m/s at contact); 10 m/s relative to the target frame is no capture.
MAX_SPEED_MM_S = 1.0e4  # mm/s
# A 10 t spacecraft at 10 m/s, or 1000 kg m^2 at 10 rad/s: the momentum of anything a servicer meets.
MAX_MOMENTUM = 1.0e5  # kg m/s, kg m^2/s
# Sensor noise and bias (standard deviations, per axis) beyond these carry no information about the motion: a
# position beyond the arm's workspace, an angle beyond pi, a speed or rate beyond the bounds above, an acceleration
# beyond 10 g (linear) or MAX_ANGULAR_RATE per 0.1 s (angular).
MAX_POSITION_NOISE_M = 1.0  # m
MAX_ANGLE_NOISE_RAD = math.pi  # rad
MAX_SPEED_NOISE_M_S = 1e-3 * MAX_SPEED_MM_S  # m/s
MAX_RATE_NOISE_RAD_S = math.radians(MAX_ANGULAR_RATE_DEG_S)  # rad/s
MAX_LINEAR_ACCELERATION_NOISE = 100.0  # m/s^2
MAX_ANGULAR_ACCELERATION_NOISE = 10.0 * MAX_RATE_NOISE_RAD_S  # rad/s^2
# The rigid model has nothing faster than the sampled loop's damped modes (lambda_max(M^-1 D) ~ 2000 1/s at the
# paper's gains): no structural, actuator or sensor bandwidth. A rate above 100 kHz (a period below 10 us) resolves
# nothing more and costs over 1e5 steps per simulated second; this bounds every rate and period of a scenario.
MAX_RATE_HZ = 1.0e5  # Hz
MIN_PERIOD_S = 1.0 / MAX_RATE_HZ  # s
# A latency beyond 1 s closes no feedback loop at these rates (the packaged 30 Hz camera: 33 ms), and a delay line
# holds delay * rate samples.
MAX_DELAY_S = 1.0  # s
# The traces hold some 100 numbers per logged sample: 1e6 samples are about 1 GB.
MAX_LOGGED_SAMPLES = 1.0e6
# The error control's relative accuracy: below ~100 eps it cannot be met in double precision; above 1 it is none.
MIN_ACCURACY, MAX_ACCURACY = 1e-14, 1.0
# The largest attitude-control thrusters flown (the Space Shuttle's primary RCS jets, 3.9 kN).
MAX_THRUST_N = 4000.0  # N
# The momentum law h_k+1 = (1 - k T) h_k at the command period T = 1 / rate_hz overshoots for k T > 1 (and
# diverges at 2): k T at most 1 (deadbeat).
MAX_MOMENTUM_GAIN_PER_PERIOD = 1.0
# No arm reaches a target step beyond 100 m.
MAX_TARGET_STEP_CM = 1.0e4  # cm


def _fail(source: str, key: str, problem: str) -> None:
    raise ScenarioError(f"scenario {source}: '{key}' {problem}")


def _at_most(source: str, key: str, value: float, bound: float, unit: str, why: str, remedy: str) -> None:
    """Refuse |value| > bound (or a NaN): "'key' is V unit; at most B unit (why); remedy"."""
    if not abs(value) <= bound:
        unit = f" {unit}" if unit else ""
        _fail(source, key, f"is {value:g}{unit}; at most {bound:g}{unit} ({why}); {remedy}.")


def _finite_list(source: str, key: str, x: list[float], size: int | None = None) -> None:
    if (size is not None and len(x) != size) or not all(math.isfinite(v) for v in x):
        _fail(source, key, f"is {x}; give {size if size is not None else 'only'} finite numbers.")


def resolved_step_s(s: Scenario, *sample_rates_hz: float) -> float:
    """The longest step a motion is followed in [s]: the control period (sampled control), the fixed step
    (fixed_step or a scheme of FIXED_STEP_INTEGRATORS) and the periods of the given sample rates (0 = none); 0 when
    none applies (continuous control with error control: the integrator shrinks its steps to resolve the motion)."""
    fixed = s.fixed_step or s.integrator in FIXED_STEP_INTEGRATORS
    periods = [1.0 / f for f in (s.control_rate_hz,) + sample_rates_hz if f > 0] + ([s.max_step_s] if fixed else [])
    return max(periods, default=0.0)


def max_angular_rate_deg_s(s: Scenario, *sample_rates_hz: float) -> float:
    """The largest rate [deg/s] a body of the scenario may turn at: MAX_ANGULAR_RATE_DEG_S, and at most
    MAX_ROTATION_PER_STEP_RAD per resolved_step_s(s, *sample_rates_hz)."""
    dt = resolved_step_s(s, *sample_rates_hz)
    return min(MAX_ANGULAR_RATE_DEG_S, math.degrees(MAX_ROTATION_PER_STEP_RAD / dt) if dt else math.inf)


def max_tumble_rate_deg_s(s: Scenario) -> float:
    """The largest target.rate_deg_s accepted for s (max_angular_rate_deg_s with the target sensor's rate)."""
    return max_angular_rate_deg_s(s, s.target.sensor.sample_rate_hz)


def _rate_bound(source: str, key: str, rate_deg_s: float, s: Scenario, *sample_rates_hz: float) -> None:
    bound = max_angular_rate_deg_s(s, *sample_rates_hz)
    dt = resolved_step_s(s, *sample_rates_hz)
    steps = f", and {MAX_ROTATION_PER_STEP_RAD:g} rad per {dt:g} s step is what the control period and the " \
        "steps resolve" if dt else ""
    _at_most(source, key, rate_deg_s, bound, "deg/s", f"10 rev/s is beyond any satellite{steps}",
             "give a slower rate" + (", or raise control_rate_hz (and lower max_step_s)" if dt else ""))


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
    for name, folder in s.packages.items():
        if not Path(folder).is_dir():
            _fail(source, f"packages.{name}", f"is {folder}, not a folder; give the package's folder (relative to the "
                  "scenario file).")
    if not s.ee_frame.strip():
        _fail(source, "ee_frame", "is empty; give the name of the end-effector frame in the model (e.g. ee, tool0).")
    if s.ee_offset:
        try:
            ModelOptions(ee_offset=tuple(s.ee_offset))  # the rule: six finite numbers
        except ValueError:
            _fail(source, "ee_offset", f"is {s.ee_offset}; give six finite numbers [x, y, z, roll, pitch, yaw] (m, "
                  "deg), or none.")
    schemes = GetIntegrationSchemes()
    if s.integrator not in schemes:
        _fail(source, "integrator", f"is {s.integrator!r}; choose one of Drake's schemes {schemes}.")
    for key in ("duration_s", "accuracy", "max_step_s", "publish_period_s", "sigma_0"):
        v = getattr(s, key)
        if not (math.isfinite(v) and v > 0):
            _fail(source, key, f"is {v}; it must be a positive number.")
    if not (math.isfinite(s.control_rate_hz) and s.control_rate_hz >= 0):
        _fail(source, "control_rate_hz", f"is {s.control_rate_hz}; use 0 (continuous) or a positive rate.")
    _validate_times(s, source)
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
    for key in ("q0_deg", "qdot0_deg_s", "base_momentum", "momentum_scale"):
        values = getattr(s, key)
        if not all(math.isfinite(x) for x in (values if isinstance(values, list) else [values])):
            _fail(source, key, f"is {values}; give finite numbers.")
    _validate_start(s, source)
    _validate_sensor(s.camera, "camera", CAMERA_NOISE, source,
                     whole_samples=not (s.observer.enabled or s.target_filter.enabled))
    _validate_sensor(s.joint_sensors, "joint_sensors", JOINT_NOISE, source)
    for key, bound in (("bias_q", MAX_ANGLE_NOISE_RAD), ("bias_qdot", MAX_RATE_NOISE_RAD_S)):
        _at_most(source, f"joint_sensors.{key}", getattr(s.joint_sensors, key), bound, "", "a bias beyond it "
                 "carries no information about the motion", "give a smaller bias")
    _validate_biases(source, "camera", (("bias_position", 3, MAX_POSITION_NOISE_M),
                                        ("bias_angle", 3, MAX_ANGLE_NOISE_RAD)), s.camera)
    _validate_twist_bias(source, "camera.bias_twist", s.camera.bias_twist)
    # every block's fields are checked whether or not its feature is on (a NaN in a file is a mistake anywhere)
    _validate_target(s, source)
    _validate_thrusters(s, source)
    _validate_observer(s, source)
    _validate_navigation(s, source)
    _validate_needs(s, source)
    _validate_target_filter(s, source)
    _validate_gripper(s, source)
    _validate_detumble(s, source)


# The noise levels of each sensor [unit] and their bounds.
CAMERA_NOISE = {"position": MAX_POSITION_NOISE_M, "angle": MAX_ANGLE_NOISE_RAD,
                "linear_velocity": MAX_SPEED_NOISE_M_S, "angular_velocity": MAX_RATE_NOISE_RAD_S}
JOINT_NOISE = {"q": MAX_ANGLE_NOISE_RAD, "qdot": MAX_RATE_NOISE_RAD_S}
TARGET_NOISE = {"linear_velocity": MAX_SPEED_NOISE_M_S, "angular_velocity": MAX_RATE_NOISE_RAD_S,
                "linear_acceleration": MAX_LINEAR_ACCELERATION_NOISE,
                "angular_acceleration": MAX_ANGULAR_ACCELERATION_NOISE}


def _validate_times(s: Scenario, source: str) -> None:
    """The accuracy, the rates and periods (MAX_RATE_HZ), the number of logged samples and the seed."""
    if not MIN_ACCURACY <= s.accuracy <= MAX_ACCURACY:
        _fail(source, "accuracy", f"is {s.accuracy:g}; give a relative accuracy in [{MIN_ACCURACY:g}, "
              f"{MAX_ACCURACY:g}] (below, double precision cannot meet it).")
    for key in ("max_step_s", "publish_period_s"):
        if getattr(s, key) < MIN_PERIOD_S:
            _fail(source, key, f"is {getattr(s, key):g} s; at least {MIN_PERIOD_S:g} s (the model has nothing "
                  "faster to resolve); give a longer period.")
    _at_most(source, "control_rate_hz", s.control_rate_hz, MAX_RATE_HZ, "Hz", "the model has nothing faster to "
             "resolve", "give a slower rate, or 0 (continuous)")
    samples = s.duration_s / s.publish_period_s
    if samples > MAX_LOGGED_SAMPLES:
        _fail(source, "duration_s", f"is {s.duration_s:g} s: {samples:.3g} logged samples at publish_period_s = "
              f"{s.publish_period_s:g} s; at most {MAX_LOGGED_SAMPLES:g} (about 1 GB of traces); raise "
              "publish_period_s or shorten the run.")
    if s.seed < 0:
        _fail(source, "seed", f"is {s.seed}; give a seed >= 0.")


def _validate_start(s: Scenario, source: str) -> None:
    """The initial motion (times momentum_scale) and the target step, within the bounds of the mission."""
    for key in ("base_linear_velocity_mm_s", "base_angular_velocity_deg_s", "target_dp_cm", "target_dphi_deg"):
        _finite_list(source, key, getattr(s, key), 3)
    _at_most(source, "target_dp_cm", _norm(s.target_dp_cm), MAX_TARGET_STEP_CM, "cm", "no arm reaches farther",
             "give a step within the arm's reach")
    scale = abs(s.momentum_scale)
    if s.base_momentum:
        for part, h in (("linear", s.base_momentum[:3]), ("angular", s.base_momentum[3:])):
            _at_most(source, "base_momentum", scale * _norm(h), MAX_MOMENTUM, "(|h| times momentum_scale, "
                     f"{part})", "a 10 t spacecraft at 10 m/s", "give a smaller momentum or momentum_scale")
    else:
        _at_most(source, "base_linear_velocity_mm_s", scale * _norm(s.base_linear_velocity_mm_s), MAX_SPEED_MM_S,
                 "mm/s (times momentum_scale)", "proximity operations close at cm/s",
                 "give a slower base or a smaller momentum_scale")
        _rate_bound(source, "base_angular_velocity_deg_s", scale * _norm(s.base_angular_velocity_deg_s), s)
    if s.qdot0_deg_s:
        _rate_bound(source, "qdot0_deg_s", max(abs(x) for x in s.qdot0_deg_s), s)


def _norm(x) -> float:
    return math.sqrt(sum(v * v for v in x))


def _validate_biases(source: str, group: str, keys, cfg) -> None:
    for key, size, bound in keys:
        x = getattr(cfg, key)
        _finite_list(source, f"{group}.{key}", x, size)
        _at_most(source, f"{group}.{key}", _norm(x), bound, "(norm)", "a bias beyond it carries no information "
                 "about the motion", "give a smaller bias")


def _validate_twist_bias(source: str, key: str, x: list[float]) -> None:
    _finite_list(source, key, x, 6)
    _at_most(source, key, _norm(x[:3]), MAX_SPEED_NOISE_M_S, "m/s (norm, linear)", "a bias beyond it carries no "
             "information about the motion", "give a smaller bias")
    _at_most(source, key, _norm(x[3:]), MAX_RATE_NOISE_RAD_S, "rad/s (norm, angular)", "a bias beyond it carries "
             "no information about the motion", "give a smaller bias")


def _validate_thrusters(s: Scenario, source: str) -> None:
    th = s.thrusters
    if th.layout not in LAYOUTS:
        _fail(source, "thrusters.layout", f"is {th.layout!r}; choose one of {LAYOUTS}.")
    for key in ("f_max_N", "rate_hz", "k_linear", "k_angular", "isp_s"):
        v = getattr(th, key)
        if not (math.isfinite(v) and v > 0):
            _fail(source, f"thrusters.{key}", f"is {v}; it must be a positive number.")
    for key in ("start_s", "lever_m", "size_m"):
        if not (math.isfinite(getattr(th, key)) and getattr(th, key) >= 0):
            _fail(source, f"thrusters.{key}", f"is {getattr(th, key)}; it must be >= 0.")
    _at_most(source, "thrusters.f_max_N", th.f_max_N, MAX_THRUST_N, "N", "the largest attitude-control thrusters "
             "flown", "give a smaller thrust")
    _at_most(source, "thrusters.rate_hz", th.rate_hz, MAX_RATE_HZ, "Hz", "the model has nothing faster to resolve",
             "give a slower rate")
    for key in ("k_linear", "k_angular"):
        _at_most(source, f"thrusters.{key}", getattr(th, key), MAX_MOMENTUM_GAIN_PER_PERIOD * th.rate_hz, "1/s",
                 f"k / rate_hz at most {MAX_MOMENTUM_GAIN_PER_PERIOD:g}: the sampled momentum law overshoots beyond",
                 "give a smaller gain or raise thrusters.rate_hz")
    if th.size_m and th.lever_m > th.size_m / 2:
        _fail(source, "thrusters.lever_m", f"is {th.lever_m} m; the thrusters sit on a face: at most size_m / 2 = "
              f"{th.size_m / 2:g} m.")
    if th.h_cmd and (len(th.h_cmd) != 6 or not all(math.isfinite(x) for x in th.h_cmd)):
        _fail(source, "thrusters.h_cmd", f"has {len(th.h_cmd)} entries; give 6 finite numbers ([linear; angular "
              "about To] in T) or none (zero).")
    for part, h in (("linear", th.h_cmd[:3]), ("angular", th.h_cmd[3:])):
        _at_most(source, "thrusters.h_cmd", _norm(h), MAX_MOMENTUM, f"(|h|, {part})", "a 10 t spacecraft at "
                 "10 m/s", "give a smaller momentum")


def _validate_observer(s: Scenario, source: str) -> None:
    o, c, js, f = s.observer, s.camera, s.joint_sensors, s.control_rate_hz
    for key, bounds in (("pose_random_walk", (MAX_POSITION_NOISE_M, MAX_ANGLE_NOISE_RAD)),
                        ("momentum_random_walk", (MAX_MOMENTUM, MAX_MOMENTUM)),
                        ("initial_momentum_std", (MAX_MOMENTUM, MAX_MOMENTUM))):
        v = getattr(o, key)
        if len(v) != 2 or not all(0 <= x <= b for x, b in zip(v, bounds)):
            _fail(source, f"observer.{key}", f"is {v}; give 2 numbers in [0, {bounds[0]:g}] and [0, {bounds[1]:g}] "
                  "(beyond, the filter assumes nothing about the motion).")
    for key, bound in (("position_std", MAX_POSITION_NOISE_M), ("angle_std", MAX_ANGLE_NOISE_RAD)):
        if not 0 <= getattr(o, key) <= bound:
            _fail(source, f"observer.{key}", f"is {getattr(o, key)}; give a standard deviation in [0, {bound:g}] "
                  "(0 = the camera's).")
    if not o.enabled:
        return
    if not f > 0:
        _fail(source, "control_rate_hz", "must be > 0 with observer.enabled (the observer runs at the control rate).")
    _read_at_ticks(s, source, "camera", c, "observer.enabled")
    if js.sample_rate_hz not in (0.0, f) or js.delay_s:
        _fail(source, "joint_sensors", "with observer.enabled the encoders are read at every control tick: give "
              "sample_rate_hz 0 (or control_rate_hz) and delay_s 0.")


def _positive(source: str, group: str, cfg, keys) -> None:
    for key in keys:
        v = getattr(cfg, key)
        if not (math.isfinite(v) and v > 0):
            _fail(source, f"{group}.{key}", f"is {v}; it must be a positive number.")


def _validate_navigation(s: Scenario, source: str) -> None:
    nav, f = s.navigation, s.control_rate_hz
    st, gy = nav.star_tracker, nav.gyro
    _validate_sensor(st, "navigation.star_tracker", {"angle": MAX_ANGLE_NOISE_RAD}, source, whole_samples=False)
    _at_most(source, "navigation.gyro.angular_velocity", gy.angular_velocity, MAX_RATE_NOISE_RAD_S, "rad/s",
             "noise beyond it carries no information about the motion", "give a smaller standard deviation")
    if not gy.angular_velocity >= 0:
        _fail(source, "navigation.gyro.angular_velocity", f"is {gy.angular_velocity}; it must be >= 0.")
    _validate_biases(source, "navigation.gyro", (("bias", 3, MAX_RATE_NOISE_RAD_S),), gy)
    if nav.initial_linear_momentum_error:
        key = "navigation.initial_linear_momentum_error"
        _finite_list(source, key, nav.initial_linear_momentum_error, 3)
        _at_most(source, key, _norm(nav.initial_linear_momentum_error), MAX_MOMENTUM, "kg m/s (norm)",
                 "a 10 t spacecraft at 10 m/s", "give a smaller error")
    if not nav.enabled:
        return
    if not f > 0:
        _fail(source, "control_rate_hz", "must be > 0 with navigation.enabled (the navigation runs at the control "
              "rate).")
    if s.observer.enabled:
        _fail(source, "navigation.enabled", "and observer.enabled both estimate the servicer for the laws; enable "
              "one (the navigation leaves the camera to the target's filter).")
    _read_at_ticks(s, source, "navigation.star_tracker", st, "navigation.enabled")


def _validate_target_filter(s: Scenario, source: str) -> None:
    tf, c = s.target_filter, s.camera
    for key, bound in (("position_std", MAX_POSITION_NOISE_M), ("angle_std", MAX_ANGLE_NOISE_RAD),
                       ("angular_velocity_std", MAX_RATE_NOISE_RAD_S), ("linear_velocity_std", MAX_SPEED_NOISE_M_S),
                       ("angular_acceleration_walk", MAX_ANGULAR_ACCELERATION_NOISE),
                       ("linear_acceleration_walk", MAX_LINEAR_ACCELERATION_NOISE)):
        v = getattr(tf, key)
        if not 0 <= v <= bound:
            _fail(source, f"target_filter.{key}", f"is {v}; give a number in [0, {bound:g}].")
    if not tf.enabled:
        return
    _read_at_ticks(s, source, "camera", c, "target_filter.enabled")
    if not (tf.position_std or c.position) or not (tf.angle_std or c.angle):
        _fail(source, "target_filter", "needs the frames' noise to weigh them: give camera.position and "
              "camera.angle, or target_filter.position_std and angle_std.")


# What a capture's feature needs, as data: (its key, whether it is on, whether what it needs is there, why and what
# to do). validate refuses the first feature on whose need is missing, naming the key.
FEATURE_NEEDS = (
    ("target_filter.enabled", lambda s: s.target_filter.enabled, lambda s: bool(s.target.model),
     "needs a target to estimate; give target.model."),
    ("target_filter.enabled", lambda s: s.target_filter.enabled, lambda s: s.navigation.enabled,
     "composes each camera frame with the servicer's navigation, which never uses the camera (so that no frame "
     "enters two filters); set navigation.enabled: true."),
    ("gripper.enabled", lambda s: s.gripper.enabled, lambda s: bool(s.target.model),
     "needs a target to grasp; give target.model."),
    ("detumble.enabled", lambda s: s.detumble.enabled, lambda s: s.gripper.enabled,
     "acts after the grasp; set gripper.enabled: true."),
    ("detumble.enabled", lambda s: s.detumble.enabled, lambda s: s.thrusters.enabled,
     "brings the joined system to rest with the base thrusters; set thrusters.enabled: true."),
    ("detumble.enabled", lambda s: s.detumble.enabled, lambda s: s.control_rate_hz > 0,
     "is a sampled law; give control_rate_hz > 0."),
    ("detumble.enabled", lambda s: s.detumble.enabled, lambda s: s.navigation.enabled,
     "reads the base pose and twist the servicer's navigation estimates; set navigation.enabled: true."),
)


def _validate_needs(s: Scenario, source: str) -> None:
    for key, on, has, why in FEATURE_NEEDS:
        if on(s) and not has(s):
            _fail(source, key, why)


def _read_at_ticks(s: Scenario, source: str, group: str, cfg, feature: str) -> None:
    """A sensor whose samples a filter reads at the control ticks (CameraFrames): a rate up to the control rate, a
    delay of whole control periods."""
    f = s.control_rate_hz
    if not 0 < cfg.sample_rate_hz <= f:
        _fail(source, f"{group}.sample_rate_hz", f"is {cfg.sample_rate_hz:g}; with {feature} give its rate, in (0, "
              f"control_rate_hz = {f:g}] Hz.")
    if abs(cfg.delay_s * f - round(cfg.delay_s * f)) > 1e-6:
        _fail(source, f"{group}.delay_s", f"is {cfg.delay_s:g} s; with {feature} it must be a whole number of control "
              f"periods (1/{f:g} s).")


def _validate_gripper(s: Scenario, source: str) -> None:
    g = s.gripper
    _positive(source, "gripper", g, ("position_mm", "angle_deg", "linear_velocity_mm_s", "angular_velocity_deg_s",
                                     "dwell_s", "k_t", "k_r", "d_t", "d_r", "check_rate_hz"))
    _at_most(source, "gripper.check_rate_hz", g.check_rate_hz, MAX_RATE_HZ, "Hz", "the model has nothing faster to "
             "resolve", "give a slower rate")
    for key, unit in (("max_force_N", "N"), ("max_torque_Nm", "N m")):
        v = getattr(g, key)
        if not (math.isfinite(v) and v >= 0):
            _fail(source, f"gripper.{key}", f"is {v}; give a load limit >= 0 [{unit}] (0 = none).")


def _validate_detumble(s: Scenario, source: str) -> None:
    d = s.detumble
    _positive(source, "detumble", d, ("K_p", "K_d"))
    if d.tau_max_Nm and not all(math.isfinite(x) and x > 0 for x in d.tau_max_Nm):
        _fail(source, "detumble.tau_max_Nm", f"is {d.tau_max_Nm}; give positive limits [N m] (one, or one per "
              "joint) or none (the model's).")
    period = 1.0 / s.control_rate_hz if s.control_rate_hz > 0 else 0.0
    if not (math.isfinite(d.correction_time_s) and (d.correction_time_s == 0 or d.correction_time_s >= period)):
        _fail(source, "detumble.correction_time_s", f"is {d.correction_time_s} s; give 0 (dead reckoning alone) or "
              f"a time constant of at least the control period ({period:g} s).")


def _validate_target(s: Scenario, source: str) -> None:
    """Refuse a tumbling target that cannot run or is not physical (see validate)."""
    t = s.target
    if t.model:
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
    _validate_sensor(t.sensor, "target.sensor", TARGET_NOISE, source)
    _rate_bound(source, "target.rate_deg_s", t.rate_deg_s, s, t.sensor.sample_rate_hz)
    _at_most(source, "target.com_velocity_mm_s", _norm(t.com_velocity_mm_s), MAX_SPEED_MM_S, "mm/s (norm)",
             "proximity operations close at cm/s", "give a slower target")
    _validate_twist_bias(source, "target.sensor.bias_twist", t.sensor.bias_twist)


def _validate_sensor(cfg, group: str, noise: dict[str, float], source: str, *,
                     whole_samples: bool = True) -> None:
    """Refuse a sensor whose noise levels (`noise`: key -> bound), rate, period or delay are negative or beyond
    their bounds, or (whole_samples) whose delay is not a whole number of samples."""
    for key in tuple(noise) + ("sample_rate_hz", "delay_s", "period"):
        v = getattr(cfg, key)
        if not (math.isfinite(v) and v >= 0) or (key == "period" and v <= 0):
            _fail(source, f"{group}.{key}", f"is {v}; it must be >= 0 (period > 0).")
    for key, bound in noise.items():
        _at_most(source, f"{group}.{key}", getattr(cfg, key), bound, "", "noise beyond it carries no information "
                 "about the motion", "give a smaller standard deviation")
    _at_most(source, f"{group}.sample_rate_hz", cfg.sample_rate_hz, MAX_RATE_HZ, "Hz", "the model has nothing "
             "faster to resolve", "give a slower rate, or 0 (continuous)")
    if cfg.period < MIN_PERIOD_S:
        _fail(source, f"{group}.period", f"is {cfg.period:g} s; at least {MIN_PERIOD_S:g} s (the model has nothing "
              "faster to resolve); give a longer period.")
    _at_most(source, f"{group}.delay_s", cfg.delay_s, MAX_DELAY_S, "s", "a latency that closes no feedback loop",
             "give a shorter delay")
    if cfg.delay_s > 0 and whole_samples:
        steps = cfg.delay_s * cfg.sample_rate_hz
        if cfg.sample_rate_hz == 0 or abs(steps - round(steps)) > 1e-6:
            _fail(source, f"{group}.delay_s", f"is {cfg.delay_s} s; a delay needs sample_rate_hz > 0 and must "
                  "be a whole number of samples.")


def camera_loop_delay_ticks(s: Scenario) -> int | None:
    """The age, in control periods, of the camera measurement the fastest loop (the EE roll) acts on, at worst:
    0 through the observer or the target's filter (the loop closes on the encoders, read at the tick, and the
    filter propagates the camera's correction);
    else, for a camera sampled at f_c with delay L read by a torque hold at f: 1 + L f for f_c = f (the two holds
    update at the same instants, campaign.roll_mode) and ceil((1 / f_c + L) f) for a slower camera (a frame is
    used until the next one arrives). None for continuous control or a continuous, undelayed camera."""
    f, c = s.control_rate_hz, s.camera
    if not f:
        return None
    if s.observer.enabled or s.target_filter.enabled:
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
    if d is None or s.observer.enabled or s.target_filter.enabled:
        return
    rho = roll_loop_radius(a, d)
    if rho > 1.0 + 1e-6:
        c = s.camera
        warnings.warn(f"camera at {c.sample_rate_hz:g} Hz with delay {c.delay_s * 1e3:g} ms read directly by a "
                      f"{s.control_rate_hz:g} Hz loop: the end-effector roll (dt * lambda_max(M^-1 D) = {a:.2f}) "
                      f"behind {d} samples of delay has spectral radius {rho:.3g} > 1 and cannot be stable; enable "
                      "the observer (observer.enabled: true) or detune gains.D_r and gains.K_r.", stacklevel=3)


def check_sampling(s: Scenario, controller_model: dy.RobotModel, x0: PaperState, gains: Gains) -> None:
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


def check_start(s: Scenario, x0: PaperState) -> None:
    """Refuse an initial base rate solved from base_momentum through (4) that turns faster than the steps resolve
    (the fields themselves are checked by validate; this one needs the model's mass matrix)."""
    if s.base_momentum:
        _rate_bound("<scenario>", "base_momentum", math.degrees(float(np.linalg.norm(x0.nu_b[3:]))), s)


def check_capture(s: Scenario, ffp: FreeFloatingPlant, x0: np.ndarray, x0_target: np.ndarray | None,
                  X_WT: RigidTransform) -> None:
    """Refuse a gripper whose joint the fixed steps cannot resolve (gripper.check_resolvable, with the conservative
    reduced mass and inertia of the grasp at the initial configuration) and a detumbling shorter than the thrusters
    allow (detumble.minimum_duration for the joined momentum at the start, about To in T): one line each, naming
    the key. x0, x0_target: the robot's and the target's initial Drake states; X_WT: the frame T."""
    if not s.gripper.enabled or x0_target is None:
        return
    plant = ffp.plant
    context = plant.CreateDefaultContext()
    ffp.set_robot_state(context, x0)
    plant.SetPositionsAndVelocities(context, ffp.target, x0_target)
    E = ffp.ee()
    G = plant.GetFrameByName(s.target.grasp_frame, ffp.target)
    if s.fixed_step or s.integrator in FIXED_STEP_INTEGRATORS:  # error control shrinks its steps to the joint's
        mu, inertia = reduced_mass_and_inertia(grasp_mobility(plant, context, E, G))
        try:
            check_resolvable(gripper_settings(s), mu, inertia, s.max_step_s)
        except GripperError as exc:
            raise ScenarioError(f"scenario: 'gripper': {exc}") from None
    if not s.detumble.enabled:
        return
    origin = np.zeros(3)
    L = plant.CalcSpatialMomentumInWorldAboutPoint(context, origin)
    R_WT, p_WT = X_WT.rotation().matrix(), X_WT.translation()
    h_T = world_to_frame(R_WT, p_WT) @ np.concatenate([L.translational(), L.rotational()])
    p_TC = R_WT.T @ (plant.CalcCenterOfMassPositionInWorld(context) - p_WT)
    p_TB = R_WT.T @ (plant.EvalBodyPoseInWorld(context, ffp.base_body()).translation() - p_WT)
    check_duration(s.duration_s, minimum_duration(h_T, scenario_layout(s), p_TC, p_TB))
