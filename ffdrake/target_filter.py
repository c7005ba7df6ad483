"""The target's motion from late camera frames: an error-state extended Kalman filter on the tumbling target's rigid-
body state, propagated at the control rate and corrected by measured poses of its grasp frame G. The functions here
are the numpy reference of the compiled tick (ffdrake.fast.target_filter), which the Drake system
ffdrake.systems.target_filter.TargetFilter runs.

State x = (R_WB, w_B, p_cm, v_cm): the attitude of the target's body B, its angular velocity in B, its CoM's position
and velocity in W. Error state (NX = 12): [dtheta (R_WB = R^_WB exp([dtheta]^)); dw_B; dp_cm; dv_cm].
Model: torque-free (ffdrake.target): Euler's equations I_B w_B' + w_B x I_B w_B = 0 with the NOMINAL inertia I_B of
the target's model, R_WB' = R_WB [w_B]^, the CoM uniform (p_cm' = v_cm, v_cm' = 0). The inertia ratios are not
estimated (they are observable only while the target nutates) and the mass is never observable: the nominal ones
are used (for the momentum output too). Process noise (0 by default): white angular acceleration (a random walk of
w_B, `angular_acceleration_noise` [rad/s^2/sqrt(Hz)]) and white CoM acceleration (`com_acceleration_noise`
[m/s^2/sqrt(Hz)]): what covers unmodelled torques and an inertia that is not the model's.

Measurement: the pose of G in W at a frame's tick, X_WG = X_WB X_BG (TargetBody.R_BG, p_BG; p_WBo = p_cm - R_WB
com_B); residual [p_meas - p^ (in W); log(R^_WG^T R_meas) (a rotation vector in G)], noise position_std [m] per axis
in W and angle_std [rad] per axis in G.

Late frames: the filter keeps a ring buffer of the mean at the last `history` control ticks; a frame taken at tick k
and arriving later corrects the mean stored at k, and the buffer is re-propagated from k to the present with the same
steps (the model has no inputs, so the late estimate is the one a frame without latency would have given). The
covariance is kept at one tick only, the last frame's (the anchor), and propagated from there to the next frame's
tick in one go (`propagate_covariance`, at most max_covariance_step per piece).
Per tick: one step of the mean (`mean_step`: RK4 for w_B, the fourth-order Magnus method with Simpson's rule for
R_WB, the midpoint w_B by Hermite interpolation; the global error ~ dt^4 |w|^5 t, below 1e-15 at 2 kHz for 20 s of a
2 deg/s tumble).

Conventions: G's twist V_G = [v_G; w_G] in G and A_G = d/dt V_G (paper order, body frame), exactly as
target.grasp_motion_at, which computes them; the momentum [linear; angular about Wo] in W.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ffdrake import layouts
from ffdrake.conventions import cross, rotation_from_rotation_vector, skew
from ffdrake.errors import FfdrakeError
from ffdrake.observer import log_so3
from ffdrake.target import TargetBody, grasp_motion_at, momentum_W

NX = 12  # the error state [dtheta; dw_B; dp_cm; dv_cm]
STD_FLOOR = 1e-9  # m, rad: the least camera noise assumed (S stays invertible)


@dataclass(frozen=True)
class Settings:
    """The filter's constants. Args:
        dt: the control period [s]. history: ticks of the mean kept (at least the camera latency in ticks + 2).
        position_std [m] (per axis, in W), angle_std [rad] (per axis, in G): the noise of a measured pose of G.
        w_prior (in B) [rad/s], w_prior_std [rad/s]: the prior of w_B at the first frame (mean, std per axis).
        v_prior (in W) [m/s], v_prior_std [m/s]: the prior of the CoM velocity v_cm at the first frame.
        angular_acceleration_noise [rad/s^2/sqrt(Hz)], com_acceleration_noise [m/s^2/sqrt(Hz)]: the process
            noise (white accelerations; 0 = the model is exact).
        max_covariance_step [s]: the longest piece of one covariance propagation.
    """

    dt: float
    history: int
    position_std: float
    angle_std: float
    w_prior: tuple[float, float, float] = (0.0, 0.0, 0.0)
    w_prior_std: float = 0.0
    v_prior: tuple[float, float, float] = (0.0, 0.0, 0.0)
    v_prior_std: float = 0.0
    angular_acceleration_noise: float = 0.0
    com_acceleration_noise: float = 0.0
    max_covariance_step: float = 0.05

    def __post_init__(self):
        if not self.dt > 0 or self.history < 2:
            raise ValueError(f"target filter: dt = {self.dt} s and history = {self.history} ticks; give dt > 0 and "
                             "a history of at least the camera latency (in ticks) plus 2.")
        if min(self.position_std, self.angle_std, self.w_prior_std, self.v_prior_std,
               self.angular_acceleration_noise, self.com_acceleration_noise) < 0 or not self.max_covariance_step > 0:
            raise ValueError("target filter: noise levels and standard deviations must be >= 0 and "
                             "max_covariance_step > 0.")


class HistoryTooShort(FfdrakeError):
    """A frame refers to a tick the filter's history no longer holds (a latency longer than the history)."""

    @classmethod
    def frame_too_old(cls, frame_tick: int, k: int, K: int) -> HistoryTooShort:
        return cls(f"target filter: the frame of tick {frame_tick} arrived at tick {k}, beyond the history of {K} "
                   "ticks; give Settings.history of at least the latency (in ticks) + 2.")

    @classmethod
    def tick_missing(cls, j: int, held: float) -> HistoryTooShort:
        """Tick j is not in the history: its slot holds tick `held`."""
        return cls(f"target filter: tick {j} is not in the history (its slot holds tick {held:g}); step the filter "
                   "at every control tick.")


# ---------------------------------------------------------------------------------------------------------------
# The model: one step of the mean, the error dynamics, the covariance over an interval.


@dataclass(frozen=True)
class Model:
    """The target's body with its inertia as Python floats (row-major): the tick's arithmetic on 3-vectors runs on
    floats, as numpy's per-call cost on them is several times the arithmetic. Build with `model(body)`."""

    body: TargetBody
    I: tuple[float, ...]
    I_inv: tuple[float, ...]


def model(body: TargetBody) -> Model:
    return Model(body, tuple(body.I_B.ravel().tolist()), tuple(body.I_B_inv.ravel().tolist()))


Vec = tuple[float, float, float]


def euler_rate(m: Model, w0: float, w1: float, w2: float) -> Vec:
    """w_B' = -I^{-1} (w_B x I w_B) (target.euler_acceleration on floats)."""
    I, Ii = m.I, m.I_inv
    a0, a1, a2 = I[0] * w0 + I[1] * w1 + I[2] * w2, I[3] * w0 + I[4] * w1 + I[5] * w2, I[6] * w0 + I[7] * w1 + I[8] * w2
    g0, g1, g2 = w1 * a2 - w2 * a1, w2 * a0 - w0 * a2, w0 * a1 - w1 * a0
    return (-(Ii[0] * g0 + Ii[1] * g1 + Ii[2] * g2), -(Ii[3] * g0 + Ii[4] * g1 + Ii[5] * g2),
            -(Ii[6] * g0 + Ii[7] * g1 + Ii[8] * g2))


def rate_step(m: Model, w: Vec, wd: Vec, h: float) -> Vec:
    """w_B after h [s] of Euler's equations from w (with wd = w_B' there): one classical RK4 step."""
    w0, w1, w2 = w
    k1 = wd
    k2 = euler_rate(m, w0 + 0.5 * h * k1[0], w1 + 0.5 * h * k1[1], w2 + 0.5 * h * k1[2])
    k3 = euler_rate(m, w0 + 0.5 * h * k2[0], w1 + 0.5 * h * k2[1], w2 + 0.5 * h * k2[2])
    k4 = euler_rate(m, w0 + h * k3[0], w1 + h * k3[1], w2 + h * k3[2])
    c = h / 6.0
    return (w0 + c * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0]), w1 + c * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1]),
            w2 + c * (k1[2] + 2.0 * (k2[2] + k3[2]) + k4[2]))


def mean_step(m: Model, R: tuple[float, ...], w: Vec, wd: Vec, h: float) -> tuple[tuple[float, ...], Vec, Vec]:
    """(R_WB (row-major), w_B, w_B') after h [s] of torque-free rotation from (R, w, wd = w_B'): RK4 for w_B
    (`rate_step`), and R_WB <- R_WB exp([phi]^) with the fourth-order Magnus rotation vector (Simpson's rule and the
    commutator term) phi = h/6 (w0 + 4 w_m + w1) + h^2/12 w0 x w1, w_m = (w0 + w1)/2 + h/8 (w0' - w1') (cubic
    Hermite); exp by Rodrigues' formula (conventions.rotation_from_rotation_vector)."""
    v = rate_step(m, w, wd, h)
    vd = euler_rate(m, *v)
    c, e = h / 6.0, h * h / 12.0
    phi = [c * (w[i] + 4.0 * (0.5 * (w[i] + v[i]) + 0.125 * h * (wd[i] - vd[i])) + v[i]) for i in range(3)]
    x, y, z = (phi[0] + e * (w[1] * v[2] - w[2] * v[1]), phi[1] + e * (w[2] * v[0] - w[0] * v[2]),
               phi[2] + e * (w[0] * v[1] - w[1] * v[0]))
    E = rotation_from_rotation_vector(np.array((x, y, z))).ravel().tolist()
    R1 = tuple(R[3 * i] * E[j] + R[3 * i + 1] * E[3 + j] + R[3 * i + 2] * E[6 + j] for i in range(3) for j in range(3))
    return R1, v, vd


def rotation_error_dynamics(body: TargetBody, w: np.ndarray) -> np.ndarray:
    """F (6x6) of d/dt [dtheta; dw_B] = F [dtheta; dw_B] at w_B: dtheta' = -[w]^ dtheta + dw, and Euler's equations
    linearised, dw' = -I^{-1} ([w]^ I - [I w]^) dw (I = I_B about the CoM, in B)."""
    F = np.zeros((6, 6))
    F[0:3, 0:3] = -skew(w)
    F[0:3, 3:6] = np.eye(3)
    F[3:6, 3:6] = -body.I_B_inv @ (skew(w) @ body.I_B - skew(body.I_B @ w))
    return F


def van_loan(M: np.ndarray) -> np.ndarray:
    """exp(M) by its Taylor series to the 6th power (Horner), for Van Loan's matrix of a piece short enough that
    |w_B| h <= PIECE_TURN: the series is then exact to ~1e-12 relative (the blocks [[0, I], [0, 0]] of F and the
    noise square to zero, so the powers of M grow like (|w| h)^k). scipy.linalg.expm does the same job but costs
    ~100 times more through LAPACK on a busy machine (its threads), and the filter calls it at the camera rate."""
    E = np.eye(M.shape[0])
    for k in range(6, 0, -1):
        E = np.eye(M.shape[0]) + (M @ E) / k
    return E


PIECE_TURN = 0.05  # rad: the largest rotation (|w_B| h) of one piece of the covariance propagation


def propagate_covariance(m: Model, w: np.ndarray, P: np.ndarray, T: float, cfg: Settings) -> np.ndarray:
    """P (12x12) after T [s] from w_B = w (the mean where P is): in n pieces (at most max_covariance_step long, each
    turning at most PIECE_TURN at the larger of |w_B| and
    |d(w_B')/dw_B|_1), for each the rotational block by Van Loan's exponential of
    [[-F h, Q_c h], [0, F^T h]] (`van_loan`) with F linearised at the piece's middle (w_B there by RK4), the uniform
    CoM's block exactly: P <- Phi P Phi^T + Q_d."""
    J = rotation_error_dynamics(m.body, w)[3:, 3:]  # Euler's linearised: its rate bounds how fast dw turns
    rate = max(float(np.linalg.norm(w)), float(np.abs(J).sum(axis=0).max()))
    n = max(1, math.ceil(T / cfg.max_covariance_step - 1e-9), math.ceil(T * rate / PIECE_TURN))
    h = T / n
    qa, qv = cfg.angular_acceleration_noise ** 2, cfg.com_acceleration_noise ** 2
    I3 = np.eye(3)
    Phi, Qd, M = np.eye(NX), np.zeros((NX, NX)), np.zeros((12, 12))
    Phi[6:9, 9:12] = h * I3
    Qd[6:9, 6:9], Qd[9:12, 9:12] = qv * h ** 3 / 3.0 * I3, qv * h * I3
    Qd[6:9, 9:12] = Qd[9:12, 6:9] = qv * h * h / 2.0 * I3
    M[3:6, 9:12] = qa * h * I3  # Q_c h: white angular acceleration on dw
    w = tuple(w.tolist())
    for _ in range(n):
        wd = euler_rate(m, *w)
        F = rotation_error_dynamics(m.body, np.array(rate_step(m, w, wd, 0.5 * h))) * h
        M[0:6, 0:6], M[6:12, 6:12] = -F, F.T
        E = van_loan(M)
        Phi[0:6, 0:6] = E[6:12, 6:12].T
        Qd[0:6, 0:6] = Phi[0:6, 0:6] @ E[0:6, 6:12]
        P = Phi @ P @ Phi.T + Qd
        w = rate_step(m, w, wd, h)
    return 0.5 * (P + P.T)


# ---------------------------------------------------------------------------------------------------------------
# The measurement, the update, the first frame, the outputs.


def grasp_pose(body: TargetBody, R: np.ndarray, p_cm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R_WG, p_WG) at the body state (R_WB, p_cm): X_WG = X_WB X_BG with p_WBo = p_cm - R_WB com_B."""
    return R @ body.R_BG, p_cm + R @ (body.p_BG - body.com_B)


def frame_residual(body: TargetBody, R: np.ndarray, p_cm: np.ndarray, R_WG: np.ndarray,
                   p_WG: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(y, H): the innovation y = [p_WG - p^_WG (in W); log(R^_WG^T R_WG) (in G)] of a measured pose of G against
    the estimate (R_WB, p_cm), and its Jacobian H (6x12) in the error state: with r = p_BG - com_B,
    dp_WG = dp_cm - R [r]^ dtheta and the angle R_BG^T dtheta (in G)."""
    R_hat, p_hat = grasp_pose(body, R, p_cm)
    y = np.concatenate([p_WG - p_hat, log_so3(R_hat.T @ R_WG)])
    H = np.zeros((6, NX))
    H[0:3, 0:3] = -R @ skew(body.p_BG - body.com_B)
    H[0:3, 6:9] = np.eye(3)
    H[3:6, 0:3] = body.R_BG.T
    return y, H


def measurement_noise(cfg: Settings) -> np.ndarray:
    """The covariance (6x6) of a frame's residual: position_std^2 (in W), angle_std^2 (in G), at least STD_FLOOR."""
    return np.diag([max(cfg.position_std, STD_FLOOR) ** 2] * 3 + [max(cfg.angle_std, STD_FLOOR) ** 2] * 3)


def update(R: np.ndarray, w: np.ndarray, p: np.ndarray, v: np.ndarray, P: np.ndarray, y: np.ndarray,
           H: np.ndarray, Rn: np.ndarray) -> tuple[np.ndarray, ...]:
    """The EKF update with innovation y, Jacobian H and noise Rn (Joseph form); the attitude corrected on the right,
    R_WB <- R_WB exp([dtheta]^) (and made orthonormal). Returns (R_WB, w_B, p_cm, v_cm, P, S)."""
    S = H @ P @ H.T + Rn
    K = np.linalg.solve(S, H @ P).T
    dx = K @ y
    IKH = np.eye(NX) - K @ H
    P = IKH @ P @ IKH.T + K @ Rn @ K.T
    U, _, Vt = np.linalg.svd(R @ rotation_from_rotation_vector(dx[0:3]))  # back onto SO(3): the round-off of the ticks
    return (U @ Vt, w + dx[3:6], p + dx[6:9], v + dx[9:12], 0.5 * (P + P.T),
            S)


def initial_state(body: TargetBody, cfg: Settings, R_WG: np.ndarray,
                  p_WG: np.ndarray) -> tuple[np.ndarray, ...]:
    """(R_WB, w_B, p_cm, v_cm, P) from the first frame: the body's pose from G's, X_WB = X_WG X_BG^{-1}; w_B and v_cm
    the prior means; P: the frame's noise mapped to (dtheta, dp_cm) through the inverse of the pose block of H, and
    the priors' variances (uncorrelated)."""
    R = R_WG @ body.R_BG.T
    p = p_WG - R @ (body.p_BG - body.com_B)
    _, H = frame_residual(body, R, p, R_WG, p_WG)
    pose = [0, 1, 2, 6, 7, 8]
    Hi = np.linalg.inv(H[:, pose])
    P = np.zeros((NX, NX))
    P[np.ix_(pose, pose)] = Hi @ measurement_noise(cfg) @ Hi.T
    P[3:6, 3:6] = cfg.w_prior_std ** 2 * np.eye(3)
    P[9:12, 9:12] = cfg.v_prior_std ** 2 * np.eye(3)
    return R, np.array(cfg.w_prior, dtype=float), p, np.array(cfg.v_prior, dtype=float), P


def body_velocity(body: TargetBody, R: np.ndarray, w: np.ndarray, p: np.ndarray,
                  v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(R_WB, p_WBo, w_WB_W, v_WBo_W): the body state (R_WB, w_B, p_cm, v_cm) as Drake's free-body pose and spatial
    velocity (angular first, in W), v_WBo = v_cm - w x R_WB com_B."""
    c_W = R @ body.com_B
    w_W = R @ w
    return R, p - c_W, w_W, v - cross(w_W, c_W)


# ---------------------------------------------------------------------------------------------------------------
# The filter's flat state (a Drake discrete state): a header and a ring buffer of the mean, laid out as data.

# The header: the last tick done, 1 once initialised, the last frame's index, the anchor (the tick of the last frame
# used, w_B there and the covariance there, row-major), the last innovation and the square roots of diag(S) at it.
HEADER = layouts.Layout((("tick", 1), ("ready", 1), ("frame", 1), ("anchor_tick", 1), ("anchor_w", 3),
                         ("P", NX * NX), ("innovation", 6), ("innovation_std", 6)))
# One tick of the ring buffer: its tick (-1 empty), R_WB (row-major), w_B, w_B' (Euler's), p_cm, v_cm.
SLOT = layouts.Layout((("tick", 1), ("R", 9), ("w", 3), ("wd", 3), ("p", 3), ("v", 3)))
_TICK, _R, _W, _WD, _P, _V = (SLOT.slices[name] for name in SLOT.names)

def state_size(history: int) -> int:
    return HEADER.size + history * SLOT.size


def state_views(x: np.ndarray, history: int) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """(header, slots): named views of the header and the ring buffer as a (history, SLOT.size) view."""
    return {name: x[k] for name, k in HEADER.slices.items()}, x[HEADER.size:].reshape(history, SLOT.size)


def initial_vector(history: int) -> np.ndarray:
    """The state before the first tick: no tick, not initialised, no frame (-1), every slot empty (tick -1)."""
    x = np.zeros(state_size(history))
    head, slots = state_views(x, history)
    head["tick"][0] = head["frame"][0] = head["anchor_tick"][0] = -1
    slots[:, _TICK] = -1
    return x


@dataclass
class Frame:
    """A measured pose of G in W: the frame's index, the tick it was taken at, R_WG and p_WG then."""

    index: int
    tick: int
    R_WG: np.ndarray
    p_WG: np.ndarray


def _read(row: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    return row[_R].reshape(3, 3), row[_W], row[_P], row[_V]


def _write(m: Model, row: np.ndarray, tick: int, R: np.ndarray, w: np.ndarray, p: np.ndarray,
           v: np.ndarray) -> None:
    row[_TICK], row[_R], row[_W], row[_P], row[_V] = tick, R.ravel(), w, p, v
    row[_WD] = euler_rate(m, *w.tolist())


def step(x: np.ndarray, cfg: Settings, m: Model, k: int, frame: Frame | None) -> None:
    """Tick k of the filter, in place on its state x: propagate the mean from tick k-1 (`mean_step`), and if
    `frame` is new (its index above the last one used) initialise from it or correct the mean at the frame's tick
    (the covariance propagated there from the last frame's) and re-propagate the ring buffer to k. A tick already
    done is left as it is. Raises HistoryTooShort if the frame's tick (or tick k-1) is no longer in the history.
    The numpy reference of ffdrake.fast.target_filter.step."""
    K = cfg.history
    head, sl = state_views(x, K)
    if k == head["tick"][0]:
        return
    ready = head["ready"][0] > 0
    if ready:
        _propagate_ticks(sl, cfg, m, k, k)
    head["tick"][0] = k
    if frame is None or frame.index <= head["frame"][0]:
        return
    s = frame.tick % K
    if not k - K < frame.tick <= k or (ready and sl[s, _TICK][0] != frame.tick):
        raise HistoryTooShort.frame_too_old(frame.tick, k, K)
    if ready:
        R, w, p, v = _read(sl[s])
        P = propagate_covariance(m, head["anchor_w"], head["P"].reshape(NX, NX),
                                 (frame.tick - head["anchor_tick"][0]) * cfg.dt, cfg)
        y, H = frame_residual(m.body, R, p, frame.R_WG, frame.p_WG)
        R, w, p, v, P, S = update(R, w, p, v, P, y, H, measurement_noise(cfg))
        head["innovation"][:], head["innovation_std"][:] = y, np.sqrt(np.diag(S))
        _anchor(x, cfg, m, frame, R, w, p, v, P)
    else:
        initialise(x, cfg, m, frame)
    _propagate_ticks(sl, cfg, m, frame.tick + 1, k)


def initialise(x: np.ndarray, cfg: Settings, m: Model, frame: Frame) -> None:
    """The state x <- the filter initialised from its first frame (`initial_state`) at the frame's tick: ready, no
    innovation. The ticks after the frame's are not propagated."""
    head, _ = state_views(x, cfg.history)
    head["innovation"][:] = head["innovation_std"][:] = 0.0
    head["ready"][0] = 1.0
    _anchor(x, cfg, m, frame, *initial_state(m.body, cfg, frame.R_WG, frame.p_WG))


def _anchor(x: np.ndarray, cfg: Settings, m: Model, frame: Frame, R: np.ndarray, w: np.ndarray, p: np.ndarray,
            v: np.ndarray, P: np.ndarray) -> None:
    """The slot of the frame's tick <- (R_WB, w_B, p_cm, v_cm), the anchor <- that tick, w_B and P; the frame used."""
    head, sl = state_views(x, cfg.history)
    _write(m, sl[frame.tick % cfg.history], frame.tick, R, w, p, v)
    head["anchor_tick"][0], head["anchor_w"][:], head["P"][:] = frame.tick, w, P.ravel()
    head["frame"][0] = frame.index


def _propagate_ticks(sl: np.ndarray, cfg: Settings, m: Model, j0: int, j1: int) -> None:
    """Slots of ticks j0..j1 <- each one `mean_step` of the one before (slot j0 - 1 must hold tick j0 - 1)."""
    K, dt = cfg.history, cfg.dt
    a = sl[(j0 - 1) % K]
    if a[_TICK][0] != j0 - 1:
        raise HistoryTooShort.tick_missing(j0 - 1, a[_TICK][0])
    R, w, wd = tuple(a[_R].tolist()), tuple(a[_W].tolist()), tuple(a[_WD].tolist())
    p, v = a[_P].tolist(), a[_V].tolist()
    for j in range(j0, j1 + 1):
        R, w, wd = mean_step(m, R, w, wd, dt)
        p = [p[0] + dt * v[0], p[1] + dt * v[1], p[2] + dt * v[2]]
        row = sl[j % K]
        row[_TICK], row[_R], row[_W], row[_WD], row[_P], row[_V] = j, R, w, wd, p, v


def current(x: np.ndarray, cfg: Settings) -> dict:
    """The estimate at the state's last tick: {ready, tick, R_WB, w_B, p_cm, v_cm} (views), and the covariance P
    (12x12) at `anchor_tick`, the last frame's tick."""
    head, sl = state_views(x, cfg.history)
    k = int(head["tick"][0])
    R, w, p, v = _read(sl[k % cfg.history])
    return {"ready": head["ready"][0] > 0, "tick": k, "R_WB": R, "w_B": w, "p_cm": p, "v_cm": v,
            "P": head["P"].reshape(NX, NX), "anchor_tick": int(head["anchor_tick"][0])}


def write_outputs(x: np.ndarray, cfg: Settings, body: TargetBody, out: dict[str, np.ndarray]) -> None:
    """The outputs (layouts.TARGET_FILTER_OUTPUTS) at the state's last tick into `out` (an array per field, e.g.
    layouts.TARGET_FILTER_OUTPUTS.unpack(y)): G's pose [p_WG; R_WG column-major], V_G and A_G by
    target.grasp_motion_at, and `write_estimate`. Once ready."""
    head, sl = state_views(x, cfg.history)
    R, w, p, v = _read(sl[int(head["tick"][0]) % cfg.history])
    R_WG, p_WG, V_G, A_G = grasp_motion_at(body, *body_velocity(body, R, w, p, v))
    pose = layouts.POSE.unpack(out["grasp_pose"])
    pose["position"][:], pose["rotation"][:] = p_WG, R_WG.ravel(order="F")
    out["grasp_twist"][:], out["grasp_acceleration"][:] = V_G, A_G
    write_estimate(x, cfg, body, out)


def write_estimate(x: np.ndarray, cfg: Settings, body: TargetBody, out: dict[str, np.ndarray]) -> None:
    """The outputs but G's motion: `target_momentum` (`momentum_W`), `ready` = 1 and the `estimate`
    (layouts.TARGET_ESTIMATE)."""
    head, sl = state_views(x, cfg.history)
    R, w, p, v = _read(sl[int(head["tick"][0]) % cfg.history])
    out["target_momentum"][:] = momentum_W(body, R, w, p, v)
    out["ready"][0] = 1.0
    e = {name: out["estimate"][k] for name, k in layouts.TARGET_ESTIMATE.slices.items()}
    e["w_B"][:], e["com_position"][:], e["com_velocity"][:] = w, p, v
    e["std"][:] = np.sqrt(np.diag(head["P"].reshape(NX, NX)))
    e["innovation"][:], e["innovation_std"][:] = head["innovation"], head["innovation_std"]
