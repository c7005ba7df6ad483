"""The target filter's tick (ffdrake.target_filter) as numba kernels.

`advance` is one control tick of the filter on its flat state (ffdrake.target_filter's HEADER and SLOT layout): the
mean propagated from the tick before, and at a new camera frame the mean at the frame's tick corrected (the
covariance propagated there from the last frame's) and the ring buffer re-propagated to now. `outputs` writes the
system's outputs (layouts.TARGET_FILTER_OUTPUTS) from the mean at the state's last tick; `tick` is both in one call
on the system's state [outputs; filter state] (one array: each array argument costs numba's dispatch). Their parts:
`propagate_slots`, `propagate_covariance`, `correct` and `joseph_update` (the EKF update of a covariance by any
measurement). The arithmetic is that of the numpy reference in ffdrake.target_filter (`mean_step`,
`propagate_covariance`, `frame_residual`, `update`, `body_velocity`, `write_outputs`; its `step` is the reference of
`step` here), which tests/test_target_filter.py compares them against; only the initialisation from the first frame
(once a run) stays in numpy. G's motion is fast.tracking's `grasp_motion` at the estimated target state, as the
target-state sensor computes it.

The kernels read a frame as the camera's port vector (layouts.CAMERA_FRAME: index, tick, ee_pose = X_WG_meas as
layouts.POSE, twist unread), and the constants from one float array (DATA, packed by `kernel_data`): the settings
(SETTINGS), the packed TargetBody (layouts.TARGET_BODY), G's motion cache (layouts.GRASP_CACHE), the target state
(layouts.TARGET_STATE) the outputs are computed at and a mean step's rotation. Nothing is allocated in a tick without
a frame.
Conventions as ffdrake.target_filter: R_WB, w_B in B, p_cm and v_cm in W, the error state [dtheta; dw_B; dp_cm;
dv_cm]; V_G = [v_G; w_G] in G (paper order); the momentum [linear; angular about Wo] in W.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ffdrake import layouts
from ffdrake import target_filter as tf
from ffdrake.conventions import SMALL_ANGLE
from ffdrake.fast.linalg import lu, lu_solve
from ffdrake.fast.observer import log_so3
from ffdrake.fast.rotations import _rodrigues, quaternion, rotation_from_rotation_vector
from ffdrake.fast.tracking import (B_COM, B_I, B_IINV, B_PBG, B_RBG, G_A, G_PWG, G_RWG, G_V, GRASP_SIZE,
                                   grasp_motion)
from ffdrake.target import TargetBody

NX = tf.NX
# The settings' entries (the noise variances floored as ffdrake.target_filter.measurement_noise has them).
SETTINGS = ("dt", "history", "position_var", "angle_var", "angular_acceleration_var", "com_acceleration_var",
            "max_covariance_step", "mass")
DT, HISTORY, POSITION_VAR, ANGLE_VAR, QA, QV, MAX_STEP, MASS = range(len(SETTINGS))
DATA = layouts.Layout((("settings", len(SETTINGS)), ("body", layouts.TARGET_BODY.size),
                       ("grasp", layouts.GRASP_CACHE.size), ("state", layouts.TARGET_STATE.size), ("step", 9)))
_D_BODY, _D_GRASP, _D_STATE, _D_STEP = (DATA.start(name) for name in ("body", "grasp", "state", "step"))
_NB, _NS = layouts.TARGET_BODY.size, layouts.TARGET_STATE.size

# The flat state: the header's entries and a slot's (ffdrake.target_filter.HEADER, SLOT).
_H = tf.HEADER.size
_TICK, _READY, _FRAME, _ANCHOR, _AW, _PP, _INN, _INS = (tf.HEADER.start(name) for name in tf.HEADER.names)
_SN = tf.SLOT.size
_ST, _SR, _SW, _SWD, _SP, _SV = (tf.SLOT.start(name) for name in tf.SLOT.names)
# The frame's entries (layouts.CAMERA_FRAME; the pose's position and column-major rotation).
_FI, _FT = layouts.CAMERA_FRAME.start("index"), layouts.CAMERA_FRAME.start("tick")
_FP = layouts.CAMERA_FRAME.start("ee_pose") + layouts.POSE.start("position")
_FR = layouts.CAMERA_FRAME.start("ee_pose") + layouts.POSE.start("rotation")
# The outputs' entries (layouts.TARGET_FILTER_OUTPUTS, the estimate's fields in layouts.TARGET_ESTIMATE).
_O = layouts.TARGET_FILTER_OUTPUTS
_OP = _O.start("grasp_pose") + layouts.POSE.start("position")
_OR = _O.start("grasp_pose") + layouts.POSE.start("rotation")
_OV, _OA, _OM, _OK = (_O.start(name) for name in ("grasp_twist", "grasp_acceleration", "target_momentum", "ready"))
_OE = {name: _O.start("estimate") + layouts.TARGET_ESTIMATE.start(name) for name in layouts.TARGET_ESTIMATE.names}
_EW, _EP, _EV, _ES, _EI, _EIS = (_OE[name] for name in layouts.TARGET_ESTIMATE.names)
# advance's status: done; the frame is the first (ffdrake.target_filter.initialise, then `propagate_slots` from its
# tick); the frame's tick is not in the history; the tick before is missing (k - 1); S singular.
DONE, INITIALISE, FRAME_TOO_OLD, TICK_MISSING, SINGULAR_S = range(5)
_NY = _O.size  # the outputs' entries at the start of `tick`'s state


def kernel_data(cfg: tf.Settings, body: TargetBody) -> np.ndarray:
    """The kernels' constants and work entries (DATA) for the filter `cfg` on `body`: a new array, one per filter."""
    d = np.zeros(DATA.size)
    f = DATA.unpack(d)
    f["settings"][:] = (cfg.dt, cfg.history, max(cfg.position_std, tf.STD_FLOOR) ** 2,
                        max(cfg.angle_std, tf.STD_FLOOR) ** 2, cfg.angular_acceleration_noise ** 2,
                        cfg.com_acceleration_noise ** 2, cfg.max_covariance_step, body.mass)
    f["body"][:] = body.kernel_data[0]
    return d


# ---------------------------------------------------------------------------------------------------------------
# The mean (ffdrake.target_filter.euler_rate, rate_step, mean_step, on tuples: no allocation).


@njit(cache=True)
def _euler_rate(b, w0, w1, w2):
    """w_B' = -I^{-1} (w_B x I w_B), b the packed body."""
    i, j = B_I, B_IINV
    a0 = b[i] * w0 + b[i + 1] * w1 + b[i + 2] * w2
    a1 = b[i + 3] * w0 + b[i + 4] * w1 + b[i + 5] * w2
    a2 = b[i + 6] * w0 + b[i + 7] * w1 + b[i + 8] * w2
    g0, g1, g2 = w1 * a2 - w2 * a1, w2 * a0 - w0 * a2, w0 * a1 - w1 * a0
    return (-(b[j] * g0 + b[j + 1] * g1 + b[j + 2] * g2), -(b[j + 3] * g0 + b[j + 4] * g1 + b[j + 5] * g2),
            -(b[j + 6] * g0 + b[j + 7] * g1 + b[j + 8] * g2))


@njit(cache=True, inline="always")
def _axpy(w, a, k):
    """w + a k (3-tuples)."""
    return w[0] + a * k[0], w[1] + a * k[1], w[2] + a * k[2]


@njit(cache=True)
def _rate_step(b, w, wd, h):
    """w_B after h of Euler's equations from w (wd = w_B' there): one RK4 step."""
    k2 = _euler_rate(b, *_axpy(w, 0.5 * h, wd))
    k3 = _euler_rate(b, *_axpy(w, 0.5 * h, k2))
    k4 = _euler_rate(b, *_axpy(w, h, k3))
    s = (wd[0] + 2.0 * (k2[0] + k3[0]) + k4[0], wd[1] + 2.0 * (k2[1] + k3[1]) + k4[1],
         wd[2] + 2.0 * (k2[2] + k3[2]) + k4[2])
    return _axpy(w, h / 6.0, s)


@njit(cache=True, inline="always")
def _magnus(w, v, wd, vd, wv, h, i):
    """Entry i of the fourth-order Magnus rotation vector of a step h from w (rate wd) to v (rate vd), wv = w x v."""
    return (h / 6.0 * (w[i] + 4.0 * (0.5 * (w[i] + v[i]) + 0.125 * h * (wd[i] - vd[i])) + v[i])
            + h * h / 12.0 * wv[i])


@njit(cache=True)
def _mean_step(b, x, o, n, h, E):
    """Slot n of x <- (R_WB, w_B, w_B') of slot o after h [s] (ffdrake.target_filter.mean_step: RK4, the fourth-order
    Magnus rotation vector phi, R_WB exp([phi]^) by Rodrigues' formula as fast.rotations.rotation_from_rotation_vector
    has it, into the work 3 x 3 E)."""
    w = (x[o + _SW], x[o + _SW + 1], x[o + _SW + 2])
    wd = (x[o + _SWD], x[o + _SWD + 1], x[o + _SWD + 2])
    v = _rate_step(b, w, wd, h)
    vd = _euler_rate(b, v[0], v[1], v[2])
    wv = (w[1] * v[2] - w[2] * v[1], w[2] * v[0] - w[0] * v[2], w[0] * v[1] - w[1] * v[0])  # w0 x w1
    p0, p1, p2 = _magnus(w, v, wd, vd, wv, h, 0), _magnus(w, v, wd, vd, wv, h, 1), _magnus(w, v, wd, vd, wv, h, 2)
    th = np.sqrt(p0 * p0 + p1 * p1 + p2 * p2)
    if th < SMALL_ANGLE:
        _rodrigues(p0, p1, p2, 1.0 - th * th / 6.0, 0.5 - th * th / 24.0, E)
    else:
        _rodrigues(p0, p1, p2, np.sin(th) / th, (1.0 - np.cos(th)) / (th * th), E)
    r, q = o + _SR, n + _SR
    for i in range(3):
        R0, R1, R2 = x[r + 3 * i], x[r + 3 * i + 1], x[r + 3 * i + 2]
        for j in range(3):
            x[q + 3 * i + j] = R0 * E[0, j] + R1 * E[1, j] + R2 * E[2, j]
    for i in range(3):
        x[n + _SW + i] = v[i]
        x[n + _SWD + i] = vd[i]


@njit(cache=True)
def propagate_slots(x, d, j0, j1):
    """Slots of ticks j0..j1 <- each one mean step of the one before (ffdrake.target_filter._propagate_ticks), in
    place on the flat state x (d: DATA). Returns -1, or the tick j0 - 1 when its slot holds another tick."""
    K, dt = int(d[HISTORY]), d[DT]
    b = d[_D_BODY:_D_BODY + _NB]
    E = d[_D_STEP:_D_STEP + 9].reshape((3, 3))
    o = _H + ((j0 - 1) % K) * _SN
    if x[o + _ST] != j0 - 1:
        return j0 - 1
    for j in range(j0, j1 + 1):
        n = _H + (j % K) * _SN
        _mean_step(b, x, o, n, dt, E)
        x[n + _ST] = j
        for i in range(3):
            x[n + _SP + i] = x[o + _SP + i] + dt * x[o + _SV + i]
            x[n + _SV + i] = x[o + _SV + i]
        o = n
    return -1


# ---------------------------------------------------------------------------------------------------------------
# The covariance and the correction (allocating: once per frame).


@njit(cache=True)
def _rotation_error_dynamics(b, w, h, F):
    """F <- h times ffdrake.target_filter.rotation_error_dynamics at w_B = w (6 x 6)."""
    I = b[B_I:B_I + 9].reshape((3, 3))
    Ii = b[B_IINV:B_IINV + 9].reshape((3, 3))
    Iw = I @ np.array([w[0], w[1], w[2]])
    A = np.empty((3, 3))  # [w]^ I - [I w]^
    for j in range(3):
        A[0, j] = -w[2] * I[1, j] + w[1] * I[2, j]
        A[1, j] = w[2] * I[0, j] - w[0] * I[2, j]
        A[2, j] = -w[1] * I[0, j] + w[0] * I[1, j]
    A[0, 1] -= -Iw[2]
    A[0, 2] -= Iw[1]
    A[1, 0] -= Iw[2]
    A[1, 2] -= -Iw[0]
    A[2, 0] -= -Iw[1]
    A[2, 1] -= Iw[0]
    J = -(Ii @ A)
    F[:] = 0.0
    F[0, 1], F[0, 2], F[1, 2] = w[2] * h, -w[1] * h, w[0] * h
    F[1, 0], F[2, 0], F[2, 1] = -w[2] * h, w[1] * h, -w[0] * h
    for i in range(3):
        F[i, 3 + i] = h
        for j in range(3):
            F[3 + i, 3 + j] = J[i, j] * h


@njit(cache=True)
def propagate_covariance(d, w, P, T):
    """P (12 x 12) <- P after T [s] from w_B = w (ffdrake.target_filter.propagate_covariance: n pieces, each by Van
    Loan's exponential at the piece's middle; the CoM's block exact), in place."""
    b = d[_D_BODY:_D_BODY + _NB]
    F = np.empty((6, 6))
    _rotation_error_dynamics(b, w, 1.0, F)
    rate = 0.0
    for j in range(3):
        s = abs(F[3, 3 + j]) + abs(F[4, 3 + j]) + abs(F[5, 3 + j])
        rate = max(rate, s)
    rate = max(np.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]), rate)
    n = max(1, int(np.ceil(T / d[MAX_STEP] - 1e-9)), int(np.ceil(T * rate / tf.PIECE_TURN)))
    h = T / n
    qa, qv = d[QA], d[QV]
    Phi, Qd, M = np.eye(NX), np.zeros((NX, NX)), np.zeros((2 * 6, 2 * 6))
    E, ME, T1 = np.empty((12, 12)), np.empty((12, 12)), np.empty((NX, NX))
    for i in range(3):
        Phi[6 + i, 9 + i] = h
        Qd[6 + i, 6 + i] = qv * h ** 3 / 3.0
        Qd[9 + i, 9 + i] = qv * h
        Qd[6 + i, 9 + i] = Qd[9 + i, 6 + i] = qv * h * h / 2.0
        M[3 + i, 9 + i] = qa * h
    wt = (w[0], w[1], w[2])
    for _ in range(n):
        wd = _euler_rate(b, wt[0], wt[1], wt[2])
        _rotation_error_dynamics(b, _rate_step(b, wt, wd, 0.5 * h), h, F)
        for i in range(6):
            for j in range(6):
                M[i, j] = -F[i, j]
                M[6 + i, 6 + j] = F[j, i]
        E[:] = 0.0  # van_loan: E <- I + M E / k, k = 6..1
        for i in range(12):
            E[i, i] = 1.0
        for k in range(6, 0, -1):
            _matmul(M, E, ME)
            for i in range(12):
                for j in range(12):
                    E[i, j] = ME[i, j] / k
                E[i, i] += 1.0
        for i in range(6):
            for j in range(6):
                Phi[i, j] = E[6 + j, 6 + i]
        for i in range(6):
            for j in range(6):
                s = 0.0
                for m in range(6):
                    s += Phi[i, m] * E[m, 6 + j]
                Qd[i, j] = s
        _matmul(Phi, P, T1)  # P <- Phi P Phi^T + Qd
        for i in range(NX):
            for j in range(NX):
                s = 0.0
                for m in range(NX):
                    s += T1[i, m] * Phi[j, m]
                P[i, j] = s + Qd[i, j]
        wt = _rate_step(b, wt, wd, h)
    _symmetrise(P)


@njit(cache=True)
def _matmul(A, B, C):
    """C <- A B (square)."""
    m = A.shape[0]
    for i in range(m):
        for j in range(m):
            s = 0.0
            for k in range(m):
                s += A[i, k] * B[k, j]
            C[i, j] = s


@njit(cache=True)
def _symmetrise(P):
    for i in range(P.shape[0]):
        for j in range(i + 1, P.shape[0]):
            s = 0.5 * (P[i, j] + P[j, i])
            P[i, j] = P[j, i] = s


@njit(cache=True)
def joseph_update(P, H, y, Rn, S, dx):
    """The EKF update of the covariance P (n x n, in place) by a measurement with Jacobian H (m x n), innovation y
    and noise covariance Rn (m x m), in Joseph form: S <- H P H^T + Rn, dx <- K y with K = P H^T S^{-1} (by
    fast.linalg's LU), P <- (I - K H) P (I - K H)^T + K Rn K^T, symmetrised. False if S is singular."""
    HP = H @ P
    S[:] = HP @ H.T + Rn
    A = S.copy()
    piv = np.empty(S.shape[0], dtype=np.int64)
    if not lu(A, piv):
        return False
    Kt = HP.copy()  # K^T = S^{-1} H P
    lu_solve(A, piv, Kt)
    Kg = Kt.T.copy()
    dx[:] = Kg @ y
    IKH = np.eye(P.shape[0]) - Kg @ H
    Pn = IKH @ P @ IKH.T + Kg @ Rn @ Kg.T
    P[:] = 0.5 * (Pn + Pn.T)
    return True


@njit(cache=True)
def correct(x, d, fr):
    """The EKF update of the frame's slot by the frame fr (layouts.CAMERA_FRAME), the covariance propagated from
    the anchor to the frame's tick (ffdrake.target_filter.frame_residual, measurement_noise and update, Joseph
    form, R_WB put back onto SO(3) by the SVD), in place; the slot becomes the anchor, the innovation and
    sqrt(diag S) go to the header. False if S is singular (it cannot be: the noise is at least STD_FLOOR)."""
    b = d[_D_BODY:_D_BODY + _NB]
    K = int(d[HISTORY])
    ft = int(fr[_FT])
    o = _H + (ft % K) * _SN
    P = x[_PP:_PP + NX * NX].reshape((NX, NX))
    propagate_covariance(d, x[_AW:_AW + 3], P, (ft - x[_ANCHOR]) * d[DT])
    R = x[o + _SR:o + _SR + 9].reshape((3, 3))
    R_BG = b[B_RBG:B_RBG + 9].reshape((3, 3))
    r = b[B_PBG:B_PBG + 3] - b[B_COM:B_COM + 3]
    R_WG = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            R_WG[i, j] = fr[_FR + 3 * j + i]
    y = np.empty(6)
    y[:3] = fr[_FP:_FP + 3] - (x[o + _SP:o + _SP + 3] + R @ r)
    y[3:] = log_so3((R @ R_BG).T @ R_WG)
    H = np.zeros((6, NX))
    Rr = R @ np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])
    for i in range(3):
        H[i, 6 + i] = 1.0
        for j in range(3):
            H[i, j] = -Rr[i, j]
            H[3 + i, j] = R_BG[j, i]
    Rn = np.zeros((6, 6))
    for i in range(3):
        Rn[i, i], Rn[3 + i, 3 + i] = d[POSITION_VAR], d[ANGLE_VAR]
    S, dx = np.empty((6, 6)), np.empty(NX)
    if not joseph_update(P, H, y, Rn, S, dx):
        return False
    U, _, Vt = np.linalg.svd(R @ rotation_from_rotation_vector(dx[0:3]))
    R[:] = U @ Vt
    for i in range(3):
        x[o + _SW + i] += dx[3 + i]
        x[o + _SP + i] += dx[6 + i]
        x[o + _SV + i] += dx[9 + i]
    wd = _euler_rate(b, x[o + _SW], x[o + _SW + 1], x[o + _SW + 2])
    for i in range(3):
        x[o + _SWD + i] = wd[i]
        x[_AW + i] = x[o + _SW + i]
    for i in range(6):
        x[_INN + i] = y[i]
        x[_INS + i] = np.sqrt(S[i, i])
    x[_ANCHOR] = ft
    x[_FRAME] = fr[_FI]
    return True


# ---------------------------------------------------------------------------------------------------------------
# The tick and the outputs.


@njit(cache=True)
def advance(x, fr, k, d):
    """Tick k of the filter in place on x (ffdrake.target_filter.step) with the camera's frame vector fr
    (layouts.CAMERA_FRAME): the mean propagated from k-1 once ready; a new frame (index above the last used)
    corrects its tick's slot, then the buffer is re-propagated to k. A tick already done is left as it is. Returns
    the status: DONE, INITIALISE (the caller initialises from the frame), FRAME_TOO_OLD, TICK_MISSING (tick k - 1
    is not in the history) or SINGULAR_S."""
    if k == x[_TICK]:
        return DONE
    K = int(d[HISTORY])
    ready = x[_READY] > 0
    if ready and propagate_slots(x, d, k, k) >= 0:
        return TICK_MISSING
    x[_TICK] = k
    if not fr[_FI] > x[_FRAME]:
        return DONE
    ft = int(fr[_FT])
    if not k - K < ft <= k or (ready and x[_H + (ft % K) * _SN + _ST] != ft):
        return FRAME_TOO_OLD
    if not ready:
        return INITIALISE
    if not correct(x, d, fr):
        return SINGULAR_S
    propagate_slots(x, d, ft + 1, k)  # from the frame's slot, checked above
    return DONE


@njit(cache=True)
def outputs(x, d, y):
    """y (layouts.TARGET_FILTER_OUTPUTS) <- the outputs at the state's last tick, once ready: G's pose, V_G and A_G
    by fast.tracking.grasp_motion at the estimated target state (layouts.TARGET_STATE: [quat_WB; p_WBo; w_WB_W;
    v_WBo_W] by ffdrake.target_filter.body_velocity), the momentum (target.momentum_W), ready = 1 and the estimate
    (ffdrake.target_filter.write_estimate). Before, nothing."""
    if not x[_READY] > 0:
        return
    K = int(d[HISTORY])
    o = _H + (int(x[_TICK]) % K) * _SN
    b = d[_D_BODY:_D_BODY + _NB]
    xs = d[_D_STATE:_D_STATE + _NS]
    R = x[o + _SR:o + _SR + 9].reshape((3, 3))
    w, p, v = x[o + _SW:o + _SW + 3], x[o + _SP:o + _SP + 3], x[o + _SV:o + _SV + 3]
    xs[0], xs[1], xs[2], xs[3] = quaternion(R)
    c = b[B_COM:B_COM + 3]
    c0 = R[0, 0] * c[0] + R[0, 1] * c[1] + R[0, 2] * c[2]  # c_W = R com_B
    c1 = R[1, 0] * c[0] + R[1, 1] * c[1] + R[1, 2] * c[2]
    c2 = R[2, 0] * c[0] + R[2, 1] * c[1] + R[2, 2] * c[2]
    xs[4], xs[5], xs[6] = p[0] - c0, p[1] - c1, p[2] - c2  # p_WBo = p_cm - c_W
    for i in range(3):  # w_W = R w
        xs[7 + i] = R[i, 0] * w[0] + R[i, 1] * w[1] + R[i, 2] * w[2]
    xs[10] = v[0] - (xs[8] * c2 - xs[9] * c1)  # v_WBo = v_cm - w_W x R c
    xs[11] = v[1] - (xs[9] * c0 - xs[7] * c2)
    xs[12] = v[2] - (xs[7] * c1 - xs[8] * c0)
    g = d[_D_GRASP:_D_GRASP + GRASP_SIZE]
    grasp_motion(b, xs, 0, g)
    for i in range(3):
        y[_OP + i] = g[G_PWG + i]
        for j in range(3):  # column-major
            y[_OR + 3 * j + i] = g[G_RWG + 3 * i + j]
    for i in range(6):
        y[_OV + i] = g[G_V + i]
        y[_OA + i] = g[G_A + i]
    m = d[MASS]
    I = b[B_I:B_I + 9].reshape((3, 3))
    l0, l1, l2 = m * v[0], m * v[1], m * v[2]
    Iw0 = I[0, 0] * w[0] + I[0, 1] * w[1] + I[0, 2] * w[2]
    Iw1 = I[1, 0] * w[0] + I[1, 1] * w[1] + I[1, 2] * w[2]
    Iw2 = I[2, 0] * w[0] + I[2, 1] * w[1] + I[2, 2] * w[2]
    y[_OM], y[_OM + 1], y[_OM + 2] = l0, l1, l2
    y[_OM + 3] = R[0, 0] * Iw0 + R[0, 1] * Iw1 + R[0, 2] * Iw2 + p[1] * l2 - p[2] * l1
    y[_OM + 4] = R[1, 0] * Iw0 + R[1, 1] * Iw1 + R[1, 2] * Iw2 + p[2] * l0 - p[0] * l2
    y[_OM + 5] = R[2, 0] * Iw0 + R[2, 1] * Iw1 + R[2, 2] * Iw2 + p[0] * l1 - p[1] * l0
    y[_OK] = 1.0
    for i in range(3):
        y[_EW + i], y[_EP + i], y[_EV + i] = w[i], p[i], v[i]
    for i in range(NX):
        y[_ES + i] = np.sqrt(x[_PP + (NX + 1) * i])
    for i in range(6):
        y[_EI + i] = x[_INN + i]
        y[_EIS + i] = x[_INS + i]


@njit(cache=True)
def tick(s, fr, t, d):
    """`advance` at the tick of time t [s], then `outputs` if the status is DONE, on s = [outputs
    (layouts.TARGET_FILTER_OUTPUTS); the filter's state]: one call per control tick. Returns advance's status; on
    any other status the outputs are left as they are."""
    x, y = s[_NY:], s[:_NY]
    status = advance(x, fr, int(np.rint(t / d[DT])), d)
    if status == DONE:
        outputs(x, d, y)
    return status


def settle(status: int, x: np.ndarray, cfg: tf.Settings, m: tf.Model, d: np.ndarray, k: int, fr: np.ndarray,
           y: np.ndarray | None = None) -> None:
    """What `advance` (or `tick`) at tick k left to Python: at INITIALISE the initialisation from the frame fr
    (numpy: ffdrake.target_filter.initialise), the buffer propagated to k and the outputs into y (if given); else
    raises HistoryTooShort (or LinAlgError for a singular S). Nothing at DONE."""
    if status == DONE:
        return
    ft, missing = int(fr[_FT]), k - 1
    if status == INITIALISE:
        R_WG = fr[_FR:_FR + 9].reshape(3, 3, order="F")
        tf.initialise(x, cfg, m, tf.Frame(int(fr[_FI]), ft, R_WG, fr[_FP:_FP + 3]))
        propagate_slots(x, d, ft + 1, k)  # from the frame's slot, just written
        if y is not None:
            outputs(x, d, y)
        return
    if status == FRAME_TOO_OLD:
        raise tf.HistoryTooShort.frame_too_old(ft, k, cfg.history)
    if status == TICK_MISSING:
        raise tf.HistoryTooShort.tick_missing(missing, x[_H + (missing % cfg.history) * _SN + _ST])
    raise np.linalg.LinAlgError(f"target filter: the innovation covariance S is singular at tick {k}.")


def frame_vector(frame: tf.Frame | None) -> np.ndarray:
    """A frame as the camera's port vector (layouts.CAMERA_FRAME, the twist zero; index -1: none)."""
    fr = np.zeros(layouts.CAMERA_FRAME.size)
    fr[_FI] = -1.0
    if frame is not None:
        fr[_FI], fr[_FT] = frame.index, frame.tick
        fr[_FP:_FP + 3] = frame.p_WG
        fr[_FR:_FR + 9] = np.asarray(frame.R_WG).ravel(order="F")
    return fr


def step(x: np.ndarray, cfg: tf.Settings, m: tf.Model, d: np.ndarray, k: int, frame: tf.Frame | None) -> None:
    """ffdrake.target_filter.step compiled (`advance`; the initialisation from the first frame in numpy): tick k of
    the filter in place on its state x, d = kernel_data(cfg, m.body). Raises HistoryTooShort."""
    fr = frame_vector(frame)
    settle(advance(x, fr, k, d), x, cfg, m, d, k, fr)


def write_outputs(x: np.ndarray, d: np.ndarray, y: np.ndarray) -> None:
    """y (layouts.TARGET_FILTER_OUTPUTS) <- the outputs at the state's last tick (`outputs`), once ready."""
    outputs(x, d, y)
