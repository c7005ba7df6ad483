"""Sensors: joint encoders and the end-effector camera, from the plant state, with optional white noise and bias.

Noise is drawn once per `noise_period` [s] from a generator seeded by (seed, stream, sample index), so every output
is a pure function of the context: reproducible, and independent of how often it is evaluated. Sampling and
transport delay are separate Drake blocks (ZeroOrderHold, DiscreteTimeDelay) added by `add_sampling_and_delay`.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder, OutputPort
from pydrake.systems.primitives import DiscreteTimeDelay, ZeroOrderHold

from ffdrake import layouts
from ffdrake.conventions import rotation_from_rotation_vector
from ffdrake.dynamics import RobotModel
from ffdrake.fast import MODE_EE_STATE, FastModel
from ffdrake.plant import X_TB_from_world, paper_state_from_vector
from ffdrake.systems.common import PackedLeaf, build_packed, pose_from_port, pose_to_port, selector
from ffdrake.systems.evaluators import Compiled, Computed

# The random streams of the sensors' noise, one per sensor: the draws of one seed are independent across sensors.
STREAMS = {"camera": 1, "joints": 2, "target": 3, "gyro": 4, "star_tracker": 5}


class Draws:
    """Standard normal noise of `size` entries held over [k period, (k+1) period), seeded by (seed, stream, k),
    remembering the last sample drawn: the outputs of a sensor (and their repeated evaluations within one sample
    period) share one draw instead of seeding a generator each. A pure function of t; read-only result."""

    def __init__(self, seed: int, stream: int, period: float, size: int):
        self._seed, self._stream, self._period, self._size = int(seed), stream, period, size
        self._k, self._e = None, None

    def __call__(self, t: float) -> np.ndarray:
        k = int(np.floor(t / self._period + 1e-9))
        if k != self._k:
            e = np.random.default_rng([self._seed, self._stream, k]).standard_normal(self._size)
            e.flags.writeable = False
            self._k, self._e = k, e
        return self._e


def check_levels(name: str, period: float, *levels) -> None:
    for x in levels:
        if np.any(np.asarray(x) < 0) or not np.all(np.isfinite(x)):
            raise ValueError(f"{name}: noise standard deviations must be finite and >= 0, got {x}.")
    if not period > 0:
        raise ValueError(f"{name}: noise_period must be > 0, got {period}.")


class JointSensors(Diagram):
    """Joint encoders. Input `plant_state` (Drake's state vector); outputs `q` [rad] and `qdot` [rad/s], each
    plus `bias` and white noise of standard deviation `noise_q` [rad] / `noise_qdot` [rad/s] (per joint).

    A Diagram: without noise and bias, of one Selector (Drake's C++ primitive: q and qdot are exact copies of the
    state's entries, with no Python call per evaluation); else of a Python block `noise` (a PackedLeaf whose
    output is [q; qdot]) and a Selector."""

    def __init__(self, n: int, *, noise_q: float = 0.0, noise_qdot: float = 0.0, bias_q=0.0, bias_qdot=0.0,
                 noise_period: float = 1e-3, seed: int = 0):
        super().__init__()
        check_levels("JointSensors", noise_period, noise_q, noise_qdot)
        self._n = n
        self._std = np.array([noise_q, noise_qdot], dtype=float)
        self._bias_q = np.broadcast_to(np.asarray(bias_q, dtype=float), (n,)).copy()
        self._bias_qdot = np.broadcast_to(np.asarray(bias_qdot, dtype=float), (n,)).copy()
        self._period, self._seed = noise_period, seed
        self._draws = Draws(seed, STREAMS["joints"], noise_period, 2 * n)
        state, outputs = layouts.plant_state(n), layouts.joint_sensors(n)
        self._q, self._qdot = state.slice("q"), state.slice("qdot")
        if not (self._std.any() or self._bias_q.any() or self._bias_qdot.any()):
            b = DiagramBuilder()
            sel = b.AddNamedSystem("select", selector(
                [("plant_state", state.size)],
                [(name, [(0, k) for k in range(state.start(name), state.start(name) + size)])
                 for name, _, size in outputs]))
            b.ExportInput(sel.get_input_port(0), "plant_state")
            for i, name in enumerate(outputs.names):
                b.ExportOutput(sel.get_output_port(i), name)
            b.BuildInto(self)
        else:
            leaf = PackedLeaf(state.size, outputs.size, self._calc, depends_on_time=bool(self._std.any()))
            build_packed(self, leaf, "noise", state.as_port("plant_state"), outputs)

    def _noise(self, context, part: int) -> np.ndarray:
        if not self._std[part]:
            return np.zeros(self._n)
        e = self._draws(context.get_time())
        return self._std[part] * e[part * self._n:(part + 1) * self._n]

    def _calc(self, context, x, y):
        n = self._n
        y[:n] = x[self._q] + self._bias_q + self._noise(context, 0)
        y[n:] = x[self._qdot] + self._bias_qdot + self._noise(context, 1)


class EndEffectorCamera(Diagram):
    """A tip camera looking at the target: the EE pose relative to the target frame T and its body twist.

    Input `plant_state`; outputs `ee_pose` ([p_TE (3) [m]; R_TE column-major (9)]) and `ee_twist`
    (nu_e = [v_e; w_e] in E [m/s, rad/s]). Optional white noise (standard deviations `noise_position` [m],
    `noise_angle` [rad] as a rotation vector applied in E, `noise_linear_velocity` [m/s], `noise_angular_velocity`
    [rad/s]) and constant biases `bias_position` (3, in T), `bias_angle` (3, rotation vector in E),
    `bias_twist` (6). `fast` selects the compiled kinematics of ffdrake.fast and of systems._kernels (else
    `ee_state` of the plant state as plant.paper_state_from_vector reads it).

    A Diagram (see common.build_packed): the Python block `kinematics` computes [ee_pose; ee_twist] once per
    evaluation, a Selector splits it.
    """

    def __init__(self, model: RobotModel, X_WT, *, noise_position: float = 0.0, noise_angle: float = 0.0,
                 noise_linear_velocity: float = 0.0, noise_angular_velocity: float = 0.0,
                 bias_position=(0.0, 0.0, 0.0), bias_angle=(0.0, 0.0, 0.0), bias_twist=(0.0,) * 6,
                 noise_period: float = 1e-3, seed: int = 0, fast: bool = True):
        super().__init__()
        self._std = np.array([noise_position, noise_angle, noise_linear_velocity, noise_angular_velocity])
        check_levels("EndEffectorCamera", noise_period, self._std)
        self._X_WT = X_WT
        self._bias_p = np.asarray(bias_position, dtype=float)
        self._bias_R = rotation_from_rotation_vector(np.asarray(bias_angle, dtype=float))
        self._bias_twist = np.asarray(bias_twist, dtype=float)
        # Neither noise nor bias: the outputs are the true pose and twist, which the general formulas below give
        # exactly (R I I = R, p + 0 + 0 = p), so they are packed without them.
        self._ideal = not (self._std.any() or self._bias_p.any() or np.any(bias_angle) or self._bias_twist.any())
        self._period = noise_period
        self._seed = int(seed)
        self._draws = Draws(self._seed, STREAMS["camera"], noise_period, 12)
        self._model = model
        inputs, outputs = self._input_layout(model.n), layouts.CAMERA
        self._pose, self._twist = outputs.slice("ee_pose"), outputs.slice("ee_twist")
        self._evaluate = self._true_outputs(model, outputs, fast)
        leaf = PackedLeaf(inputs.size, outputs.size, self._calc, depends_on_time=bool(self._std.any()))
        build_packed(self, leaf, "kinematics", inputs, outputs)

    def _input_layout(self, n: int) -> layouts.Layout:
        """The camera's input ports: `plant_state`."""
        return layouts.plant_state(n).as_port("plant_state")

    def _true_outputs(self, model: RobotModel, outputs: layouts.Layout, fast: bool):
        """The evaluator of the true pose and twist (the compiled kernel's arguments and buffers are allocated once,
        reused every evaluation)."""
        state = layouts.plant_state(model.n)
        return (Compiled(MODE_EE_STATE, FastModel(model), state, outputs, X_WT=self._X_WT) if fast else
                Computed(self._reference, outputs))

    def _reference(self, x: np.ndarray) -> dict:
        s = paper_state_from_vector(x, self._model.n)
        R_TB, p_TB = X_TB_from_world(self._X_WT, s.R_WB, s.p_WB)
        R_TE, p_TE, nu_e = ee_state(self._model, R_TB, p_TB, s.q, s.v)
        return {"ee_pose": pose_to_port(R_TE, p_TE), "ee_twist": nu_e}

    def _noise(self, context) -> np.ndarray:
        if not self._std.any():
            return np.zeros(12)
        return self._draws(context.get_time()) * np.repeat(self._std, 3)

    def _calc(self, context, x, y):
        self._evaluate(x, y)  # the true pose and twist
        if self._ideal:
            return
        R, p = pose_from_port(y[self._pose])
        e = self._noise(context)
        R_noisy = R @ self._bias_R @ rotation_from_rotation_vector(e[3:6])
        y[self._pose] = pose_to_port(R_noisy, p + self._bias_p + e[0:3])
        y[self._twist] = y[self._twist] + self._bias_twist + e[6:12]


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
