"""Compiled glue of the systems (numba): each system's whole evaluation in one call (`packed_into`).

The systems' per-tick cost was dominated not by the dynamics kernels of ffdrake.fast but by the small numpy and
pydrake calls around them (the quaternion, the base twist in B, X_TB, the pose port layout, the argument checks
and the output arrays). These kernels do that work on preallocated buffers and write into the output port's own
storage, with the same formulas as the reference functions they replace (named in each docstring), so they agree
with them to rounding (tests/test_fast.py: bit for bit with the FastModel methods). Where each quantity sits in the
packed input u and output y is data: offsets from ffdrake.layouts (`input_offsets`, `output_offsets`). Like
ffdrake.fast, they are @njit(cache=True): compiled once per machine (cached in ffdrake/systems/__pycache__).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ffdrake import layouts
from ffdrake.fast import MODE_EE_STATE, MODE_ESTIMATE, MODE_PD, MODE_TRUTH, evaluate
from ffdrake.fast.rotations import quaternion, rotation_from_quaternion

# The quantities the kernels read from u, in the order of `input_offsets`: the measurements (and the momentum of
# the laws), or Drake's plant state.
MEASURED = ("q", "qdot", "p_TE", "R_TE", "nu_e", "h", "v_n")
STATE = ("base_quaternion", "base_position", "q", "base_angular_velocity", "base_linear_velocity", "qdot")
# and what they write into y, in the order of `output_offsets`: the output layout's fields, the pose split.
CAMERA = ("p_TE", "R_TE", "ee_twist")
IN_Q, IN_QDOT, IN_P_TE, IN_R_TE, IN_NU_E, IN_H, IN_V_N = range(len(MEASURED))
X_QUAT, X_P_WB, X_Q, X_W_WB, X_V_WB, X_QDOT = range(len(STATE))
_TRUTH = layouts.truth(0).names
(T_ERR, T_NORM, T_ROT, T_P_WB, T_QUAT, T_H, T_V_N, T_SIGMA, T_NU_E) = (
    _TRUTH.index(name) for name in ("ee_position_error", "ee_position_error_norm", "ee_orientation_error",
                                    "base_position", "base_quaternion", "h_true", "v_n_true", "sigma_min",
                                    "nu_e_true"))
E_P, E_R, E_TWIST = range(len(CAMERA))
O_H, O_V_N, O_NU_B = (layouts.estimator_outputs(0).names.index(name) for name in ("h", "v_n", "nu_b"))
O_TAU, O_F_E, O_F_N, O_SIGMA = (layouts.law_outputs(0, 0).names.index(name) for name in ("tau", "f_e", "f_n",
                                                                                          "sigma_min"))


def input_offsets(layout: layouts.Layout) -> np.ndarray:
    """Where the kernels find MEASURED (for a layout of measurements) or STATE (for Drake's plant state) in u."""
    if "ee_pose" not in layout.names:
        return layout.starts(*STATE)
    k = layout.start("ee_pose")
    first = {"p_TE": k + layouts.POSE.start("position"), "R_TE": k + layouts.POSE.start("rotation"),
             "nu_e": layout.start("ee_twist")}
    return np.array([first[name] if name in first else layout.start(name) if name in layout.names else -1
                     for name in MEASURED], dtype=np.int64)


def output_offsets(layout: layouts.Layout) -> np.ndarray:
    """Where the kernels write each field of `layout` in y (the camera's pose split into CAMERA)."""
    if layout == layouts.CAMERA:
        k = layout.start("ee_pose")
        return np.array([k + layouts.POSE.start("position"), k + layouts.POSE.start("rotation"),
                         layout.start("ee_twist")], dtype=np.int64)
    return layout.starts()


@njit(cache=True)
def state_in_target(x, at, n, R_WT, p_WT, R_WB, p_WB, R_TB, p_TB, q, v):
    """Drake's plant state x (fields at x[at[X_...]]) -> the base pose in W (R_WB, p_WB), in the target frame T
    (R_TB, p_TB), q, and the paper's v = [v_b; w_b; qdot] (base body twist in B), into the given buffers. As
    plant.paper_state_from_vector (conventions.rotation_from_quaternion, which normalises the quaternion, and
    drake_to_paper_velocity) followed by plant.X_TB_from_world."""
    s = at[X_QUAT]
    rotation_from_quaternion(x[s:s + 4], R_WB)
    sp, sw, sv = at[X_P_WB], at[X_W_WB], at[X_V_WB]
    for i in range(3):
        p_WB[i] = x[sp + i]
        # v_b = R_WB^T v_WBo_W, w_b = R_WB^T w_WB_W
        v[i] = R_WB[0, i] * x[sv] + R_WB[1, i] * x[sv + 1] + R_WB[2, i] * x[sv + 2]
        v[3 + i] = R_WB[0, i] * x[sw] + R_WB[1, i] * x[sw + 1] + R_WB[2, i] * x[sw + 2]
    sq, sqd = at[X_Q], at[X_QDOT]
    for j in range(n):
        q[j] = x[sq + j]
        v[6 + j] = x[sqd + j]
    d0, d1, d2 = p_WB[0] - p_WT[0], p_WB[1] - p_WT[1], p_WB[2] - p_WT[2]
    for i in range(3):  # R_TB = R_WT^T R_WB, p_TB = R_WT^T (p_WB - p_WT)
        for j in range(3):
            R_TB[i, j] = R_WT[0, i] * R_WB[0, j] + R_WT[1, i] * R_WB[1, j] + R_WT[2, i] * R_WB[2, j]
        p_TB[i] = R_WT[0, i] * d0 + R_WT[1, i] * d1 + R_WT[2, i] * d2


@njit(cache=True)
def pose_to_port(R, p, out, ip, iR):
    """out[ip:ip + 3] = p, out[iR:iR + 9] = R column-major (common.pose_to_port, into `out`)."""
    for i in range(3):
        out[ip + i] = p[i]
        for j in range(3):
            out[iR + 3 * j + i] = R[i, j]


@njit(cache=True)
def rotation_from_port(x, iR, R):
    """R of the column-major x[iR:iR + 9] (common.pose_from_port), into a C-contiguous buffer."""
    for i in range(3):
        for j in range(3):
            R[i, j] = x[iR + 3 * j + i]


# ---------------------------------------------------------------------------------------------------------------
# The systems' whole evaluations, in one entry point (each further entry calling fast.evaluate would add ~5-9 s to
# the first compilation): `mode` selects the system, `u` is its packed input, `y` its packed output (the output
# port's own storage), written; at = [u_at; y_at] says where each quantity is (input_offsets, output_offsets). mi, mf,
# wf, wi: FastModel.kernel_args; z1, z2: empty 1-D and 2-D arrays (the unused arguments of fast.evaluate, and of
# this function for the modes that take fewer); B3 (3 x 3 x 3) and b3 (3 x 3): 3x3 and 3-vector buffers; q (n) and
# v (6 + n) buffers.
#   MODE_ESTIMATE (estimator): u = the measurements, y = [h; v_n; nu_b] (layouts.estimator_outputs).
#   MODE_PD (baseline (49)): u = the measurements, gains K, D; y = tau.
#   MODE_DECOUPLING: u = the measurements and the momentum, gains K, D, Dn; y = layouts.law_outputs.
#   MODE_EE_STATE (camera): u = Drake's plant state, the target pose R_WT, p_WT; y = layouts.CAMERA.
#   MODE_TRUTH (truth monitor): u, R_WT, p_WT as the camera's; y = the signals of layouts.truth except base_rpy
#     (left to the caller).
# Returns fast.evaluate's status and sigma_min (decoupling, truth; else 0).


@njit(cache=True)
def packed_into(mode, mi, mf, wf, wi, K, D, Dn, R_WT, p_WT, B3, b3, q, v, z1, z2, at, u, y):
    """The evaluation of one system (see above): as FastModel.estimate, .pd_torque, .decoupling_torque, .ee_state
    after state_in_target, and the truth monitor's quantities (L v, N v, J v, ...). (fast.evaluate gets the
    runtime `mode`, never a constant: numba would type a constant as a literal and compile it once more for
    each.)"""
    n, r = mi[1], mi[2]
    u_at, y_at = at[0], at[1]
    if mode == MODE_EE_STATE:
        state_in_target(u, u_at, n, R_WT, p_WT, B3[0], b3[0], B3[1], b3[1], q, v)
        k = y_at[E_TWIST]
        st, _ = evaluate(mode, mi, mf, wf, wi, q, z1, v, B3[1], b3[1], B3[2], b3[2], y[k:k + 6], z1, z1, z2, z2, z2,
                         z1, z1, z1, z1, z1)
        pose_to_port(B3[2], b3[2], y, y_at[E_P], y_at[E_R])
        return st, 0.0
    if mode == MODE_TRUTH:
        state_in_target(u, u_at, n, R_WT, p_WT, B3[0], b3[0], B3[1], b3[1], q, v)
        kh, kv, ke = y_at[T_H], y_at[T_V_N], y_at[T_NU_E]
        st, sig = evaluate(mode, mi, mf, wf, wi, q, z1, v, B3[1], b3[1], B3[2], b3[2], y[ke:ke + 6], y[kh:kh + 6],
                           y[kv:kv + r], z2, z2, z2, z1, z1, z1, z1, z1)
        y[y_at[T_SIGMA]] = sig
        RTE, pTE = B3[2], b3[2]
        ke, kp = y_at[T_ERR], y_at[T_P_WB]
        e2 = 0.0
        for i in range(3):  # p_WE - p_WT = R_WT p_TE
            e = R_WT[i, 0] * pTE[0] + R_WT[i, 1] * pTE[1] + R_WT[i, 2] * pTE[2]
            y[ke + i] = e
            e2 += e * e
            y[kp + i] = b3[0][i]
        y[y_at[T_NORM]] = np.sqrt(e2)
        w, x1, x2, x3 = quaternion(RTE)  # rotation vector = axis * angle, angle = 2 atan2(|xyz|, w) in [0, pi]
        nv = np.sqrt(x1 * x1 + x2 * x2 + x3 * x3)
        f = 2.0 * np.arctan2(nv, w) / nv if nv > 0.0 else 0.0
        k = y_at[T_ROT]
        y[k], y[k + 1], y[k + 2] = f * x1, f * x2, f * x3
        k = y_at[T_QUAT]
        y[k], y[k + 1], y[k + 2], y[k + 3] = quaternion(B3[0])
        return st, sig
    R = B3[2]
    rotation_from_port(u, u_at[IN_R_TE], R)
    iq, iqd, ip, ie = u_at[IN_Q], u_at[IN_QDOT], u_at[IN_P_TE], u_at[IN_NU_E]
    qm, qdm, pm, num = u[iq:iq + n], u[iqd:iqd + n], u[ip:ip + 3], u[ie:ie + 6]
    if mode == MODE_ESTIMATE:
        kh, kv, kb = y_at[O_H], y_at[O_V_N], y_at[O_NU_B]
        st, _ = evaluate(mode, mi, mf, wf, wi, qm, qdm, z1, z2, z1, R, pm, num, y[kh:kh + 6], y[kv:kv + r], z2, z2,
                         z2, z1, z1, z1, y[kb:kb + 6], z1)
        return st, 0.0
    if mode == MODE_PD:
        k = y_at[O_TAU]
        st, _ = evaluate(mode, mi, mf, wf, wi, qm, qdm, z1, z2, z1, R, pm, num, z1, z1, K, D, z2, y[k:k + n], z1, z1,
                         z1, z1)
        return st, 0.0
    ih, iv = u_at[IN_H], u_at[IN_V_N]
    kt, ke, kn = y_at[O_TAU], y_at[O_F_E], y_at[O_F_N]
    # the runtime `mode` (MODE_DECOUPLING here), never the constant: numba would type it as a literal and compile
    # the entry point once more
    st, sig = evaluate(mode, mi, mf, wf, wi, qm, qdm, z1, z2, z1, R, pm, num, u[ih:ih + 6], u[iv:iv + r],
                       K, D, Dn, y[kt:kt + n], y[ke:ke + 6], y[kn:kn + r], z1, z1)
    y[y_at[O_SIGMA]] = sig
    return st, sig


def packed_arguments(mode: int, kernel_args: tuple, n: int, inputs: layouts.Layout, outputs: layouts.Layout, *,
                     K=None, D=None, Dn=None, X_WT=None) -> tuple:
    """The arguments of packed_into before (u, y), allocated once per system: the mode, the FastModel's kernel_args,
    the gains (C-contiguous copies) or the target pose (a RigidTransform, copied; or (R_WT, p_WT), C-contiguous
    arrays used as they are, for a T that moves: the caller writes them before each call), the buffers and the
    offsets of the system's input and output layouts."""
    z1, z2 = np.zeros(0), np.zeros((0, 0))

    def mat(x):
        return z2 if x is None else np.ascontiguousarray(x, dtype=np.float64)

    if isinstance(X_WT, tuple):
        R_WT, p_WT = X_WT
        if not (R_WT.flags.c_contiguous and p_WT.flags.c_contiguous):
            raise ValueError("packed_arguments: give X_WT's arrays C-contiguous (they are used as they are).")
    else:
        R_WT = z2 if X_WT is None else np.ascontiguousarray(X_WT.rotation().matrix())
        p_WT = z1 if X_WT is None else np.ascontiguousarray(X_WT.translation())
    u_at, y_at = input_offsets(inputs), output_offsets(outputs)
    at = np.full((2, max(len(u_at), len(y_at))), -1, dtype=np.int64)
    at[0, :len(u_at)], at[1, :len(y_at)] = u_at, y_at
    return (mode, *kernel_args, mat(K), mat(D), mat(Dn), R_WT, p_WT, np.empty((3, 3, 3)), np.empty((3, 3)),
            np.empty(n), np.empty(6 + n), z1, z2, at)
