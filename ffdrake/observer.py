"""The momentum-aware observer for real sensors (a slow, delayed camera and noisy encoders): an error-state extended
Kalman filter on the base pose X_TB and the momentum h, propagated at the control rate with the measured joints and
corrected by delayed camera frames. The functions here are the numpy reference, `step` its tick, and the layout of
the filter's flat state and settings (`header_fields`, `slot_fields`, `SETTINGS`); ffdrake.fast.observer compiles the
tick on that layout.

Why this form. Between camera frames the free-floating model needs no torque and no dynamics integration: with the
momentum h conserved (Sec. II, h-dot = 0; with base thrusters, h-dot = G(X_TB) F_b, their known wrench) and the
joints measured, the base twist is a function of the state,

    nu_b = H_b^{-1} (h_b - H_bm qdot),   h_b = Ad_TB^T h  (the inverse of (4)-(5); `base_twist_from_momentum`),

and the base pose follows kinematically (R_TB-dot = R_TB [w_b]^, p_TB-dot = R_TB v_b). The EE pose and twist the
controllers need follow from it and q: X_TE = X_TB X_BE(q), nu_e = J [nu_b; qdot] (3), v_n = N [nu_b; qdot] (47).
So the filter state is x = (X_TB, h) (error state [dp_TB (3, in T); dtheta_B (3, R = R^ exp([dtheta]^)); dh (6)],
12), with h a state of zero (or small, tunable) process noise: the camera noise averages out of h instead of
entering it sample by sample as in the static map (46)-(48). The propagation uses the measured joints, so the
filter's error dynamics do not depend on the torque or on the controller (the estimate is the plant's kinematics,
not a model of the closed loop).

A camera frame (the EE pose in T, taken at a control tick `latency` ticks before it arrives) corrects the state
*at the tick it was taken*: the filter keeps a history of the control-rate states (a ring buffer in its flat state,
`state_views`), makes the EKF update there and re-propagates to the present with the stored joints and wrenches
(no approximation of the delay).
The first frame initialises the filter: X_TB from the frame and q at its tick, h from (46)-(48) with the frame's
twist (its only use of the camera twist), the covariance from the sensors' noise.

Conventions: p_TB, h_linear in T; the base twist [v_b; w_b] in B (the paper's order); the EE twist [v_e; w_e] in E;
the camera's position noise in T, its angle noise a rotation vector in E (as `systems.sensors.EndEffectorCamera`).
Propagation: Heun's method on SO(3) x R^3 x R^6 (second order: with exact joints the state is exact to ~1e-11 over a
camera period at 2 kHz); covariance: Phi = I + F dt + (F dt)^2 / 2.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ffdrake.controllers import Measurements, base_twist
from ffdrake.conventions import cross, rotation_from_rotation_vector, skew
from ffdrake.momentum_management import wrench_to_target

NX = 12  # the error state [dp_TB (in T); dtheta_B; dh]
STD_FLOOR = 1e-9  # m, rad: the least camera noise assumed (S stays invertible)


def log_so3(R: np.ndarray) -> np.ndarray:
    """The rotation vector w with exp([w]^) = R (angles below pi)."""
    c = min(1.0, max(-1.0, 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)))
    th = float(np.arccos(c))
    v = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if th < 1e-4:
        return v * (1.0 + th * th / 6.0)
    return v * (th / np.sin(th))


def momentum_about_base(R_TB: np.ndarray, p_TB: np.ndarray, h: np.ndarray) -> np.ndarray:
    """h_b = Ad_TB^T h: the momentum about Bo in B from h about To in T (the inverse of (5))."""
    return np.concatenate([R_TB.T @ h[:3], R_TB.T @ (h[3:] - cross(p_TB, h[:3]))])


def momentum_about_target(R_TB: np.ndarray, p_TB: np.ndarray, h_b: np.ndarray) -> np.ndarray:
    """h = Ad_TB^{-T} h_b (5): the momentum about To in T from h_b about Bo in B."""
    lin = R_TB @ h_b[:3]
    return np.concatenate([lin, R_TB @ h_b[3:] + cross(p_TB, lin)])


def base_twist_from_momentum(R_TB: np.ndarray, p_TB: np.ndarray, h: np.ndarray, Hb_inv: np.ndarray,
                             c: np.ndarray) -> np.ndarray:
    """nu_b = [v_b; w_b] (in B) = H_b^{-1} (Ad_TB^T h - H_bm qdot), with c = H_bm qdot: the base twist that the
    momentum h (about To, in T) and the joint rates impose (the first block row of T_N^{-1}, from (4)-(5))."""
    return Hb_inv @ (momentum_about_base(R_TB, p_TB, h) - c)


@dataclass
class JointTerms:
    """What the filter needs from the joints at one tick (all independent of the base pose). Args:
        H_top: the first six rows of the mass matrix (2), 6 x (6+n): [H_b, H_bm].
        J: the EE Jacobian (3), 6 x (6+n), [v_e; w_e] in E.
        N: the null-space matrix (23), r x (6+n) (null(T) = null([J; H_b H_bm]) does not depend on the pose).
        R_BE, p_BE: the EE pose in B.
    """

    H_top: np.ndarray
    J: np.ndarray
    N: np.ndarray
    R_BE: np.ndarray
    p_BE: np.ndarray

    @functools.cached_property
    def Hb_inv(self) -> np.ndarray:
        """H_b(q)^{-1} (6x6), computed once (or given: `terms.Hb_inv = ...`)."""
        return np.linalg.inv(self.H_b)

    @property
    def H_b(self) -> np.ndarray:
        """The base's locked inertia H_b (2), 6x6."""
        return self.H_top[:, :6]

    @property
    def H_bm(self) -> np.ndarray:
        """The coupling inertia H_bm (2), 6 x n."""
        return self.H_top[:, 6:]


TermsFn = Callable[[np.ndarray], JointTerms]


def joint_terms(model, q: np.ndarray) -> JointTerms:
    """JointTerms from the reference dynamics (numpy; `fast_joint_terms` is the compiled equivalent)."""
    from ffdrake import dynamics as dy
    n = model.n
    kin = model.kinematics(np.eye(3), np.zeros(3), q, np.zeros(6 + n))
    H, J = dy.mass_matrix(kin), dy.ee_jacobian(kin)
    if model.r:
        N = dy.nullspace_matrix(dy.nullspace_basis(np.vstack([J, H[:6]]), model.redundant), H)
    else:
        N = np.zeros((0, 6 + n))
    R_BE, p_BE = model.ee_pose_in_base(q)
    return JointTerms(H[:6].copy(), J, N, R_BE, p_BE)


def fast_joint_terms(fast) -> TermsFn:
    """A TermsFn on a `FastModel` (its compiled `joint_terms`)."""

    def terms(q: np.ndarray) -> JointTerms:
        T, R_BE, p_BE = fast.joint_terms(q)
        return JointTerms(T[6:12], T[0:6], T[12:], R_BE, p_BE)

    return terms


# ---------------------------------------------------------------------------------------------------------------
# Propagation, update, initialisation (one tick, one frame).


def propagate(R: np.ndarray, p: np.ndarray, h: np.ndarray, P: np.ndarray, Hi0: np.ndarray, c0: np.ndarray,
              Hi1: np.ndarray, c1: np.ndarray, dt: float, Q: np.ndarray,
              F_b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One control period from tick k-1 (H_b^{-1} = Hi0, H_bm qdot = c0) to tick k (Hi1, c1) with the base wrench
    F_b ([force; torque about Bo] in B, held over the period; the thrusters'): Heun's method on SO(3) x R^3 x R^6
    for the base pose with nu_b = base_twist_from_momentum and h-dot = G(X_TB) F_b (momentum_management.
    wrench_to_target; h constant when F_b = 0), and P <- Phi P Phi^T + Q with Phi from the error dynamics F at
    tick k-1 (`error_dynamics`). Returns (R, p, h, P)."""
    w0 = wrench_to_target(R, p) @ F_b
    nu0 = base_twist_from_momentum(R, p, h, Hi0, c0)
    R1 = R @ rotation_from_rotation_vector(dt * nu0[3:])
    p1 = p + dt * (R @ nu0[:3])
    nu1 = base_twist_from_momentum(R1, p1, h + dt * w0, Hi1, c1)
    R_new = R @ rotation_from_rotation_vector(0.5 * dt * (nu0[3:] + nu1[3:]))
    p_new = p + 0.5 * dt * (R @ nu0[:3] + R1 @ nu1[:3])
    h_new = h + 0.5 * dt * (w0 + wrench_to_target(R1, p1) @ F_b)
    Fd = error_dynamics(R, p, h, Hi0, nu0, F_b) * dt
    Phi = np.eye(NX) + Fd + 0.5 * Fd @ Fd
    return R_new, p_new, h_new, Phi @ P @ Phi.T + Q


def error_dynamics(R: np.ndarray, p: np.ndarray, h: np.ndarray, Hb_inv: np.ndarray, nu_b: np.ndarray,
                   F_b: np.ndarray) -> np.ndarray:
    """F (12x12) of d/dt [dp; dtheta; dh] = F [dp; dtheta; dh] at the estimate, with the base wrench F_b = [f; m]
    (in B) whose h-dot = [R f; R m + p x R f] depends on the pose:

        dp-dot = R dv_b - R [v_b]^ dtheta,   dtheta-dot = dw_b - [w_b]^ dtheta,
        dh-dot = [-R [f]^ dtheta;  -[R f]^ dp - (R [m]^ + [p]^ R [f]^) dtheta],
        dnu_b = H_b^{-1} (G_p dp + G_theta dtheta + Ad^T dh)  (h_b = Ad_TB^T h linearised)."""
    hl, ha = h[:3], h[3:]
    Rt = R.T
    G = np.zeros((6, NX))
    G[3:, 0:3] = Rt @ skew(hl)  # d h_b / d p
    G[0:3, 3:6] = skew(Rt @ hl)  # d h_b / d theta
    G[3:, 3:6] = skew(Rt @ (ha - cross(p, hl)))
    G[0:3, 6:9] = Rt  # Ad_TB^T
    G[3:, 6:9] = -Rt @ skew(p)
    G[3:, 9:12] = Rt
    dnu = Hb_inv @ G
    F = np.zeros((NX, NX))
    F[0:3] = R @ dnu[:3]
    F[0:3, 3:6] -= R @ skew(nu_b[:3])
    F[3:6] = dnu[3:]
    F[3:6, 3:6] -= skew(nu_b[3:])
    Rf = R @ skew(F_b[:3])
    F[6:9, 3:6] = -Rf
    F[9:12, 0:3] = -skew(R @ F_b[:3])
    F[9:12, 3:6] = -(R @ skew(F_b[3:]) + skew(p) @ Rf)
    return F


def process_noise(R: np.ndarray, Hb_inv: np.ndarray, H_bm: np.ndarray, dt: float, *, qdot_std: float,
                  pose_rw: tuple[float, float], momentum_rw: tuple[float, float]) -> np.ndarray:
    """Q of one period: the joint-rate noise through nu_b (dnu_b = -H_b^{-1} H_bm dqdot, held over dt), and random
    walks of the pose (pose_rw = (position [m/sqrt(s)], angle [rad/sqrt(s)])) and of h (momentum_rw = (linear
    [kg m/s/sqrt(s)], angular [kg m^2/s/sqrt(s)]), 0 = h strictly conserved)."""
    Q = np.zeros((NX, NX))
    if qdot_std:
        B = -Hb_inv @ H_bm * dt
        B[:3] = R @ B[:3]
        Q[:6, :6] = qdot_std ** 2 * B @ B.T
    d = np.concatenate([np.full(3, pose_rw[0] ** 2), np.full(3, pose_rw[1] ** 2), np.full(3, momentum_rw[0] ** 2),
                        np.full(3, momentum_rw[1] ** 2)]) * dt
    return Q + np.diag(d)


def camera_noise(R_TB: np.ndarray, terms: JointTerms, n: int, *, position_std: float, angle_std: float,
                 q_std: float) -> np.ndarray:
    """The covariance (6x6) of a frame's residual [p_TE (in T); rotation vector in E]: the camera's own noise (at
    least STD_FLOOR) and the encoder noise through X_BE(q) (d[p_BE; theta_E] = J_m dq, in E)."""
    Rc = np.diag([max(position_std, STD_FLOOR) ** 2] * 3 + [max(angle_std, STD_FLOOR) ** 2] * 3)
    if q_std:
        R_TE = R_TB @ terms.R_BE
        G = np.vstack([R_TE @ terms.J[:3, 6:6 + n], terms.J[3:, 6:6 + n]])
        Rc = Rc + q_std ** 2 * G @ G.T
    return Rc


def frame_residual(R_TB: np.ndarray, p_TB: np.ndarray, terms: JointTerms, R_TE: np.ndarray,
                   p_TE: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(y, Hm): the innovation y = [p_TE - p^_TE (in T); log(R^_TE^T R_TE) (in E)] of a frame against the estimate
    at its tick, and its Jacobian Hm (6x12) with respect to the error state."""
    p_hat = p_TB + R_TB @ terms.p_BE
    R_hat = R_TB @ terms.R_BE
    y = np.concatenate([p_TE - p_hat, log_so3(R_hat.T @ R_TE)])
    Hm = np.zeros((6, NX))
    Hm[0:3, 0:3] = np.eye(3)
    Hm[0:3, 3:6] = -R_TB @ skew(terms.p_BE)
    Hm[3:6, 3:6] = terms.R_BE.T
    return y, Hm


def update(R: np.ndarray, p: np.ndarray, h: np.ndarray, P: np.ndarray, y: np.ndarray, Hm: np.ndarray,
           Rn: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The EKF update with innovation y, Jacobian Hm and noise Rn (Joseph form). Returns (R, p, h, P, S)."""
    S = Hm @ P @ Hm.T + Rn
    K = np.linalg.solve(S, Hm @ P).T
    dx = K @ y
    IKH = np.eye(NX) - K @ Hm
    P = IKH @ P @ IKH.T + K @ Rn @ K.T
    return R @ rotation_from_rotation_vector(dx[3:6]), p + dx[0:3], h + dx[6:], 0.5 * (P + P.T), S


def initial_state(terms: JointTerms, qdot: np.ndarray, R_TE: np.ndarray, p_TE: np.ndarray, nu_e: np.ndarray,
                  n: int, *, position_std: float, angle_std: float, q_std: float, twist_std: tuple[float, float],
                  momentum_std: tuple[float, float]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(R_TB, p_TB, h, P) from the first frame (pose and twist at its tick) and the joints there:
    X_TB = X_TE X_BE(q)^{-1}; h from (46)-(48), nu_b = J_b^{-1} (nu_e - J_m qdot), h = Ad_TB^{-T} (H_b nu_b + H_bm
    qdot); P: the frame's pose noise mapped to the base pose, and for h the twist noise (twist_std = (linear [m/s],
    angular [rad/s])) through (46)-(48) plus momentum_std = (linear, angular) (uncorrelated)."""
    R_TB = R_TE @ terms.R_BE.T
    p_TB = p_TE - R_TB @ terms.p_BE
    Jb = terms.J[:, :6]
    nu_b = base_twist(terms.J, Measurements(q=np.zeros(n), qdot=qdot, R_TE=R_TE, p_TE=p_TE, nu_e=nu_e))
    Hb = terms.H_b
    h = momentum_about_target(R_TB, p_TB, Hb @ nu_b + terms.H_bm @ qdot)
    _, Hm = frame_residual(R_TB, p_TB, terms, R_TE, p_TE)
    Hp = np.linalg.inv(Hm[:, :6])
    P = np.zeros((NX, NX))
    P[:6, :6] = Hp @ camera_noise(R_TB, terms, n, position_std=position_std, angle_std=angle_std, q_std=q_std) @ Hp.T
    Ad_inv_T = np.zeros((6, 6))  # h = Ad^{-T} h_b
    Ad_inv_T[:3, :3] = R_TB
    Ad_inv_T[3:, 3:] = R_TB
    Ad_inv_T[3:, :3] = skew(p_TB) @ R_TB
    G = Ad_inv_T @ Hb @ np.linalg.inv(Jb)
    Sv = np.diag([twist_std[0] ** 2] * 3 + [twist_std[1] ** 2] * 3)
    P[6:, 6:] = G @ Sv @ G.T + np.diag([momentum_std[0] ** 2] * 3 + [momentum_std[1] ** 2] * 3)
    return R_TB, p_TB, h, P


def estimate_outputs(R_TB: np.ndarray, p_TB: np.ndarray, h: np.ndarray, terms: JointTerms,
                     qdot: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """What the controllers need from the state at one tick: (R_TE, p_TE, nu_e (3), v_n (47), nu_b)."""
    nu_b = base_twist_from_momentum(R_TB, p_TB, h, terms.Hb_inv, terms.H_bm @ qdot)
    v = np.concatenate([nu_b, qdot])
    return R_TB @ terms.R_BE, p_TB + R_TB @ terms.p_BE, terms.J @ v, terms.N @ v, nu_b


# ---------------------------------------------------------------------------------------------------------------
# The filter with its history: one flat state vector (a Drake discrete state), laid out as data.


@dataclass(frozen=True)
class Settings:
    """The filter's constants. Args:
        n, r: joints, redundancy. dt: the control period [s]. history: ticks kept (at least latency + 2).
        position_std [m], angle_std [rad]: the camera pose noise assumed (1 sigma; position in T, angle in E).
        twist_std: (linear [m/s], angular [rad/s]) of the camera twist, used once, at initialisation.
        q_std [rad], qdot_std [rad/s]: the encoders' noise assumed.
        pose_rw: random walk of the base pose (position [m/sqrt(s)], angle [rad/sqrt(s)]): model error.
        momentum_rw: random walk of h (linear, angular, per sqrt(s)); 0 = h strictly conserved.
        momentum_std: (linear, angular) added to the initial h covariance.
    """

    n: int
    r: int
    dt: float
    history: int
    position_std: float
    angle_std: float
    twist_std: tuple[float, float]
    q_std: float
    qdot_std: float
    pose_rw: tuple[float, float] = (0.0, 0.0)
    momentum_rw: tuple[float, float] = (0.0, 0.0)
    momentum_std: tuple[float, float] = (0.0, 0.0)


# The entries of the compiled kernels' settings array (kernel_settings packs it).
SETTINGS = ("dt", "qdot_std", "position_std", "angle_std", "q_std", "pose_rw_position", "pose_rw_angle",
            "momentum_rw_linear", "momentum_rw_angular")
# The filter state's fields, in order: the header, then one array per slot field (shapes in header_fields and
# slot_fields; the compiled kernels take their offsets, `kernel_offsets`, in this order).
HEADER = ("tick", "ready", "frame", "innovation", "innovation_std")
SLOTS = ("tick", "q", "qdot", "R", "p", "h", "P", "Hb_inv", "H_bm", "J", "R_BE", "p_BE", "wrench")


@functools.lru_cache(maxsize=64)
def kernel_settings(cfg: Settings) -> np.ndarray:
    """The settings array of the compiled kernels (SETTINGS, in its order; the camera noise at least STD_FLOOR, as
    `camera_noise` takes it); read-only."""
    a = np.array([cfg.dt, cfg.qdot_std, max(cfg.position_std, STD_FLOOR), max(cfg.angle_std, STD_FLOOR), cfg.q_std,
                  *cfg.pose_rw, *cfg.momentum_rw], dtype=float)
    assert a.size == len(SETTINGS)
    a.flags.writeable = False
    return a


def header_fields() -> list[tuple[str, tuple[int, ...]]]:
    """The header of the filter's state, in the order HEADER: the last tick, initialised flag, last frame index
    processed, the last frame's innovation [p (T); rotation vector (E)] and the square roots of diag(S) at it."""
    shapes = {"tick": (1,), "ready": (1,), "frame": (1,), "innovation": (6,), "innovation_std": (6,)}
    return [(name, shapes[name]) for name in HEADER]


def slot_fields(n: int) -> list[tuple[str, tuple[int, ...]]]:
    """One tick of the history, in the order SLOTS: its index, the joints, the filter state (R_TB, p_TB, h, P)
    after that tick, the joint terms the propagation and the update need, and the base wrench read at the tick (the
    one applied over the period that ends there)."""
    shapes = {"tick": (), "q": (n,), "qdot": (n,), "R": (3, 3), "p": (3,), "h": (6,), "P": (NX, NX),
              "Hb_inv": (6, 6), "H_bm": (6, n), "J": (6, 6 + n), "R_BE": (3, 3), "p_BE": (3,), "wrench": (6,)}
    return [(name, shapes[name]) for name in SLOTS]


@functools.lru_cache(maxsize=16)
def _layout(n: int, history: int) -> tuple[tuple, tuple, int]:
    """((name, start, stop, shape) of the header, the same of the slots (shape with the history first), size)."""
    head, slots, o = [], [], 0
    for name, shape in header_fields():
        k = math.prod(shape)
        head.append((name, o, o + k, shape))
        o += k
    for name, shape in slot_fields(n):
        k = history * math.prod(shape)
        slots.append((name, o, o + k, (history,) + shape))
        o += k
    return tuple(head), tuple(slots), o


def state_size(n: int, history: int) -> int:
    return _layout(n, history)[2]


@functools.lru_cache(maxsize=16)
def kernel_offsets(n: int, history: int) -> tuple[np.ndarray, np.ndarray]:
    """(header, slots): the first entry of each field in the flat state, in the kernels' order; read-only."""
    head, slots, _ = _layout(n, history)
    out = tuple(np.array([a for _, a, _, _ in fields], dtype=np.int64) for fields in (head, slots))
    for a in out:
        a.flags.writeable = False
    return out


def state_views(x: np.ndarray, n: int, history: int) -> tuple[dict, dict]:
    """(header, slots): named views into the flat state x; slots[name] has shape (history, *shape)."""
    head, slots, _ = _layout(n, history)
    return ({name: x[a:b] for name, a, b, _ in head},
            {name: x[a:b].reshape(shape) for name, a, b, shape in slots})


def initial_vector(n: int, history: int) -> np.ndarray:
    """The state before the first tick: no tick, not initialised, no frame (-1), every slot empty (tick -1)."""
    x = np.zeros(state_size(n, history))
    head, slots = state_views(x, n, history)
    head["tick"][0], head["frame"][0] = -1, -1
    slots["tick"][:] = -1
    return x


@dataclass
class Frame:
    """A camera frame: its index, the tick it was taken at, the EE pose in T and twist in E measured then."""

    index: int
    tick: int
    R_TE: np.ndarray
    p_TE: np.ndarray
    nu_e: np.ndarray


class HistoryTooShort(RuntimeError):
    """A frame refers to a tick the history no longer holds (latency longer than the history)."""

    @classmethod
    def frame_too_old(cls, frame_tick: int, k: int, K: int) -> HistoryTooShort:
        return cls(f"observer: the frame of tick {frame_tick} arrived at tick {k}, beyond the history of {K} ticks; "
                   "give Settings.history of at least the camera latency (in ticks) plus 2.")

    @classmethod
    def tick_missing(cls, slots: dict, cfg: Settings, j: int) -> HistoryTooShort:
        """Tick j is not in the history: its slot holds another tick."""
        return cls(f"observer: tick {j} is not in the history (holds {slots['tick'][j % cfg.history]:g}).")


def step(x: np.ndarray, cfg: Settings, k: int, q: np.ndarray, qdot: np.ndarray, terms: JointTerms,
         frame: Frame | None, *, wrench: np.ndarray | None = None) -> None:
    """Tick k of the filter, in place on its state x: store the joints, their terms and the base wrench (F_b in B
    at Bo [N; N m], the one applied since tick k-1; None = 0), propagate from tick k-1, and if `frame` is new (its
    index above the last one processed) initialise from it or correct the state at the frame's tick and
    re-propagate to k with the stored joints and wrenches. A tick already done is left as it is. The numpy
    reference of ffdrake.fast.observer.step; both raise HistoryTooShort."""
    F_b = np.zeros(6) if wrench is None else wrench
    K, n = cfg.history, cfg.n
    head, sl = state_views(x, n, K)
    if k == head["tick"][0]:  # this tick is done (an initialisation event and the periodic one at t = 0)
        return
    s = k % K
    sl["tick"][s] = k
    sl["q"][s], sl["qdot"][s] = q, qdot
    sl["Hb_inv"][s], sl["H_bm"][s], sl["J"][s] = terms.Hb_inv, terms.H_bm, terms.J
    sl["R_BE"][s], sl["p_BE"][s], sl["wrench"][s] = terms.R_BE, terms.p_BE, F_b
    ready = head["ready"][0] > 0
    if ready:
        _propagate_ticks(sl, cfg, k, k)
    head["tick"][0] = k
    if frame is None or frame.index <= head["frame"][0]:
        return
    m = frame.tick % K
    if not frame.tick <= k or sl["tick"][m] != frame.tick:
        raise HistoryTooShort.frame_too_old(frame.tick, k, K)
    if not ready:
        initialise(head, sl, cfg, frame)
    else:
        t = _slot_terms(sl, m)
        y, Hm = frame_residual(sl["R"][m], sl["p"][m], t, frame.R_TE, frame.p_TE)
        Rn = camera_noise(sl["R"][m], t, n, position_std=cfg.position_std, angle_std=cfg.angle_std,
                          q_std=cfg.q_std)
        sl["R"][m], sl["p"][m], sl["h"][m], sl["P"][m], S = update(sl["R"][m], sl["p"][m], sl["h"][m], sl["P"][m],
                                                                   y, Hm, Rn)
        head["innovation"][:] = y
        head["innovation_std"][:] = np.sqrt(np.diag(S))
        head["frame"][0] = frame.index
    _propagate_ticks(sl, cfg, frame.tick + 1, k)


def _propagate_ticks(sl: dict, cfg: Settings, j0: int, j1: int) -> None:
    """Slots of ticks j0..j1 <- each the propagation of the one before (numpy; HistoryTooShort if one is missing)."""
    for j in range(j0, j1 + 1):
        _propagate_slot(sl, cfg, j)


def initialise(head: dict, sl: dict, cfg: Settings, frame: Frame) -> None:
    """The slot of the frame's tick <- the filter's initial state from the frame (initial_state); ready."""
    m = frame.tick % cfg.history
    R, p, h, P = initial_state(_slot_terms(sl, m), sl["qdot"][m], frame.R_TE, frame.p_TE, frame.nu_e, cfg.n,
                               position_std=cfg.position_std, angle_std=cfg.angle_std, q_std=cfg.q_std,
                               twist_std=cfg.twist_std, momentum_std=cfg.momentum_std)
    sl["R"][m], sl["p"][m], sl["h"][m], sl["P"][m] = R, p, h, P
    head["innovation"][:] = 0.0
    head["innovation_std"][:] = 0.0
    head["ready"][0] = 1.0
    head["frame"][0] = frame.index


def _slot_terms(sl: dict, s: int) -> JointTerms:
    """The JointTerms a slot holds (its H_b from the stored inverse; no N: the slots' users need none)."""
    Hi = sl["Hb_inv"][s]
    t = JointTerms(np.hstack([np.linalg.inv(Hi), sl["H_bm"][s]]), sl["J"][s], np.zeros((0, 0)), sl["R_BE"][s],
                   sl["p_BE"][s])
    t.Hb_inv = Hi
    return t


def _propagate_slot(sl: dict, cfg: Settings, j: int) -> None:
    """Slot of tick j <- the propagation of slot j-1 (which must hold tick j-1) with the joints of both (numpy)."""
    K = cfg.history
    a, b = (j - 1) % K, j % K
    if sl["tick"][a] != j - 1:
        raise HistoryTooShort.tick_missing(sl, cfg, j - 1)
    Hi0, Hbm0, qd0 = sl["Hb_inv"][a], sl["H_bm"][a], sl["qdot"][a]
    Q = process_noise(sl["R"][a], Hi0, Hbm0, cfg.dt, qdot_std=cfg.qdot_std, pose_rw=cfg.pose_rw,
                      momentum_rw=cfg.momentum_rw)
    sl["R"][b], sl["p"][b], sl["h"][b], sl["P"][b] = propagate(
        sl["R"][a], sl["p"][a], sl["h"][a], sl["P"][a], Hi0, Hbm0 @ qd0, sl["Hb_inv"][b], sl["H_bm"][b] @ sl["qdot"][b],
        cfg.dt, Q, sl["wrench"][b])


def current(x: np.ndarray, cfg: Settings) -> dict:
    """The estimate at the state's last tick: {ready, R_TB, p_TB, h, P, q, qdot} (views) ."""
    head, sl = state_views(x, cfg.n, cfg.history)
    s = int(head["tick"][0]) % cfg.history
    return {"ready": head["ready"][0] > 0, "R_TB": sl["R"][s], "p_TB": sl["p"][s], "h": sl["h"][s], "P": sl["P"][s],
            "q": sl["q"][s], "qdot": sl["qdot"][s], "innovation": head["innovation"],
            "innovation_std": head["innovation_std"]}
