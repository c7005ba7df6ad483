"""Compiled cores of the joined system's systems (numba): the wrist-sensor joint hold (J3), the rigid joined momentum
(J2) and CoM, the thrust compensation, the base wrench of the navigation, the thrusters' wrench about To and the
joined momentum estimate's update, each in one call on preallocated buffers, with the formulas of their numpy
references (named in each docstring), which they agree with to rounding (tests/test_detumble.py,
tests/test_capture.py, tests/test_thrusters.py).

Conventions: the paper's (ffdrake.detumble): v = [nu_b; qdot] with the base body twist nu_b = [v_b; w_b] in B;
wrenches [force; torque] and momenta [linear; angular], F_b about Bo in B, F_E about Eo in E, h about To in T; pose
ports as layouts.POSE ([p; R column-major]). Matrices are row-major flat arrays where packed (`body_parameters`).

`evaluate` runs the model's kernels for the systems on the servicer's model, by `mode` (one compilation of them for
all), as fast.entry does: all in the base frame B (the base at the identity; H, S and J do not depend on the base
pose, which only the MOMENTUM's move of h_b and p_TC to T reads), the poses at q (kinematics.positions_at: shared
with the other kernels on the buffers), the columns of v (kinematics.joint_columns), J (ee_jacobian), H from the
subtrees' sums (terms.composites, mass_and_coriolis) and, for HOLD, S (formed, then S v):

    mode          q, qdot, pose, twist        w1        w2                  w3      prm                   y
    HOLD          q, qdot, -, nu_b            F_b       F_E                 q_hold  [k_p, k_d, tau_max]   [tau; sat]
    MOMENTUM      q, qdot, X_TB, nu_b         X_EG0     memo (48)           -       body_parameters       [h_J; p_TC]
    COMPENSATION  q                           F_b       -                   -       -                     tau_c (n)

(-, the unused: not read, empty arrays will do). Returns a status of ffdrake.fast.status: OK, or SINGULAR_HB when
H_b is singular (HOLD), SINGULAR_G, SINGULAR_TS or SINGULAR_TN for the null space and T_N (COMPENSATION).
`base_wrench` (the EE pose alone), `wrench_in_target`, `estimate_before` and `estimate_after` are entries of their
own, with few arguments (numba's dispatch costs ~0.1-0.2 us per argument).
The MOMENTUM memo holds the last grasp X_EG0 and its payload inertia M_P (detumble.payload_inertia): M_P is
recomputed only when the grasp input differs from it (NaN at first), a pure function of the grasp kept once.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ffdrake.fast.buffers import H_, LU_, M3a_, R_E_, S_, T_N_, a_, d_, model_views, p_E_, u_, v_, work_views
from ffdrake.fast.kinematics import ee_jacobian, joint_columns, positions_at, velocities
from ffdrake.fast.memo import forget
from ffdrake.fast.linalg import lu, lu_solve_v
from ffdrake.fast.rotations import rotation_from_quaternion
from ffdrake.fast.status import OK, SINGULAR_HB, SINGULAR_TN
from ffdrake.fast.terms import composites, mass_and_coriolis, nullspace

MODE_HOLD, MODE_MOMENTUM, MODE_COMPENSATION = range(3)
MEMO_SIZE = 12 + 36  # the grasp (layouts.POSE) and M_P (6 x 6, row-major)
# body_parameters: mass, R_BG (9), p_BG (3), com_B (3), I_B (9); offsets
B_MASS, B_R_BG, B_P_BG, B_COM, B_I = 0, 1, 10, 13, 16
BODY_SIZE = 25
SCRATCH = 30  # the scratch buffer of estimate_before and estimate_after


def body_parameters(mass: float, R_BG: np.ndarray, p_BG: np.ndarray, com_B: np.ndarray,
                    I_B: np.ndarray) -> np.ndarray:
    """The target's constants packed for the kernels (target.TargetBody's: mass [kg], the grasp frame G in its body
    frame B, the CoM in B [m], the inertia about the CoM in B [kg m^2]), rotations and inertia row-major."""
    return np.concatenate([[float(mass)], np.asarray(R_BG, float).ravel(), np.asarray(p_BG, float),
                           np.asarray(com_B, float), np.asarray(I_B, float).ravel()])


def new_memo() -> np.ndarray:
    """An empty MOMENTUM memo (NaN: no grasp seen yet)."""
    return np.full(MEMO_SIZE, np.nan)


@njit(cache=True, inline="always")
def _pose_R(pose, i, j):
    """R[i, j] of a layouts.POSE vector ([p; R column-major])."""
    return pose[3 + 3 * j + i]


@njit(cache=True)
def payload_inertia(body, grasp, M):
    """M (6 x 6) = detumble.payload_inertia(body, R_EG, p_EG) for the grasp X_EG0 = `grasp` (a POSE vector):
    [[m I, -m [c]^], [m [c]^, R_EP I_B R_EP^T - m [c]^ [c]^]], R_EP = R_EG R_BG^T, c = p_EP + R_EP com_B."""
    m = body[B_MASS]
    R = np.empty((3, 3))  # R_EP
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += _pose_R(grasp, i, k) * body[B_R_BG + 3 * j + k]  # R_EG[i, k] R_BG[j, k]
            R[i, j] = s
    c = np.empty(3)
    for i in range(3):
        s = grasp[i]
        for k in range(3):
            s += R[i, k] * (body[B_COM + k] - body[B_P_BG + k])
        c[i] = s
    C = np.zeros((3, 3))
    C[0, 1], C[0, 2], C[1, 0], C[1, 2], C[2, 0], C[2, 1] = -c[2], c[1], c[2], -c[0], -c[1], c[0]
    RI = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += R[i, k] * body[B_I + 3 * k + j]
            RI[i, j] = s
    for i in range(3):
        for j in range(3):
            Ic, CC = 0.0, 0.0
            for k in range(3):
                Ic += RI[i, k] * R[j, k]
                CC += C[i, k] * C[k, j]
            M[i, j] = m if i == j else 0.0
            M[i, 3 + j] = -m * C[i, j]
            M[3 + i, j] = m * C[i, j]
            M[3 + i, 3 + j] = Ic - m * CC


@njit(cache=True)
def _coriolis_times_v(b, out):
    """out = S v (S of mass_and_coriolis, dynamics.coriolis_matrix; v = b.v)."""
    S, v = b.square[S_], b.vectors[v_]
    for i in range(out.shape[0]):
        s = 0.0
        for j in range(out.shape[0]):
            s += S[i, j] * v[j]
        out[i] = s


@njit(cache=True)
def _hold(b, n, q, qdot, F_b, F_E, q_hold, prm, y):
    """detumble.joint_hold_torque(H, wrist_bias(S, v, J, F_E), F_b, q, qdot, q_hold, gains, tau_max) from b's H,
    J (T_N's rows 0:6) and S v (`_coriolis_times_v`): y = [tau clipped; saturated]."""
    H, J = b.square[H_], b.square[T_N_]
    N = 6 + n
    c, qdd, rhs = b.vectors[u_], b.vectors[a_], b.vectors[d_]
    _coriolis_times_v(b, c)
    for i in range(N):  # c = S v - J^T F_E
        s = c[i]
        for k in range(6):
            s -= J[k, i] * F_E[k]
        c[i] = s
    k_p, k_d = prm[0], prm[1]
    for j in range(n):
        qdd[j] = -k_p * (q[j] - q_hold[j]) - k_d * qdot[j]
    A = b.A6
    for i in range(6):
        s = F_b[i] - c[i]
        for j in range(n):
            s -= H[i, 6 + j] * qdd[j]
        rhs[i] = s
        for j in range(6):
            A[i, j] = H[i, j]
    if not lu(A, b.piv_6):
        return SINGULAR_HB
    lu_solve_v(A, b.piv_6, rhs[0:6])
    saturated = 0.0
    for i in range(n):
        s = c[6 + i]
        for j in range(6):
            s += H[6 + i, j] * rhs[j]
        for j in range(n):
            s += H[6 + i, 6 + j] * qdd[j]
        t_max = prm[2 + i]
        clipped = min(max(s, -t_max), t_max)
        if clipped != s:
            saturated = 1.0
        y[i] = clipped
    y[n] = saturated
    return OK


@njit(cache=True, inline="always")
def _joined_inertia(H, J, MJ, i, j):
    """(H_top[:, :6] + J_b^T M_P J_b)[i, j], with MJ = M_P J_b."""
    s = H[i, j]
    for k in range(6):
        s += J[k, i] * MJ[k, j]
    return s


@njit(cache=True)
def _momentum(b, n, pose, M_P, y):
    """y = [detumble.joined_momentum(R_TB, p_TB, H_top, J, v, M_P); detumble.joined_com(R_TB, p_TB, H_top, J, M_P)]
    from b's H (rows 0:6), J and v: h_b = H_top v + J_b^T M_P J v moved to To (G(X_TB)), and p_TC from the joined
    inertia H_top[:, :6] + J_b^T M_P J_b."""
    H, J, v = b.square[H_], b.square[T_N_], b.vectors[v_]
    N = 6 + n
    nu, pl, hb, R, MJ = b.vectors[u_], b.vectors[a_], b.vectors[d_], b.rotations[M3a_], b.A6
    for i in range(6):
        s = 0.0
        for j in range(N):
            s += J[i, j] * v[j]
        nu[i] = s
    for i in range(6):  # M_P nu_e
        s = 0.0
        for j in range(6):
            s += M_P[i, j] * nu[j]
        pl[i] = s
    for i in range(6):
        s = 0.0
        for j in range(N):
            s += H[i, j] * v[j]
        for k in range(6):
            s += J[k, i] * pl[k]
        hb[i] = s
    for i in range(3):
        for j in range(3):
            R[i, j] = _pose_R(pose, i, j)
    _to_target(R, pose[0:3], hb, y[0:6])
    for i in range(6):  # M_P J_b
        for j in range(6):
            s = 0.0
            for k in range(6):
                s += M_P[i, k] * J[k, j]
            MJ[i, j] = s
    m = -_joined_inertia(H, J, MJ, 0, 0)  # M[:3, 3:] = -m [p_BC]^
    c0 = _joined_inertia(H, J, MJ, 2, 4) / m
    c1 = _joined_inertia(H, J, MJ, 0, 5) / m
    c2 = _joined_inertia(H, J, MJ, 1, 3) / m
    for i in range(3):
        y[6 + i] = pose[i] + (R[i, 0] * c0 + R[i, 1] * c1 + R[i, 2] * c2)


@njit(cache=True, inline="always")
def _to_target(R, p, F, out):
    """out = G(X_TB) F = [R f; p x (R f) + R t] (momentum_management.wrench_to_target, dynamics.
    adjoint_inverse_transpose)."""
    f0 = R[0, 0] * F[0] + R[0, 1] * F[1] + R[0, 2] * F[2]
    f1 = R[1, 0] * F[0] + R[1, 1] * F[1] + R[1, 2] * F[2]
    f2 = R[2, 0] * F[0] + R[2, 1] * F[1] + R[2, 2] * F[2]
    t0 = R[0, 0] * F[3] + R[0, 1] * F[4] + R[0, 2] * F[5]
    t1 = R[1, 0] * F[3] + R[1, 1] * F[4] + R[1, 2] * F[5]
    t2 = R[2, 0] * F[3] + R[2, 1] * F[4] + R[2, 2] * F[5]
    out[0], out[1], out[2] = f0, f1, f2
    out[3] = (p[1] * f2 - p[2] * f1) + t0
    out[4] = (p[2] * f0 - p[0] * f2) + t1
    out[5] = (p[0] * f1 - p[1] * f0) + t2


@njit(cache=True)
def _compensation(m, b, n, F_b, yes, no, y):
    """y = Gamma(q) F_b = (H T_N^-1)[6:, 6:12] F_b (controllers.thrust_compensation_matrix) as H[6:] delta with
    T_N delta = [0; F_b; 0], T_N = [J; L; N] at the identity base pose, where L = H_top (G = I in (5)); from b's H and
    J; N (23) from [J; H_top] (fast.nullspace, as FastModel.joint_terms)."""
    H, TN, LU, d = b.square[H_], b.square[T_N_], b.square[LU_], b.vectors[d_]
    N = 6 + n
    for i in range(6):
        for j in range(N):
            TN[6 + i, j] = H[i, j]
    if N > 12:
        st = nullspace(m, b, no, yes)  # with dynamics.evaluate's check of cond_2(T_s)
        if st != OK:
            return st
    for i in range(N):
        d[i] = 0.0
        for j in range(N):
            LU[i, j] = TN[i, j]
    if not lu(LU, b.piv_N):
        return SINGULAR_TN
    for i in range(6):
        d[6 + i] = F_b[i]
    lu_solve_v(LU, b.piv_N, d)
    for i in range(n):
        s = 0.0
        for j in range(N):
            s += H[6 + i, j] * d[j]
        y[i] = s
    return OK


@njit(cache=True)
def evaluate(mode, mi, mf, wf, wi, q, qdot, pose, twist, w1, w2, w3, prm, y):
    """The joined systems' evaluations by `mode` (see the module docstring). mi, mf, wf, wi: FastModel.kernel_args.
    The kernels' flags are runtime values (ffdrake.fast.entry: a constant would be typed as a literal and compile
    them once more)."""
    m = model_views(mi, mf)
    b, _ = work_views(wf, wi, m.nb, m.n)
    forget(b)  # these kernels write the buffers (fast.memo)
    n = m.n
    yes = mode >= 0
    no = mode < 0
    hold = mode == MODE_HOLD
    compensation = mode == MODE_COMPENSATION
    vb = b.vectors[v_]
    if not compensation:
        for i in range(6):
            vb[i] = twist[i]
        for j in range(n):
            vb[6 + j] = qdot[j]
    positions_at(m, b, q)  # in B: H, S, J do not depend on the base pose
    if hold:
        velocities(m, b, vb)
    joint_columns(m, b, hold)
    ee_jacobian(m, b, yes, no)
    composites(m, b, hold)
    mass_and_coriolis(m, b, hold)
    if hold:
        return _hold(b, n, q, qdot, w1, w2, w3, prm, y)
    if compensation:
        return _compensation(m, b, n, w1, yes, no, y)
    M_P = w2[12:48].reshape((6, 6))
    same = True
    for i in range(12):
        if not w1[i] == w2[i]:
            same = False
    if not same:
        payload_inertia(prm, w1, M_P)
        for i in range(12):
            w2[i] = w1[i]
    _momentum(b, n, pose, M_P, y)
    return OK


@njit(cache=True)
def base_wrench(mi, mf, wf, wi, q, thrust, F_E, y):
    """y = thrust + [R_BE f; R_BE t + p_BE x R_BE f] for F_E = [f; t] (systems.capture.BaseWrench): the wrench on E
    moved from Eo in E to Bo in B at X_BE(q) (the kernels' EE pose with the base at the identity, as
    FastModel.ee_pose_in_base); y = thrust when F_E is zero. mi, mf, wf, wi: FastModel.kernel_args."""
    m = model_views(mi, mf)
    b, _ = work_views(wf, wi, m.nb, m.n)
    forget(b)  # these kernels write the buffers (fast.memo)
    for i in range(6):
        y[i] = thrust[i]
    if F_E[0] == 0.0 and F_E[1] == 0.0 and F_E[2] == 0.0 and F_E[3] == 0.0 and F_E[4] == 0.0 and F_E[5] == 0.0:
        return
    positions_at(m, b, q)
    R, p = b.rotations[R_E_], b.points[p_E_]
    f0 = R[0, 0] * F_E[0] + R[0, 1] * F_E[1] + R[0, 2] * F_E[2]
    f1 = R[1, 0] * F_E[0] + R[1, 1] * F_E[1] + R[1, 2] * F_E[2]
    f2 = R[2, 0] * F_E[0] + R[2, 1] * F_E[1] + R[2, 2] * F_E[2]
    y[0] += f0
    y[1] += f1
    y[2] += f2
    y[3] += (R[0, 0] * F_E[3] + R[0, 1] * F_E[4] + R[0, 2] * F_E[5]) + (p[1] * f2 - p[2] * f1)
    y[4] += (R[1, 0] * F_E[3] + R[1, 1] * F_E[4] + R[1, 2] * F_E[5]) + (p[2] * f0 - p[0] * f2)
    y[5] += (R[2, 0] * F_E[3] + R[2, 1] * F_E[4] + R[2, 2] * F_E[5]) + (p[0] * f1 - p[1] * f0)


def wrench_parameters(R_WT: np.ndarray, p_WT: np.ndarray, quaternion_at: int, position_at: int) -> np.ndarray:
    """wrench_in_target's prm: [R_WT (row-major); p_WT; where the base quaternion and position are in x; scratch]."""
    return np.concatenate([np.asarray(R_WT, float).ravel(), np.asarray(p_WT, float), [quaternion_at, position_at],
                           np.zeros(18)])


@njit(cache=True)
def wrench_in_target(x, F, prm, out):
    """out = G(X_TB) F_b (systems.thrusters.wrench_in_target) at Drake's plant state x (the base quaternion [w, x,
    y, z], normalised as fast.rotations.rotation_from_quaternion, and p_WB where prm says, `wrench_parameters`):
    R_TB = R_WT^T R_WB, p_TB = R_WT^T (p_WB - p_WT)."""
    R_WT, p_WT = prm[0:9].reshape((3, 3)), prm[9:12]
    s, k = int(prm[12]), int(prm[13])
    R_WB, R_TB = prm[14:23].reshape((3, 3)), prm[23:32].reshape((3, 3))
    rotation_from_quaternion(x[s:s + 4], R_WB)
    d0, d1, d2 = x[k] - p_WT[0], x[k + 1] - p_WT[1], x[k + 2] - p_WT[2]
    p = R_WB[0]  # R_WB's first row is free once R_TB is formed: p_TB after it
    for i in range(3):
        for j in range(3):
            R_TB[i, j] = R_WT[0, i] * R_WB[0, j] + R_WT[1, i] * R_WB[1, j] + R_WT[2, i] * R_WB[2, j]
    for i in range(3):
        p[i] = R_WT[0, i] * d0 + R_WT[1, i] * d1 + R_WT[2, i] * d2
    _to_target(R_TB, p, F, out)


@njit(cache=True)
def estimate_before(x, h, grasp_pose, grasp_twist, prm, w):
    """x[1:] = h + to_T target.grasp_momentum_W(body, R_WG, p_WG, V_G) (JoinedMomentumEstimate before the grasp):
    the target's momentum from G's pose in W and body twist V_G = [v_G; w_G] in G, moved to To in T.
    prm = [body_parameters; to_T (6 x 6 row-major, dynamics.world_to_frame)]; w: a scratch buffer (SCRATCH)."""
    m = prm[B_MASS]
    RWB = w[0:9].reshape((3, 3))  # R_WG R_BG^T
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += _pose_R(grasp_pose, i, k) * prm[B_R_BG + 3 * j + k]
            RWB[i, j] = s
    c, wW, wB, v, t, Iw = w[9:12], w[12:15], w[15:18], w[18:21], w[21:27], w[27:30]
    for i in range(3):
        s = grasp_pose[i]
        for k in range(3):
            s += RWB[i, k] * (prm[B_COM + k] - prm[B_P_BG + k])
        c[i] = s
        wW[i] = (_pose_R(grasp_pose, i, 0) * grasp_twist[3] + _pose_R(grasp_pose, i, 1) * grasp_twist[4]
                + _pose_R(grasp_pose, i, 2) * grasp_twist[5])
        wB[i] = (prm[B_R_BG + 3 * i] * grasp_twist[3] + prm[B_R_BG + 3 * i + 1] * grasp_twist[4]
                 + prm[B_R_BG + 3 * i + 2] * grasp_twist[5])
    r0, r1, r2 = c[0] - grasp_pose[0], c[1] - grasp_pose[1], c[2] - grasp_pose[2]
    cw = (wW[1] * r2 - wW[2] * r1, wW[2] * r0 - wW[0] * r2, wW[0] * r1 - wW[1] * r0)
    for i in range(3):  # v_cm = R_WG v_G + w x (c - p_WG)
        v[i] = (_pose_R(grasp_pose, i, 0) * grasp_twist[0] + _pose_R(grasp_pose, i, 1) * grasp_twist[1]
                + _pose_R(grasp_pose, i, 2) * grasp_twist[2]) + cw[i]
    for i in range(3):  # momentum_W: t = [m v_cm; R_WB I_B w_B + c x m v_cm]
        t[i] = m * v[i]
        Iw[i] = prm[B_I + 3 * i] * wB[0] + prm[B_I + 3 * i + 1] * wB[1] + prm[B_I + 3 * i + 2] * wB[2]
    for i in range(3):
        t[3 + i] = RWB[i, 0] * Iw[0] + RWB[i, 1] * Iw[1] + RWB[i, 2] * Iw[2]
    t[3] += c[1] * t[2] - c[2] * t[1]
    t[4] += c[2] * t[0] - c[0] * t[2]
    t[5] += c[0] * t[1] - c[1] * t[0]
    for i in range(6):
        s = h[i]
        for j in range(6):
            s += prm[BODY_SIZE + 6 * i + j] * t[j]
        x[1 + i] = s


@njit(cache=True)
def estimate_after(x, base_pose, F_b, h_rigid, com, gain, dt, w):
    """JoinedMomentumEstimate after the grasp, on h_J = x[1:7]: L_J += gain ((L_J2 - L_J) - p_TC x (P_J2 - P_J))
    (with gain != 0), then h_J += dt G(X_TB) F_b. w: a scratch buffer (SCRATCH)."""
    h = x[1:7]
    e, d, R = w[0:6], w[6:12], w[12:21].reshape((3, 3))
    if gain != 0.0:
        for i in range(6):
            e[i] = h_rigid[i] - h[i]
        h[3] += gain * (e[3] - (com[1] * e[2] - com[2] * e[1]))
        h[4] += gain * (e[4] - (com[2] * e[0] - com[0] * e[2]))
        h[5] += gain * (e[5] - (com[0] * e[1] - com[1] * e[0]))
    for i in range(3):
        for j in range(3):
            R[i, j] = _pose_R(base_pose, i, j)
    _to_target(R, base_pose[0:3], F_b, d)
    for i in range(6):
        h[i] += dt * d[i]
