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
def pose_from_port(x, R, p):
    """(R, p) of a pose port vector (common.pose_from_port), into C-contiguous buffers."""
    for i in range(3):
        p[i] = x[i]
        for j in range(3):
            R[i, j] = x[3 + 3 * j + i]


@njit(cache=True)
def rotation_from_port(x, offset, R):
    """R of the pose port vector x[offset:offset + 12] (common.pose_from_port), into a C-contiguous buffer."""
    for i in range(3):
        for j in range(3):
            R[i, j] = x[offset + 3 + 3 * j + i]


@njit(cache=True)
def camera_output(R, p, nu, y):
    """y = [p (3); R column-major (9); nu (6)]: the camera's ee_pose and ee_twist, concatenated."""
    for i in range(3):
        y[i] = p[i]
        for j in range(3):
            y[3 + 3 * j + i] = R[i, j]
    for i in range(6):
        y[12 + i] = nu[i]
