"""Dynamics-term kernels: H and S of (1) by the subtrees' spatial inertias (O(N^2)), L and L_dot of (7) from H's
first six rows, the null space of footnote 3 with N of (23) and their rates, and T_N^{-1}, M_N, C_N of (24); on the
named buffers `b` of the model `m`."""

from __future__ import annotations

from numba import njit

from ffdrake.dynamics import COND_LIMIT
from ffdrake.fast.buffers import (B_c_, C_N_, G_, G_dot_, G_lu_, H_, H_dot_, Hb_inv_Hbm_, I_, I_c_, Jhat_, LU_,
                                  M3a_, M_N_, N_rhs_, N_rows_, R0_, S_, T_N_, T_N_dot_, T_N_inv_, T_N_inv_dot_, T_s_,
                                  T_s_copy_, W_, W_dot_, X_, Y_, ZH_, ZH_dot_, Z_, Z_dot_, c_, c_dot_, mc_, mc_dot_,
                                  p0_, s_, s_dot_, w_)
from ffdrake.fast.linalg import lu, lu_solve, matmul, sv_extremes
from ffdrake.fast.status import OK, SINGULAR_G, SINGULAR_TN, SINGULAR_TS


@njit(cache=True)
def subtree_inertias(m, b):
    """Per body, the sums over its subtree (bodies parents first, so children are summed into parents backwards):
    the mass m_c, the first moment mc = sum m c and the inertia about Bo I_c = sum I + m (|c|^2 1 - c c^T); with
    the body's spatial inertia about Bo [[I_c, [mc]^], [[mc]^T, m_c]] on [w; v_Bo] (after the poses)."""
    nb, parent, mass, Is, cs = m.nb, m.parent, m.mass, b.frames[I_], b.body_vectors[c_]
    Ic, mc, mcs = b.frames[I_c_], b.body_vectors[mc_], b.body_masses
    for k in range(nb):
        I, c, mk = Is[k], cs[k], mass[k]
        mcs[k] = mk
        c2 = c[0] * c[0] + c[1] * c[1] + c[2] * c[2]
        for i in range(3):
            mc[k, i] = mk * c[i]
            for j in range(3):
                Ic[k, i, j] = I[i, j] + mk * ((c2 if i == j else 0.0) - c[i] * c[j])
    for k in range(nb - 1, 0, -1):
        P = parent[k]
        mcs[P] += mcs[k]
        for i in range(3):
            mc[P, i] += mc[k, i]
            for j in range(3):
                Ic[P, i, j] += Ic[k, i, j]


@njit(cache=True)
def subtree_rates(m, b):
    """Per body, the sums over its subtree (as subtree_inertias; after `velocities`) of mc_dot = sum m c_dot and of
    the angular block of the Coriolis term B_c = sum B + m ((c . c_dot) 1 - c_dot c^T),
    B = ([w]^ I - I [w]^ - [I w]^) / 2 (dynamics.coriolis_matrix): the subtree's Coriolis term is
    [[B_c, 0], [-[mc_dot]^, 0]] (the sum over bodies of Jw^T (I Jw_dot + B Jw) + m Jv^T Jv_dot on the columns)."""
    nb, parent, mass, Is, cs, ws, cds = m.nb, m.parent, m.mass, b.frames[I_], b.body_vectors[c_], b.body_vectors[w_], \
        b.body_vectors[c_dot_]
    Bc, mcd, B = b.frames[B_c_], b.body_vectors[mc_dot_], b.rotations[M3a_]
    for k in range(nb):
        I, c, mk = Is[k], cs[k], mass[k]
        w, cd = ws[k], cds[k]
        for j in range(3):  # B = [w]^ I, then (B + B^T) / 2 - [I w]^ / 2 = ([w]^ I - I [w]^ - [I w]^) / 2
            a0, a1, a2 = I[0, j], I[1, j], I[2, j]
            B[0, j] = w[1] * a2 - w[2] * a1
            B[1, j] = w[2] * a0 - w[0] * a2
            B[2, j] = w[0] * a1 - w[1] * a0
        Iw0 = I[0, 0] * w[0] + I[0, 1] * w[1] + I[0, 2] * w[2]
        Iw1 = I[1, 0] * w[0] + I[1, 1] * w[1] + I[1, 2] * w[2]
        Iw2 = I[2, 0] * w[0] + I[2, 1] * w[1] + I[2, 2] * w[2]
        ccd = c[0] * cd[0] + c[1] * cd[1] + c[2] * cd[2]
        for i in range(3):
            mcd[k, i] = mk * cd[i]
            for j in range(3):
                Bc[k, i, j] = 0.5 * (B[i, j] + B[j, i]) + mk * ((ccd if i == j else 0.0) - cd[i] * c[j])
        Bc[k, 0, 1] += 0.5 * Iw2
        Bc[k, 0, 2] -= 0.5 * Iw1
        Bc[k, 1, 0] -= 0.5 * Iw2
        Bc[k, 1, 2] += 0.5 * Iw0
        Bc[k, 2, 0] += 0.5 * Iw1
        Bc[k, 2, 1] -= 0.5 * Iw0
    for k in range(nb - 1, 0, -1):
        P = parent[k]
        for i in range(3):
            mcd[P, i] += mcd[k, i]
            for j in range(3):
                Bc[P, i, j] += Bc[k, i, j]


@njit(cache=True, inline="always")
def composites(m, b, with_dot):
    """`subtree_inertias`, and `subtree_rates` with with_dot."""
    subtree_inertias(m, b)
    if with_dot:
        subtree_rates(m, b)


@njit(cache=True, inline="always")
def _inertia_times_column(I, h, M, s, c):
    """F = M_k s_c = [I w + mc x v; m v - mc x w] for the subtree's spatial inertia (I, mc = h, m = M) and column c
    of s = [w; v]: the product `mass_matrix` and `coriolis_matrix` project."""
    w0, w1, w2, v0, v1, v2 = s[0, c], s[1, c], s[2, c], s[3, c], s[4, c], s[5, c]
    return (I[0, 0] * w0 + I[0, 1] * w1 + I[0, 2] * w2 + (h[1] * v2 - h[2] * v1),
            I[1, 0] * w0 + I[1, 1] * w1 + I[1, 2] * w2 + (h[2] * v0 - h[0] * v2),
            I[2, 0] * w0 + I[2, 1] * w1 + I[2, 2] * w2 + (h[0] * v1 - h[1] * v0),
            M * v0 - (h[1] * w2 - h[2] * w1),
            M * v1 - (h[2] * w0 - h[0] * w2),
            M * v2 - (h[0] * w1 - h[1] * w0))


@njit(cache=True)
def mass_matrix(m, b):
    """H of (1) (dynamics.mass_matrix) into b.H from the columns (kinematics.columns) and the subtrees' inertias
    (`subtree_inertias`): for column c of body k = body_of[c] and each column a that moves k's parent chain (k's
    own columns, cols[k]; a <= c among the base's), H[a, c] = H[c, a] = s_a . M_k s_c (M_k: the subtree's spatial
    inertia); pairs of columns on separate branches are zero. O(N^2)."""
    N, body_of, cols, ncol = m.N, m.body_of, m.cols, m.ncol
    H, s = b.square[H_], b.columns[s_]
    Ic, mc, mcs = b.frames[I_c_], b.body_vectors[mc_], b.body_masses
    for a in range(N):
        for c in range(N):
            H[a, c] = 0.0
    for c in range(N):
        k = body_of[c]
        I, h, M = Ic[k], mc[k], mcs[k]
        F0, F1, F2, F3, F4, F5 = _inertia_times_column(I, h, M, s, c)
        na = c + 1 if c < 6 else ncol[k]
        for ia in range(na):
            a = ia if c < 6 else cols[k, ia]
            Hac = (s[0, a] * F0 + s[1, a] * F1 + s[2, a] * F2) + (s[3, a] * F3 + s[4, a] * F4 + s[5, a] * F5)
            H[a, c] = Hac
            H[c, a] = Hac


@njit(cache=True)
def coriolis_matrix(m, b):
    """S (dynamics.coriolis_matrix) into b.S from the columns and their rates (kinematics.columns, column_rates)
    and the subtrees' sums (`subtree_inertias`, `subtree_rates`): for the pairs of columns of `mass_matrix`,
    S[a, c] = s_a . (M_k s_c_dot + C_k s_c), S[c, a] = s_a_dot . M_k s_c + s_a . C_k^T s_c (C_k: the subtree's
    Coriolis term); zero on separate branches. O(N^2)."""
    N, body_of, cols, ncol = m.N, m.body_of, m.cols, m.ncol
    S, s, sd = b.square[S_], b.columns[s_], b.columns[s_dot_]
    Ic, Bc, mc, mcd, mcs = b.frames[I_c_], b.frames[B_c_], b.body_vectors[mc_], b.body_vectors[mc_dot_], b.body_masses
    for a in range(N):
        for c in range(N):
            S[a, c] = 0.0
    for c in range(N):
        k = body_of[c]
        I, h, M = Ic[k], mc[k], mcs[k]
        w0, w1, w2, v0, v1, v2 = s[0, c], s[1, c], s[2, c], s[3, c], s[4, c], s[5, c]
        F0, F1, F2, F3, F4, F5 = _inertia_times_column(I, h, M, s, c)
        B, g = Bc[k], mcd[k]
        x0, x1, x2, y0, y1, y2 = sd[0, c], sd[1, c], sd[2, c], sd[3, c], sd[4, c], sd[5, c]
        # G = M_k s_c_dot + C_k s_c = [I x + mc x y + B w; m y - mc x x - mc_dot x w]
        G0 = I[0, 0] * x0 + I[0, 1] * x1 + I[0, 2] * x2 + (h[1] * y2 - h[2] * y1) + (
            B[0, 0] * w0 + B[0, 1] * w1 + B[0, 2] * w2)
        G1 = I[1, 0] * x0 + I[1, 1] * x1 + I[1, 2] * x2 + (h[2] * y0 - h[0] * y2) + (
            B[1, 0] * w0 + B[1, 1] * w1 + B[1, 2] * w2)
        G2 = I[2, 0] * x0 + I[2, 1] * x1 + I[2, 2] * x2 + (h[0] * y1 - h[1] * y0) + (
            B[2, 0] * w0 + B[2, 1] * w1 + B[2, 2] * w2)
        G3 = M * y0 - (h[1] * x2 - h[2] * x1) - (g[1] * w2 - g[2] * w1)
        G4 = M * y1 - (h[2] * x0 - h[0] * x2) - (g[2] * w0 - g[0] * w2)
        G5 = M * y2 - (h[0] * x1 - h[1] * x0) - (g[0] * w1 - g[1] * w0)
        # C_k^T s_c = [B^T w + mc_dot x v; 0]
        E0 = B[0, 0] * w0 + B[1, 0] * w1 + B[2, 0] * w2 + (g[1] * v2 - g[2] * v1)
        E1 = B[0, 1] * w0 + B[1, 1] * w1 + B[2, 1] * w2 + (g[2] * v0 - g[0] * v2)
        E2 = B[0, 2] * w0 + B[1, 2] * w1 + B[2, 2] * w2 + (g[0] * v1 - g[1] * v0)
        na = c + 1 if c < 6 else ncol[k]
        for ia in range(na):
            a = ia if c < 6 else cols[k, ia]
            S[a, c] = (s[0, a] * G0 + s[1, a] * G1 + s[2, a] * G2) + (s[3, a] * G3 + s[4, a] * G4 + s[5, a] * G5)
            if a != c:
                S[c, a] = ((sd[0, a] * F0 + sd[1, a] * F1 + sd[2, a] * F2)
                           + (sd[3, a] * F3 + sd[4, a] * F4 + sd[5, a] * F5)
                           + (s[0, a] * E0 + s[1, a] * E1 + s[2, a] * E2))


@njit(cache=True, inline="always")
def mass_and_coriolis(m, b, with_S):
    """`mass_matrix`, and `coriolis_matrix` with with_S."""
    mass_matrix(m, b)
    if with_S:
        coriolis_matrix(m, b)


@njit(cache=True)
def momentum_rows(b, v, with_L, with_dot):
    """L of (7) (dynamics.momentum_matrix_direct) into rows 6:12 of b.T_N (with_L) and L_dot
    (dynamics.momentum_matrix_dot) into rows 6:12 of b.T_N_dot (with_dot), in T, from H's first six rows (after
    mass_matrix, and coriolis_matrix for L_dot; v: the base twist in its first six entries): the momentum in B
    about Bo is H_top v, so L = X H_top with X [l; a] = [R l; R a + p x R l] (X_TB = (R, p) in b.R0, b.p0), and
    L_dot = X (H_top_dot + [w_b x l; w_b x a + v_b x l]) columnwise, with
    H_top_dot = rows 0:6 of H_dot = S + S^T."""
    R, p, H, S, TN, TNd = b.rotations[R0_], b.points[p0_], b.square[H_], b.square[S_], b.square[T_N_], \
        b.square[T_N_dot_]
    N = H.shape[0]
    u0, u1, u2, w0, w1, w2 = v[0], v[1], v[2], v[3], v[4], v[5]
    for c in range(N):
        for t in range(0 if with_L else 1, 2 if with_dot else 1):
            if t == 0:
                l0, l1, l2, a0, a1, a2 = H[0, c], H[1, c], H[2, c], H[3, c], H[4, c], H[5, c]
                M = TN
            else:
                m0, m1, m2, n0, n1, n2 = H[0, c], H[1, c], H[2, c], H[3, c], H[4, c], H[5, c]
                l0 = (S[0, c] + S[c, 0]) + (w1 * m2 - w2 * m1)
                l1 = (S[1, c] + S[c, 1]) + (w2 * m0 - w0 * m2)
                l2 = (S[2, c] + S[c, 2]) + (w0 * m1 - w1 * m0)
                a0 = (S[3, c] + S[c, 3]) + (w1 * n2 - w2 * n1) + (u1 * m2 - u2 * m1)
                a1 = (S[4, c] + S[c, 4]) + (w2 * n0 - w0 * n2) + (u2 * m0 - u0 * m2)
                a2 = (S[5, c] + S[c, 5]) + (w0 * n1 - w1 * n0) + (u0 * m1 - u1 * m0)
                M = TNd
            x0 = R[0, 0] * l0 + R[0, 1] * l1 + R[0, 2] * l2
            x1 = R[1, 0] * l0 + R[1, 1] * l1 + R[1, 2] * l2
            x2 = R[2, 0] * l0 + R[2, 1] * l1 + R[2, 2] * l2
            M[6, c], M[7, c], M[8, c] = x0, x1, x2
            M[9, c] = R[0, 0] * a0 + R[0, 1] * a1 + R[0, 2] * a2 + (p[1] * x2 - p[2] * x1)
            M[10, c] = R[1, 0] * a0 + R[1, 1] * a1 + R[1, 2] * a2 + (p[2] * x0 - p[0] * x2)
            M[11, c] = R[2, 0] * a0 + R[2, 1] * a1 + R[2, 2] * a2 + (p[0] * x1 - p[1] * x0)


# ||L^{-1}||_F^2 <= sum_j (1 + sum_{i > j} 4^(i - j - 1)) for a unit lower triangular 12 x 12 L with |l_ij| <= 1
# (partial pivoting; |(L^{-1})_ij| <= 2^(i - j - 1)), doubled for the rounding of l_ij to 1 + O(eps)
L_INV_F2_MAX = 2.0 * sum(1.0 + sum(4.0 ** (i - j - 1) for i in range(j + 1, 12)) for j in range(12))


@njit(cache=True)
def nullspace_rows(m, b):
    """Z of footnote 3 from T = rows 0:12 of b.T_N and N = (Z H Z^T)^{-1} Z H (23) into rows 12: of b.T_N, with
    T_s's LU factors in b.T_s, b.piv_12 and those of Z H Z^T in b.G_lu, b.piv_r (for `cond_exceeded` and
    `nullspace_rates`). SINGULAR_TS if T_s is exactly singular, SINGULAR_G if Z H Z^T is."""
    split, T_N, H = m.split, b.square[T_N_], b.square[H_]
    T_s, piv_12 = b.squares12[T_s_], b.piv_12
    W, Z, ZH, G = b.split_columns[W_], b.null_rows[Z_], b.null_rows[ZH_], b.null_inertia[G_]
    G_lu, piv_r, N_rows = b.null_inertia[G_lu_], b.piv_r, b.null_rows[N_rows_]
    TN, H, split = T_N, H, split
    N = TN.shape[0]
    r = N - 12
    Ts = T_s
    for i in range(12):
        for jj in range(12):
            Ts[i, jj] = TN[i, split[jj]]
    if not lu(Ts, piv_12):
        return SINGULAR_TS
    for i in range(12):
        for t in range(r):
            W[i, t] = TN[i, split[12 + t]]
    lu_solve(Ts, piv_12, W)
    for t in range(r):
        for jj in range(12):
            Z[t, split[jj]] = -W[jj, t]
        for u in range(r):
            Z[t, split[12 + u]] = 1.0 if t == u else 0.0
    # Products with Z and Z_dot use their structure (Z = -W^T on the columns of T_s and I on the redundant ones,
    # Z_dot zero on the redundant ones): O(r n N) instead of O(r N^2); the same sums as the dense products bar the
    # exact zeros and ones.
    for t in range(r):
        for cb in range(N):
            ZH[t, cb] = H[split[12 + t], cb]
        for jj in range(12):
            w = W[jj, t]
            c = split[jj]
            for cb in range(N):
                ZH[t, cb] -= w * H[c, cb]
    Gl = G_lu
    for t in range(r):
        for u in range(r):
            s = ZH[t, split[12 + u]]
            for jj in range(12):
                s -= ZH[t, split[jj]] * W[jj, u]
            G[t, u] = s
            Gl[t, u] = s
    if not lu(Gl, piv_r):
        return SINGULAR_G
    Nm = N_rows
    for t in range(r):
        for cb in range(N):
            Nm[t, cb] = ZH[t, cb]
    lu_solve(Gl, piv_r, Nm)
    for t in range(r):
        for cb in range(N):
            TN[12 + t, cb] = Nm[t, cb]
    return OK


@njit(cache=True, inline="always")
def cond_exceeded(m, b):
    """The check of dynamics.evaluate after `nullspace_rows` (T_s's factors in b.T_s): True if
    cond_2(T_s) > COND_LIMIT, decided on the bound
    ||T_s||_F ||U^{-1}||_F ||L^{-1}||_F >= ||T_s||_F ||T_s^{-1}||_F >= cond_2 (||L^{-1}||_F bounded by L_INV_F2_MAX
    first, computed only when that does not decide) and, only when that bound exceeds 1e12, on cond_2 itself
    (Jacobi; b.T_s_copy scratch)."""
    split, TN, Ts, T_s_copy = m.split, b.square[T_N_], b.squares12[T_s_], b.squares12[T_s_copy_]
    fro2 = 0.0
    for i in range(12):
        for jj in range(12):
            x = TN[i, split[jj]]
            fro2 += x * x
    # ||U^{-1}||_F^2 ||L^{-1}||_F^2 >= ||T_s^{-1}||_F^2, at a third of the cost of T_s^{-1}
    x = T_s_copy[0]
    usum = 0.0
    for j in range(12):
        for i in range(j, -1, -1):  # U x = e_j
            s = 1.0 if i == j else 0.0
            for l in range(i + 1, j + 1):
                s -= Ts[i, l] * x[l]
            s /= Ts[i, i]
            x[i] = s
            usum += s * s
    bound = fro2 * L_INV_F2_MAX * usum
    if bound > COND_LIMIT * COND_LIMIT:  # the bound of ||L^{-1}||_F is too loose to decide: L^{-1} itself
        lsum = 0.0
        for j in range(12):
            for i in range(j, 12):  # L x = e_j (unit lower)
                s = 1.0 if i == j else 0.0
                for l in range(j, i):
                    s -= Ts[i, l] * x[l]
                x[i] = s
                lsum += s * s
        bound = fro2 * lsum * usum
    if bound > COND_LIMIT * COND_LIMIT:
        Tc = T_s_copy
        for i in range(12):
            for jj in range(12):
                Tc[i, jj] = TN[i, split[jj]]
        smin, smax = sv_extremes(Tc, Tc)
        if not smax <= COND_LIMIT * smin:
            return True
    return False


@njit(cache=True, inline="always")
def nullspace_rates(m, b):
    """Z_dot from T_dot = rows 0:12 of b.T_N_dot and N_dot (dynamics.nullspace_matrix_dot) into rows 12: of
    b.T_N_dot, after `nullspace_rows` (status OK) and with S (H_dot = S + S^T)."""
    split, T_N_dot, H, S = m.split, b.square[T_N_dot_], b.square[H_], b.square[S_]
    T_s, piv_12 = b.squares12[T_s_], b.piv_12
    W, ZH = b.split_columns[W_], b.null_rows[ZH_]
    G_lu, piv_r, N_rows, W_dot = b.null_inertia[G_lu_], b.piv_r, b.null_rows[N_rows_], b.split_columns[W_dot_]
    Z_dot = b.null_rows[Z_dot_]
    H_dot, ZH_dot, N_rhs, G_dot = b.square[H_dot_], b.null_rows[ZH_dot_], b.null_rows[N_rhs_], b.null_inertia[G_dot_]
    TNd, H, S, split = T_N_dot, H, S, split
    N = TNd.shape[0]
    r = N - 12
    Ts, Gl, Nm = T_s, G_lu, N_rows
    R2 = W_dot
    for i in range(12):
        for t in range(r):
            s = TNd[i, split[12 + t]]
            for jj in range(12):
                s -= TNd[i, split[jj]] * W[jj, t]
            R2[i, t] = s
    lu_solve(Ts, piv_12, R2)
    Zd = Z_dot
    for t in range(r):
        for jj in range(12):
            Zd[t, split[jj]] = -R2[jj, t]  # Z_s = -W^T, W_dot = T_s^{-1} (T_dot_r - T_dot_s W)
        for u in range(r):
            Zd[t, split[12 + u]] = 0.0
    Hd = H_dot
    for a in range(N):
        for c in range(N):
            Hd[a, c] = S[a, c] + S[c, a]
    ZHd = ZH_dot
    rhs = N_rhs
    for t in range(r):
        for cb in range(N):
            ZHd[t, cb] = Hd[split[12 + t], cb]
            rhs[t, cb] = 0.0
        for jj in range(12):
            w = W[jj, t]
            wd = Zd[t, split[jj]]
            c = split[jj]
            for cb in range(N):
                ZHd[t, cb] -= w * Hd[c, cb]
                rhs[t, cb] += wd * H[c, cb]  # (Z_dot H)[t]
    Gd = G_dot
    for t in range(r):
        for u in range(r):
            s = ZHd[t, split[12 + u]]
            for jj in range(12):
                c = split[jj]
                s += Zd[t, c] * ZH[u, c] - ZHd[t, c] * W[jj, u] + ZH[t, c] * Zd[u, c]
            Gd[t, u] = s
    for t in range(r):
        for cb in range(N):
            s = ZHd[t, cb] + rhs[t, cb]
            for u in range(r):
                s -= Gd[t, u] * Nm[u, cb]
            rhs[t, cb] = s
    lu_solve(Gl, piv_r, rhs)
    for t in range(r):
        for cb in range(N):
            TNd[12 + t, cb] = rhs[t, cb]


@njit(cache=True)
def nullspace_checks(m, b, st, with_dot, with_cond):
    """After `nullspace_rows` (its status st): its status and, with with_cond, `cond_exceeded`, in the order of
    dynamics.evaluate's checks (SINGULAR_TS before SINGULAR_G); then, if OK and with with_dot, `nullspace_rates`."""
    if st == SINGULAR_TS:
        return st
    if with_cond and cond_exceeded(m, b):
        return SINGULAR_TS
    if st != OK:
        return st
    if with_dot:
        nullspace_rates(m, b)
    return OK


@njit(cache=True, inline="always")
def nullspace(m, b, with_dot, with_cond):
    """Z and Z_dot of footnote 3 from T = rows 0:12 of b.T_N (and T_dot = rows 0:12 of b.T_N_dot),
    N = (Z H Z^T)^{-1} Z H (23) into rows 12: of b.T_N and N_dot into rows 12: of b.T_N_dot (`nullspace_rows`,
    `nullspace_rates`). With with_cond, the check of dynamics.evaluate: SINGULAR_TS if cond_2(T_s) > COND_LIMIT
    (`cond_exceeded`). SINGULAR_G if Z H Z^T is singular."""
    return nullspace_checks(m, b, nullspace_rows(m, b), with_dot, with_cond)


@njit(cache=True)
def transformed_dynamics(b):
    """T_N^{-1} (from T_N's LU), its rate, M_N and C_N of (24) into b, after the state terms; SINGULAR_TN if T_N is
    singular."""
    H, S, T_N, T_N_dot, LU = b.square[H_], b.square[S_], b.square[T_N_], b.square[T_N_dot_], b.square[LU_]
    T_N_inv, T_N_inv_dot = b.square[T_N_inv_], b.square[T_N_inv_dot_]
    X, Y, piv_N, M_N, C_N = b.square[X_], b.square[Y_], b.piv_N, b.square[M_N_], b.square[C_N_]
    H, S, TN, TNd, LU, Ti, Tid, X, Y = H, S, T_N, T_N_dot, LU, T_N_inv, T_N_inv_dot, X, Y
    N = H.shape[0]
    for i in range(N):
        for j in range(N):
            LU[i, j] = TN[i, j]
            Ti[i, j] = 1.0 if i == j else 0.0
    if not lu(LU, piv_N):
        return SINGULAR_TN
    lu_solve(LU, piv_N, Ti)
    matmul(TNd, Ti, X)
    matmul(Ti, X, Tid)
    for i in range(N):
        for j in range(N):
            Tid[i, j] = -Tid[i, j]
    MN = M_N
    CN = C_N
    matmul(H, Ti, Y)
    matmul(Ti.T, Y, MN)
    for i in range(N):
        for j in range(i + 1, N):
            s = 0.5 * (MN[i, j] + MN[j, i])
            MN[i, j] = s
            MN[j, i] = s
    matmul(S, Ti, Y)
    matmul(H, Tid, X)
    for i in range(N):
        for j in range(N):
            Y[i, j] += X[i, j]
    matmul(Ti.T, Y, CN)
    return OK


@njit(cache=True)
def generalized_jacobian(b):
    """Jhat_m = J_m - J_b H_b^{-1} H_bm of (12) into b.Jhat, from J (rows 0:6 of b.T_N) and H; False if H_b is
    singular."""
    H, T_N, Hb_inv_Hbm, A6 = b.square[H_], b.square[T_N_], b.joint_blocks[Hb_inv_Hbm_], b.A6
    Jhat, piv_6 = b.joint_blocks[Jhat_], b.piv_6
    H, TN, X, A6, Jh = H, T_N, Hb_inv_Hbm, A6, Jhat
    n = X.shape[1]
    for i in range(6):
        for j in range(6):
            A6[i, j] = H[i, j]
        for j in range(n):
            X[i, j] = H[i, 6 + j]
    if not lu(A6, piv_6):
        return False
    lu_solve(A6, piv_6, X)
    for i in range(6):
        for j in range(n):
            s = TN[i, 6 + j]
            for l in range(6):
                s -= TN[i, l] * X[l, j]
            Jh[i, j] = s
    return True
