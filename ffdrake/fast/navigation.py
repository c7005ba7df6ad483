"""The servicer's navigation tick (ffdrake.navigation) and its sensors' measurements as numba kernels.

`advance` is one control tick of the filter on its flat state (ffdrake.navigation's layout, passed as data: the
offsets of the fields HEADER and SLOTS name, in that order, ffdrake.navigation.kernel_offsets): store the gyro
sample and the base wrench, propagate from the tick before (the first tick starts from the initial state), and at a
new star-tracker sample correct the attitude and bias at its tick and re-propagate the history to now. `outputs`
writes what the controllers read (and what is logged) from the state at the tick, in the order OUTPUTS.
`propagate_slots` and `correct_slot` are their parts, on the (history, ...) views of ffdrake.navigation.state_views.
`tick` is the Drake system's whole update: it reads the packed input (layouts.navigation_inputs), advances and writes
the packed output. The arithmetic is that of the numpy reference in ffdrake.navigation (`rotation_increment`,
`propagate_attitude`, `propagate_linear`, `attitude_update`, `estimate_outputs`; its `step` is the reference of
`advance`), which tests/test_navigation.py compares them against; ffdrake.navigation's `compiled_step` and
`compiled_outputs` call them (this module sits below it: it imports no ffdrake.navigation). `gyro_rate` and
`attitude_sample` are the Gyro's and the star tracker's measurements (ffdrake.systems.navigation) on Drake's plant
state.

Settings arrive as one float array (SETTINGS, packed by ffdrake.navigation.kernel_settings): dt, the mass, the star
tracker's noise variance and the process noise's entries. The joints' terms as FastModel.joint_terms gives them:
T' = [J; H_top; N] ((6+n) x (6+n)), R_BE, p_BE.
Conventions as ffdrake.navigation: R_TB, P, c, p_TB and h in T, the error state [dtheta (B); db (B)], the base twist
[v_b; w_b] in B, the EE twist [v_e; w_e] in E, the base wrench F_b [force; torque about Bo] in B; a pose output as
layouts.POSE ([p; R column-major]).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ffdrake import layouts
from ffdrake.fast.linalg import lu, lu_solve
from ffdrake.fast.observer import log_so3
from ffdrake.fast.rotations import rotation_from_quaternion, rotation_from_rotation_vector

NX = 6  # the error state [dtheta; db] (ffdrake.navigation.NX)
# The fields of the filter's state whose offsets the kernels take, in their order (shapes: ffdrake.navigation's
# HEADER and SLOTS).
HEADER = ("tick", "ready", "frame", "innovation", "innovation_std", "R0", "momentum0", "com0", "cov0")
SLOTS = ("tick", "gyro", "wrench", "R", "bias", "cov", "momentum", "com")
# The entries of the settings array: dt [s], the mass [kg], the star tracker's noise variance [rad^2] and the
# distinct entries of ffdrake.navigation.process_noise's Q (its 3x3 blocks are multiples of the identity).
SETTINGS = ("dt", "mass", "star_variance", "q_attitude", "q_cross", "q_bias")
DT, MASS, STAR_VAR, Q_ATT, Q_CROSS, Q_BIAS = range(len(SETTINGS))
# The outputs `outputs` writes, by their offsets in the navigation's output vector (layouts.navigation_outputs).
OUTPUTS = ("q", "qdot", "ee_pose", "ee_twist", "h", "v_n", "ready", "base_pose", "base_twist", "attitude_innovation",
           "attitude_innovation_std", "attitude_std", "gyro_bias")
# What `tick` reads of its input (layouts.navigation_inputs): the joints, the star frame's index, tick and measured
# rotation (column-major), the gyro and the wrench (-1: none, a zero wrench).
INPUTS = ("q", "qdot", "star_index", "star_tick", "star_rotation", "gyro", "wrench")
# advance's status: done; the sample's tick is not in the history; S singular.
DONE, SAMPLE_TOO_OLD, SINGULAR_S = range(3)


@njit(cache=True)
def _views(x, ho, so, K):
    """The header's and the slots' views of the flat state x (offsets ho, so in the order HEADER, SLOTS)."""
    head = (x[ho[0]:ho[0] + 1], x[ho[1]:ho[1] + 1], x[ho[2]:ho[2] + 1], x[ho[3]:ho[3] + 3], x[ho[4]:ho[4] + 3],
            x[ho[5]:ho[5] + 9].reshape((3, 3)), x[ho[6]:ho[6] + 3], x[ho[7]:ho[7] + 3],
            x[ho[8]:ho[8] + NX * NX].reshape((NX, NX)))
    tick = x[so[0]:so[0] + K]
    gyro = x[so[1]:so[1] + K * 3].reshape((K, 3))
    wrench = x[so[2]:so[2] + K * 6].reshape((K, 6))
    R = x[so[3]:so[3] + K * 9].reshape((K, 3, 3))
    bias = x[so[4]:so[4] + K * 3].reshape((K, 3))
    cov = x[so[5]:so[5] + K * NX * NX].reshape((K, NX, NX))
    momentum = x[so[6]:so[6] + K * 3].reshape((K, 3))
    com = x[so[7]:so[7] + K * 3].reshape((K, 3))
    return head, (tick, gyro, wrench, R, bias, cov, momentum, com)


@njit(cache=True)
def propagate_slots(gyro, wrench, R, bias, cov, momentum, com, j0, j1, cfg, M):
    """Slots of ticks j0..j1 <- the propagation of each previous slot (ffdrake.navigation.propagate_attitude and
    propagate_linear, with the gyro samples at both ends and the wrench stored at each slot's tick), in place; M a
    6x6 work array."""
    K = R.shape[0]
    dt, m = cfg[DT], cfg[MASS]
    c12 = dt * dt / 12.0
    phi = np.empty(3)
    for j in range(j0, j1 + 1):
        a, b = (j - 1) % K, j % K
        ba, Ra, Pa = bias[a], R[a], cov[a]
        w0, w1 = gyro[a] - ba, gyro[b] - ba
        phi[0] = 0.5 * dt * (w0[0] + w1[0]) + c12 * (w0[1] * w1[2] - w0[2] * w1[1])
        phi[1] = 0.5 * dt * (w0[1] + w1[1]) + c12 * (w0[2] * w1[0] - w0[0] * w1[2])
        phi[2] = 0.5 * dt * (w0[2] + w1[2]) + c12 * (w0[0] * w1[1] - w0[1] * w1[0])
        dR = rotation_from_rotation_vector(phi)
        Rb = R[b]
        for i in range(3):
            for l in range(3):
                Rb[i, l] = Ra[i, 0] * dR[0, l] + Ra[i, 1] * dR[1, l] + Ra[i, 2] * dR[2, l]
        # cov <- Phi P Phi^T + Q, Phi = [[dR^T, -dt I]; [0, I]]: M = Phi P, then M Phi^T
        for i in range(3):
            for l in range(NX):
                M[i, l] = dR[0, i] * Pa[0, l] + dR[1, i] * Pa[1, l] + dR[2, i] * Pa[2, l] - dt * Pa[3 + i, l]
                M[3 + i, l] = Pa[3 + i, l]
        Pb = cov[b]
        for i in range(NX):
            for l in range(3):
                Pb[i, l] = M[i, 0] * dR[0, l] + M[i, 1] * dR[1, l] + M[i, 2] * dR[2, l] - dt * M[i, 3 + l]
                Pb[i, 3 + l] = M[i, 3 + l]
        for i in range(3):
            Pb[i, i] += cfg[Q_ATT]
            Pb[i, 3 + i] += cfg[Q_CROSS]
            Pb[3 + i, i] += cfg[Q_CROSS]
            Pb[3 + i, 3 + i] += cfg[Q_BIAS]
        bias[b] = ba
        # P <- P + dt/2 (R0 + R1) f, c <- c + dt / (2 m) (P0 + P1)
        f, P0, P1 = wrench[b], momentum[a], momentum[b]
        for i in range(3):
            P1[i] = P0[i] + (0.5 * dt) * ((Ra[i, 0] + Rb[i, 0]) * f[0] + (Ra[i, 1] + Rb[i, 1]) * f[1]
                                           + (Ra[i, 2] + Rb[i, 2]) * f[2])
            com[b, i] = com[a, i] + (0.5 * dt / m) * (P0[i] + P1[i])


@njit(cache=True)
def correct_slot(s, R, bias, cov, R_meas, cfg, innovation, innovation_std, M):
    """The MEKF update of slot s by a measured attitude R_meas (R_TB; ffdrake.navigation.attitude_update: H = [I,
    0], Joseph form), in place; the innovation and sqrt(diag S) into the two 3-vectors; M a 6x6 work array. False
    if S is singular (it cannot be: the noise variance is at least ffdrake.navigation.STD_FLOOR^2)."""
    Rs, P = R[s], cov[s]
    var = cfg[STAR_VAR]
    y = log_so3(Rs.T @ R_meas)
    S = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            S[i, j] = P[i, j] + (var if i == j else 0.0)
    A = S.copy()
    piv = np.empty(3, dtype=np.int64)
    if not lu(A, piv):
        return False
    Kt = P[:3, :].copy()  # K^T = S^{-1} H P
    lu_solve(A, piv, Kt)
    dx = np.zeros(NX)
    for i in range(NX):
        for l in range(3):
            dx[i] += Kt[l, i] * y[l]
    # P <- (I - K H) P (I - K H)^T + K Rn K^T: M = (I - K H) P (row i: P[i] - K[i] P[:3]), then M (I - K H)^T
    for i in range(NX):
        for j in range(NX):
            M[i, j] = P[i, j] - (Kt[0, i] * P[0, j] + Kt[1, i] * P[1, j] + Kt[2, i] * P[2, j])
    for i in range(NX):
        for j in range(i, NX):
            a = M[i, j] - (M[i, 0] * Kt[0, j] + M[i, 1] * Kt[1, j] + M[i, 2] * Kt[2, j])
            a += (Kt[0, i] * var) * Kt[0, j] + (Kt[1, i] * var) * Kt[1, j] + (Kt[2, i] * var) * Kt[2, j]
            b = M[j, i] - (M[j, 0] * Kt[0, i] + M[j, 1] * Kt[1, i] + M[j, 2] * Kt[2, i])
            b += (Kt[0, j] * var) * Kt[0, i] + (Kt[1, j] * var) * Kt[1, i] + (Kt[2, j] * var) * Kt[2, i]
            P[i, j] = P[j, i] = 0.5 * (a + b)
    R[s] = Rs @ rotation_from_rotation_vector(dx[:3])
    for i in range(3):
        bias[s, i] += dx[3 + i]
        innovation[i] = y[i]
        innovation_std[i] = np.sqrt(S[i, i])
    return True


@njit(cache=True)
def advance(x, ho, so, K, k, gyro, F_b, sample_index, sample_tick, R_meas, cfg):
    """Tick k of the filter in place on x (ffdrake.navigation.step): the slot of k <- the gyro sample (w_m in B) and
    the base wrench F_b (in B at Bo, applied since k-1); propagation from k-1 once the filter is ready, else the
    initial state; and a new star-tracker sample (index >= 0 and above the last processed, taken at sample_tick,
    measuring R_TB = R_meas) corrects its tick's slot, then the history is re-propagated to k. A tick already done
    is left as it is. Returns (status, tick): DONE, SAMPLE_TOO_OLD (tick: the sample's) or SINGULAR_S."""
    head, sl = _views(x, ho, so, K)
    tick, gy, wrench, R, bias, cov, momentum, com = sl
    if k == head[0][0]:
        return DONE, k
    M = np.empty((NX, NX))
    s = k % K
    tick[s] = k
    gy[s] = gyro
    wrench[s] = F_b
    if head[1][0] > 0:
        propagate_slots(gy, wrench, R, bias, cov, momentum, com, k, k, cfg, M)
    else:
        R[s], bias[s], cov[s], momentum[s], com[s] = head[5], 0.0, head[8], head[6], head[7]
        head[1][0] = 1.0
    head[0][0] = k
    if sample_index < 0 or sample_index <= head[2][0]:
        return DONE, k
    m = sample_tick % K
    if sample_tick > k or tick[m] != sample_tick:
        return SAMPLE_TOO_OLD, sample_tick
    if not correct_slot(m, R, bias, cov, R_meas, cfg, head[3], head[4], M):
        return SINGULAR_S, sample_tick
    head[2][0] = sample_index
    propagate_slots(gy, wrench, R, bias, cov, momentum, com, sample_tick + 1, k, cfg, M)
    return DONE, k


@njit(cache=True)
def _pose_to(y, o, R, p):
    """y[o:o + 12] <- the pose (R, p) as layouts.POSE: [p; R column-major]."""
    for i in range(3):
        y[o + i] = p[i]
        for j in range(3):
            y[o + 3 + 3 * j + i] = R[i, j]


@njit(cache=True)
def outputs(x, ho, so, K, n, q, qdot, T, R_BE, p_BE, cfg, y, yo):
    """The estimate at the state's last tick into y, at the offsets yo of OUTPUTS (ffdrake.navigation
    .estimate_outputs with w_b = the gyro - the bias): q, qdot, X_TE, nu_e = J v, h (5), v_n = N v (v = [nu_b;
    qdot]), ready = 1, X_TB, nu_b, the last innovation and its standard deviation, sqrt(diag P_theta) and the bias.
    T = [J; H_top; N] at q, (R_BE, p_BE) the EE pose in B at q."""
    head, sl = _views(x, ho, so, K)
    tick, gy, wrench, R, bias, cov, momentum, com = sl
    s = int(head[0][0]) % K
    Rb, P, c, b, g = R[s], momentum[s], com[s], bias[s], gy[s]
    m = cfg[MASS]
    N = 6 + n
    v = np.empty(N)
    for i in range(3):
        v[3 + i] = g[i] - b[i]
    for j in range(n):
        v[6 + j] = qdot[j]
    # v_b = (R^T P - H[:3, 3:6] w_b - H[:3, 6:] qdot) / m, H = T[6:12]
    for i in range(3):
        a = Rb[0, i] * P[0] + Rb[1, i] * P[1] + Rb[2, i] * P[2]
        a -= T[6 + i, 3] * v[3] + T[6 + i, 4] * v[4] + T[6 + i, 5] * v[5]
        e = 0.0
        for j in range(n):
            e += T[6 + i, 6 + j] * qdot[j]
        v[i] = (a - e) / m
    # p_TB = c - R p_BC, p_BC = (H[1, 5], H[2, 3], H[0, 4]) / m
    pc0, pc1, pc2 = T[7, 5] / m, T[8, 3] / m, T[6, 4] / m
    p = np.empty(3)
    for i in range(3):
        p[i] = c[i] - (Rb[i, 0] * pc0 + Rb[i, 1] * pc1 + Rb[i, 2] * pc2)
    hb = np.zeros(6)
    for i in range(6):
        for j in range(N):
            hb[i] += T[6 + i, j] * v[j]
    lin = np.empty(3)
    for i in range(3):
        lin[i] = Rb[i, 0] * hb[0] + Rb[i, 1] * hb[1] + Rb[i, 2] * hb[2]
    o = yo[4]  # h = [R h_b,lin; R h_b,ang + p_TB x lin] (5)
    y[o], y[o + 1], y[o + 2] = lin[0], lin[1], lin[2]
    y[o + 3] = Rb[0, 0] * hb[3] + Rb[0, 1] * hb[4] + Rb[0, 2] * hb[5] + (p[1] * lin[2] - p[2] * lin[1])
    y[o + 4] = Rb[1, 0] * hb[3] + Rb[1, 1] * hb[4] + Rb[1, 2] * hb[5] + (p[2] * lin[0] - p[0] * lin[2])
    y[o + 5] = Rb[2, 0] * hb[3] + Rb[2, 1] * hb[4] + Rb[2, 2] * hb[5] + (p[0] * lin[1] - p[1] * lin[0])
    RE = np.empty((3, 3))
    pE = np.empty(3)
    for i in range(3):
        pE[i] = p[i] + (Rb[i, 0] * p_BE[0] + Rb[i, 1] * p_BE[1] + Rb[i, 2] * p_BE[2])
        for j in range(3):
            RE[i, j] = Rb[i, 0] * R_BE[0, j] + Rb[i, 1] * R_BE[1, j] + Rb[i, 2] * R_BE[2, j]
    _pose_to(y, yo[2], RE, pE)
    _pose_to(y, yo[7], Rb, p)
    for i in range(6):
        a = 0.0
        for j in range(N):
            a += T[i, j] * v[j]
        y[yo[3] + i] = a
        y[yo[8] + i] = v[i]
    for t in range(n - 6):  # v_n = N v (r rows)
        a = 0.0
        for j in range(N):
            a += T[12 + t, j] * v[j]
        y[yo[5] + t] = a
    for j in range(n):
        y[yo[0] + j] = q[j]
        y[yo[1] + j] = qdot[j]
    y[yo[6]] = 1.0
    for i in range(3):
        y[yo[9] + i] = head[3][i]
        y[yo[10] + i] = head[4][i]
        y[yo[11] + i] = np.sqrt(cov[s][i, i])
        y[yo[12] + i] = b[i]


@njit(cache=True)
def tick(x, at, k, u, T, R_BE, p_BE, R_WT, cfg, y):
    """The navigation's update at tick k (ffdrake.systems.navigation): from the packed input u, `advance` (the star
    sample's R_TB = R_WT^T R_WB) and `outputs` into the packed output y. `at` (tick_offsets): [K, n, the state's
    header and slot offsets, u's offsets of INPUTS, y's of OUTPUTS] (ffdrake.navigation.tick_offsets). Returns
    advance's (status, tick)."""
    K, n = at[0], at[1]
    nh, ns = len(HEADER), len(SLOTS)
    ho, so = at[2:2 + nh], at[2 + nh:2 + nh + ns]
    ui = at[2 + nh + ns:2 + nh + ns + len(INPUTS)]
    yo = at[2 + nh + ns + len(INPUTS):]
    F_b = np.zeros(6)
    if ui[6] >= 0:
        F_b[:] = u[ui[6]:ui[6] + 6]
    index = u[ui[2]]
    R_meas = np.empty((3, 3))
    o = ui[4]
    for i in range(3):
        for j in range(3):
            R_meas[i, j] = R_WT[0, i] * u[o + 3 * j] + R_WT[1, i] * u[o + 3 * j + 1] + R_WT[2, i] * u[o + 3 * j + 2]
    status, j = advance(x, ho, so, K, k, u[ui[5]:ui[5] + 3], F_b, int(index) if index >= 0 else -1,
                        int(u[ui[3]]), R_meas, cfg)
    if status != DONE:
        return status, j
    outputs(x, ho, so, K, n, u[ui[0]:ui[0] + n], u[ui[1]:ui[1] + n], T, R_BE, p_BE, cfg, y, yo)
    return DONE, k


@njit(cache=True)
def gyro_rate(x, at, bias, std, e, y):
    """y <- R_WB^T w_WB_W + bias + std e: the gyro's w_B (in B) from Drake's plant state x (its quaternion at
    x[at[0]:at[0] + 4], w_WB_W at x[at[1]:at[1] + 3]); e the noise draw (ignored at std = 0)."""
    R = np.empty((3, 3))
    rotation_from_quaternion(x[at[0]:at[0] + 4], R)
    w = at[1]
    for i in range(3):
        y[i] = (R[0, i] * x[w] + R[1, i] * x[w + 1] + R[2, i] * x[w + 2]) + bias[i]
        if std != 0.0:
            y[i] += std * e[i]


@njit(cache=True)
def attitude_sample(x, at, std, e, y):
    """y <- the star tracker's measurement as layouts.POSE: R_WB exp([std e]^) (R_WB of the quaternion at
    x[at:at + 4], e the noise draw, ignored at std = 0), a zero position."""
    R = np.empty((3, 3))
    rotation_from_quaternion(x[at:at + 4], R)
    if std != 0.0:
        w = np.empty(3)
        for i in range(3):
            w[i] = std * e[i]
        R = R @ rotation_from_rotation_vector(w)
    _pose_to(y, 0, R, np.zeros(3))


# ---------------------------------------------------------------------------------------------------------------
# Where the kernels read and write.


def input_offsets(layout: layouts.Layout) -> np.ndarray:
    """The offsets in the navigation's packed input (layouts.navigation_inputs, with or without the wrench) of
    INPUTS, in their order (-1: no wrench)."""
    frame = layout.start("star_frame")
    first = {"star_index": frame + layouts.STAR_FRAME.start("index"),
             "star_tick": frame + layouts.STAR_FRAME.start("tick"),
             "star_rotation": frame + layouts.STAR_FRAME.start("ee_pose") + layouts.POSE.start("rotation")}
    return np.array([first[name] if name in first else layout.start(name) if name in layout.names else -1
                     for name in INPUTS], dtype=np.int64)


def output_offsets(layout: layouts.Layout) -> np.ndarray:
    """The offsets in the navigation's output vector (layouts.navigation_outputs) of the fields `outputs` writes,
    in the kernels' order (OUTPUTS); read-only."""
    a = layout.starts(*OUTPUTS)
    a.flags.writeable = False
    return a
