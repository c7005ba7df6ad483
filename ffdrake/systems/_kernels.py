"""Compiled glue of the systems (numba): each system's whole evaluation in one call (`packed_into`).

The systems' per-tick cost was dominated not by the dynamics kernels of ffdrake.fast but by the small numpy and
pydrake calls around them (the quaternion, the base twist in B, X_TB, the pose port layout, the argument checks
and the output arrays). These kernels do that work on preallocated buffers and write into the output port's own
storage, with the same formulas as the reference functions they replace (named in each docstring), so they agree
with them to rounding (tests/test_fast.py: bit for bit with the FastModel methods). Like ffdrake.fast, they are
@njit(cache=True): compiled once per machine (cached in ffdrake/systems/__pycache__).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ffdrake.fast import MODE_EE_STATE, MODE_ESTIMATE, MODE_PD, MODE_TRUTH, _run, quaternion


@njit(cache=True)
def state_in_target(x, n, R_WT, p_WT, R_WB, p_WB, R_TB, p_TB, q, v):
    """Drake's plant state x = [quat_WB (w, x, y, z); p_WB; q; w_WB_W; v_WBo_W; qdot] -> the base pose in W
    (R_WB, p_WB), in the target frame T (R_TB, p_TB), q, and the paper's v = [v_b; w_b; qdot] (base body twist in
    B), into the given buffers. As plant.paper_state_from_vector (conventions.rotation_from_quaternion, which
    normalises the quaternion, and drake_to_paper_velocity) followed by plant.X_TB_from_world."""
    nrm = np.sqrt(x[0] ** 2 + x[1] ** 2 + x[2] ** 2 + x[3] ** 2)
    w, a, b, c = x[0] / nrm, x[1] / nrm, x[2] / nrm, x[3] / nrm
    R_WB[0, 0] = 1 - 2 * (b * b + c * c)
    R_WB[0, 1] = 2 * (a * b - w * c)
    R_WB[0, 2] = 2 * (a * c + w * b)
    R_WB[1, 0] = 2 * (a * b + w * c)
    R_WB[1, 1] = 1 - 2 * (a * a + c * c)
    R_WB[1, 2] = 2 * (b * c - w * a)
    R_WB[2, 0] = 2 * (a * c - w * b)
    R_WB[2, 1] = 2 * (b * c + w * a)
    R_WB[2, 2] = 1 - 2 * (a * a + b * b)
    o = 7 + n
    for i in range(3):
        p_WB[i] = x[4 + i]
        # v_b = R_WB^T v_WBo_W, w_b = R_WB^T w_WB_W
        v[i] = R_WB[0, i] * x[o + 3] + R_WB[1, i] * x[o + 4] + R_WB[2, i] * x[o + 5]
        v[3 + i] = R_WB[0, i] * x[o] + R_WB[1, i] * x[o + 1] + R_WB[2, i] * x[o + 2]
    for j in range(n):
        q[j] = x[7 + j]
        v[6 + j] = x[o + 6 + j]
    d0, d1, d2 = p_WB[0] - p_WT[0], p_WB[1] - p_WT[1], p_WB[2] - p_WT[2]
    for i in range(3):  # R_TB = R_WT^T R_WB, p_TB = R_WT^T (p_WB - p_WT)
        for j in range(3):
            R_TB[i, j] = R_WT[0, i] * R_WB[0, j] + R_WT[1, i] * R_WB[1, j] + R_WT[2, i] * R_WB[2, j]
        p_TB[i] = R_WT[0, i] * d0 + R_WT[1, i] * d1 + R_WT[2, i] * d2


@njit(cache=True)
def pose_to_port(R, p, out):
    """out = [p (3); R column-major (9)] (common.pose_to_port, into `out`)."""
    for i in range(3):
        out[i] = p[i]
        for j in range(3):
            out[3 + 3 * j + i] = R[i, j]


@njit(cache=True)
def rotation_from_port(x, offset, R):
    """R of the pose port vector x[offset:offset + 12] (common.pose_from_port), into a C-contiguous buffer."""
    for i in range(3):
        for j in range(3):
            R[i, j] = x[offset + 3 + 3 * j + i]


# ---------------------------------------------------------------------------------------------------------------
# The systems' whole evaluations, in one entry point (each further entry calling fast._run would add ~5-9 s to the
# first compilation): `mode` selects the system, `u` is its packed input, `y` its packed output (the output port's
# own storage), written. mi, mf, wf, wi: FastModel.kernel_args; z1, z2: empty 1-D and 2-D arrays (the unused
# arguments of fast._run, and of this function for the modes that take fewer); B3 (4 x 3 x 3) and b3 (4 x 3): 3x3
# and 3-vector buffers; q (n) and v (6 + n) buffers.
#   MODE_ESTIMATE (estimator): u = [q; qdot; ee_pose (12); ee_twist (6)], y = [h (6); v_n (r); nu_b (6)].
#   MODE_PD (baseline (49)): u as the estimator's, gains K, D; y = tau (n).
#   MODE_DECOUPLING: u = [q; qdot; ee_pose; ee_twist; h (6); v_n (r)], gains K, D, Dn; y = [tau; f_e; f_n; sigma_min].
#   MODE_EE_STATE (camera): u = Drake's plant state, the target pose R_WT, p_WT; y = [p_TE; R_TE col-major; nu_e].
#   MODE_TRUTH (truth monitor): u, R_WT, p_WT as the camera's; y = the signals of monitor.SIGNALS in their order
#     except base_rpy (y[14:17], left to the caller): p_WE - p_WT in W (3), its norm, the rotation vector of R_TE
#     (3), p_WB (3), quaternion of R_WB (4, w >= 0), [rpy (3)], h (6), v_n (r), sigma_min, nu_e (6).
# Returns fast._run's status and sigma_min (decoupling, truth; else 0).


@njit(cache=True)
def packed_into(mode, mi, mf, wf, wi, K, D, Dn, R_WT, p_WT, B3, b3, q, v, z1, z2, u, y):
    """The evaluation of one system (see above): as FastModel.estimate, .pd_torque, .decoupling_torque, .ee_state
    after state_in_target, and the truth monitor's quantities (L v, N v, J v, ...). (fast._run gets the runtime
    `mode`, never a constant: numba would type a constant as a literal and compile _run once more for each.)"""
    n, r = mi[1], mi[2]
    m = 2 * n
    if mode == MODE_EE_STATE:
        state_in_target(u, n, R_WT, p_WT, B3[0], b3[0], B3[1], b3[1], q, v)
        st, _, _ = _run(mode, mi, mf, wf, wi, q, z1, B3[1], b3[1], v, z1, z1, z2, z2, z2, b3[2], y[12:18],
                        z1, B3[2])
        pose_to_port(B3[2], b3[2], y)
        return st, 0.0
    if mode == MODE_TRUTH:
        state_in_target(u, n, R_WT, p_WT, B3[0], b3[0], B3[1], b3[1], q, v)
        o = 17  # h, v_n, then nu_e one entry later (sigma_min between)
        st, sig, _ = _run(mode, mi, mf, wf, wi, q, z1, B3[1], b3[1], v, z1, z1, z2, z2, z2, y[o:o + 12 + r], b3[2],
                          z1, B3[2])
        for i in range(5, -1, -1):
            y[o + 7 + r + i] = y[o + 6 + r + i]
        y[o + 6 + r] = sig
        RTE, pTE = B3[2], b3[2]
        e2 = 0.0
        for i in range(3):  # p_WE - p_WT = R_WT p_TE
            e = R_WT[i, 0] * pTE[0] + R_WT[i, 1] * pTE[1] + R_WT[i, 2] * pTE[2]
            y[i] = e
            e2 += e * e
            y[7 + i] = b3[0][i]
        y[3] = np.sqrt(e2)
        w, x1, x2, x3 = quaternion(RTE)  # rotation vector = axis * angle, angle = 2 atan2(|xyz|, w) in [0, pi]
        nv = np.sqrt(x1 * x1 + x2 * x2 + x3 * x3)
        f = 2.0 * np.arctan2(nv, w) / nv if nv > 0.0 else 0.0
        y[4], y[5], y[6] = f * x1, f * x2, f * x3
        y[10], y[11], y[12], y[13] = quaternion(B3[0])
        return st, sig
    R = B3[2]
    rotation_from_port(u, m, R)
    o = m + 18
    if mode == MODE_ESTIMATE:
        st, _, _ = _run(mode, mi, mf, wf, wi, u[0:n], u[n:m], R, u[m:m + 3], u[m + 12:o], z1, z1, z2, z2,
                        z2, y[0:6], y[6:6 + r], y[6 + r:12 + r], z2)
        return st, 0.0
    if mode == MODE_PD:
        st, _, _ = _run(mode, mi, mf, wf, wi, u[0:n], u[n:m], R, u[m:m + 3], u[m + 12:o], z1, z1, K, D, z2, y,
                        z1, z1, z2)
        return st, 0.0
    st, sig, _ = _run(mode, mi, mf, wf, wi, u[0:n], u[n:m], R, u[m:m + 3], u[m + 12:o], u[o:o + 6],
                      u[o + 6:o + 6 + r], K, D, Dn, y[0:n], y[n:n + 6], y[n + 6:n + 6 + r], z2)
    y[n + 6 + r] = sig
    return st, sig


def packed_arguments(mode: int, kernel_args: tuple, n: int, *, K=None, D=None, Dn=None, X_WT=None) -> tuple:
    """The arguments of packed_into before (u, y), allocated once per system: the mode, the FastModel's kernel_args,
    the gains (C-contiguous copies) or the target pose, and the buffers."""
    z1, z2 = np.zeros(0), np.zeros((0, 0))

    def mat(x):
        return z2 if x is None else np.ascontiguousarray(x, dtype=np.float64)

    R_WT = z2 if X_WT is None else np.ascontiguousarray(X_WT.rotation().matrix())
    p_WT = z1 if X_WT is None else np.ascontiguousarray(X_WT.translation())
    return (mode, *kernel_args, mat(K), mat(D), mat(Dn), R_WT, p_WT, np.empty((4, 3, 3)), np.empty((4, 3)),
            np.empty(n), np.empty(6 + n), z1, z2)
