"""The grasp's numeric core as numba kernels: the gripper's spring-damper joint about X_EG0 and its closing check
from E's and G's frames (references: ffdrake.gripper's grasp_wrench, relative_motion, within_tolerances,
rotation_vector), those frames from Drake's plant state (robot and target; reference: Drake's body poses and
velocities), and the changes of frame between the fixed T and the grasp frame G (references: ffdrake.grasp_frames).

The gripper's kernels follow ffdrake.gripper: Drake's conventions, angular first, in W (a frame F's V_WF = [w_WF;
v_WFo] in W, Drake's SpatialVelocity.get_coeffs()); only the robot's kinematics inside grasp_frames use the paper's
(v = [v_b; w_b; qdot], the base body twist and the EE twist linear first, in their body frames). The frame changes
follow ffdrake.grasp_frames: paper order, linear first, body frames. Poses in and out are pose ports
(layouts.POSE: [p; R column-major]). Each kernel writes its outputs into `y` and its intermediates into a work
array `w` (WORK_SIZE, or gripper_work_size(n) for gripper_into; allocated once by its system): nothing is
allocated in a call.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ffdrake import layouts
from ffdrake.fast.entry import evaluate
from ffdrake.fast.rotations import quaternion, rotation_from_quaternion

# The gripper's constants (gripper_data): E's and G's frames on their bodies (R_BF row-major, p_BF), the joint's
# gains and the closing tolerances (gripper.GripperSettings).
GRIPPER_DATA = layouts.Layout((("R_BE", 9), ("p_BE", 3), ("R_BG", 9), ("p_BG", 3), ("k_t", 1), ("k_r", 1),
                               ("d_t", 1), ("d_r", 1), ("position_m", 1), ("angle_rad", 1),
                               ("angular_velocity_rad_s", 1), ("linear_velocity_m_s", 1)))
# grasp_joint's output: the joint's wrench on G's body ([t; f] in W, at P), P in E's and G's body frames and the
# wrench a wrist sensor at E reads ([f; t about Eo] in E).
JOINT_OUT = layouts.Layout((("F_G", 6), ("p_EbP", 3), ("p_GbP", 3), ("F_E", 6)))
# grasp_check's output: G's pose in E (a pose port), G's motion relative to E's body ([w; v] in W) and whether they
# are within the closing tolerances (1) or not (0).
CHECK_OUT = layouts.Layout((("pose", layouts.POSE.size), ("twist", 6), ("within", 1)))
# frame_change's constants (frame_change_data): X_WT (R_WT row-major, p_WT) and the change's kind.
FRAME_DATA = layouts.Layout((("R_WT", 9), ("p_WT", 3), ("to_target", 1), ("twist", 1), ("momentum", 1)))
WORK_SIZE = 96  # entries of a kernel's work array `w` (frame_change, grasp_from_ee, grasp_joint, grasp_check)
# E's and G's frames (grasp_frames' output, grasp_joint's and grasp_check's input): R_WF row-major, p_WFo and V_WF =
# [w_WF; v_WFo] in W.
FRAMES = layouts.Layout((("R_WE", 9), ("p_WE", 3), ("V_WE", 6), ("R_WG", 9), ("p_WG", 3), ("V_WG", 6)))
# The fields of Drake's plant state (layouts.plant_state_with_target) grasp_frames reads, in the order of its `at`.
PLANT_STATE = ("base_quaternion", "base_position", "q", "base_angular_velocity", "base_linear_velocity", "qdot",
               "target_quaternion", "target_position", "target_angular_velocity", "target_linear_velocity")
# gripper_into's modes: the joint (JOINT_OUT), the closing check (CHECK_OUT), the frames alone (FRAMES).
MODE_JOINT, MODE_CHECK, MODE_FRAMES = range(3)

_PP, _PR, _POSE_SIZE = layouts.POSE.start("position"), layouts.POSE.start("rotation"), layouts.POSE.size
_RBE, _PBE, _RBG, _PBG, _KT, _KR, _DT, _DR, _TP, _TA, _TW, _TV = (
    GRIPPER_DATA.start(k) for k in GRIPPER_DATA.names)
_FG, _PEB, _PGB, _FE = (JOINT_OUT.start(k) for k in JOINT_OUT.names)
_CPOSE, _CTWIST, _CWITHIN = (CHECK_OUT.start(k) for k in CHECK_OUT.names)
_RWT, _PWT, _TOT, _TWIST, _MOMENTUM = (FRAME_DATA.start(k) for k in FRAME_DATA.names)
_S_POSE = layouts.GRIPPER_STATUS.start("pose_at_close")
_FRE, _FPE, _FVE, _FRG, _FPG, _FVG = (FRAMES.start(k) for k in FRAMES.names)
_FSIZE = FRAMES.size
_XBQ, _XBP, _XQ, _XBW, _XBV, _XQD, _XTQ, _XTP, _XTW, _XTV = range(len(PLANT_STATE))


def gripper_work_size(n: int) -> int:
    """The entries of gripper_into's work array for a robot of n joints: FRAMES, then the larger of grasp_joint's
    54 and grasp_frames' 36 + 2 n."""
    return _FSIZE + max(54, 36 + 2 * n)


def gripper_data(R_BE: np.ndarray, p_BE: np.ndarray, R_BG: np.ndarray, p_BG: np.ndarray, settings) -> np.ndarray:
    """The GRIPPER_DATA of E's frame (R_BE, p_BE) on its body, G's (R_BG, p_BG) on its body and the
    gripper.GripperSettings `settings`."""
    c = np.empty(GRIPPER_DATA.size)
    at = GRIPPER_DATA.slices
    for name, x in (("R_BE", R_BE), ("p_BE", p_BE), ("R_BG", R_BG), ("p_BG", p_BG)):
        c[at[name]] = np.asarray(x, dtype=float).ravel()
    for name in GRIPPER_DATA.names[4:]:
        c[at[name]] = getattr(settings, name)
    return c


def frame_change_data(R_WT: np.ndarray, p_WT: np.ndarray, *, to_target: bool, twist: bool,
                      momentum: bool) -> np.ndarray:
    """The FRAME_DATA of X_WT and of a change to T (`to_target`) or to G moving E's twist and/or the momentum."""
    return np.concatenate([np.asarray(R_WT, dtype=float).ravel(), p_WT, [float(to_target), float(twist),
                                                                         float(momentum)]])


# ---------------------------------------------------------------------------------------------------------------
# Small products (3-vectors and 3x3 matrices; every output distinct from its inputs).


@njit(cache=True, inline="always")
def _mm(A, B, out):
    """out = A B."""
    for i in range(3):
        for j in range(3):
            out[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]


@njit(cache=True, inline="always")
def _tm(A, B, out):
    """out = A^T B."""
    for i in range(3):
        for j in range(3):
            out[i, j] = A[0, i] * B[0, j] + A[1, i] * B[1, j] + A[2, i] * B[2, j]


@njit(cache=True, inline="always")
def _mt(A, B, out):
    """out = A B^T."""
    for i in range(3):
        for j in range(3):
            out[i, j] = A[i, 0] * B[j, 0] + A[i, 1] * B[j, 1] + A[i, 2] * B[j, 2]


@njit(cache=True, inline="always")
def _mv(A, x, out):
    """out = A x."""
    for i in range(3):
        out[i] = A[i, 0] * x[0] + A[i, 1] * x[1] + A[i, 2] * x[2]


@njit(cache=True, inline="always")
def _tv(A, x, out):
    """out = A^T x."""
    for i in range(3):
        out[i] = A[0, i] * x[0] + A[1, i] * x[1] + A[2, i] * x[2]


@njit(cache=True, inline="always")
def _cross(a, b, out):
    """out = a x b (conventions.cross)."""
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@njit(cache=True, inline="always")
def _norm(x):
    return math.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2])


@njit(cache=True)
def rotation_vector(R, out):
    """out <- the rotation vector theta a of R, 0 <= theta <= pi (gripper.rotation_vector): 2 atan2(|xyz|, w)
    xyz / |xyz| of R's unit quaternion with w >= 0 (fast.rotations.quaternion, Drake's ToQuaternion)."""
    w, x, y, z = quaternion(R)
    s = math.sqrt(x * x + y * y + z * z)
    f = 2.0 * math.atan2(s, w) / s if s > 1e-12 else 2.0 / w
    out[0], out[1], out[2] = f * x, f * y, f * z


@njit(cache=True, inline="always")
def _read_pose(x, R, p):
    """(R, p) <- the pose port x (layouts.POSE)."""
    for i in range(3):
        p[i] = x[_PP + i]
        for j in range(3):
            R[i, j] = x[_PR + i + 3 * j]


@njit(cache=True, inline="always")
def _write_pose(R, p, y, k):
    """y[k:k + POSE.size] <- the pose port of (R, p)."""
    for i in range(3):
        y[k + _PP + i] = p[i]
        for j in range(3):
            y[k + _PR + i + 3 * j] = R[i, j]


# ---------------------------------------------------------------------------------------------------------------
# The gripper (Drake's conventions, angular first, in W).


@njit(cache=True, inline="always")
def _in_frame(R_WF, p_WF, c, kR, kp, p_W, d, e, y, k):
    """y[k:k + 3] <- p_BP = R_BF p_FP + p_BF, the point p_W in the body frame of B, F a frame fixed on B at X_WF
    (p_FP = R_WF^T (p_W - p_WF); R_BF = c[kR:kR + 9] row-major, p_BF = c[kp:kp + 3]); d, e scratch."""
    for i in range(3):
        d[i] = p_W[i] - p_WF[i]
    _tv(R_WF, d, e)
    for i in range(3):
        y[k + i] = c[kR + 3 * i] * e[0] + c[kR + 3 * i + 1] * e[1] + c[kR + 3 * i + 2] * e[2] + c[kp + i]


@njit(cache=True)
def grasp_joint(F, s, c, w, y):
    """y <- JOINT_OUT of the closed gripper's joint (gripper.grasp_wrench at E and G, X_EG0 from the gripper's state
    s, layouts.GRIPPER_STATUS), from E's and G's frames F (FRAMES: poses and V_WF = [w_WF; v_WFo] in W); c =
    GRIPPER_DATA (the bodies' frames B of E and G: P in each body frame).

    With X_WG0 = X_WE X_EG0, r = p_WGo - p_WG0o, theta the rotation vector of R_G0G (in W) and P = G0o + r / 2:
    F_G = [-k_r theta - d_r (w_WG - w_WE); -k_t r - d_t u], u the velocity of G's body's point at P minus that of
    E's body's. E's wrist reads [R_WE^T f_E; R_WE^T (t_E)] with f_E = -f, t_E = -t + (p_WP - p_WE) x f_E."""
    R_WE, p_WE, V_WE = F[_FRE:_FRE + 9].reshape((3, 3)), F[_FPE:_FPE + 3], F[_FVE:_FVE + 6]
    R_WG, p_WG, V_WG = F[_FRG:_FRG + 9].reshape((3, 3)), F[_FPG:_FPG + 3], F[_FVG:_FVG + 6]
    R_EG0, p_EG0 = w[0:9].reshape((3, 3)), w[9:12]
    R_WG0, p_WG0 = w[12:21].reshape((3, 3)), w[21:24]
    R_G0G, a, theta = w[24:33].reshape((3, 3)), w[33:36], w[36:39]
    r, p_WP, d, e, u = w[39:42], w[42:45], w[45:48], w[48:51], w[51:54]
    _read_pose(s[_S_POSE:_S_POSE + _POSE_SIZE], R_EG0, p_EG0)
    _mm(R_WE, R_EG0, R_WG0)
    _mv(R_WE, p_EG0, p_WG0)
    for i in range(3):
        p_WG0[i] += p_WE[i]
        r[i] = p_WG[i] - p_WG0[i]
        p_WP[i] = p_WG0[i] + 0.5 * r[i]
    _tm(R_WG0, R_WG, R_G0G)
    rotation_vector(R_G0G, a)
    _mv(R_WG0, a, theta)
    for i in range(3):
        d[i] = p_WP[i] - p_WG[i]
    _cross(V_WG[0:3], d, u)
    for i in range(3):
        d[i] = p_WP[i] - p_WE[i]
    _cross(V_WE[0:3], d, e)
    k_t, k_r, d_t, d_r = c[_KT], c[_KR], c[_DT], c[_DR]
    for i in range(3):
        u[i] = V_WG[3 + i] + u[i] - V_WE[3 + i] - e[i]
        y[_FG + i] = -k_r * theta[i] - d_r * (V_WG[i] - V_WE[i])
        y[_FG + 3 + i] = -k_t * r[i] - d_t * u[i]
    _in_frame(R_WE, p_WE, c, _RBE, _PBE, p_WP, d, e, y, _PEB)
    _in_frame(R_WG, p_WG, c, _RBG, _PBG, p_WP, d, e, y, _PGB)
    # the wrist's reading: f_E = -f and t_E = -t + (p_WP - p_WE) x f_E, in E
    for i in range(3):
        e[i] = -y[_FG + 3 + i]
        d[i] = p_WP[i] - p_WE[i]
    _cross(d, e, u)
    for i in range(3):
        u[i] = -y[_FG + i] + u[i]
    _tv(R_WE, e, y[_FE:_FE + 3])
    _tv(R_WE, u, y[_FE + 3:_FE + 6])


@njit(cache=True)
def grasp_check(F, c, w, y):
    """y <- CHECK_OUT: G's pose in E (R_EG = R_WE^T R_WG, p_EG = R_WE^T (p_WGo - p_WEo)), G's motion relative to
    E's body V_rel = [w_WG - w_WE; v_WGo - v_WEo - w_WE x (p_WGo - p_WEo)] in W (gripper.relative_motion) and
    whether |p_EG|, the angle of R_EG, |w_rel| and |v_rel| are each within its tolerance of c = GRIPPER_DATA
    (gripper.within_tolerances), from E's and G's frames F (FRAMES: poses and V_WF = [w_WF; v_WFo] in W)."""
    R_WE, p_WE, V_WE = F[_FRE:_FRE + 9].reshape((3, 3)), F[_FPE:_FPE + 3], F[_FVE:_FVE + 6]
    R_WG, p_WG, V_WG = F[_FRG:_FRG + 9].reshape((3, 3)), F[_FPG:_FPG + 3], F[_FVG:_FVG + 6]
    R_EG, p_EG, r, e, a = w[0:9].reshape((3, 3)), w[9:12], w[12:15], w[15:18], w[18:21]
    for i in range(3):
        r[i] = p_WG[i] - p_WE[i]
    _tm(R_WE, R_WG, R_EG)
    _tv(R_WE, r, p_EG)
    _write_pose(R_EG, p_EG, y, _CPOSE)
    _cross(V_WE[0:3], r, e)
    for i in range(3):
        y[_CTWIST + i] = V_WG[i] - V_WE[i]
        y[_CTWIST + 3 + i] = V_WG[3 + i] - V_WE[3 + i] - e[i]
    rotation_vector(R_EG, a)
    within = (_norm(p_EG) <= c[_TP] and _norm(a) <= c[_TA] and _norm(y[_CTWIST:_CTWIST + 3]) <= c[_TW]
              and _norm(y[_CTWIST + 3:_CTWIST + 6]) <= c[_TV])
    y[_CWITHIN] = 1.0 if within else 0.0


@njit(cache=True)
def grasp_frames(fmode, at, mi, mf, wf, wi, c, w, x, F):
    """F <- FRAMES: E's and G's frames (poses, V_WF = [w_WF; v_WFo] in W) from Drake's plant state x (robot and
    target; the first entry of each field of PLANT_STATE at x[at[k]]); w scratch (36 + 2 n entries).

    E by the robot's compiled kinematics (fast.entry.evaluate in mode `fmode` = MODE_EE_STATE with the base at X_WB
    in place of X_TB: T = W; mi, mf, wf, wi = FastModel.kernel_args): R_WB of the base quaternion (normalised, as
    Drake's), the paper's v = [v_b; w_b; qdot] with the base twist in B (v_b = R_WB^T v_WBo_W, w_b = R_WB^T
    w_WB_W), then from E's twist nu_e = [v_e; w_e] in E, Drake's V_WE = [R_WE w_e; R_WE v_e]. G from the target's
    free-body state (quaternion, p_WTo, w_WT and v_WTo in W) and X_TG = (R_BG, p_BG) of c: R_WG = R_WT R_TG,
    p_WG = p_WTo + R_WT p_TG, V_WG = [w_WT; v_WTo + w_WT x (p_WG - p_WTo)]."""
    n = mi[1]
    R_WB, R_WT, p_WB, d, nu_e = w[0:9].reshape((3, 3)), w[9:18].reshape((3, 3)), w[18:21], w[21:24], w[24:30]
    q, v = w[30:30 + n], w[30 + n:36 + 2 * n]
    z1 = w[0:0]
    z2 = z1.reshape((0, 0))
    k = at[_XBQ]
    rotation_from_quaternion(x[k:k + 4], R_WB)
    kp, kw, kv, kq, kd = at[_XBP], at[_XBW], at[_XBV], at[_XQ], at[_XQD]
    p_WB[:] = x[kp:kp + 3]
    _tv(R_WB, x[kv:kv + 3], v[0:3])  # v_b = R_WB^T v_WBo_W
    _tv(R_WB, x[kw:kw + 3], v[3:6])  # w_b = R_WB^T w_WB_W
    q[:] = x[kq:kq + n]
    v[6:] = x[kd:kd + n]
    R_WE, p_WE, V_WE = F[_FRE:_FRE + 9].reshape((3, 3)), F[_FPE:_FPE + 3], F[_FVE:_FVE + 6]
    evaluate(fmode, mi, mf, wf, wi, q, z1, v, R_WB, p_WB, R_WE, p_WE, nu_e, z1, z1, z2, z2, z2, z1, z1, z1, z1, z1)
    _mv(R_WE, nu_e[3:6], V_WE[0:3])
    _mv(R_WE, nu_e[0:3], V_WE[3:6])
    k = at[_XTQ]
    rotation_from_quaternion(x[k:k + 4], R_WT)
    kp, kw, kv = at[_XTP], at[_XTW], at[_XTV]
    R_WG, p_WG, V_WG = F[_FRG:_FRG + 9].reshape((3, 3)), F[_FPG:_FPG + 3], F[_FVG:_FVG + 6]
    for i in range(3):
        for j in range(3):
            R_WG[i, j] = R_WT[i, 0] * c[_RBG + j] + R_WT[i, 1] * c[_RBG + 3 + j] + R_WT[i, 2] * c[_RBG + 6 + j]
        p_WG[i] = x[kp + i] + (R_WT[i, 0] * c[_PBG] + R_WT[i, 1] * c[_PBG + 1] + R_WT[i, 2] * c[_PBG + 2])
    for i in range(3):
        d[i] = p_WG[i] - x[kp + i]
    _cross(x[kw:kw + 3], d, V_WG[3:6])
    for i in range(3):
        V_WG[i] = x[kw + i]
        V_WG[3 + i] += x[kv + i]


@njit(cache=True)
def gripper_into(mode, fmode, at, mi, mf, wf, wi, c, w, x, s, y):
    """The gripper's evaluation at Drake's plant state x in one call: E's and G's frames (grasp_frames, into
    w[0:FRAMES.size]), then by `mode` y <- JOINT_OUT (MODE_JOINT: grasp_joint with the gripper's state s),
    CHECK_OUT (MODE_CHECK: grasp_check; s unused) or FRAMES (MODE_FRAMES). w: gripper_work_size(n) entries."""
    F = w[0:_FSIZE]
    grasp_frames(fmode, at, mi, mf, wf, wi, c, w[_FSIZE:], x, F)
    if mode == MODE_JOINT:
        grasp_joint(F, s, c, w[_FSIZE:], y)
    elif mode == MODE_CHECK:
        grasp_check(F, c, w[_FSIZE:], y)
    else:
        for i in range(_FSIZE):
            y[i] = F[i]


# ---------------------------------------------------------------------------------------------------------------
# Changes of frame between T and G (paper order, linear first, body frames).


@njit(cache=True, inline="always")
def _reference_twist(R_EG, p_GE, V_G, p, a, b, nu_f):
    """nu_f = Ad_{X_EG} V_G = [R_EG v_G + p x R_EG w_G; R_EG w_G] with p = -R_EG p_GE (tracking.reference_twist);
    p, a, b scratch."""
    _mv(R_EG, p_GE, p)
    for i in range(3):
        p[i] = -p[i]
    _mv(R_EG, V_G[3:6], b)
    _cross(p, b, a)
    _mv(R_EG, V_G[0:3], nu_f[0:3])
    for i in range(3):
        nu_f[i] += a[i]
        nu_f[3 + i] = b[i]


@njit(cache=True, inline="always")
def _move_momentum(R, p, h, a, b, out):
    """out = [R h_p; p x R h_p + R h_L] (dynamics.adjoint_inverse_transpose(R, p) @ h); a, b scratch."""
    _mv(R, h[0:3], a)
    _cross(p, a, b)
    _mv(R, h[3:6], out[3:6])
    for i in range(3):
        out[i] = a[i]
        out[3 + i] += b[i]


@njit(cache=True)
def frame_change(c, grasp_pose, V_G, pose, nu, h, w, y):
    """y <- [E's pose; E's twist; h] moved between G and T at G's pose X_WG (`grasp_pose`), c = FRAME_DATA: to T
    (grasp_frames.ee_in_target, momentum_in_target) from X_GE, nu_r and h about Go in G, or to G (ee_in_grasp,
    momentum_in_grasp) from X_TE, nu_e and h about To in T; V_G = [v_G; w_G] G's body twist in G. The twist and h
    are read and written only where c says so (y holds the pose port, then the twist, then h, of those present)."""
    R_WT, p_WT = c[_RWT:_RWT + 9].reshape((3, 3)), c[_PWT:_PWT + 3]
    R_WG, p_WG, R, p = w[0:9].reshape((3, 3)), w[9:12], w[12:21].reshape((3, 3)), w[21:24]
    R_TG, p_TG, R_out, p_out = w[24:33].reshape((3, 3)), w[33:36], w[36:45].reshape((3, 3)), w[45:48]
    R_EG, d, a, b, q = w[48:57].reshape((3, 3)), w[57:60], w[60:63], w[63:66], w[66:69]
    nu_f, h_out = w[69:75], w[75:81]
    _read_pose(grasp_pose, R_WG, p_WG)
    _read_pose(pose, R, p)
    _tm(R_WT, R_WG, R_TG)  # X_TG = X_WT^-1 X_WG
    for i in range(3):
        d[i] = p_WG[i] - p_WT[i]
    _tv(R_WT, d, p_TG)
    to_target = c[_TOT] != 0.0
    if to_target:  # X_TE = X_TG X_GE
        _mm(R_TG, R, R_out)
        _mv(R_TG, p, p_out)
        for i in range(3):
            p_out[i] += p_TG[i]
        R_GE, p_GE = R, p
    else:  # X_GE = X_TG^-1 X_TE
        _tm(R_TG, R, R_out)
        for i in range(3):
            d[i] = p[i] - p_TG[i]
        _tv(R_TG, d, p_out)
        R_GE, p_GE = R_out, p_out
    _write_pose(R_out, p_out, y, 0)
    k = _POSE_SIZE
    if c[_TWIST] != 0.0:  # nu_e = nu_r + nu_f, nu_r = nu_e - nu_f
        for i in range(3):
            for j in range(3):
                R_EG[i, j] = R_GE[j, i]
        _reference_twist(R_EG, p_GE, V_G, q, a, b, nu_f)
        sign = 1.0 if to_target else -1.0
        for i in range(6):
            y[k + i] = nu[i] + sign * nu_f[i]
        k += 6
    if c[_MOMENTUM] != 0.0:
        if to_target:
            _move_momentum(R_TG, p_TG, h, a, b, h_out)
        else:  # X_GT = (R_TG^T, -R_TG^T p_TG)
            for i in range(3):
                for j in range(3):
                    R_EG[i, j] = R_TG[j, i]
            _tv(R_TG, p_TG, q)
            for i in range(3):
                q[i] = -q[i]
            _move_momentum(R_EG, q, h, a, b, h_out)
        for i in range(6):
            y[k + i] = h_out[i]


@njit(cache=True)
def grasp_from_ee(c, pose_T, pose_G, w, y):
    """y <- the pose port of X_WG = X_WT X_TE X_GE^-1 (grasp_frames.grasp_from_ee) from the pose ports of X_TE
    (pose_T) and X_GE (pose_G); c = FRAME_DATA (X_WT)."""
    R_WT, p_WT = c[_RWT:_RWT + 9].reshape((3, 3)), c[_PWT:_PWT + 3]
    R_TE, p_TE, R_GE, p_GE = w[0:9].reshape((3, 3)), w[9:12], w[12:21].reshape((3, 3)), w[21:24]
    R_WE, p_WE, R_WG, p_WG = w[24:33].reshape((3, 3)), w[33:36], w[36:45].reshape((3, 3)), w[45:48]
    _read_pose(pose_T, R_TE, p_TE)
    _read_pose(pose_G, R_GE, p_GE)
    _mm(R_WT, R_TE, R_WE)
    _mv(R_WT, p_TE, p_WE)
    for i in range(3):
        p_WE[i] += p_WT[i]
    _mt(R_WE, R_GE, R_WG)
    _mv(R_WG, p_GE, p_WG)
    for i in range(3):
        p_WG[i] = p_WE[i] - p_WG[i]
    _write_pose(R_WG, p_WG, y, 0)
