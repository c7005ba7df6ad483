"""The small dense kernels of ffdrake.fast.linalg against numpy's LAPACK: the smallest singular value of a wide
6-row matrix (sigma_min_rows) on both of its branches, the Gram matrix's and the one-sided Jacobi's."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from ffdrake.fast.linalg import GRAM_COND_MAX, sigma_min_rows, sv_extremes

# sigma_min_rows' bound: (n + m) eps cond^2 / 2 < 2e-12 on the Gram branch (cond < 30, n <= 20), ~n eps on the
# Jacobi's. 1e-11 covers both with a margin and fails on any wrong eigenvalue. numpy's SVD (LAPACK's bidiagonal
# QR) is accurate to ~eps ||A|| absolutely, so against it ABS_EPS eps sigma_max is allowed on top.
REL = 1e-11
ABS_EPS = 64.0


def _with_singular_values(rng, m: int, n: int, sigma: np.ndarray) -> np.ndarray:
    """An m x n matrix U diag(sigma) V^T with random orthonormal U (m x m) and V (n x m)."""
    U = np.linalg.qr(rng.normal(size=(m, m)))[0]
    V = np.linalg.qr(rng.normal(size=(n, m)))[0]
    return U @ np.diag(sigma) @ V.T


@settings(derandomize=True, database=None, deadline=None, max_examples=300)
@given(seed=st.integers(0, 2 ** 32 - 1), n=st.integers(6, 20), log_cond=st.floats(0.0, 8.0),
       scale=st.floats(1e-6, 1e6))
def test_sigma_min_rows_is_lapacks_on_both_branches(seed, n, log_cond, scale):
    """At a drawn condition number from 1 to 1e8 (either side of GRAM_COND_MAX) and scale, sigma_min_rows is the
    smallest singular value numpy's SVD gives (to REL, plus LAPACK's absolute error), and sv_extremes' to REL."""
    rng = np.random.default_rng(seed)
    cond = 10.0 ** log_cond
    sigma = scale * np.concatenate([[1.0, 1.0 / cond], np.exp(rng.uniform(-np.log(cond), 0.0, 4))])
    A = _with_singular_values(rng, 6, n, sigma)
    want = np.linalg.svd(A, compute_uv=False).min()
    got = sigma_min_rows(A.copy(), np.zeros((6, n)), np.zeros(6), np.zeros(6))
    assert abs(got - want) <= REL * want + ABS_EPS * np.finfo(float).eps * sigma.max(), (got, want, cond)
    assert abs(got - sv_extremes(A.copy(), np.zeros((6, n)))[0]) <= REL * want


def test_sigma_min_rows_either_side_of_its_bound_and_at_a_rank_deficiency():
    """The exact sigma_min either side of the branches' bound (sigma_min = ||A||_F / GRAM_COND_MAX, times 0.96 and
    1.04), and at a matrix of rank 5 ~eps ||A||, not a NaN."""
    rng = np.random.default_rng(7)
    for factor in (0.96, 1.04):
        sigma = np.array([1.0, 0.7, 0.5, 0.3, 0.2, 0.0])
        # sigma_min = factor ||A||_F / GRAM_COND_MAX, with ||A||_F^2 = |sigma[:5]|^2 + sigma_min^2
        k = factor / GRAM_COND_MAX
        sigma[5] = k * np.linalg.norm(sigma[:5]) / np.sqrt(1.0 - k * k)
        A = _with_singular_values(rng, 6, 13, sigma)
        assert np.isclose(sigma[5], factor * np.linalg.norm(A) / GRAM_COND_MAX)
        got = sigma_min_rows(A, np.zeros((6, 13)), np.zeros(6), np.zeros(6))
        assert abs(got - sigma[5]) <= REL * sigma[5], factor
    A = _with_singular_values(rng, 6, 13, np.array([1.0, 1.0, 1.0, 1.0, 1.0, 0.0]))
    got = sigma_min_rows(A, np.zeros((6, 13)), np.zeros(6), np.zeros(6))
    assert np.isfinite(got) and got < 1e-14
