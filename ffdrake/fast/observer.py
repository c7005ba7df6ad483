"""The momentum-aware observer's tick (ffdrake.observer) as numba kernels.

`advance` is one control tick of the filter on its flat state (ffdrake.observer's layout, passed as data: the
offsets of ffdrake.observer.HEADER and SLOTS, in their order): store the joints and their terms, propagate from the
tick before, and correct the state at a new camera frame's tick and re-propagate the history to now. `outputs`
writes what the controllers read (and what is logged) from the state at the tick, in the order OUTPUTS.
`propagate_slots` and `correct_slot` are their parts, on the (history, ...) views of ffdrake.observer.state_views.
The arithmetic is that of the numpy reference in ffdrake.observer (`propagate`, `error_dynamics`, `process_noise`,
`frame_residual`, `camera_noise`, `update`, `estimate_outputs`; its `step` is the reference of `step` here), which
tests/test_observer.py compares them against; only the initialisation from the first frame (once a run) stays in
numpy. `step` and `write_outputs` call the kernels on ffdrake.observer's state and settings.

Settings arrive as one float array (ffdrake.observer.SETTINGS, packed by kernel_settings): dt, the noise levels (the
camera's at least ffdrake.observer.STD_FLOOR) and the random walks.
Conventions as ffdrake.observer: p_TB and h in T, the base twist [v_b; w_b] in B, the error state [dp_TB (T);
dtheta_B; dh]; the base wrench F_b [force; torque about Bo] in B; a pose output as layouts.POSE ([p; R
column-major]).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ffdrake import layouts
from ffdrake import observer as ob
from ffdrake.fast.entry import MODE_JOINT_TERMS, evaluate
from ffdrake.fast.linalg import lu, lu_solve
from ffdrake.fast.rotations import rotation_from_rotation_vector
from ffdrake.fast.status import OK

NX = ob.NX
# The settings' entries the kernels read (their indices in ffdrake.observer.SETTINGS).
(DT, QDOT_STD, POSITION_STD, ANGLE_STD, Q_STD, POSE_RW_P, POSE_RW_A, MOMENTUM_RW_L, MOMENTUM_RW_A) = (
    ob.SETTINGS.index(name) for name in ("dt", "qdot_std", "position_std", "angle_std", "q_std", "pose_rw_position",
                                         "pose_rw_angle", "momentum_rw_linear", "momentum_rw_angular"))
# The outputs `outputs` writes, by their offsets in the observer's output vector (layouts.observer_outputs).
OUTPUTS = ("q", "qdot", "ee_pose", "ee_twist", "h", "v_n", "ready", "base_pose", "innovation", "innovation_std",
           "h_std")
# advance's status: done; the frame is the first (ffdrake.observer initialises from it, then calls
# `propagate_slots` from its tick); the frame's tick is not in the history; a tick before is missing; S singular;
# (observer_tick) the joint terms failed (fast.status code and sigma returned with it).
DONE, INITIALISE, FRAME_TOO_OLD, TICK_MISSING, SINGULAR_S, TERMS_FAILED = range(6)
# observer_tick's integers `io`: history, n, the mode of fast.entry.evaluate, then where a camera frame
# (layouts.CAMERA_FRAME) holds its index, tick, position and rotation (column-major).
IO_K, IO_N, IO_MODE, IO_INDEX, IO_TICK, IO_P, IO_R = range(7)


@njit(cache=True)
def _skew(w):
    S = np.zeros((3, 3))
    S[0, 1], S[0, 2], S[1, 2] = -w[2], w[1], -w[0]
    S[1, 0], S[2, 0], S[2, 1] = w[2], -w[1], w[0]
    return S


@njit(cache=True)
def _mm(A, B):
    """A @ B by loops (the small products of a tick: a BLAS call each costs more than the arithmetic)."""
    C = np.zeros((A.shape[0], B.shape[1]))
    for i in range(A.shape[0]):
        for k in range(A.shape[1]):
            a = A[i, k]
            for j in range(B.shape[1]):
                C[i, j] += a * B[k, j]
    return C


@njit(cache=True)
def _mv(A, v):
    """A @ v by loops."""
    y = np.zeros(A.shape[0])
    for i in range(A.shape[0]):
        for k in range(A.shape[1]):
            y[i] += A[i, k] * v[k]
    return y


@njit(cache=True)
def log_so3(R):
    """The rotation vector of R (ffdrake.observer.log_so3)."""
    c = min(1.0, max(-1.0, 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)))
    th = np.arccos(c)
    v = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if th < 1e-4:
        return v * (1.0 + th * th / 6.0)
    return v * (th / np.sin(th))


@njit(cache=True)
def _base_twist(R, p, h, Hb_inv, c, nu):
    """nu <- nu_b = H_b^{-1} (Ad_TB^T h - c) (ffdrake.observer.base_twist_from_momentum)."""
    d = np.empty(6)  # Ad_TB^T h - c: [R^T h_l; R^T (h_a - p x h_l)] - c
    m0, m1, m2 = (h[3] - (p[1] * h[2] - p[2] * h[1]), h[4] - (p[2] * h[0] - p[0] * h[2]),
                  h[5] - (p[0] * h[1] - p[1] * h[0]))
    for i in range(3):
        d[i] = R[0, i] * h[0] + R[1, i] * h[1] + R[2, i] * h[2] - c[i]
        d[3 + i] = R[0, i] * m0 + R[1, i] * m1 + R[2, i] * m2 - c[3 + i]
    for i in range(6):
        a = 0.0
        for k in range(6):
            a += Hb_inv[i, k] * d[k]
        nu[i] = a


@njit(cache=True)
def _wrench_to_target(R, p, F_b, w):
    """w <- G(X_TB) F_b = [R f; R m + p x R f] (momentum_management.wrench_to_target)."""
    for i in range(3):
        w[i] = R[i, 0] * F_b[0] + R[i, 1] * F_b[1] + R[i, 2] * F_b[2]
    for i in range(3):
        w[3 + i] = R[i, 0] * F_b[3] + R[i, 1] * F_b[4] + R[i, 2] * F_b[5]
    w[3] += p[1] * w[2] - p[2] * w[1]
    w[4] += p[2] * w[0] - p[0] * w[2]
    w[5] += p[0] * w[1] - p[1] * w[0]


@njit(cache=True)
def _skew_at(M, r, c, w, sign):
    """M[r:r + 3, c:c + 3] <- sign [w]^."""
    M[r, c], M[r, c + 1], M[r, c + 2] = 0.0, -sign * w[2], sign * w[1]
    M[r + 1, c], M[r + 1, c + 1], M[r + 1, c + 2] = sign * w[2], 0.0, -sign * w[0]
    M[r + 2, c], M[r + 2, c + 1], M[r + 2, c + 2] = -sign * w[1], sign * w[0], 0.0


@njit(cache=True)
def _error_dynamics(R, p, h, Hb_inv, nu_b, F_b, G, dnu, F):
    """F <- F of ffdrake.observer.error_dynamics (G (6 x 12), dnu (6 x 12): work arrays)."""
    S = np.empty((3, 3))
    v3 = np.empty(3)
    G[:] = 0.0
    for i in range(3):  # d h_b / d p = R^T [h_l]^, d h_b / d theta, Ad_TB^T
        v3[i] = R[0, i] * h[0] + R[1, i] * h[1] + R[2, i] * h[2]
    _skew_at(G, 0, 3, v3, 1.0)
    m = np.array([h[3] - (p[1] * h[2] - p[2] * h[1]), h[4] - (p[2] * h[0] - p[0] * h[2]),
                  h[5] - (p[0] * h[1] - p[1] * h[0])])
    for i in range(3):
        v3[i] = R[0, i] * m[0] + R[1, i] * m[1] + R[2, i] * m[2]
    _skew_at(G, 3, 3, v3, 1.0)
    _skew_at(S, 0, 0, h, 1.0)
    for i in range(3):
        for j in range(3):
            G[3 + i, j] = R[0, i] * S[0, j] + R[1, i] * S[1, j] + R[2, i] * S[2, j]
    _skew_at(S, 0, 0, p, 1.0)
    for i in range(3):
        for j in range(3):
            G[3 + i, 6 + j] = -(R[0, i] * S[0, j] + R[1, i] * S[1, j] + R[2, i] * S[2, j])
            G[i, 6 + j] = R[j, i]
            G[3 + i, 9 + j] = R[j, i]
    for i in range(6):  # dnu = H_b^{-1} G
        for c in range(NX):
            a = 0.0
            for k in range(6):
                a += Hb_inv[i, k] * G[k, c]
            dnu[i, c] = a
    F[:] = 0.0
    for i in range(3):
        for c in range(NX):
            F[i, c] = R[i, 0] * dnu[0, c] + R[i, 1] * dnu[1, c] + R[i, 2] * dnu[2, c]
            F[3 + i, c] = dnu[3 + i, c]
    _skew_at(S, 0, 0, nu_b, 1.0)  # - R [v_b]^, - [w_b]^
    for i in range(3):
        for j in range(3):
            F[i, 3 + j] -= R[i, 0] * S[0, j] + R[i, 1] * S[1, j] + R[i, 2] * S[2, j]
    _skew_at(S, 0, 0, nu_b[3:], 1.0)
    for i in range(3):
        for j in range(3):
            F[3 + i, 3 + j] -= S[i, j]
    # the wrench: Rf = R [f]^; rows dh: [-Rf; -[R f]^ dp - (R [m]^ + [p]^ Rf)]
    Rf, Rm, P_ = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    _skew_at(S, 0, 0, F_b, 1.0)
    _skew_at(P_, 0, 0, p, 1.0)
    for i in range(3):
        for j in range(3):
            Rf[i, j] = R[i, 0] * S[0, j] + R[i, 1] * S[1, j] + R[i, 2] * S[2, j]
    _skew_at(S, 0, 0, F_b[3:], 1.0)
    for i in range(3):
        for j in range(3):
            Rm[i, j] = R[i, 0] * S[0, j] + R[i, 1] * S[1, j] + R[i, 2] * S[2, j]
        v3[i] = R[i, 0] * F_b[0] + R[i, 1] * F_b[1] + R[i, 2] * F_b[2]
    _skew_at(F, 9, 0, v3, -1.0)
    for i in range(3):
        for j in range(3):
            F[6 + i, 3 + j] = -Rf[i, j]
            F[9 + i, 3 + j] = -(Rm[i, j] + (P_[i, 0] * Rf[0, j] + P_[i, 1] * Rf[1, j] + P_[i, 2] * Rf[2, j]))


@njit(cache=True)
def _process_noise(R, Hb_inv, H_bm, cfg, B, Q):
    """Q <- Q of ffdrake.observer.process_noise (B: a 6 x n work array)."""
    dt = cfg[DT]
    Q[:] = 0.0
    if cfg[QDOT_STD] != 0.0:
        n = H_bm.shape[1]
        for i in range(6):  # B = -H_b^{-1} H_bm dt, its first three rows turned by R
            for j in range(n):
                a = 0.0
                for k in range(6):
                    a += Hb_inv[i, k] * H_bm[k, j]
                B[i, j] = -a * dt
        for j in range(n):
            b0, b1, b2 = B[0, j], B[1, j], B[2, j]
            for i in range(3):
                B[i, j] = R[i, 0] * b0 + R[i, 1] * b1 + R[i, 2] * b2
        s2 = cfg[QDOT_STD] ** 2
        for i in range(6):
            for j in range(6):
                a = 0.0
                for k in range(n):
                    a += B[i, k] * B[j, k]
                Q[i, j] = s2 * a
    for i in range(3):
        Q[i, i] += cfg[POSE_RW_P] ** 2 * dt
        Q[3 + i, 3 + i] += cfg[POSE_RW_A] ** 2 * dt
        Q[6 + i, 6 + i] += cfg[MOMENTUM_RW_L] ** 2 * dt
        Q[9 + i, 9 + i] += cfg[MOMENTUM_RW_A] ** 2 * dt


@njit(cache=True)
def propagate_slots(tick, qdot, R, p, h, P, Hb_inv, H_bm, wrench, j0, j1, cfg):
    """Slots of ticks j0..j1 <- the propagation of each previous slot (ffdrake.observer.propagate, with the wrench
    stored at each slot's tick), in place. Returns -1, or the tick j - 1 missing from the history where the run
    stopped."""
    K, n = tick.shape[0], qdot.shape[1]
    dt = cfg[DT]
    G, dnu, F, Q, B = np.empty((6, NX)), np.empty((6, NX)), np.empty((NX, NX)), np.empty((NX, NX)), np.empty((6, n))
    V = np.empty((7, 6))
    c0, c1, w0, w1, nu0, nu1, h1 = V[0], V[1], V[2], V[3], V[4], V[5], V[6]
    p1, th = np.empty(3), np.empty(3)
    R1 = np.empty((3, 3))
    for j in range(j0, j1 + 1):
        a, b = (j - 1) % K, j % K
        if tick[a] != j - 1:
            return j - 1
        Ra, pa, ha, F_b = R[a], p[a], h[a], wrench[b]
        for i in range(6):
            c0[i] = _dot(H_bm[a][i], qdot[a])
            c1[i] = _dot(H_bm[b][i], qdot[b])
        _process_noise(Ra, Hb_inv[a], H_bm[a], cfg, B, Q)
        _wrench_to_target(Ra, pa, F_b, w0)
        _base_twist(Ra, pa, ha, Hb_inv[a], c0, nu0)
        for i in range(3):
            th[i] = dt * nu0[3 + i]
        E = rotation_from_rotation_vector(th)
        for i in range(3):
            p1[i] = pa[i] + dt * (Ra[i, 0] * nu0[0] + Ra[i, 1] * nu0[1] + Ra[i, 2] * nu0[2])
            for k in range(3):
                R1[i, k] = Ra[i, 0] * E[0, k] + Ra[i, 1] * E[1, k] + Ra[i, 2] * E[2, k]
        for i in range(6):
            h1[i] = ha[i] + dt * w0[i]
        _base_twist(R1, p1, h1, Hb_inv[b], c1, nu1)
        _error_dynamics(Ra, pa, ha, Hb_inv[a], nu0, F_b, G, dnu, F)
        Fd = F * dt
        Phi = np.eye(NX) + Fd + 0.5 * (Fd @ Fd)
        P[b] = Phi @ P[a] @ Phi.T + Q
        _wrench_to_target(R1, p1, F_b, w1)
        for i in range(3):
            th[i] = 0.5 * dt * (nu0[3 + i] + nu1[3 + i])
        E = rotation_from_rotation_vector(th)
        Rb, pb, hb = R[b], p[b], h[b]
        for i in range(3):
            pb[i] = pa[i] + 0.5 * dt * ((Ra[i, 0] * nu0[0] + Ra[i, 1] * nu0[1] + Ra[i, 2] * nu0[2])
                                        + (R1[i, 0] * nu1[0] + R1[i, 1] * nu1[1] + R1[i, 2] * nu1[2]))
            for k in range(3):
                Rb[i, k] = Ra[i, 0] * E[0, k] + Ra[i, 1] * E[1, k] + Ra[i, 2] * E[2, k]
        for i in range(6):
            hb[i] = ha[i] + 0.5 * dt * (w0[i] + w1[i])
    return -1


@njit(cache=True)
def _dot(a, b):
    s = 0.0
    for i in range(a.shape[0]):
        s += a[i] * b[i]
    return s


@njit(cache=True)
def correct_slot(m, R, p, h, P, J, R_BE, p_BE, R_TE, p_TE, n, cfg, innovation, innovation_std):
    """The EKF update of slot m by a frame (R_TE, p_TE) (ffdrake.observer.frame_residual, camera_noise and update,
    Joseph form), in place; the innovation and sqrt(diag S) into the two 6-vectors. False if S is singular (it
    cannot be: the settings' camera noise is at least ffdrake.observer.STD_FLOOR)."""
    Rm, pm, RBE, pBE = R[m], p[m], R_BE[m], p_BE[m]
    R_hat = Rm @ RBE
    y = np.empty(6)
    y[:3] = p_TE - (pm + Rm @ pBE)
    y[3:] = log_so3(R_hat.T @ R_TE)
    Hm = np.zeros((6, NX))
    for i in range(3):
        Hm[i, i] = 1.0
    Hm[0:3, 3:6] = -Rm @ _skew(pBE)
    Hm[3:6, 3:6] = RBE.T
    Rn = np.zeros((6, 6))
    for i in range(3):
        Rn[i, i] = cfg[POSITION_STD] ** 2
        Rn[3 + i, 3 + i] = cfg[ANGLE_STD] ** 2
    if cfg[Q_STD] != 0.0:
        G = np.empty((6, n))
        Jm = np.ascontiguousarray(J[m][:, 6:6 + n])
        G[:3] = R_hat @ Jm[:3]
        G[3:] = Jm[3:]
        Rn += cfg[Q_STD] ** 2 * (G @ G.T)
    Pm = P[m]
    HP = Hm @ Pm
    S = HP @ Hm.T + Rn
    A = S.copy()
    piv = np.empty(6, dtype=np.int64)
    if not lu(A, piv):
        return False
    Kt = HP.copy()  # K^T = S^{-1} H P
    lu_solve(A, piv, Kt)
    Kg = Kt.T.copy()
    dx = Kg @ y
    IKH = np.eye(NX) - Kg @ Hm
    Pn = IKH @ Pm @ IKH.T + Kg @ Rn @ Kg.T
    P[m] = 0.5 * (Pn + Pn.T)
    R[m] = Rm @ rotation_from_rotation_vector(dx[3:6])
    p[m] = pm + dx[0:3]
    h[m] = h[m] + dx[6:]
    for i in range(6):
        innovation[i] = y[i]
        innovation_std[i] = np.sqrt(S[i, i])
    return True


@njit(cache=True)
def _views(x, ho, so, K, n):
    """The header's and the slots' views of the flat state x (offsets ho, so in the order of ffdrake.observer.HEADER,
    SLOTS)."""
    N = 6 + n
    head = (x[ho[0]:ho[0] + 1], x[ho[1]:ho[1] + 1], x[ho[2]:ho[2] + 1], x[ho[3]:ho[3] + 6], x[ho[4]:ho[4] + 6])
    tick = x[so[0]:so[0] + K]
    q = x[so[1]:so[1] + K * n].reshape((K, n))
    qdot = x[so[2]:so[2] + K * n].reshape((K, n))
    R = x[so[3]:so[3] + K * 9].reshape((K, 3, 3))
    p = x[so[4]:so[4] + K * 3].reshape((K, 3))
    h = x[so[5]:so[5] + K * 6].reshape((K, 6))
    P = x[so[6]:so[6] + K * NX * NX].reshape((K, NX, NX))
    Hb_inv = x[so[7]:so[7] + K * 36].reshape((K, 6, 6))
    H_bm = x[so[8]:so[8] + K * 6 * n].reshape((K, 6, n))
    J = x[so[9]:so[9] + K * 6 * N].reshape((K, 6, N))
    R_BE = x[so[10]:so[10] + K * 9].reshape((K, 3, 3))
    p_BE = x[so[11]:so[11] + K * 3].reshape((K, 3))
    wrench = x[so[12]:so[12] + K * 6].reshape((K, 6))
    return head, (tick, q, qdot, R, p, h, P, Hb_inv, H_bm, J, R_BE, p_BE, wrench)


@njit(cache=True)
def advance(x, ho, so, K, n, k, q, qdot, H_top, J, R_BE, p_BE, F_b, frame_index, frame_tick, R_TE, p_TE, cfg):
    """Tick k of the filter in place on x (ffdrake.observer.step): the slot of k <- the joints and the terms (H_top
    = the first six rows of H, 6 x (6+n), whose first block H_b is inverted here; J the EE Jacobian) and the base
    wrench F_b (in B at Bo, applied since k-1); propagation from k-1 once the filter is ready; and a new frame
    (index >= 0 and above the last processed, taken at frame_tick) corrects its tick's slot, then the history is
    re-propagated to k. A tick already done is left as it is. Returns (status, tick): DONE, INITIALISE (the caller
    initialises from the frame), FRAME_TOO_OLD (tick: the frame's), TICK_MISSING (tick: the one not in the history)
    or SINGULAR_S."""
    head, sl = _views(x, ho, so, K, n)
    tick, qs, qds, R, p, h, P, Hb_inv, H_bm, Js, R_BEs, p_BEs, wrench = sl
    if k == head[0][0]:
        return DONE, k
    s = k % K
    tick[s] = k
    qs[s], qds[s] = q, qdot
    A = np.ascontiguousarray(H_top[:, :6])
    piv = np.empty(6, dtype=np.int64)
    if not lu(A, piv):
        return SINGULAR_S, k
    Hi = np.eye(6)
    lu_solve(A, piv, Hi)
    Hb_inv[s] = Hi
    H_bm[s] = H_top[:, 6:]
    Js[s], R_BEs[s], p_BEs[s], wrench[s] = J, R_BE, p_BE, F_b
    ready = head[1][0] > 0
    if ready:
        j = propagate_slots(tick, qds, R, p, h, P, Hb_inv, H_bm, wrench, k, k, cfg)
        if j >= 0:
            return TICK_MISSING, j
    head[0][0] = k
    if frame_index < 0 or frame_index <= head[2][0]:
        return DONE, k
    m = frame_tick % K
    if not frame_tick <= k or tick[m] != frame_tick:
        return FRAME_TOO_OLD, frame_tick
    if not ready:
        return INITIALISE, frame_tick
    if not correct_slot(m, R, p, h, P, Js, R_BEs, p_BEs, R_TE, p_TE, n, cfg, head[3], head[4]):
        return SINGULAR_S, frame_tick
    head[2][0] = frame_index
    j = propagate_slots(tick, qds, R, p, h, P, Hb_inv, H_bm, wrench, frame_tick + 1, k, cfg)
    if j >= 0:
        return TICK_MISSING, j
    return DONE, k


@njit(cache=True)
def outputs(x, ho, so, K, n, J, N, y, yo):
    """The estimate at the state's last tick into y (ffdrake.observer.estimate_outputs), at the offsets yo of
    OUTPUTS: q, qdot; once ready the EE pose, nu_e = J v, h, v_n = N v (v = [nu_b; qdot], nu_b from h), ready = 1,
    the base pose, the last innovation and its standard deviation, sqrt(diag P_h). Before, only q and qdot."""
    head, sl = _views(x, ho, so, K, n)
    tick, qs, qds, R, p, h, P, Hb_inv, H_bm, Js, R_BEs, p_BEs, _ = sl
    s = int(head[0][0]) % K
    qd = qds[s]
    for i in range(n):
        y[yo[0] + i] = qs[s][i]
        y[yo[1] + i] = qd[i]
    if not head[1][0] > 0:
        return
    Rb, pb, hs = R[s], p[s], h[s]
    nu = np.empty(6)
    _base_twist(Rb, pb, hs, Hb_inv[s], _mv(H_bm[s], qd), nu)
    v = np.empty(6 + n)
    v[:6] = nu
    v[6:] = qd
    R_TE = _mm(Rb, R_BEs[s])
    p_TE = pb + _mv(Rb, p_BEs[s])
    nu_e = _mv(J, v)
    for i in range(3):
        y[yo[2] + i] = p_TE[i]
        y[yo[7] + i] = pb[i]
        for j in range(3):  # column-major
            y[yo[2] + 3 + 3 * j + i] = R_TE[i, j]
            y[yo[7] + 3 + 3 * j + i] = Rb[i, j]
    for i in range(6):
        y[yo[3] + i] = nu_e[i]
        y[yo[4] + i] = hs[i]
        y[yo[8] + i] = head[3][i]
        y[yo[9] + i] = head[4][i]
        y[yo[10] + i] = np.sqrt(P[s][6 + i, 6 + i])
    for t in range(N.shape[0]):  # v_n = N v (r rows; none at r = 0)
        a = 0.0
        for j in range(6 + n):
            a += N[t, j] * v[j]
        y[yo[5] + t] = a
    y[yo[6]] = 1.0


@njit(cache=True)
def _work_views(w, n):
    """The tick's work array w as (J (6 x N), H_top (6 x N), N (r x N), T' = [J; H_top; N] flat (N x N), R_BE,
    p_BE, R_TE, p_TE), N = 6 + n."""
    N = 6 + n
    T = w[:N * N]
    o = N * N
    return (T[:6 * N].reshape((6, N)), T[6 * N:12 * N].reshape((6, N)), T[12 * N:].reshape((N - 12, N)), T,
            w[o:o + 9].reshape((3, 3)), w[o + 9:o + 12], w[o + 12:o + 21].reshape((3, 3)), w[o + 21:o + 24])


@njit(cache=True)
def observer_tick(mi, mf, wf, wi, ho, so, yo, io, cfg, w, x, y, k, q, qdot, frame, wrench):
    """Tick k of the filter with its joint terms from a FastModel, in one call: T' = [J; H_top; N] and X_BE at q
    (fast.entry.evaluate, mode io[IO_MODE]: FastModel.joint_terms), `advance` with the camera frame (a vector of
    layouts.CAMERA_FRAME, where io says) and the base wrench, and once done the outputs into y at the offsets yo
    (`outputs`). mi, mf, wf, wi: FastModel.kernel_args; ho, so: ffdrake.observer.kernel_offsets; io: the integers
    IO_*; w: the work array of `_work_views` (these first: fixed per filter, ObserverTick packs them once).
    Returns (status, tick, the terms' fast.status, sigma): advance's, or TERMS_FAILED with evaluate's status and
    sigma."""
    K, n = io[IO_K], io[IO_N]
    J, H_top, Nm, T, R_BE, p_BE, R_TE, p_TE = _work_views(w, n)
    z1, z2 = np.zeros(0), np.zeros((0, 0))
    st, sig = evaluate(io[IO_MODE], mi, mf, wf, wi, q, z1, z1, z2, z1, R_BE, p_BE, z1, z1, z1, z2, z2, z2, z1, z1,
                       z1, z1, T)
    if st != OK:
        return TERMS_FAILED, k, st, sig
    fi, ft = int(frame[io[IO_INDEX]]), int(frame[io[IO_TICK]])
    if fi >= 0:
        for i in range(3):
            p_TE[i] = frame[io[IO_P] + i]
            for j in range(3):  # column-major
                R_TE[i, j] = frame[io[IO_R] + 3 * j + i]
    status, j = advance(x, ho, so, K, n, k, q, qdot, H_top, J, R_BE, p_BE, wrench, fi, ft, R_TE, p_TE, cfg)
    if status == DONE:
        outputs(x, ho, so, K, n, J, Nm, y, yo)
    return status, j, OK, 0.0


class ObserverTick:
    """The filter's tick on a FastModel (its joint terms at the measured q) with the camera frame as its port
    carries it (layouts.CAMERA_FRAME): `observer_tick`, one compiled call a tick (the initialisation from the first
    frame, once a run, in numpy: ffdrake.observer.initialise). The arrays it needs are made once here."""

    def __init__(self, fast, cfg: ob.Settings, offsets: np.ndarray):
        """fast: a FastModel of the observer's model; offsets: `output_offsets` of the output vector."""
        self._fast, self._cfg, self._yo = fast, cfg, offsets
        n, K = cfg.n, cfg.history
        self._ho, self._so = ob.kernel_offsets(n, K)
        self._c = ob.kernel_settings(cfg)
        F, P = layouts.CAMERA_FRAME, layouts.POSE
        pose = F.start("ee_pose")
        self._io = np.array([K, n, MODE_JOINT_TERMS, F.start("index"), F.start("tick"), pose + P.start("position"),
                             pose + P.start("rotation")], dtype=np.int64)
        self._io.flags.writeable = False
        self._w = np.zeros((6 + n) ** 2 + 24)
        self._views = _work_views(self._w, n)
        self._fixed = (*fast.kernel_args, self._ho, self._so, offsets, self._io, self._c, self._w)
        self._frame_at = (pose + P.slice("rotation").start, pose + P.slice("rotation").stop,
                          pose + P.slice("position").start, pose + P.slice("position").stop, F.slice("ee_twist"))

    def __call__(self, x: np.ndarray, y: np.ndarray, k: int, q: np.ndarray, qdot: np.ndarray, frame: np.ndarray,
                 wrench: np.ndarray | None = None) -> None:
        """Tick k in place on the filter's state x (ffdrake.observer's layout), and y <- the estimate at k (as
        `write_outputs`); frame: the newest camera frame (index -1: none); wrench: the base wrench F_b in B at Bo
        (None = 0). Raises HistoryTooShort, SingularConfigurationError (the joint terms at q)."""
        q, qdot, frame = _f(q), _f(qdot), _f(frame)
        status, j, st, sig = observer_tick(*self._fixed, x, y, k, q, qdot, frame,
                                           _NO_WRENCH if wrench is None else _f(wrench))
        if status == DONE:
            return
        if status == TERMS_FAILED:
            self._fast.check_status(st, sig, q)
        cfg = self._cfg
        if status == INITIALISE:
            r0, r1, p0, p1, twist = self._frame_at
            _initialise(x, cfg, k, ob.Frame(int(frame[self._io[IO_INDEX]]), j, frame[r0:r1].reshape(3, 3, order="F"),
                                            frame[p0:p1], frame[twist]))
            J, _, N = self._views[:3]
            outputs(x, self._ho, self._so, cfg.history, cfg.n, J, N, y, self._yo)
            return
        _raise(status, j, x, cfg, k)


def step(x: np.ndarray, cfg: ob.Settings, k: int, q: np.ndarray, qdot: np.ndarray, terms: ob.JointTerms,
         frame: ob.Frame | None, *, wrench: np.ndarray | None = None) -> None:
    """ffdrake.observer.step compiled (`advance`; the initialisation from the first frame in numpy): tick k of the
    filter in place on its state x, with the base wrench F_b in B at Bo (None = 0). Raises HistoryTooShort."""
    K, n = cfg.history, cfg.n
    ho, so = ob.kernel_offsets(n, K)
    c = ob.kernel_settings(cfg)
    F_b = _NO_WRENCH if wrench is None else wrench
    if frame is None:
        fi, ft, R_TE, p_TE = -1, -1, _NO_R, _NO_P
    else:
        fi, ft = frame.index, frame.tick
        # new C-ordered arrays: a pose port's R is a column-major view, which numba would compile for again
        R_TE, p_TE = np.array(frame.R_TE, dtype=float, order="C"), np.array(frame.p_TE, dtype=float, order="C")
    status, j = advance(x, ho, so, K, n, k, _f(q), _f(qdot), _f(terms.H_top), _f(terms.J), _f(terms.R_BE),
                        _f(terms.p_BE), _f(F_b), fi, ft, R_TE, p_TE, c)
    if status == DONE:
        return
    if status == INITIALISE:
        _initialise(x, cfg, k, frame)
        return
    _raise(status, j, x, cfg, k)


def _initialise(x: np.ndarray, cfg: ob.Settings, k: int, frame: ob.Frame) -> None:
    """advance's INITIALISE: the filter initialised from the frame (ffdrake.observer.initialise) and propagated
    from its tick to k."""
    head, sl = ob.state_views(x, cfg.n, cfg.history)
    ob.initialise(head, sl, cfg, frame)
    j = propagate_slots(sl["tick"], sl["qdot"], sl["R"], sl["p"], sl["h"], sl["P"], sl["Hb_inv"], sl["H_bm"],
                        sl["wrench"], frame.tick + 1, k, ob.kernel_settings(cfg))
    if j >= 0:
        raise ob.HistoryTooShort.tick_missing(sl, cfg, j)


def _raise(status: int, j: int, x: np.ndarray, cfg: ob.Settings, k: int) -> None:
    """The error of advance's status other than DONE and INITIALISE at tick k (j: the tick it names)."""
    if status == FRAME_TOO_OLD:
        raise ob.HistoryTooShort.frame_too_old(j, k, cfg.history)
    if status == TICK_MISSING:
        raise ob.HistoryTooShort.tick_missing(ob.state_views(x, cfg.n, cfg.history)[1], cfg, j)
    raise np.linalg.LinAlgError(f"observer: a singular matrix at tick {k} (H_b or the innovation covariance).")


_NO_R, _NO_P, _NO_WRENCH = np.eye(3), np.zeros(3), np.zeros(6)


def _f(a: np.ndarray) -> np.ndarray:
    """a as a C-contiguous, writable float array (one numba signature for every caller)."""
    return a if a.flags.c_contiguous and a.flags.writeable and a.dtype == np.float64 else np.array(a, dtype=float)


def output_offsets(layout) -> np.ndarray:
    """The offsets in the observer's output vector (a Layout with the names of OUTPUTS, e.g.
    layouts.observer_outputs) of the fields `write_outputs` fills, in the kernels' order; read-only."""
    a = layout.starts(*OUTPUTS)
    a.flags.writeable = False
    return a


def write_outputs(x: np.ndarray, cfg: ob.Settings, terms: ob.JointTerms, y: np.ndarray, offsets: np.ndarray) -> None:
    """y <- the estimate at the state's last tick (`outputs`: q, qdot, and once ready ffdrake.observer's
    `estimate_outputs`, h, the base pose, the innovation, its and h's standard deviations), with `terms` the joint
    terms of that tick; y's other entries are left as they are. Poses as layouts.POSE."""
    ho, so = ob.kernel_offsets(cfg.n, cfg.history)
    outputs(x, ho, so, cfg.history, cfg.n, _f(terms.J), _f(terms.N), y, offsets)
