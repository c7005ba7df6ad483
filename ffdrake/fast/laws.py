"""The estimator's base twist and the control laws as kernels: the base twist (48), the baseline (49) and the
momentum decoupling control (26), (29), (30) / (15)-(17), after the terms they need (on the named buffers `b`)."""

from __future__ import annotations

from numba import njit

from ffdrake.fast.buffers import H_, Jhat_, LU_, S_, T_N_, T_N_dot_, a2_, a_, d2_, d_, u2_, u_, y2_, y_
from ffdrake.fast.linalg import lu, lu_solve_tv, lu_solve_tv2, lu_solve_v, lu_solve_v2
from ffdrake.fast.rotations import quaternion
from ffdrake.fast.status import OK, SINGULAR_TN


@njit(cache=True, inline="always")
def base_twist(b, qdot, nu_e, nu_b):
    """(48): nu_b = J_b^{-1} (nu_e - J_m qdot) with J = rows 0:6 of b.T_N (it depends on q alone); J_b's LU factors
    stay in b.A6, b.piv_6 (controllers.base_twist). False if J_b is singular."""
    T_N, A6, piv_6 = b.square[T_N_], b.A6, b.piv_6
    TN = T_N
    n = qdot.shape[0]
    for i in range(6):
        s = nu_e[i]
        for j in range(n):
            s -= TN[i, 6 + j] * qdot[j]
        nu_b[i] = s
        for j in range(6):
            A6[i, j] = TN[i, j]
    if not lu(A6, piv_6):
        return False
    lu_solve_v(A6, piv_6, nu_b)
    return True


@njit(cache=True)
def fbar(R_TE, p_TE, nu_e, K, D, out, y):
    """f_bar_e = -J_x~nu^T K x~ - D nu_e of (17)/(30a), x~ = [p_TE; 2 eps] (controllers._fbar_e); y: 12 scratch."""
    eta, e0, e1, e2 = quaternion(R_TE)
    for i in range(3):
        y[i] = p_TE[i]
    y[3], y[4], y[5] = 2.0 * e0, 2.0 * e1, 2.0 * e2  # x~
    for i in range(6):
        s = 0.0
        for j in range(6):
            s += K[i, j] * y[j]
        y[6 + i] = s
    for i in range(6):
        y[i] = y[6 + i]  # y = K x~
    for i in range(3):
        out[i] = -(R_TE[0, i] * y[0] + R_TE[1, i] * y[1] + R_TE[2, i] * y[2])
    # (eta I + [eps]^)^T y = eta y - eps x y
    out[3] = -(eta * y[3] - (e1 * y[5] - e2 * y[4]))
    out[4] = -(eta * y[4] - (e2 * y[3] - e0 * y[5]))
    out[5] = -(eta * y[5] - (e0 * y[4] - e1 * y[3]))
    for i in range(6):
        s = 0.0
        for j in range(6):
            s += D[i, j] * nu_e[j]
        out[i] -= s


@njit(cache=True)
def pd_law(b, R_TE, p_TE, nu_e, K, D, tau):
    """The baseline (49): tau = Jhat_m^T f_bar_e, with Jhat_m in b.Jhat."""
    u, f12, Jhat = b.vectors[u_], b.f12, b.joint_blocks[Jhat_]
    fb = u
    fbar(R_TE, p_TE, nu_e, K, D, fb, f12)
    Jh = Jhat
    for j in range(tau.shape[0]):
        s = 0.0
        for i in range(6):
            s += Jh[i, j] * fb[i]
        tau[j] = s


@njit(cache=True)
def cn_times(b, u, y):
    """y <- C_N u = T_N^{-T} (S a - H T_N^{-1} T_N_dot a) with a = T_N^{-1} u (T_N's factors in b.LU, b.piv_N);
    b.a, b.d scratch."""
    LU, piv_N, T_N_dot, H, S = b.square[LU_], b.piv_N, b.square[T_N_dot_], b.square[H_], b.square[S_]
    a, d = b.vectors[a_], b.vectors[d_]
    LU, piv, TNd, H, S, a, d = LU, piv_N, T_N_dot, H, S, a, d
    N = H.shape[0]
    for i in range(N):
        a[i] = u[i]
    lu_solve_v(LU, piv, a)
    for i in range(N):
        s = 0.0
        for j in range(N):
            s += TNd[i, j] * a[j]
        d[i] = s
    lu_solve_v(LU, piv, d)  # d = -(d/dt T_N^{-1}) u
    for i in range(N):
        s = 0.0
        for j in range(N):
            s += S[i, j] * a[j] - H[i, j] * d[j]
        y[i] = s
    lu_solve_tv(LU, piv, y)


@njit(cache=True)
def cn_times2(b, u, u2, y, y2):
    """y <- C_N u and y2 <- C_N u2, each as cn_times (the same operations in the same order: the same results), in
    one pass over T_N's factors, T_N_dot, H and S; b.a, b.d, b.a2, b.d2 scratch."""
    LU, piv, TNd, H, S = b.square[LU_], b.piv_N, b.square[T_N_dot_], b.square[H_], b.square[S_]
    a, d, a2, d2 = b.vectors[a_], b.vectors[d_], b.vectors[a2_], b.vectors[d2_]
    N = H.shape[0]
    for i in range(N):
        a[i] = u[i]
        a2[i] = u2[i]
    lu_solve_v2(LU, piv, a, a2)
    for i in range(N):
        s = 0.0
        s2 = 0.0
        for j in range(N):
            s += TNd[i, j] * a[j]
            s2 += TNd[i, j] * a2[j]
        d[i] = s
        d2[i] = s2
    lu_solve_v2(LU, piv, d, d2)
    for i in range(N):
        s = 0.0
        s2 = 0.0
        for j in range(N):
            s += S[i, j] * a[j] - H[i, j] * d[j]
            s2 += S[i, j] * a2[j] - H[i, j] * d2[j]
        y[i] = s
        y2[i] = s2
    lu_solve_tv2(LU, piv, y, y2)


@njit(cache=True, inline="always")
def decoupling_law(b, R_TE, p_TE, nu_e, h, v_n, K, D, D_n, tau, f_e, f_n):
    """(26), (29), (30) (r > 0) or (15)-(17) (r = 0) after the state terms (entry.evaluate); SINGULAR_TN if T_N
    is singular."""
    T_N, LU, piv_N, u, y, f12 = b.square[T_N_], b.square[LU_], b.piv_N, b.vectors[u_], b.vectors[y_], b.f12
    u2, y2 = b.vectors[u2_], b.vectors[y2_]
    Jhat = b.joint_blocks[Jhat_]
    TN, LU = T_N, LU
    N = TN.shape[0]
    n = N - 6
    r = N - 12
    for i in range(N):
        for j in range(N):
            LU[i, j] = TN[i, j]
    if not lu(LU, piv_N):
        return SINGULAR_TN
    fbar(R_TE, p_TE, nu_e, K, D, f_e, f12)
    # f_e = C_eh h + C_en v_n + f_bar: rows e of C_N [0; h; v_n]; f_n = C_ne nu_e + C_nh h - D_n v_n: rows n of
    # C_N [nu_e; h; 0] (r > 0; both products in one pass)
    for i in range(6):
        u[i] = 0.0
        u[6 + i] = h[i]
        u2[i] = nu_e[i]
        u2[6 + i] = h[i]
    for t in range(r):
        u[12 + t] = v_n[t]
        u2[12 + t] = 0.0
    if r > 0:
        cn_times2(b, u, u2, y, y2)
    else:
        cn_times(b, u, y)
    for i in range(6):
        f_e[i] += y[i]
    Jh = Jhat
    for j in range(n):
        s = 0.0
        for i in range(6):
            s += Jh[i, j] * f_e[i]
        tau[j] = s
    if r > 0:
        for t in range(r):
            s = y2[12 + t]
            for l in range(r):
                s -= D_n[t, l] * v_n[l]
            f_n[t] = s
        # tau += Nhat^T f_n, Nhat = N's joint block (27)
        for j in range(n):
            s = 0.0
            for t in range(r):
                s += TN[12 + t, 6 + j] * f_n[t]
            tau[j] += s
    return OK
