"""Sensors: joint encoders and the end-effector camera, from the plant state, with optional white noise and bias.

Noise is drawn once per `noise_period` [s] from a generator seeded by (seed, stream, sample index), so every output
is a pure function of the context: reproducible, and independent of how often it is evaluated. Sampling and
transport delay are separate Drake blocks (ZeroOrderHold, DiscreteTimeDelay) added by `add_sampling_and_delay`.
"""

from __future__ import annotations

from functools import partial

import numpy as np
from pydrake.systems.framework import DiagramBuilder, LeafSystem, OutputPort
from pydrake.systems.primitives import DiscreteTimeDelay, ZeroOrderHold

from ffdrake.conventions import skew
from ffdrake.dynamics import RobotModel
from ffdrake.fast import FastModel
from ffdrake.plant import X_TB_from_world, paper_state_from_vector
from ffdrake.systems.common import POSE_SIZE, pose_to_port, value_producer

_CAMERA_STREAM, _JOINT_STREAM = 1, 2


def white_noise(seed: int, stream: int, t: float, period: float, size: int) -> np.ndarray:
    """Standard normal noise held over [k period, (k+1) period), seeded by (seed, stream, k)."""
    k = int(np.floor(t / period + 1e-9))
    return np.random.default_rng([int(seed), stream, k]).standard_normal(size)


def _check_levels(name: str, period: float, *levels) -> None:
    for x in levels:
        if np.any(np.asarray(x) < 0) or not np.all(np.isfinite(x)):
            raise ValueError(f"{name}: noise standard deviations must be finite and >= 0, got {x}.")
    if not period > 0:
        raise ValueError(f"{name}: noise_period must be > 0, got {period}.")


class JointSensors(LeafSystem):
    """Joint encoders. Input `plant_state` (Drake's state vector); outputs `q` [rad] and `qdot` [rad/s], each
    plus `bias` and white noise of standard deviation `noise_q` [rad] / `noise_qdot` [rad/s] (per joint)."""

    def __init__(self, n: int, *, noise_q: float = 0.0, noise_qdot: float = 0.0, bias_q=0.0, bias_qdot=0.0,
                 noise_period: float = 1e-3, seed: int = 0):
        super().__init__()
        _check_levels("JointSensors", noise_period, noise_q, noise_qdot)
        self._n = n
        self._std = np.array([noise_q, noise_qdot], dtype=float)
        self._bias_q = np.broadcast_to(np.asarray(bias_q, dtype=float), (n,)).copy()
        self._bias_qdot = np.broadcast_to(np.asarray(bias_qdot, dtype=float), (n,)).copy()
        self._period, self._seed = noise_period, seed
        self.DeclareVectorInputPort("plant_state", 2 * n + 13)
        self.DeclareVectorOutputPort("q", n, self.CalcQ)
        self.DeclareVectorOutputPort("qdot", n, self.CalcQdot)

    def _noise(self, context, part: int) -> np.ndarray:
        if not self._std[part]:
            return np.zeros(self._n)
        e = white_noise(self._seed, _JOINT_STREAM, context.get_time(), self._period, 2 * self._n)
        return self._std[part] * e[part * self._n:(part + 1) * self._n]

    def CalcQ(self, context, output):
        x = self.get_input_port().Eval(context)
        output.SetFromVector(x[7:7 + self._n] + self._bias_q + self._noise(context, 0))

    def CalcQdot(self, context, output):
        x = self.get_input_port().Eval(context)
        output.SetFromVector(x[13 + self._n:] + self._bias_qdot + self._noise(context, 1))


class EndEffectorCamera(LeafSystem):
    """A tip camera looking at the target: the EE pose relative to the target frame T and its body twist.

    Input `plant_state`; outputs `ee_pose` ([p_TE (3) [m]; R_TE column-major (9)]) and `ee_twist`
    (nu_e = [v_e; w_e] in E [m/s, rad/s]). Optional white noise (standard deviations `noise_position` [m],
    `noise_angle` [rad] as a rotation vector applied in E, `noise_linear_velocity` [m/s], `noise_angular_velocity`
    [rad/s]) and constant biases `bias_position` (3, in T), `bias_angle` (3, rotation vector in E),
    `bias_twist` (6). `fast` selects the compiled kinematics of ffdrake.fast (else `ee_state`).
    """

    def __init__(self, model: RobotModel, X_WT, *, noise_position: float = 0.0, noise_angle: float = 0.0,
                 noise_linear_velocity: float = 0.0, noise_angular_velocity: float = 0.0,
                 bias_position=(0.0, 0.0, 0.0), bias_angle=(0.0, 0.0, 0.0), bias_twist=(0.0,) * 6,
                 noise_period: float = 1e-3, seed: int = 0, fast: bool = True):
        super().__init__()
        self._ee_state = FastModel(model).ee_state if fast else partial(ee_state, model)
        self._std = np.array([noise_position, noise_angle, noise_linear_velocity, noise_angular_velocity])
        _check_levels("EndEffectorCamera", noise_period, self._std)
        self._X_WT = X_WT
        self._bias_p = np.asarray(bias_position, dtype=float)
        self._bias_R = _exp_so3(np.asarray(bias_angle, dtype=float))
        self._bias_twist = np.asarray(bias_twist, dtype=float)
        self._period = noise_period
        self._seed = int(seed)
        self._n = model.n
        self.DeclareVectorInputPort("plant_state", 2 * self._n + 13)
        self._cache = self.DeclareCacheEntry("true_ee", value_producer(self._calc_true),
                                             {self.all_input_ports_ticket()})
        prereq = {self._cache.ticket(), self.time_ticket()}  # the noise depends on time
        self.DeclareVectorOutputPort("ee_pose", POSE_SIZE, self.CalcPose, prerequisites_of_calc=prereq)
        self.DeclareVectorOutputPort("ee_twist", 6, self.CalcTwist, prerequisites_of_calc=prereq)

    def _calc_true(self, context, value) -> None:
        s = paper_state_from_vector(self.get_input_port().Eval(context), self._n)
        R_TB, p_TB = X_TB_from_world(self._X_WT, s.R_WB, s.p_WB)
        value.set_value(self._ee_state(R_TB, p_TB, s.q, s.v))

    def _noise(self, context) -> np.ndarray:
        if not self._std.any():
            return np.zeros(12)
        e = white_noise(self._seed, _CAMERA_STREAM, context.get_time(), self._period, 12)
        return e * np.repeat(self._std, 3)

    def CalcPose(self, context, output):
        R, p, _ = self._cache.Eval(context)
        e = self._noise(context)
        output.SetFromVector(pose_to_port(R @ self._bias_R @ _exp_so3(e[3:6]), p + self._bias_p + e[0:3]))

    def CalcTwist(self, context, output):
        _, _, nu = self._cache.Eval(context)
        output.SetFromVector(nu + self._bias_twist + self._noise(context)[6:12])


def ee_state(model: RobotModel, R_TB, p_TB, q, v) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(R_TE, p_TE, nu_e = [v_e; w_e] in E) at a state (reference for FastModel.ee_state)."""
    kin = model.kinematics(R_TB, p_TB, q, v)
    R_TE = kin.R_RE
    return R_TE, kin.p_RE, np.concatenate([R_TE.T @ kin.v_E, R_TE.T @ kin.w_E])


def add_sampling_and_delay(builder: DiagramBuilder, port: OutputPort, name: str, *, rate_hz: float,
                           delay_s: float) -> OutputPort:
    """`port` sampled at `rate_hz` (a ZeroOrderHold; 0 = continuous) and delayed by `delay_s` (a DiscreteTimeDelay
    of delay_s * rate_hz samples, which must be a whole number). Returns the port to read instead."""
    if rate_hz < 0 or delay_s < 0:
        raise ValueError(f"{name}: sample rate and delay must be >= 0 (got {rate_hz} Hz, {delay_s} s).")
    if rate_hz == 0:
        if delay_s > 0:
            raise ValueError(f"{name}: a transport delay needs a sample rate (give sample_rate_hz > 0).")
        return port
    period = 1.0 / rate_hz
    steps = delay_s * rate_hz
    if abs(steps - round(steps)) > 1e-6:
        raise ValueError(f"{name}: delay {delay_s} s is not a whole number of samples at {rate_hz} Hz.")
    size = port.size()
    steps = int(round(steps))
    # A DiscreteTimeDelay samples its own input: y(k) = u(k - steps). Chaining it behind a hold would add a step.
    block = DiscreteTimeDelay(period, steps, size) if steps else ZeroOrderHold(period, size)
    sampler = builder.AddNamedSystem(f"{name}_{'delay' if steps else 'sampler'}", block)
    builder.Connect(port, sampler.get_input_port())
    out = sampler.get_output_port()
    return out


def _exp_so3(w: np.ndarray) -> np.ndarray:
    th = float(np.linalg.norm(w))
    if th < 1e-12:
        return np.eye(3)
    K = skew(w / th)
    return np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K

