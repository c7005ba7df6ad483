"""Compiled glue of the systems (numba): what each system does around the FastModel calls, in one call each.

The systems' per-tick cost was dominated not by the dynamics kernels of ffdrake.fast but by ~50 small numpy and
pydrake calls around them (the quaternion, the base twist in B, X_TB, the pose port layout). These kernels do that
work on preallocated buffers, with the same formulas as the reference functions they replace (named in each
docstring), so they agree with them to rounding. Like ffdrake.fast, they are @njit(cache=True): compiled once per
machine (cached in ffdrake/systems/__pycache__).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ffdrake.fast import MODE_DECOUPLING, MODE_EE_STATE, MODE_ESTIMATE, MODE_PD, _run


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
# The systems' whole evaluations: the packed input vector u in, the packed output vector y (the output port's own
# storage) written, one call each. `k` is FastModel.kernel_args (its packed model and work arrays); z1 and z2 are
# empty 1-D and 2-D arrays for the unused arguments of fast._run; R is a 3 x 3 buffer for the measured R_TE.
# u = [q (n); qdot (n); ee_pose (12); ee_twist (6); h (6); v_n (r)] (common.measurement_input_sizes and the laws'
# momentum inputs). Each returns fast._run's status (and sigma_min).


@njit(cache=True)
def estimator_into(mi, mf, wf, wi, u, R, z1, z2, y):
    """y = [h (6); v_n (r); nu_b (6)] of FastModel.estimate on the measurements in u."""
    n, r = mi[1], mi[2]
    m = 2 * n
    rotation_from_port(u, m, R)
    st, _, _ = _run(MODE_ESTIMATE, mi, mf, wf, wi, u[0:n], u[n:m], R, u[m:m + 3], u[m + 12:m + 18], z1, z1, z2, z2,
                    z2, y[0:6], y[6:6 + r], y[6 + r:12 + r], z2)
    return st


@njit(cache=True)
def decoupling_into(mi, mf, wf, wi, u, K, D, Dn, R, z2, y):
    """y = [tau (n); f_e (6); f_n (r); sigma_min] of FastModel.decoupling_torque on the inputs in u."""
    n, r = mi[1], mi[2]
    m = 2 * n
    o = m + 18
    rotation_from_port(u, m, R)
    st, sig, _ = _run(MODE_DECOUPLING, mi, mf, wf, wi, u[0:n], u[n:m], R, u[m:m + 3], u[m + 12:m + 18], u[o:o + 6],
                      u[o + 6:o + 6 + r], K, D, Dn, y[0:n], y[n:n + 6], y[n + 6:n + 6 + r], z2)
    y[n + 6 + r] = sig
    return st, sig


@njit(cache=True)
def pd_into(mi, mf, wf, wi, u, K, D, R, z1, z2, y):
    """y = tau (n) of FastModel.pd_torque on the measurements in u."""
    n = mi[1]
    m = 2 * n
    rotation_from_port(u, m, R)
    st, _, _ = _run(MODE_PD, mi, mf, wf, wi, u[0:n], u[n:m], R, u[m:m + 3], u[m + 12:m + 18], z1, z1, K, D, z2, y,
                    z1, z1, z2)
    return st


@njit(cache=True)
def camera_into(mi, mf, wf, wi, x, R_WT, p_WT, B3, b3, q, v, z1, z2, y):
    """y = [p_TE (3); R_TE column-major (9); nu_e (6)] at Drake's plant state x (state_in_target, then
    FastModel.ee_state). B3: 4 x 3 x 3 and b3: 4 x 3 buffers (R_WB, R_TB, R_TE and p_WB, p_TB, p_TE, nu_e)."""
    n = mi[1]
    state_in_target(x, n, R_WT, p_WT, B3[0], b3[0], B3[1], b3[1], q, v)
    nu = y[12:18]
    st, _, _ = _run(MODE_EE_STATE, mi, mf, wf, wi, q, z1, B3[1], b3[1], v, z1, z1, z2, z2, z2, b3[2], nu, z1,
                    B3[2])
    pose_to_port(B3[2], b3[2], y)
    return st
