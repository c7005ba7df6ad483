"""The memo of the estimator's terms, for the law that follows it at the same measurements.

The estimator (46)-(48) and the decoupling law (or the measured terms) at the same measurements (q, qdot, R_TE,
p_TE, nu_e) compute the same first terms: X_TB, J, the base twist (48), H, L and Z, N from T = [J; L] (entry:
`_measured`). The estimator leaves them in the work buffers with the measurements they are at (the key, bit for
bit: signed zeros told apart, a NaN never equal) and `memo` set; the next evaluation reads and clears the memo
(entry.evaluate clears it on every call), and a law or the measured terms at the key start from those terms
instead of computing them again, with the same results bit for bit (the same kernels on the same inputs). Kernels
writing the buffers other than through entry.evaluate clear the memo first (`forget`). The memo is set only when
the estimator's terms are complete (status OK)."""

from __future__ import annotations

import numpy as np
from numba import njit

from ffdrake.fast.buffers import q_memo_, qdot_memo_


@njit(cache=True, inline="always")
def _same(x, y):
    """x and y are the same float bit for bit (a NaN is never the same)."""
    return x == y and np.copysign(1.0, x) == np.copysign(1.0, y)


@njit(cache=True, inline="always")
def remember(b, q, qdot, R_TE, p_TE, nu_e):
    """Record the measurements as the memo's key and set the memo (the estimator's terms at them are in b)."""
    qk, qdk, ek = b.memo_joints[q_memo_], b.memo_joints[qdot_memo_], b.memo_ee
    for j in range(q.shape[0]):
        qk[j] = q[j]
        qdk[j] = qdot[j]
    for i in range(3):
        for j in range(3):
            ek[3 * i + j] = R_TE[i, j]
        ek[9 + i] = p_TE[i]
    for i in range(6):
        ek[12 + i] = nu_e[i]
    b.memo[0] = 1


@njit(cache=True, inline="always")
def recall(b, q, qdot, R_TE, p_TE, nu_e):
    """True if the memo is set and its key is these measurements bit for bit (b holds the estimator's terms at
    them). The caller clears the memo."""
    if b.memo[0] != 1:
        return False
    qk, qdk, ek = b.memo_joints[q_memo_], b.memo_joints[qdot_memo_], b.memo_ee
    for j in range(q.shape[0]):
        if not (_same(q[j], qk[j]) and _same(qdot[j], qdk[j])):
            return False
    for i in range(3):
        for j in range(3):
            if not _same(R_TE[i, j], ek[3 * i + j]):
                return False
        if not _same(p_TE[i], ek[9 + i]):
            return False
    for i in range(6):
        if not _same(nu_e[i], ek[12 + i]):
            return False
    return True


@njit(cache=True, inline="always")
def forget(b):
    """Clear the memo (before a kernel writes the buffers other than through entry.evaluate)."""
    b.memo[0] = 0
