"""Dense linear algebra on small matrices for the kernels: LU with partial pivoting (as LAPACK getrf/getrs), its
solves, one-sided Jacobi for the extreme singular values, and square matrix products."""

from __future__ import annotations

import numpy as np
from numba import njit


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

