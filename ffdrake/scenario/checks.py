"""Every check of a scenario before anything is built: the fields one by one, the combinations of features, and
the stability of the sampled loop (the control rate against the damping, the camera's rate and latency)."""

import math
import warnings

from pydrake.systems.analysis import GetIntegrationSchemes

from ffdrake import dynamics as dy
from ffdrake.controllers import Gains
from ffdrake.errors import ModelError, ScenarioError
from ffdrake.models import model_path, target_path
from ffdrake.plant import PaperState
from ffdrake.sampled_loop import roll_loop_radius, sampling_stability_ratio
from ffdrake.scenario.schema import Scenario, TargetConfig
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
    _validate_thrusters(s, source)
    if s.observer.enabled:
        _validate_observer(s, source)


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
    if th.size_m and th.lever_m > th.size_m / 2:
        _fail(source, "thrusters.lever_m", f"is {th.lever_m} m; the thrusters sit on a face: at most size_m / 2 = "
              f"{th.size_m / 2:g} m.")
    if th.h_cmd and (len(th.h_cmd) != 6 or not all(math.isfinite(x) for x in th.h_cmd)):
        _fail(source, "thrusters.h_cmd", f"has {len(th.h_cmd)} entries; give 6 finite numbers ([linear; angular "
              "about To] in T) or none (zero).")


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


