"""Dense linear algebra on small matrices for the kernels: LU with partial pivoting (as LAPACK getrf/getrs), its
solves, one-sided Jacobi for the extreme singular values, the smallest singular value from the Gram matrix where
it is well conditioned, and square matrix products."""

from __future__ import annotations

import numpy as np
from numba import njit

GRAM_COND_MAX = 30.0  # sigma_min_rows uses the Gram matrix where sigma_min > ||A||_F / GRAM_COND_MAX


@njit(cache=True)
def lu(A, piv):
    """In-place LU with partial pivoting of the square A (P A = L U); False on an exactly zero pivot."""
    m = A.shape[0]
    for k in range(m):
        p = k
        amax = abs(A[k, k])
        for i in range(k + 1, m):
            x = abs(A[i, k])
            if x > amax:
                amax = x
                p = i
        piv[k] = p
        if amax == 0.0:
            return False
        if p != k:
            for j in range(m):
                t = A[k, j]
                A[k, j] = A[p, j]
                A[p, j] = t
        inv = 1.0 / A[k, k]
        for i in range(k + 1, m):
            lik = A[i, k] * inv
            A[i, k] = lik
            for j in range(k + 1, m):
                A[i, j] -= lik * A[k, j]
    return True


@njit(cache=True)
def lu_solve(A, piv, B):
    """B <- A^{-1} B for B (m x k), with A holding `lu`'s factors."""
    m = A.shape[0]
    nr = B.shape[1]
    for k in range(m):
        p = piv[k]
        if p != k:
            for j in range(nr):
                t = B[k, j]
                B[k, j] = B[p, j]
                B[p, j] = t
    for i in range(m):
        for l in range(i):
            a = A[i, l]
            for j in range(nr):
                B[i, j] -= a * B[l, j]
    for i in range(m - 1, -1, -1):
        for l in range(i + 1, m):
            a = A[i, l]
            for j in range(nr):
                B[i, j] -= a * B[l, j]
        inv = 1.0 / A[i, i]
        for j in range(nr):
            B[i, j] *= inv


@njit(cache=True)
def lu_solve_v(A, piv, b):
    """b <- A^{-1} b."""
    m = A.shape[0]
    for k in range(m):
        p = piv[k]
        if p != k:
            t = b[k]
            b[k] = b[p]
            b[p] = t
    for i in range(m):
        s = b[i]
        for l in range(i):
            s -= A[i, l] * b[l]
        b[i] = s
    for i in range(m - 1, -1, -1):
        s = b[i]
        for l in range(i + 1, m):
            s -= A[i, l] * b[l]
        b[i] = s / A[i, i]


@njit(cache=True)
def lu_solve_tv(A, piv, b):
    """b <- A^{-T} b (A = P^T L U, so A^T = U^T L^T P)."""
    m = A.shape[0]
    for i in range(m):
        s = b[i]
        for l in range(i):
            s -= A[l, i] * b[l]
        b[i] = s / A[i, i]
    for i in range(m - 1, -1, -1):
        s = b[i]
        for l in range(i + 1, m):
            s -= A[l, i] * b[l]
        b[i] = s
    for k in range(m - 1, -1, -1):
        p = piv[k]
        if p != k:
            t = b[k]
            b[k] = b[p]
            b[p] = t


@njit(cache=True, inline="always")
def _swap2(b, c, k, p):
    """Swap entries k and p of b, and of c."""
    t = b[k]
    b[k] = b[p]
    b[p] = t
    t = c[k]
    c[k] = c[p]
    c[p] = t


@njit(cache=True)
def lu_solve_v2(A, piv, b, c):
    """b <- A^{-1} b and c <- A^{-1} c, each as lu_solve_v (the same operations in the same order: the same
    results), in one pass: the two recurrences are independent, so they overlap."""
    m = A.shape[0]
    for k in range(m):
        p = piv[k]
        if p != k:
            _swap2(b, c, k, p)
    for i in range(m):
        s = b[i]
        u = c[i]
        for l in range(i):
            s -= A[i, l] * b[l]
            u -= A[i, l] * c[l]
        b[i] = s
        c[i] = u
    for i in range(m - 1, -1, -1):
        s = b[i]
        u = c[i]
        for l in range(i + 1, m):
            s -= A[i, l] * b[l]
            u -= A[i, l] * c[l]
        b[i] = s / A[i, i]
        c[i] = u / A[i, i]


@njit(cache=True)
def lu_solve_tv2(A, piv, b, c):
    """b <- A^{-T} b and c <- A^{-T} c, each as lu_solve_tv, in one pass (as lu_solve_v2)."""
    m = A.shape[0]
    for i in range(m):
        s = b[i]
        u = c[i]
        for l in range(i):
            s -= A[l, i] * b[l]
            u -= A[l, i] * c[l]
        b[i] = s / A[i, i]
        c[i] = u / A[i, i]
    for i in range(m - 1, -1, -1):
        s = b[i]
        u = c[i]
        for l in range(i + 1, m):
            s -= A[l, i] * b[l]
            u -= A[l, i] * c[l]
        b[i] = s
        c[i] = u
    for k in range(m - 1, -1, -1):
        p = piv[k]
        if p != k:
            _swap2(b, c, k, p)


@njit(cache=True)
def sv_extremes(A, W):
    """(smallest, largest) singular value of A (m x n, m <= n) by one-sided Jacobi on its rows (W: m x n scratch,
    may be A itself): rotate pairs of rows until all are mutually orthogonal; the singular values are then the row
    norms."""
    m, n = A.shape
    for i in range(m):
        for j in range(n):
            W[i, j] = A[i, j]
    for sweep in range(40):
        rotated = False
        for i in range(m - 1):
            for j in range(i + 1, m):
                al = 0.0
                be = 0.0
                ga = 0.0
                for l in range(n):
                    x = W[i, l]
                    y = W[j, l]
                    al += x * x
                    be += y * y
                    ga += x * y
                if abs(ga) > 1e-15 * np.sqrt(al * be):
                    rotated = True
                    zeta = (be - al) / (2.0 * ga)
                    if zeta >= 0.0:
                        t = 1.0 / (zeta + np.sqrt(1.0 + zeta * zeta))
                    else:
                        t = -1.0 / (-zeta + np.sqrt(1.0 + zeta * zeta))
                    c = 1.0 / np.sqrt(1.0 + t * t)
                    s = c * t
                    for l in range(n):
                        x = W[i, l]
                        y = W[j, l]
                        W[i, l] = c * x - s * y
                        W[j, l] = s * x + c * y
        if not rotated:
            break
    smin = np.inf
    smax = 0.0
    for i in range(m):
        s2 = 0.0
        for l in range(n):
            s2 += W[i, l] * W[i, l]
        smin = min(smin, s2)
        smax = max(smax, s2)
    return np.sqrt(smin), np.sqrt(smax)


@njit(cache=True)
def matmul(A, B, C):
    """C = A @ B (square N x N), each C[i, j] summed over l in order; C = A^T @ B is matmul(A.T, B, C)."""
    N = A.shape[0]
    for i in range(N):
        for j in range(N):
            C[i, j] = 0.0
        for l in range(N):
            a = A[i, l]
            for j in range(N):
                C[i, j] += a * B[l, j]




@njit(cache=True)
def tridiagonalize(G, d, e):
    """The symmetric tridiagonal T = Q^T G Q of the symmetric m x m G (its lower triangle is read and overwritten)
    by Householder reflections (tred2 of Numerical Recipes without Q, as LAPACK dsytrd): T's diagonal into d[0:m],
    its subdiagonal into e[1:m] (e[0] = 0). Backward stable: T is similar to G + E, ||E||_2 = O(m eps ||G||_2)."""
    m = G.shape[0]
    for i in range(m - 1, 0, -1):
        lo = i - 1
        h = 0.0
        if lo > 0:
            scale = 0.0
            for k in range(lo + 1):
                scale += abs(G[i, k])
            if scale == 0.0:
                e[i] = G[i, lo]
            else:
                for k in range(lo + 1):
                    G[i, k] /= scale
                    h += G[i, k] * G[i, k]
                f = G[i, lo]
                g = -np.sqrt(h) if f >= 0.0 else np.sqrt(h)
                e[i] = scale * g
                h -= f * g
                G[i, lo] = f - g
                f = 0.0
                for j in range(lo + 1):
                    g = 0.0
                    for k in range(j + 1):
                        g += G[j, k] * G[i, k]
                    for k in range(j + 1, lo + 1):
                        g += G[k, j] * G[i, k]
                    e[j] = g / h
                    f += e[j] * G[i, j]
                hh = f / (h + h)
                for j in range(lo + 1):
                    f = G[i, j]
                    g = e[j] - hh * f
                    e[j] = g
                    for k in range(j + 1):
                        G[j, k] -= f * e[k] + g * G[i, k]
        else:
            e[i] = G[i, lo]
    e[0] = 0.0
    for i in range(m):
        d[i] = G[i, i]


@njit(cache=True)
def sigma_min_rows(A, W, d, e):
    """The smallest singular value of A (m x n, m <= n): from the smallest eigenvalue of the Gram matrix
    G = A A^T / ||A||_F^2 when it exceeds c = 1 / GRAM_COND_MAX^2, else sv_extremes (one-sided Jacobi). W: m x n
    scratch (G in its first m columns); d, e: at least m scratch entries each.

    G is tridiagonalized (`tridiagonalize`); T - c I positive definite (all pivots of its LDL^T positive) decides
    lambda_min(G) > c, and Newton's iteration on the characteristic polynomial p(x) = det(T - x I) (its three-term
    recurrence, with p') from x = c < lambda_min increases monotonically to lambda_min (p has real roots only and
    x stays left of the smallest), stopping when a step no longer increases x. Accuracy: forming G, the reduction
    and evaluating p are backward stable, so lambda_min carries an absolute error <~ (n + m) eps lambda_max(G),
    i.e. sigma_min a relative error <~ (n + m) eps cond^2 / 2 with cond = sigma_max / sigma_min < GRAM_COND_MAX
    (lambda_max(G) <= 1 <= GRAM_COND_MAX^2 lambda_min(G)): below 2e-12 for n <= 20. Below that bound (near the
    rank deficiency, where the Gram matrix loses accuracy) the Jacobi of sv_extremes, relative error ~ n eps."""
    m, n = A.shape
    F = 0.0
    for i in range(m):
        for l in range(n):
            F += A[i, l] * A[i, l]
    if not F > 0.0:
        return sv_extremes(A, W)[0]
    inv = 1.0 / F
    for i in range(m):
        for j in range(i + 1):
            s = 0.0
            for l in range(n):
                s += A[i, l] * A[j, l]
            W[i, j] = s * inv
    tridiagonalize(W[:, :m], d, e)
    c = 1.0 / (GRAM_COND_MAX * GRAM_COND_MAX)
    piv = d[0] - c
    if not piv > 0.0:
        return sv_extremes(A, W)[0]
    for k in range(1, m):
        piv = (d[k] - c) - e[k] * e[k] / piv
        if not piv > 0.0:
            return sv_extremes(A, W)[0]
    x = c
    for _ in range(100):
        p0, p1 = 1.0, d[0] - x  # p_k = det of the leading k x k block of T - x I, and their derivatives dp
        dp0, dp1 = 0.0, -1.0
        for k in range(1, m):
            e2 = e[k] * e[k]
            a = d[k] - x
            p0, p1, dp0, dp1 = p1, a * p1 - e2 * p0, dp1, a * dp1 - p1 - e2 * dp0
        y = x - p1 / dp1
        if not y > x:
            return np.sqrt(x * F)
        x = y
    return sv_extremes(A, W)[0]
