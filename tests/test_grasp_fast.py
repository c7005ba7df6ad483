"""The compiled grasp (ffdrake.fast.grasp) against its numpy references on poses and twists drawn by hypothesis
(derandomized: the same examples every run, no example database): the gripper's joint against gripper.grasp_wrench
at E's and G's frames composed and shifted by Drake (RigidTransform, SpatialVelocity.Shift, SpatialForce.Shift),
its closing check against gripper.relative_motion and within_tolerances, the rotation vector against
gripper.rotation_vector, the frame changes against ffdrake.grasp_frames, and E's and G's frames from Drake's plant
state (servicer and target) against Drake's.

Tolerances: 1e-12 relative to the scale of what each result is made of, not to the result alone. A difference of
positions of metre scale (r = p_WGo - p_WG0o, a point minus a body's origin) carries their rounding, ~1e-16 m per
metre, whatever its own size: the joint's force is held to 1e-12 of k_t L + d_t U (L the positions' scale in m, U
the velocities' in m/s), its torque to 1e-12 of k_r pi + d_r W (W the angular velocities' scale), points to 1e-12
of L; the frame changes (unit rotations, offsets of order 1) to 1e-12 of their inputs' scale."""

from __future__ import annotations

import functools
import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.math import SpatialForce, SpatialVelocity
from pydrake.systems.framework import DiagramBuilder

from ffdrake import grasp_frames as gf
from ffdrake import gripper as gr
from ffdrake import layouts
from ffdrake.conventions import rotation_from_rotation_vector
from ffdrake.fast import MODE_EE_STATE, FastModel
from ffdrake.fast import grasp as fg
from ffdrake.layouts import GRIPPER_STATUS
from ffdrake.plant import add_free_floating_plant, robot_model
from ffdrake.systems.common import pose_from_port, pose_to_port

REL = 1e-12
SETTINGS = gr.GripperSettings()
DRAWN = settings(derandomize=True, database=None, deadline=None, max_examples=150)
AT = GRIPPER_STATUS.slices


def vec3(bound: float):
    return arrays(np.float64, 3, elements=st.floats(-bound, bound, allow_nan=False))


def rotation_vectors(max_angle: float):
    """Rotation vectors of angle at most max_angle (an axis and an angle drawn apart)."""
    return st.builds(lambda a, t: t * a / np.linalg.norm(a) if np.linalg.norm(a) > 1e-3 else np.zeros(3),
                     vec3(1.0), st.floats(0.0, max_angle))


def poses(max_offset: float = 1.0, max_angle: float = 3.0):
    return st.builds(lambda w, p: RigidTransform(RotationMatrix(rotation_from_rotation_vector(w)), p),
                     rotation_vectors(max_angle), vec3(max_offset))


def twists(angular: float = 1.0, linear: float = 1.0):
    return st.builds(lambda w, v: np.concatenate([w, v]), vec3(angular), vec3(linear))


def _close(got, want, scale: float) -> None:
    err = np.abs(np.asarray(got) - np.asarray(want)).max()
    assert err <= REL * scale, f"{err:.3g} > {REL:g} x {scale:.3g}"


def _frame(X_WB: RigidTransform, V_WB: SpatialVelocity, X_BF: RigidTransform):
    """Drake's X_WF and V_WF (of Fo) for the frame F fixed on the body B."""
    X_WF = X_WB @ X_BF
    return X_WF, V_WB.Shift(X_WF.translation() - X_WB.translation())


def _frames(X_WE: RigidTransform, V_WE: SpatialVelocity, X_WG: RigidTransform, V_WG: SpatialVelocity) -> np.ndarray:
    """The kernels' input fast.grasp.FRAMES of E's and G's frames."""
    return np.concatenate([X_WE.rotation().matrix().ravel(), X_WE.translation(), V_WE.get_coeffs(),
                           X_WG.rotation().matrix().ravel(), X_WG.translation(), V_WG.get_coeffs()])


def _case(X_WEb, w_E, v_E, X_BE, X_EG0, X_G0G, X_BG, V_rel):
    """E's body and frames, and G's body placed by X_WG = X_WE X_EG0 X_G0G, moving at V_WGb = V_WEb + V_rel."""
    X_WGb = X_WEb @ X_BE @ X_EG0 @ X_G0G @ X_BG.inverse()
    V_WEb = SpatialVelocity(w_E, v_E)
    V_WGb = SpatialVelocity(w_E + V_rel[0:3], v_E + V_rel[3:6])
    return X_WEb, V_WEb, X_WGb, V_WGb


@DRAWN
@given(X_WEb=poses(1.0), w_E=vec3(1.0), v_E=vec3(1.0), X_BE=poses(0.3), X_EG0=poses(0.1), X_G0G=poses(0.05, 3.0),
       X_BG=poses(0.3), V_rel=twists(0.5, 0.5))
def test_the_compiled_joint_is_grasp_wrench_at_drakes_frames(X_WEb, w_E, v_E, X_BE, X_EG0, X_G0G, X_BG, V_rel):
    X_WEb, V_WEb, X_WGb, V_WGb = _case(X_WEb, w_E, v_E, X_BE, X_EG0, X_G0G, X_BG, V_rel)
    X_WE, V_WE = _frame(X_WEb, V_WEb, X_BE)
    X_WG, V_WG = _frame(X_WGb, V_WGb, X_BG)
    R_EG0, p_EG0 = X_EG0.rotation().matrix(), X_EG0.translation()
    F, p_WP = gr.grasp_wrench(SETTINGS, X_WE.rotation().matrix(), X_WE.translation(), X_WG.rotation().matrix(),
                              X_WG.translation(), R_EG0, p_EG0, V_WE.get_coeffs(), V_WG.get_coeffs())
    on_E = SpatialForce(-F).Shift(X_WE.translation() - p_WP)  # about Eo, in W
    R_EW = X_WE.rotation().inverse().matrix()
    wrist = np.concatenate([R_EW @ on_E.translational(), R_EW @ on_E.rotational()])

    s = np.zeros(GRIPPER_STATUS.size)
    s[AT["closed"]], s[AT["pose_at_close"]] = 1.0, pose_to_port(R_EG0, p_EG0)
    c = fg.gripper_data(X_BE.rotation().matrix(), X_BE.translation(), X_BG.rotation().matrix(), X_BG.translation(),
                        SETTINGS)
    y = np.full(fg.JOINT_OUT.size, np.nan)
    fg.grasp_joint(_frames(X_WE, V_WE, X_WG, V_WG), s, c, np.zeros(fg.WORK_SIZE), y)
    out = fg.JOINT_OUT.unpack(y)

    L = 1.0 + max(np.linalg.norm(X_WEb.translation()), np.linalg.norm(X_WGb.translation()))
    W = np.linalg.norm(V_WEb.rotational()) + np.linalg.norm(V_WGb.rotational())
    U = np.linalg.norm(V_WEb.translational()) + np.linalg.norm(V_WGb.translational()) + W * L
    f_scale = SETTINGS.k_t * L + SETTINGS.d_t * U
    t_scale = SETTINGS.k_r * math.pi + SETTINGS.d_r * W
    _close(out["F_G"][0:3], F[0:3], t_scale)
    _close(out["F_G"][3:6], F[3:6], f_scale)
    _close(out["p_EbP"], X_WEb.inverse() @ p_WP, L)
    _close(out["p_GbP"], X_WGb.inverse() @ p_WP, L)
    _close(out["F_E"][0:3], wrist[0:3], f_scale)
    _close(out["F_E"][3:6], wrist[3:6], t_scale + f_scale * L)


@DRAWN
@given(X_WEb=poses(1.0), w_E=vec3(0.01), v_E=vec3(0.01), X_BE=poses(0.3), X_EG=poses(0.008, 0.05),
       X_BG=poses(0.3), V_rel=twists(0.03, 0.008))
def test_the_compiled_check_is_relative_motion_and_within_tolerances(X_WEb, w_E, v_E, X_BE, X_EG, X_BG, V_rel):
    """Offsets, angles and relative velocities drawn around the tolerances (up to ~1.6x each), so both answers
    occur; the answer is compared unless a norm is within 1e-9 of its tolerance (where rounding may decide)."""
    X_WEb, V_WEb, X_WGb, V_WGb = _case(X_WEb, w_E, v_E, X_BE, X_EG, RigidTransform(), X_BG, V_rel)
    X_WE, V_WE = _frame(X_WEb, V_WEb, X_BE)
    X_WG, V_WG = _frame(X_WGb, V_WGb, X_BG)
    R_EG, p_EG, twist = gr.relative_motion(X_WE.rotation().matrix(), X_WE.translation(), X_WG.rotation().matrix(),
                                           X_WG.translation(), V_WE.get_coeffs(), V_WG.get_coeffs())
    c = fg.gripper_data(X_BE.rotation().matrix(), X_BE.translation(), X_BG.rotation().matrix(), X_BG.translation(),
                        SETTINGS)
    y = np.full(fg.CHECK_OUT.size, np.nan)
    fg.grasp_check(_frames(X_WE, V_WE, X_WG, V_WG), c, np.zeros(fg.WORK_SIZE), y)
    out = fg.CHECK_OUT.unpack(y)
    L = 1.0 + max(np.linalg.norm(X_WEb.translation()), np.linalg.norm(X_WGb.translation()))
    R, p = pose_from_port(out["pose"])
    _close(R, R_EG, 1.0)
    _close(p, p_EG, L)
    _close(out["twist"], twist, 1.0 + L * np.linalg.norm(w_E))
    s = SETTINGS
    margins = [np.linalg.norm(p_EG) / s.position_m, np.linalg.norm(gr.rotation_vector(R_EG)) / s.angle_rad,
               np.linalg.norm(twist[0:3]) / s.angular_velocity_rad_s,
               np.linalg.norm(twist[3:6]) / s.linear_velocity_m_s]
    if all(abs(m - 1.0) > 1e-9 for m in margins):
        assert out["within"][0] == float(gr.within_tolerances(s, R_EG, p_EG, twist))


def test_the_check_holds_g_at_e_at_rest_and_refuses_it_beyond_a_tolerance():
    X_WEb, X_BE, X_BG = RigidTransform([0.3, -0.2, 1.0]), RigidTransform([0.0, 0.0, 0.1]), RigidTransform()
    c = fg.gripper_data(X_BE.rotation().matrix(), X_BE.translation(), X_BG.rotation().matrix(), X_BG.translation(),
                        SETTINGS)
    for dx, within in ((0.0, 1.0), (2.0 * SETTINGS.position_m, 0.0)):
        X_WE = X_WEb @ X_BE
        y = np.zeros(fg.CHECK_OUT.size)
        fg.grasp_check(_frames(X_WE, SpatialVelocity.Zero(), X_WE @ RigidTransform([dx, 0.0, 0.0]),
                               SpatialVelocity.Zero()), c, np.zeros(fg.WORK_SIZE), y)
        assert y[fg.CHECK_OUT.slice("within")][0] == within


@DRAWN
@given(w=st.one_of(rotation_vectors(3.0), rotation_vectors(1e-6), rotation_vectors(1e-13)))
def test_the_compiled_rotation_vector_is_the_reference(w):
    """From angles near 3 rad down to below the quaternion's small-angle branch (|xyz| <= 1e-12): 1e-12 of the
    angle plus the rounding of R's entries (~1e-16)."""
    R = rotation_from_rotation_vector(w)
    got = np.zeros(3)
    fg.rotation_vector(R, got)
    want = gr.rotation_vector(R)
    _close(got, want, np.linalg.norm(want) + 1e-4)


def _port(X: RigidTransform) -> np.ndarray:
    return pose_to_port(X.rotation().matrix(), X.translation())


@DRAWN
@given(X_WT=poses(2.0), X_WG=poses(2.0), X=poses(1.0), V_G=twists(), nu=twists(), h=twists(5.0, 5.0),
       kind=st.sampled_from([(True, True, True), (True, True, False), (True, False, True), (False, True, True),
                             (False, False, True), (False, True, False)]))
def test_the_compiled_frame_change_is_grasp_frames(X_WT, X_WG, X, V_G, nu, h, kind):
    """To T (ee_in_target, momentum_in_target) or to G (ee_in_grasp, momentum_in_grasp), with and without the
    twist and the momentum; X is X_GE (to T) or X_TE (to G)."""
    to_target, twist, momentum = kind
    R_WT, p_WT = X_WT.rotation().matrix(), X_WT.translation()
    R_TG, p_TG = gf.grasp_in_target(R_WT, p_WT, X_WG.rotation().matrix(), X_WG.translation())
    move = gf.ee_in_target if to_target else gf.ee_in_grasp
    R, p, nu_out = move(R_TG, p_TG, X.rotation().matrix(), X.translation(), nu, V_G)
    want = [pose_to_port(R, p)] + ([nu_out] if twist else [])
    if momentum:
        want.append((gf.momentum_in_target if to_target else gf.momentum_in_grasp)(R_TG, p_TG, h))
    want = np.concatenate(want)
    zero = np.zeros(6)
    y = np.full(want.size, np.nan)
    fg.frame_change(fg.frame_change_data(R_WT, p_WT, to_target=to_target, twist=twist, momentum=momentum),
                    _port(X_WG), V_G if twist else zero, _port(X), nu if twist else zero, h if momentum else zero,
                    np.zeros(fg.WORK_SIZE), y)
    L = 1.0 + np.linalg.norm(p_WT) + np.linalg.norm(X_WG.translation()) + np.linalg.norm(X.translation())
    _close(y, want, L * (1.0 + np.abs(V_G).max() + np.abs(nu).max() + np.abs(h).max()))


@DRAWN
@given(X_WT=poses(2.0), X_TE=poses(2.0), X_GE=poses(1.0))
def test_the_compiled_grasp_from_ee_is_grasp_frames(X_WT, X_TE, X_GE):
    R_WT, p_WT = X_WT.rotation().matrix(), X_WT.translation()
    R, p = gf.grasp_from_ee(R_WT, p_WT, X_TE.rotation().matrix(), X_TE.translation(), X_GE.rotation().matrix(),
                            X_GE.translation())
    y = np.full(12, np.nan)
    fg.grasp_from_ee(fg.frame_change_data(R_WT, p_WT, to_target=False, twist=False, momentum=False), _port(X_TE),
                     _port(X_GE), np.zeros(fg.WORK_SIZE), y)
    _close(y, pose_to_port(R, p), 1.0 + np.linalg.norm(p_WT) + np.linalg.norm(X_TE.translation())
           + np.linalg.norm(X_GE.translation()))


# ---------------------------------------------------------------------------------------------------------------
# E's and G's frames from Drake's plant state (servicer and target) against Drake's.


@functools.cache
def _servicer_and_target():
    """The packaged servicer and target in one plant, its context, E and G, and gripper_into's arguments before
    (x, s, y)."""
    ffp = add_free_floating_plant(DiagramBuilder(), "free_floating_7dof", target="target_satellite")
    plant = ffp.plant
    E, G = ffp.ee(), plant.GetFrameByName("grasp", ffp.target)
    X_BE, X_BG = E.GetFixedPoseInBodyFrame(), G.GetFixedPoseInBodyFrame()
    c = fg.gripper_data(X_BE.rotation().matrix(), X_BE.translation(), X_BG.rotation().matrix(), X_BG.translation(),
                        SETTINGS)
    at = layouts.plant_state_with_target(ffp.n).starts(*fg.PLANT_STATE)
    args = (MODE_EE_STATE, at, *FastModel(robot_model(ffp)).kernel_args, c, np.zeros(fg.gripper_work_size(ffp.n)))
    return ffp, plant.CreateDefaultContext(), E, G, args


def quaternions():
    """Quaternions [w, x, y, z] of any rotation, their norm within 1e-3 of 1 (as an integrator leaves them)."""
    return st.builds(lambda a, k: k * a / np.linalg.norm(a),
                     arrays(np.float64, 4, elements=st.floats(-1.0, 1.0)).filter(lambda a: np.linalg.norm(a) > 0.1),
                     st.floats(0.999, 1.001))


def joint_values(bound: float):
    return arrays(np.float64, 7, elements=st.floats(-bound, bound, allow_nan=False))


@DRAWN
@given(quat_B=quaternions(), p_WB=vec3(2.0), q=joint_values(3.0), w_B=vec3(1.0), v_B=vec3(1.0),
       qdot=joint_values(1.0), quat_T=quaternions(), p_WT=vec3(2.0), w_T=vec3(1.0), v_T=vec3(1.0))
def test_the_frames_from_the_plant_state_are_drakes(quat_B, p_WB, q, w_B, v_B, qdot, quat_T, p_WT, w_T, v_T):
    """grasp_frames (gripper_into, MODE_FRAMES) at a plant state of the servicer and the target against Drake's
    CalcPoseInWorld and CalcSpatialVelocityInWorld of E and G: rotations to 1e-12, points to 1e-12 of L (the
    positions' scale plus the arm's reach, < 3 m), angular velocities to 1e-12 of W + U (W the sum of the rates'
    sizes, U the linear speeds': the kernels' products carry the linear parts' round-off into the angular ones, so
    W = 0 leaves an error of ~eps U), linear ones to 1e-12 of U + W L."""
    ffp, ctx, E, G, args = _servicer_and_target()
    x = np.concatenate([quat_B, p_WB, q, quat_T, p_WT, w_B, v_B, qdot, w_T, v_T])
    ffp.plant.SetPositionsAndVelocities(ctx, x)
    y = np.full(fg.FRAMES.size, np.nan)
    fg.gripper_into(fg.MODE_FRAMES, *args, x, np.zeros(GRIPPER_STATUS.size), y)
    got = fg.FRAMES.unpack(y)
    L = 3.0 + np.linalg.norm(p_WB) + np.linalg.norm(p_WT)
    W = np.linalg.norm(w_B) + np.abs(qdot).sum() + np.linalg.norm(w_T)
    U = np.linalg.norm(v_B) + np.linalg.norm(v_T)
    for name, frame in (("E", E), ("G", G)):
        X, V = frame.CalcPoseInWorld(ctx), frame.CalcSpatialVelocityInWorld(ctx)
        _close(got["R_W" + name].reshape(3, 3), X.rotation().matrix(), 1.0)
        _close(got["p_W" + name], X.translation(), L)
        _close(got["V_W" + name][0:3], V.rotational(), W + U)
        _close(got["V_W" + name][3:6], V.translational(), U + W * L)
