"""Sensors: joint encoders and the end-effector camera, from the plant state, with optional white noise and bias.

Noise is drawn once per `noise_period` [s] from a generator seeded by (seed, stream, sample index), so every output
is a pure function of the context: reproducible, and independent of how often it is evaluated. Sampling and
transport delay are separate Drake blocks (ZeroOrderHold, DiscreteTimeDelay) added by `add_sampling_and_delay`.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder, OutputPort
from pydrake.systems.primitives import DiscreteTimeDelay, ZeroOrderHold

from ffdrake import layouts
from ffdrake.conventions import rotation_from_rotation_vector
from ffdrake.dynamics import RobotModel
from ffdrake.fast import MODE_EE_STATE, FastModel
from ffdrake.plant import X_TB_from_world, paper_state_from_vector
from ffdrake.systems.common import PackedLeaf, build_packed, pose_from_port, pose_to_port, selector, split
from ffdrake.systems.evaluators import Compiled, Computed

# The random streams of the sensors' noise, one per sensor: the draws of one seed are independent across sensors.
STREAMS = {"camera": 1, "joints": 2, "target": 3, "gyro": 4, "star_tracker": 5}


# numpy's SeedSequence (numpy/random/bit_generator.pyx: a 128-bit pool of uint32 words, hashmix and mix) and PCG64's
# seeding from its generate_state(4, uint64) (pcg64.c: pcg_setseq_128_srandom_r, 128-bit arithmetic).
_M32, _M128 = 0xFFFFFFFF, (1 << 128) - 1
_INIT_A, _MULT_A, _INIT_B, _MULT_B = 0x43B0D7E5, 0x931E8875, 0x8B51F9DD, 0x58F38DED
_MIX_L, _MIX_R = 0xCA01F9DD, 0x4973F715
_PCG_MULT = 0x2360ED051FC65DA44385DF649FCCF645
_BLOCK = (16, 4096)  # the fewest and most sample indices `_pcg64_states` seeds at once (a run's block doubles)


def _hash_constants(init: int, mult: int, count: int) -> list[np.uint32]:
    """The multipliers of SeedSequence's hashes: init, init mult, init mult^2, ... (mod 2^32)."""
    c = [init]
    for _ in range(count):
        c.append(c[-1] * mult & _M32)
    return [np.uint32(x) for x in c]


_HASH_A, _HASH_B = _hash_constants(_INIT_A, _MULT_A, 16), _hash_constants(_INIT_B, _MULT_B, 8)


def uint32_words(value: int) -> list[int]:
    """A non-negative integer as SeedSequence reads it: its 32-bit words, lowest first (0 is one word)."""
    if value < 0:
        raise ValueError(f"Draws: seeds, streams and sample indices must be integers >= 0, got {value}.")
    words = [value & _M32]
    value >>= 32
    while value:
        words.append(value & _M32)
        value >>= 32
    return words


def _pcg64_states(prefix: list[int], k0: int, count: int) -> tuple[list[int], list[int]]:
    """(state, inc) of PCG64(SeedSequence(prefix words + words of k)) for k = k0, k0 + 1, ... (Python ints of 128
    bits), the same as numpy's, for the indices from k0 with as many words as k0 (at most `count`): SeedSequence's
    mixing on uint32 arrays and PCG64's seeding on uint64 ones (wrapping like their C code)."""
    n_words = len(uint32_words(k0))
    count = min(count, (1 << 32 * n_words) - k0)
    if n_words <= 2:
        k = np.uint64(k0) + np.arange(count, dtype=np.uint64)
    else:
        k = np.array([k0 + i for i in range(count)], dtype=object)
    entropy = [np.full(count, w, dtype=np.uint32) for w in prefix]
    entropy += [((k >> 32 * i) & _M32).astype(np.uint32) for i in range(n_words)]
    c = _HASH_A if len(entropy) <= 4 else _hash_constants(_INIT_A, _MULT_A, 16 + 4 * (len(entropy) - 4))
    j, shift, mix_l, mix_r = 0, np.uint32(16), np.uint32(_MIX_L), np.uint32(_MIX_R)

    def hashmix(value):
        nonlocal j
        h = (value ^ c[j]) * c[j + 1]
        j += 1
        return h ^ (h >> shift)

    def mix(x, y):
        r = mix_l * x - mix_r * y
        return r ^ (r >> shift)

    pool = [hashmix(entropy[i] if i < len(entropy) else np.zeros(count, dtype=np.uint32)) for i in range(4)]
    for src in range(4):
        for dst in range(4):
            if src != dst:
                pool[dst] = mix(pool[dst], hashmix(pool[src]))
    for src in range(4, len(entropy)):
        for dst in range(4):
            pool[dst] = mix(pool[dst], hashmix(entropy[src]))
    words = []
    for i in range(8):
        h = (pool[i % 4] ^ _HASH_B[i]) * _HASH_B[i + 1]
        words.append((h ^ (h >> shift)).astype(np.uint64))
    seed_hi, seed_lo, seq_hi, seq_lo = (words[2 * i] | words[2 * i + 1] << np.uint64(32) for i in range(4))
    # PCG64's seeding: inc = 2 seq + 1, state = (inc + seed) MULT + inc (mod 2^128), on (high, low) uint64 pairs.
    inc = (seq_hi << np.uint64(1) | seq_lo >> np.uint64(63), seq_lo << np.uint64(1) | np.uint64(1))
    state = _add128(_mul128(_add128(inc, (seed_hi, seed_lo)), _PCG_MULT), inc)
    return ([hi << 64 | lo for hi, lo in zip(state[0].tolist(), state[1].tolist())],
            [hi << 64 | lo for hi, lo in zip(inc[0].tolist(), inc[1].tolist())])


def _add128(a: tuple, b: tuple) -> tuple:
    """a + b mod 2^128 of (high, low) uint64 arrays."""
    lo = a[1] + b[1]
    return a[0] + b[0] + (lo < a[1]), lo


def _mul128(a: tuple, m: int) -> tuple:
    """a m mod 2^128 of (high, low) uint64 arrays and a 128-bit constant m."""
    m_hi, m_lo = np.uint64(m >> 64), np.uint64(m & (1 << 64) - 1)
    x0, x1, y0, y1 = a[1] & _M32, a[1] >> np.uint64(32), m_lo & _M32, m_lo >> np.uint64(32)
    p00, p01, p10, p11 = x0 * y0, x0 * y1, x1 * y0, x1 * y1
    mid = (p00 >> np.uint64(32)) + (p01 & _M32) + (p10 & _M32)
    carry = p11 + (p01 >> np.uint64(32)) + (p10 >> np.uint64(32)) + (mid >> np.uint64(32))  # the high word of a_lo m_lo
    return carry + a[1] * m_hi + a[0] * m_lo, a[1] * m_lo


class Draws:
    """Standard normal noise of `size` entries held over [k period, (k+1) period), seeded by (seed, stream, k):
    np.random.default_rng([seed, stream, k]).standard_normal(size), bitwise, remembering the last sample drawn: the
    outputs of a sensor (and their repeated evaluations within one sample period) share one draw. A pure function
    of t; read-only result.

    One generator is reused: its PCG64 state is set to the one numpy's seeding gives for k (SeedSequence's hash,
    computed for a block of consecutive k at once on arrays: `_pcg64_states`), which costs a few microseconds
    where seeding a new generator costs tens."""

    def __init__(self, seed: int, stream: int, period: float, size: int):
        self._period, self._size = period, size
        self._prefix = uint32_words(int(seed)) + uint32_words(stream)
        self._k, self._e = None, None
        self._k0, self._states, self._incs = 0, [], []
        self._bits = np.random.PCG64(0)
        self._generator = np.random.Generator(self._bits)
        self._pcg = {"state": 0, "inc": 1}
        self._bits_state = {"bit_generator": "PCG64", "state": self._pcg, "has_uint32": 0, "uinteger": 0}

    def __call__(self, t: float) -> np.ndarray:
        k = math.floor(t / self._period + 1e-9)
        if k != self._k:
            i = k - self._k0
            if not 0 <= i < len(self._states):
                self._seed_block(k)
                i = 0
            self._pcg["state"], self._pcg["inc"] = self._states[i], self._incs[i]
            self._bits.state = self._bits_state
            e = self._generator.standard_normal(self._size)
            e.flags.writeable = False
            self._k, self._e = k, e
        return self._e

    def _seed_block(self, k: int) -> None:
        """The states from sample k on: twice the last block's count if k follows it (a run), else the fewest."""
        follows = k == self._k0 + len(self._states)
        count = min(max(2 * len(self._states), _BLOCK[0]), _BLOCK[1]) if follows else _BLOCK[0]
        self._k0 = k
        self._states, self._incs = _pcg64_states(self._prefix, k, count)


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
    state's entries, with no Python call per evaluation); else of a Selector `select` of [q; qdot], a Python block
    `noise` (a PackedLeaf: [q; qdot] + bias + the sample's noise) and a Selector splitting its output."""

    def __init__(self, n: int, *, noise_q: float = 0.0, noise_qdot: float = 0.0, bias_q=0.0, bias_qdot=0.0,
                 noise_period: float = 1e-3, seed: int = 0):
        super().__init__()
        check_levels("JointSensors", noise_period, noise_q, noise_qdot)
        self._std = np.array([noise_q, noise_qdot], dtype=float)
        self._bias = np.concatenate([np.broadcast_to(np.asarray(b, dtype=float), (n,)) for b in (bias_q, bias_qdot)])
        self._draws = Draws(seed, STREAMS["joints"], noise_period, 2 * n)
        state, outputs = layouts.plant_state(n), layouts.joint_sensors(n)
        at = {name: [(0, k) for k in range(state.start(name), state.start(name) + size)] for name, _, size in outputs}
        # The noise of the last sample: std_q e[:n], std_qdot e[n:], +0.0 (not std e = -0.0) where a std is 0.
        self._noisy, self._scale = bool(self._std.any()), np.repeat(self._std, n)
        self._noiseless = [part for part, std in zip(outputs.slices.values(), self._std) if not std]
        self._e, self._noise_e = None, np.zeros(2 * n)
        builder = DiagramBuilder()
        if not (self._noisy or self._bias.any()):
            sel = out = builder.AddNamedSystem("select", selector([("plant_state", state.size)], list(at.items())))
        else:
            sel = builder.AddNamedSystem("select", selector([("plant_state", state.size)],
                                                            [("y", at["q"] + at["qdot"])]))
            leaf = builder.AddNamedSystem("noise", PackedLeaf(outputs.size, outputs.size, self._calc,
                                                              depends_on_time=self._noisy))
            out = builder.AddNamedSystem("noise_outputs", split("y", list(outputs.fields)))
            builder.Connect(sel.get_output_port(0), leaf.get_input_port(0))
            builder.Connect(leaf.get_output_port(0), out.get_input_port(0))
        builder.ExportInput(sel.get_input_port(0), "plant_state")
        for i, name in enumerate(outputs.names):
            builder.ExportOutput(out.get_output_port(i), name)
        builder.BuildInto(self)

    def _noise(self, context) -> np.ndarray:
        """The noise of the sample at the context's time (computed once per sample)."""
        if self._noisy:
            e = self._draws(context.get_time())
            if e is not self._e:
                np.multiply(self._scale, e, out=self._noise_e)
                for part in self._noiseless:
                    self._noise_e[part] = 0.0
                self._e = e
        return self._noise_e

    def _calc(self, context, x, y):
        """y = x + bias + noise, x = [q; qdot] of the plant state (the Selector's)."""
        np.add(x, self._bias, out=y)
        y += self._noise(context)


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
        self._noisy, self._scale, self._zero = bool(self._std.any()), np.repeat(self._std, 3), np.zeros(12)
        self._model = model
        inputs, outputs = self._input_layout(model.n), layouts.CAMERA
        self._pose, self._twist = outputs.slice("ee_pose"), outputs.slice("ee_twist")
        self._evaluate = self._true_outputs(model, outputs, fast)
        leaf = PackedLeaf(inputs.size, outputs.size, self._calc, depends_on_time=self._noisy)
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
        return self._draws(context.get_time()) * self._scale if self._noisy else self._zero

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
