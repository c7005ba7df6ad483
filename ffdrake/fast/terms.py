"""Dynamics-term kernels: H and S of (1), L and L_dot of (7) from the body Jacobians, the null space of footnote 3
with N of (23) and their rates, and T_N^{-1}, M_N, C_N of (24); on the named buffers `b` of the model `m`."""

from __future__ import annotations

from numba import njit

from ffdrake.dynamics import COND_LIMIT
from ffdrake.fast.buffers import (C_N_, G_, G_dot_, G_lu_, H_, H_dot_, Hb_inv_Hbm_, I_, Jhat_, Jv_, Jv_dot_, Jw_,
                                  Jw_dot_, LU_, M3a_, M3b_, M_N_, N_rhs_, N_rows_, S_, T_N_, T_N_dot_, T_N_inv_,
                                  T_N_inv_dot_, T_s_, T_s_copy_, W_, W_dot_, X_, Y_, ZH_, ZH_dot_, Z_, Z_dot_, c_,
                                  c_dot_, w_)
from ffdrake.fast.linalg import lu, lu_solve, matmul, sv_extremes
from ffdrake.fast.status import OK, SINGULAR_G, SINGULAR_TN, SINGULAR_TS


@njit(cache=True, inline="always")
def _add_body_term(M, P, Jw, Jv, Jv2, mk, cols, nc, upper):
    """M[ca, cb] += Jw[:, ca] . P[:, ib] + mk Jv[:, ca] . Jv2[:, cb] over body k's columns ca = cols[ia], cb = cols[ib]
    (ib >= ia only, for `upper`): one body's part of H (Jv2 = Jv, P = I Jw) or of S (Jv2 = Jv_dot)."""
    for ia in range(nc):
        ca = cols[ia]
        w0, w1, w2 = Jw[0, ca], Jw[1, ca], Jw[2, ca]
        v0, v1, v2 = mk * Jv[0, ca], mk * Jv[1, ca], mk * Jv[2, ca]
        for ib in range(ia if upper else 0, nc):
            cb = cols[ib]
            M[ca, cb] += (w0 * P[0, ib] + w1 * P[1, ib] + w2 * P[2, ib]
                          + v0 * Jv2[0, cb] + v1 * Jv2[1, cb] + v2 * Jv2[2, cb])


@njit(cache=True)
def mass_matrix(m, b):
    """b.H = sum_k Jw^T I Jw + m Jv^T Jv (dynamics.mass_matrix), upper triangle then mirrored."""
    cols, nb, ncol, mass, H, P, Is = m.cols, m.nb, m.ncol, m.mass, b.square[H_], b.P, b.frames[I_]
    Jws, Jvs = b.jacobians[Jw_], b.jacobians[Jv_]
    N = H.shape[0]
    for a in range(N):
        for j in range(N):
            H[a, j] = 0.0
    for k in range(nb):
        nc = ncol[k]
        I = Is[k]
        mk = mass[k]
        Jw = Jws[k]
        Jv = Jvs[k]
        for ib in range(nc):
            cb = cols[k, ib]
            x0, x1, x2 = Jw[0, cb], Jw[1, cb], Jw[2, cb]
            for i in range(3):
                P[i, ib] = I[i, 0] * x0 + I[i, 1] * x1 + I[i, 2] * x2
        _add_body_term(H, P, Jw, Jv, Jv, mk, cols[k], nc, True)
    for a in range(N):
        for j in range(a + 1, N):
            H[j, a] = H[a, j]


@njit(cache=True)
def coriolis_matrix(m, b):
    """b.S = sum_k Jw^T (I Jw_dot + B_k Jw) + m Jv^T Jv_dot, B_k = ([w]^ I - I [w]^ - [I w]^) / 2
    (dynamics.coriolis_matrix)."""
    cols, nb, ncol, mass, S, P, M3a = m.cols, m.nb, m.ncol, m.mass, b.square[S_], b.P, b.rotations[M3a_]
    M3b, Is, ws = b.rotations[M3b_], b.frames[I_], b.body_vectors[w_]
    Jws, Jvs, Jw_dot, Jv_dot = b.jacobians[Jw_], b.jacobians[Jv_], b.jacobians[Jw_dot_], b.jacobians[Jv_dot_]
    N = S.shape[0]
    for a in range(N):
        for j in range(N):
            S[a, j] = 0.0
    B = M3a
    T = M3b
    for k in range(nb):
        nc = ncol[k]
        I = Is[k]
        w = ws[k]
        mk = mass[k]
        for j in range(3):  # B = [w]^ I, T = its copy ([w] I)^T = -I [w]
            a0, a1, a2 = I[0, j], I[1, j], I[2, j]
            B[0, j] = w[1] * a2 - w[2] * a1
            B[1, j] = w[2] * a0 - w[0] * a2
            B[2, j] = w[0] * a1 - w[1] * a0
            for i in range(3):
                T[i, j] = B[i, j]
        Iw0 = I[0, 0] * w[0] + I[0, 1] * w[1] + I[0, 2] * w[2]
        Iw1 = I[1, 0] * w[0] + I[1, 1] * w[1] + I[1, 2] * w[2]
        Iw2 = I[2, 0] * w[0] + I[2, 1] * w[1] + I[2, 2] * w[2]
        for i in range(3):
            for j in range(3):
                B[i, j] = 0.5 * (B[i, j] + T[j, i])
        B[0, 1] += 0.5 * Iw2
        B[0, 2] -= 0.5 * Iw1
        B[1, 0] -= 0.5 * Iw2
        B[1, 2] += 0.5 * Iw0
        B[2, 0] += 0.5 * Iw1
        B[2, 1] -= 0.5 * Iw0
        Jw = Jws[k]
        Jv = Jvs[k]
        Jwd = Jw_dot[k]
        Jvd = Jv_dot[k]
        for ib in range(nc):
            cb = cols[k, ib]
            x0, x1, x2 = Jwd[0, cb], Jwd[1, cb], Jwd[2, cb]
            y0, y1, y2 = Jw[0, cb], Jw[1, cb], Jw[2, cb]
            for i in range(3):
                P[i, ib] = (I[i, 0] * x0 + I[i, 1] * x1 + I[i, 2] * x2) + (B[i, 0] * y0 + B[i, 1] * y1 + B[i, 2] * y2)
        _add_body_term(S, P, Jw, Jv, Jvd, mk, cols[k], nc, False)


@njit(cache=True)
def momentum_matrix(m, b, with_dot):
    """L (dynamics.momentum_matrix_direct) into rows 6:12 of b.T_N, and L_dot (dynamics.momentum_matrix_dot) into
    rows 6:12 of b.T_N_dot: L = sum_k [m Jv; I Jw + m [c]^ Jv], L_dot with I_dot = [w]^ I - I [w]^."""
    cols, nb, mass, ncol, T_N, T_N_dot = m.cols, m.nb, m.mass, m.ncol, b.square[T_N_], b.square[T_N_dot_]
    M3a, M3b = b.rotations[M3a_], b.rotations[M3b_]
    Is, cs, ws, c_dot = b.frames[I_], b.body_vectors[c_], b.body_vectors[w_], b.body_vectors[c_dot_]
    Jws, Jvs, Jw_dot, Jv_dot = b.jacobians[Jw_], b.jacobians[Jv_], b.jacobians[Jw_dot_], b.jacobians[Jv_dot_]
    L, Ld, cols = T_N, T_N_dot, cols
    N = L.shape[1]
    for i in range(6, 12):
        for c in range(N):
            L[i, c] = 0.0
            if with_dot:
                Ld[i, c] = 0.0
    Id = M3a
    T = M3b
    for k in range(nb):
        I = Is[k]
        mk = mass[k]
        c = cs[k]
        if with_dot:
            w = ws[k]
            cd = c_dot[k]
            for j in range(3):  # T = [w]^ I
                a0, a1, a2 = I[0, j], I[1, j], I[2, j]
                T[0, j] = w[1] * a2 - w[2] * a1
                T[1, j] = w[2] * a0 - w[0] * a2
                T[2, j] = w[0] * a1 - w[1] * a0
            for i in range(3):
                for j in range(3):
                    Id[i, j] = T[i, j] + T[j, i]  # [w] I - I [w] = [w] I + ([w] I)^T
        Jw = Jws[k]
        Jv = Jvs[k]
        Jwd = Jw_dot[k]
        Jvd = Jv_dot[k]
        for ic in range(ncol[k]):
            col = cols[k, ic]
            a0, a1, a2 = Jw[0, col], Jw[1, col], Jw[2, col]
            b0, b1, b2 = Jv[0, col], Jv[1, col], Jv[2, col]
            L[6, col] += mk * b0
            L[7, col] += mk * b1
            L[8, col] += mk * b2
            L[9, col] += (I[0, 0] * a0 + I[0, 1] * a1 + I[0, 2] * a2) + mk * (c[1] * b2 - c[2] * b1)
            L[10, col] += (I[1, 0] * a0 + I[1, 1] * a1 + I[1, 2] * a2) + mk * (c[2] * b0 - c[0] * b2)
            L[11, col] += (I[2, 0] * a0 + I[2, 1] * a1 + I[2, 2] * a2) + mk * (c[0] * b1 - c[1] * b0)
            if with_dot:
                e0, e1, e2 = Jwd[0, col], Jwd[1, col], Jwd[2, col]
                f0, f1, f2 = Jvd[0, col], Jvd[1, col], Jvd[2, col]
                Ld[6, col] += mk * f0
                Ld[7, col] += mk * f1
                Ld[8, col] += mk * f2
                for i in range(3):
                    Ld[9 + i, col] += (Id[i, 0] * a0 + Id[i, 1] * a1 + Id[i, 2] * a2
                                       + I[i, 0] * e0 + I[i, 1] * e1 + I[i, 2] * e2)
                Ld[9, col] += mk * ((cd[1] * b2 - cd[2] * b1) + (c[1] * f2 - c[2] * f1))
                Ld[10, col] += mk * ((cd[2] * b0 - cd[0] * b2) + (c[2] * f0 - c[0] * f2))
                Ld[11, col] += mk * ((cd[0] * b1 - cd[1] * b0) + (c[0] * f1 - c[1] * f0))


@njit(cache=True)
def nullspace(m, b, with_dot, with_cond):
    """Z and Z_dot of footnote 3 from T = rows 0:12 of b.T_N (and T_dot = rows 0:12 of b.T_N_dot),
    N = (Z H Z^T)^{-1} Z H (23) into rows 12: of b.T_N and N_dot (dynamics.nullspace_matrix_dot) into rows 12: of
    b.T_N_dot. With with_cond, the check of dynamics.evaluate: SINGULAR_TS if cond_2(T_s) > COND_LIMIT, decided
    on the bound
    ||T_s||_F ||U^{-1}||_F ||L^{-1}||_F >= ||T_s||_F ||T_s^{-1}||_F >= cond_2 and, only when that bound exceeds 1e12,
    on cond_2 itself (Jacobi). SINGULAR_G if Z H Z^T is singular."""
    split, T_N, T_N_dot, H, S = m.split, b.square[T_N_], b.square[T_N_dot_], b.square[H_], b.square[S_]
    T_s, piv_12, T_s_copy = b.squares12[T_s_], b.piv_12, b.squares12[T_s_copy_]
    W, Z, ZH, G = b.split_columns[W_], b.null_rows[Z_], b.null_rows[ZH_], b.null_inertia[G_]
    G_lu, piv_r, N_rows, W_dot = b.null_inertia[G_lu_], b.piv_r, b.null_rows[N_rows_], b.split_columns[W_dot_]
    Z_dot = b.null_rows[Z_dot_]
    H_dot, ZH_dot, N_rhs, G_dot = b.square[H_dot_], b.null_rows[ZH_dot_], b.null_rows[N_rhs_], b.null_inertia[G_dot_]
    TN, TNd, H, S, split = T_N, T_N_dot, H, S, split
    N = TN.shape[0]
    r = N - 12
    Ts = T_s
    fro2 = 0.0
    for i in range(12):
        for jj in range(12):
            x = TN[i, split[jj]]
            Ts[i, jj] = x
            fro2 += x * x
    if not lu(Ts, piv_12):
        return SINGULAR_TS
    bound = 0.0
    if with_cond:  # ||U^{-1}||_F^2 ||L^{-1}||_F^2 >= ||T_s^{-1}||_F^2, at a third of the cost of T_s^{-1}
        x = T_s_copy[0]
        lsum = 0.0
        usum = 0.0
        for j in range(12):
            for i in range(j, 12):  # L x = e_j (unit lower)
                s = 1.0 if i == j else 0.0
                for l in range(j, i):
                    s -= Ts[i, l] * x[l]
                x[i] = s
                lsum += s * s
            for i in range(j, -1, -1):  # U x = e_j
                s = 1.0 if i == j else 0.0
                for l in range(i + 1, j + 1):
                    s -= Ts[i, l] * x[l]
                s /= Ts[i, i]
                x[i] = s
                usum += s * s
        bound = fro2 * lsum * usum
    if with_cond and bound > COND_LIMIT * COND_LIMIT:
        Tc = T_s_copy
        for i in range(12):
            for jj in range(12):
                Tc[i, jj] = TN[i, split[jj]]
        smin, smax = sv_extremes(Tc, Tc)
        if not smax <= COND_LIMIT * smin:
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
    if with_dot:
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
    return OK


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
