"""The servicer's own navigation from the sensors it carries (a star tracker, a gyro, the joint encoders and the
thrusters' known wrench), never from the camera: an attitude error-state Kalman filter (MEKF) with the gyro bias,
and the linear momentum and the CoM dead-reckoned from a known initial state. From these and the joints, what the
controllers read (the outputs of ffdrake.observer's MomentumObserver: X_TE, nu_e (3), h (5)/(7), v_n (47)).

The state. Attitude R_TB and gyro bias b (in B), error state [dtheta (in B, R = R^ exp([dtheta]^)); db] (6):

    R-dot = R [w_m - b]^ (w_m the gyro, in B),  b-dot = 0 (+ a tunable random walk),

propagated at the control rate with the two-sample rotation vector phi = dt (w0 + w1) / 2 + dt^2 (w0 x w1) / 12
(exact for a rate linear over the period: the local error is dt^3 |w''| / 12), corrected by star-tracker samples of
R_WB (noise a rotation vector in B) at the tick each was taken: late samples update the history slot of their tick
and the history is re-propagated to now with the stored gyro samples and wrenches, as ffdrake.observer does.
Linear part, in the fixed T, dead-reckoned: the servicer's linear momentum P and CoM position c,

    P-dot = R_TB f_b (the thrust force; P is conserved without thrust),  c-dot = P / m,

both by the trapezoidal rule over each period (exact for a constant force in T).

The outputs at tick k (`estimate_outputs`). The base twist nu_b = [v_b; w_b] in B: w_b = w_m - b, and v_b from the
linear rows of h_b = H_b nu_b + H_bm qdot (4), whose left side is R_TB^T P:
v_b = (R_TB^T P - H_b[:3, 3:] w_b - H_bm[:3] qdot) / m (H_b[:3, :3] = m I). The base pose: p_TB = c - R_TB p_BC(q),
with the CoM in B read off the same rows (H_b[:3, 3:] = -m [p_BC]^). Then X_TE = X_TB X_BE(q), nu_e = J [nu_b; qdot]
(3), h = Ad_TB^{-T} h_b about To in T (5) (its linear part is P), v_n = N [nu_b; qdot] (47).

Unobservable directions (the gauge). The star tracker makes the attitude absolute (to its noise), and the gyro bias
observable through it. Nothing the servicer carries measures its translation: P and c are fixed only by the initial
state and the thrust model. An error dP0 of the initial linear momentum stays (it is conserved) and makes the CoM
error grow as dc0 + dP0 t / m; an error of the thrust force integrates into both. These three directions (a rigid
translation of the whole servicer, and its uniform drift) are the gauge that relative measurements (the target's
camera) cannot fix either: a motion common to servicer and target. Since the angular momentum about To depends on
p_TB (h_angular = R_TB h_b,angular + p_TB x P), its error follows c's: dh_angular = dp_TB x P.

Conventions: R_TB, P, c, p_TB in T (T a fixed inertial frame, X_WT given); the base twist [v_b; w_b] in B (the
paper's order); the EE twist [v_e; w_e] in E; the base wrench F_b = [force; torque about Bo] in B; Drake's robot
state [quat_WB (w, x, y, z); p_WB; q; w_WB_W; v_WBo_W; qdot] (layouts.plant_state) for the initial state.

This module is the numpy reference: ffdrake.fast.navigation compiles the tick (`step`, `estimate_outputs`) on the same
flat state (`kernel_offsets`) and settings (`kernel_settings`), and the Drake system runs the compiled one.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from ffdrake import layouts
from ffdrake.conventions import drake_to_paper_velocity, rotation_from_quaternion, skew
from ffdrake.errors import FfdrakeError
from ffdrake.fast import navigation as compiled
from ffdrake.fast.rotations import rotation_from_rotation_vector
from ffdrake.observer import JointTerms, log_so3

NX = 6  # the error state [dtheta (in B); db (in B)]
assert compiled.NX == NX
STD_FLOOR = 1e-9  # rad: the least star-tracker noise assumed (S stays invertible)
_I3, _I6 = np.eye(3), np.eye(NX)
_I3.flags.writeable = _I6.flags.writeable = False

@dataclass(frozen=True)
class Settings:
    """The filter's constants. Args:
        n, r: joints, redundancy. dt: the control period [s]. history: ticks kept (at least latency + 2).
        mass: the servicer's total mass [kg] (the controller's model).
        star_std [rad]: the star tracker's noise assumed (1 sigma per axis, a rotation vector in B).
        gyro_std [rad/s]: the gyro's white noise assumed (1 sigma per sample, one sample per tick).
        bias_rw [rad/s/sqrt(s)]: the random walk of the gyro bias assumed (0: a constant bias).
        attitude_std0 [rad], bias_std0 [rad/s]: the initial standard deviations (per axis).
        attitude_error0 (rotation vector in B [rad]), com_error0 (in T [m]), momentum_error0 (in T [kg m/s]): the
            errors of the initial estimate with respect to the nominal initial state.
    """

    n: int
    r: int
    dt: float
    history: int
    mass: float
    star_std: float
    gyro_std: float
    bias_rw: float = 0.0
    attitude_std0: float = 1e-3
    bias_std0: float = 1e-3
    attitude_error0: tuple[float, float, float] = (0.0, 0.0, 0.0)
    com_error0: tuple[float, float, float] = (0.0, 0.0, 0.0)
    momentum_error0: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        for name in ("star_std", "gyro_std", "bias_rw", "attitude_std0", "bias_std0"):
            x = getattr(self, name)
            if not (math.isfinite(x) and x >= 0):
                raise ValueError(f"navigation.Settings: {name} must be finite and >= 0, got {x}.")
        if not (self.dt > 0 and self.mass > 0 and self.history >= 2):
            raise ValueError(f"navigation.Settings: need dt > 0, mass > 0 and history >= 2 (got {self.dt}, "
                             f"{self.mass}, {self.history}).")


class NavigationHistoryTooShort(FfdrakeError):
    """A star-tracker sample refers to a tick the history no longer holds."""

    @classmethod
    def sample_too_old(cls, tick: int, k: int, K: int) -> NavigationHistoryTooShort:
        return cls(f"navigation: the star-tracker sample of tick {tick} arrived at tick {k}, beyond the history of "
                   f"{K} ticks; give Settings.history of at least the star tracker's latency (in ticks) plus 2.")


# ---------------------------------------------------------------------------------------------------------------
# One period, one sample.


def rotation_increment(w0: np.ndarray, w1: np.ndarray, dt: float) -> np.ndarray:
    """phi with R(t + dt) = R(t) exp([phi]^) for a body rate (in B) linear from w0 to w1 over dt: the two-sample
    rotation vector dt (w0 + w1) / 2 + dt^2 (w0 x w1) / 12 (its error is third order in dt)."""
    return 0.5 * dt * (w0 + w1) + (dt * dt / 12.0) * (skew(w0) @ w1)


@functools.lru_cache(maxsize=64)
def process_noise(cfg: Settings) -> np.ndarray:
    """Q of one period (6x6, read-only): the gyro's white noise (per sample; it enters the angle as sigma dt) and
    the bias random walk (integrated once into the angle)."""
    dt, s2 = cfg.dt, cfg.bias_rw ** 2
    Q = np.zeros((NX, NX))
    Q[:3, :3] = ((cfg.gyro_std * dt) ** 2 + s2 * dt ** 3 / 3.0) * np.eye(3)
    Q[:3, 3:] = Q[3:, :3] = -0.5 * s2 * dt * dt * np.eye(3)
    Q[3:, 3:] = s2 * dt * np.eye(3)
    Q.flags.writeable = False
    return Q


def propagate_attitude(R: np.ndarray, b: np.ndarray, P: np.ndarray, gyro0: np.ndarray, gyro1: np.ndarray,
                       cfg: Settings) -> tuple[np.ndarray, np.ndarray]:
    """One period of the MEKF from the gyro samples at its ends (gyro0, gyro1, in B) with the bias estimate b:
    R <- R exp([phi]^) (rotation_increment of w = gyro - b), P <- Phi P Phi^T + Q with Phi = [[exp(-[phi]^),
    -dt I]; [0, I]] (the error dynamics dtheta-dot = -[w]^ dtheta - db). Returns (R, P)."""
    dR = rotation_from_rotation_vector(rotation_increment(gyro0 - b, gyro1 - b, cfg.dt))
    Phi = _I6.copy()
    Phi[:3, :3] = dR.T
    Phi[:3, 3:] = -cfg.dt * _I3
    return R @ dR, Phi @ P @ Phi.T + process_noise(cfg)


def propagate_linear(R0: np.ndarray, R1: np.ndarray, P: np.ndarray, c: np.ndarray, force: np.ndarray,
                     cfg: Settings) -> tuple[np.ndarray, np.ndarray]:
    """One period of the dead reckoning in T: P-dot = R_TB f (the thrust force f in B, held over the period),
    c-dot = P / m, both trapezoidal with the attitudes R0, R1 at the period's ends. Returns (P, c)."""
    P1 = P + (0.5 * cfg.dt) * ((R0 + R1) @ force)
    return P1, c + (0.5 * cfg.dt / cfg.mass) * (P + P1)


def attitude_update(R: np.ndarray, b: np.ndarray, P: np.ndarray, R_meas: np.ndarray,
                    std: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The MEKF update with a measured attitude R_meas (noise `std` per axis, a rotation vector in B, at least
    STD_FLOOR): innovation y = log(R^T R_meas) (in B), Jacobian [I, 0], Joseph form. Returns (R, b, P, y, S)."""
    y = log_so3(R.T @ R_meas)
    Rn = max(std, STD_FLOOR) ** 2 * _I3
    S = P[:3, :3] + Rn
    K = np.linalg.solve(S, P[:3, :]).T  # P H^T S^-1 with H = [I, 0] (S symmetric)
    dx = K @ y
    IKH = _I6.copy()
    IKH[:, :3] -= K
    P = IKH @ P @ IKH.T + K @ Rn @ K.T
    return R @ rotation_from_rotation_vector(dx[:3]), b + dx[3:], 0.5 * (P + P.T), y, S


# ---------------------------------------------------------------------------------------------------------------
# From the state and the joints: the base and the EE (the outputs).


def com_in_base(terms: JointTerms, mass: float) -> np.ndarray:
    """p_BC(q): the servicer's CoM in B, from the linear rows of H_b (2): H_b[:3, 3:] = -m [p_BC]^."""
    S = terms.H_top[:3, 3:6]
    return np.array([S[1, 2], S[2, 0], S[0, 1]]) / mass


def base_twist(R_TB: np.ndarray, P: np.ndarray, w_b: np.ndarray, terms: JointTerms, qdot: np.ndarray,
               mass: float) -> np.ndarray:
    """nu_b = [v_b; w_b] in B: v_b from the linear rows of (4), R_TB^T P = m v_b + H_b[:3, 3:] w_b + H_bm[:3] qdot
    (H_b[:3, :3] = m I: v_b is Bo's velocity), with the angular rate w_b given."""
    H = terms.H_top
    v_b = (R_TB.T @ P - H[:3, 3:6] @ w_b - H[:3, 6:] @ qdot) / mass
    return np.concatenate([v_b, w_b])


def base_position(R_TB: np.ndarray, c: np.ndarray, terms: JointTerms, mass: float) -> np.ndarray:
    """p_TB = c - R_TB p_BC(q): the base origin from the CoM position c (in T)."""
    return c - R_TB @ com_in_base(terms, mass)


@dataclass
class Estimate:
    """What the controllers need at one tick: the base pose X_TB and twist nu_b (in B), the EE pose X_TE, its twist
    nu_e (3) in E, the momentum h about To in T (5) and v_n (47)."""

    R_TB: np.ndarray
    p_TB: np.ndarray
    nu_b: np.ndarray
    R_TE: np.ndarray
    p_TE: np.ndarray
    nu_e: np.ndarray
    h: np.ndarray
    v_n: np.ndarray


def estimate_outputs(R_TB: np.ndarray, P: np.ndarray, c: np.ndarray, w_b: np.ndarray, terms: JointTerms,
                     qdot: np.ndarray, mass: float) -> Estimate:
    """The Estimate from the attitude, P and c (in T), the bias-corrected gyro w_b (in B) and the joints' terms."""
    nu_b = base_twist(R_TB, P, w_b, terms, qdot, mass)
    p_TB = base_position(R_TB, c, terms, mass)
    v = np.concatenate([nu_b, qdot])
    h_b = terms.H_top @ v
    lin = R_TB @ h_b[:3]  # h = Ad_TB^{-T} h_b (5)
    h = np.concatenate([lin, R_TB @ h_b[3:] + skew(p_TB) @ lin])
    return Estimate(R_TB, p_TB, nu_b, R_TB @ terms.R_BE, p_TB + R_TB @ terms.p_BE, terms.J @ v, h, terms.N @ v)


def initial_state(x0: np.ndarray, R_WT: np.ndarray, p_WT: np.ndarray, terms: JointTerms,
                  cfg: Settings) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(R_TB, P, c, Pcov) at tick 0 from the nominal robot state x0 (Drake's, layouts.plant_state) and X_WT, with
    the settings' initial errors added (R_TB exp(attitude_error0), c + com_error0, P + momentum_error0) and the
    covariance diag(attitude_std0^2, bias_std0^2). `terms` at x0's q."""
    at = layouts.plant_state(cfg.n).slices
    R_WB = rotation_from_quaternion(x0[at["base_quaternion"]])
    v = drake_to_paper_velocity(R_WB, x0[layouts.plant_state(cfg.n).span("base_angular_velocity", "qdot")])
    R_TB = R_WT.T @ R_WB
    p_TB = R_WT.T @ (x0[at["base_position"]] - p_WT)
    P = R_TB @ (terms.H_top[:3] @ v)
    c = p_TB + R_TB @ com_in_base(terms, cfg.mass)
    cov = np.diag([cfg.attitude_std0 ** 2] * 3 + [cfg.bias_std0 ** 2] * 3)
    return (R_TB @ rotation_from_rotation_vector(np.asarray(cfg.attitude_error0, dtype=float)),
            P + np.asarray(cfg.momentum_error0, dtype=float), c + np.asarray(cfg.com_error0, dtype=float), cov)


# ---------------------------------------------------------------------------------------------------------------
# The filter with its history: one flat state vector (a Drake discrete state), laid out as data.

# The header: the last tick, 1 once started, the last star-tracker sample processed, its residual and sqrt diag S,
# and the initial state the first tick starts from (R_TB, P, c, covariance).
HEADER = (("tick", (1,)), ("ready", (1,)), ("frame", (1,)), ("innovation", (3,)), ("innovation_std", (3,)),
          ("R0", (3, 3)), ("momentum0", (3,)), ("com0", (3,)), ("cov0", (NX, NX)))
# One tick of the history: its index, the gyro sample and the base wrench read at it (the one applied over the period
# that ends there), and the state after it: R_TB, the bias, the covariance, P and c.
SLOTS = (("tick", ()), ("gyro", (3,)), ("wrench", (6,)), ("R", (3, 3)), ("bias", (3,)), ("cov", (NX, NX)),
         ("momentum", (3,)), ("com", (3,)))


@functools.lru_cache(maxsize=16)
def _layout(history: int) -> tuple[tuple, tuple, int]:
    """((name, start, stop, shape) of the header, the same of the slots (history first), size)."""
    head, slots, o = [], [], 0
    for name, shape in HEADER:
        k = math.prod(shape)
        head.append((name, o, o + k, shape))
        o += k
    for name, shape in SLOTS:
        k = history * math.prod(shape)
        slots.append((name, o, o + k, (history,) + shape))
        o += k
    return tuple(head), tuple(slots), o


def state_size(history: int) -> int:
    return _layout(history)[2]


@functools.lru_cache(maxsize=16)
def kernel_offsets(history: int) -> tuple[np.ndarray, np.ndarray]:
    """(header, slots): the first entry of each field of the compiled kernels' HEADER and SLOTS
    (ffdrake.fast.navigation) in the flat state, in their order; read-only."""
    head, slots, _ = _layout(history)
    first = [{name: a for name, a, _, _ in fields} for fields in (head, slots)]
    out = tuple(np.array([at[name] for name in names], dtype=np.int64)
                for at, names in zip(first, (compiled.HEADER, compiled.SLOTS)))
    for a in out:
        a.flags.writeable = False
    return out


@functools.lru_cache(maxsize=64)
def kernel_settings(cfg: Settings) -> np.ndarray:
    """The settings array of the compiled kernels (ffdrake.fast.navigation.SETTINGS, in its order): dt, the mass,
    the star tracker's noise variance (at least STD_FLOOR^2, as attitude_update takes it) and Q's entries
    (process_noise); read-only."""
    Q = process_noise(cfg)
    values = {"dt": cfg.dt, "mass": cfg.mass, "star_variance": max(cfg.star_std, STD_FLOOR) ** 2,
              "q_attitude": Q[0, 0], "q_cross": Q[0, 3], "q_bias": Q[3, 3]}
    a = np.array([values[name] for name in compiled.SETTINGS], dtype=float)
    a.flags.writeable = False
    return a


def state_views(x: np.ndarray, history: int) -> tuple[dict, dict]:
    """(header, slots): named views into the flat state x; slots[name] has shape (history, *shape)."""
    head, slots, _ = _layout(history)
    return ({name: x[a:b] if len(shape) == 1 else x[a:b].reshape(shape) for name, a, b, shape in head},
            {name: x[a:b] if len(shape) == 1 else x[a:b].reshape(shape) for name, a, b, shape in slots})


def initial_vector(cfg: Settings, R_TB: np.ndarray, momentum: np.ndarray, com: np.ndarray,
                   cov: np.ndarray) -> np.ndarray:
    """The state before the first tick, which starts from (R_TB, P, c, covariance) with a zero bias estimate."""
    x = np.zeros(state_size(cfg.history))
    head, slots = state_views(x, cfg.history)
    head["tick"][0], head["frame"][0] = -1, -1
    head["R0"][:], head["momentum0"][:], head["com0"][:], head["cov0"][:] = R_TB, momentum, com, cov
    slots["tick"][:] = -1
    return x


@dataclass
class StarSample:
    """A star-tracker sample: its index, the tick it was taken at and the attitude R_WB it measured then."""

    index: int
    tick: int
    R_WB: np.ndarray


def step(x: np.ndarray, cfg: Settings, k: int, gyro: np.ndarray, sample: StarSample | None, R_WT: np.ndarray, *,
         wrench: np.ndarray | None = None) -> None:
    """Tick k of the navigation, in place on its state x: store the gyro sample and the base wrench (F_b in B at Bo,
    the one applied since tick k-1; None = 0), propagate from tick k-1 (the first tick starts from the initial state),
    and if `sample` is new (its index above the last one processed) correct the attitude and bias at the sample's
    tick (R_TB measured = R_WT^T R_WB) and re-propagate to k with the stored gyro samples and wrenches. A tick
    already done is left as it is; raises NavigationHistoryTooShort for a sample older than the history."""
    K = cfg.history
    head, sl = state_views(x, K)
    if k == head["tick"][0]:  # this tick is done (an initialisation event and the periodic one at t = 0)
        return
    s = k % K
    sl["tick"][s] = k
    sl["gyro"][s] = gyro
    sl["wrench"][s] = 0.0 if wrench is None else wrench
    if head["ready"][0] > 0:
        _propagate_slot(sl, cfg, k)
    else:
        sl["R"][s], sl["bias"][s], sl["cov"][s] = head["R0"], 0.0, head["cov0"]
        sl["momentum"][s], sl["com"][s] = head["momentum0"], head["com0"]
        head["ready"][0] = 1.0
    head["tick"][0] = k
    if sample is not None and sample.index > head["frame"][0]:
        _correct(head, sl, cfg, k, sample, R_WT)


def _correct(head: dict, sl: dict, cfg: Settings, k: int, sample: StarSample, R_WT: np.ndarray) -> None:
    """The attitude update at the slot of the sample's tick, then the history re-propagated from there to tick k."""
    slot = sample.tick % cfg.history
    if sample.tick > k or sl["tick"][slot] != sample.tick:
        raise NavigationHistoryTooShort.sample_too_old(sample.tick, k, cfg.history)
    R, b, cov, y, S = attitude_update(sl["R"][slot], sl["bias"][slot], sl["cov"][slot], R_WT.T @ sample.R_WB,
                                      cfg.star_std)
    sl["R"][slot], sl["bias"][slot], sl["cov"][slot] = R, b, cov
    head["innovation"][:], head["innovation_std"][:] = y, np.sqrt(np.diag(S))
    head["frame"][0] = sample.index
    for j in range(sample.tick + 1, k + 1):
        _propagate_slot(sl, cfg, j)


def _propagate_slot(sl: dict, cfg: Settings, j: int) -> None:
    """Slot of tick j <- the propagation of slot j-1 (which holds tick j-1: the history is contiguous)."""
    K = cfg.history
    a, b = (j - 1) % K, j % K
    R0 = sl["R"][a]
    sl["R"][b], sl["cov"][b] = propagate_attitude(R0, sl["bias"][a], sl["cov"][a], sl["gyro"][a], sl["gyro"][b], cfg)
    sl["bias"][b] = sl["bias"][a]
    sl["momentum"][b], sl["com"][b] = propagate_linear(R0, sl["R"][b], sl["momentum"][a], sl["com"][a],
                                                       sl["wrench"][b][:3], cfg)


def current(x: np.ndarray, cfg: Settings) -> dict:
    """The state at its last tick: {tick, R_TB, bias, cov, momentum, com, gyro, innovation, innovation_std}
    (views)."""
    head, sl = state_views(x, cfg.history)
    s = int(head["tick"][0]) % cfg.history
    return {"tick": int(head["tick"][0]), "R_TB": sl["R"][s], "bias": sl["bias"][s], "cov": sl["cov"][s],
            "momentum": sl["momentum"][s], "com": sl["com"][s], "gyro": sl["gyro"][s],
            "innovation": head["innovation"], "innovation_std": head["innovation_std"]}


def current_estimate(x: np.ndarray, cfg: Settings, terms: JointTerms, qdot: np.ndarray) -> tuple[Estimate, dict]:
    """(Estimate, current(x)) at the state's last tick, with the joints' terms and qdot of that tick."""
    c = current(x, cfg)
    return estimate_outputs(c["R_TB"], c["momentum"], c["com"], c["gyro"] - c["bias"], terms, qdot, cfg.mass), c


# ---------------------------------------------------------------------------------------------------------------
# The compiled tick (ffdrake.fast.navigation) on the same state: what the Drake system runs.


def tick_offsets(cfg: Settings, inputs: layouts.Layout, outputs: layouts.Layout) -> np.ndarray:
    """ffdrake.fast.navigation.tick's `at` for the navigation's packed input and output layouts
    (layouts.navigation_inputs, with or without the wrench, and layouts.navigation_outputs); read-only."""
    a = np.concatenate([[cfg.history, cfg.n], *kernel_offsets(cfg.history), compiled.input_offsets(inputs),
                        compiled.output_offsets(outputs)]).astype(np.int64)
    a.flags.writeable = False
    return a


def check_status(status: int, tick: int, k: int, cfg: Settings) -> None:
    """Raise as `step` does for the compiled tick's status at tick k (nothing for DONE): NavigationHistoryTooShort
    for a sample older than the history (`tick`: the sample's)."""
    if status == compiled.SAMPLE_TOO_OLD:
        raise NavigationHistoryTooShort.sample_too_old(tick, k, cfg.history)
    if status == compiled.SINGULAR_S:
        raise np.linalg.LinAlgError(f"navigation: a singular innovation covariance at tick {k}.")


def compiled_step(x: np.ndarray, cfg: Settings, k: int, gyro: np.ndarray, sample: StarSample | None,
                  R_WT: np.ndarray, *, wrench: np.ndarray | None = None) -> None:
    """`step` compiled (ffdrake.fast.navigation.advance): tick k of the filter in place on its state x, with the gyro
    sample (in B) and the base wrench F_b in B at Bo (None = 0). Raises NavigationHistoryTooShort."""
    ho, so = kernel_offsets(cfg.history)
    if sample is None:
        index, tick, R_meas = -1, -1, _NO_R
    else:
        index, tick, R_meas = sample.index, sample.tick, R_WT.T @ sample.R_WB
    status, j = compiled.advance(x, ho, so, cfg.history, k, _f(gyro), _NO_WRENCH if wrench is None else _f(wrench),
                                 index, tick, _f(R_meas), kernel_settings(cfg))
    check_status(status, j, k, cfg)


def compiled_outputs(x: np.ndarray, cfg: Settings, T: np.ndarray, R_BE: np.ndarray, p_BE: np.ndarray,
                     q: np.ndarray, qdot: np.ndarray, y: np.ndarray, offsets: np.ndarray) -> None:
    """y <- `current_estimate`'s outputs at the state's last tick, compiled (ffdrake.fast.navigation.outputs, at
    `offsets`, ffdrake.fast.navigation.output_offsets of layouts.navigation_outputs), with the joints' terms of that
    tick as FastModel.joint_terms gives them (T = [J; H_top; N], R_BE, p_BE) and q, qdot. Poses as layouts.POSE."""
    ho, so = kernel_offsets(cfg.history)
    compiled.outputs(x, ho, so, cfg.history, cfg.n, _f(q), _f(qdot), _f(T), _f(R_BE), _f(p_BE), kernel_settings(cfg),
                     y, offsets)


_NO_R, _NO_WRENCH = np.eye(3), np.zeros(6)


def _f(a: np.ndarray) -> np.ndarray:
    """a as a C-contiguous, writable float array (one numba signature for every caller)."""
    return a if a.flags.c_contiguous and a.flags.writeable and a.dtype == np.float64 else np.array(a, dtype=float)
