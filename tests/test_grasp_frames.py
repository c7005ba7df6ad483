"""The change of frame between the fixed T and a moving grasp frame G (ffdrake.grasp_frames) against Drake's own
algebra: RigidTransform composition, SpatialVelocity.ComposeWithMovingFrameVelocity and SpatialMomentum's Rotate and
Shift; and the system GraspFrameChange against the functions.

Tolerances: 1e-12 absolute on quantities of order 1 (a few products of unit rotations and metre-scale offsets)."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.math import SpatialMomentum, SpatialVelocity

from ffdrake import grasp_frames as gf
from ffdrake.conventions import rotation_from_rotation_vector
from ffdrake.systems.common import pose_from_port, pose_to_port
from ffdrake.systems.frames import GraspFrameChange, MeasuredGrasp

TOL = 1e-12


def _pose(rng):
    return rotation_from_rotation_vector(rng.normal(size=3)), rng.normal(size=3)


@pytest.fixture
def draw():
    return np.random.default_rng(7)


def _body_twist_of(V_W: SpatialVelocity, R_WE: np.ndarray) -> np.ndarray:
    """Drake's spatial velocity of E (in W, angular first) as the paper's body twist [v; w] in E."""
    return np.concatenate([R_WE.T @ V_W.translational(), R_WE.T @ V_W.rotational()])


def test_poses_and_twists_agree_with_drake(draw):
    for _ in range(5):
        (R_WT, p_WT), (R_WG, p_WG), (R_GE, p_GE) = _pose(draw), _pose(draw), _pose(draw)
        V_G, nu_r = draw.normal(size=6), draw.normal(size=6)  # body twists of G (in G) and of E relative to G (in E)
        R_TG, p_TG = gf.grasp_in_target(R_WT, p_WT, R_WG, p_WG)
        X = RigidTransform(RotationMatrix(R_WT), p_WT).inverse() @ RigidTransform(RotationMatrix(R_WG), p_WG)
        np.testing.assert_allclose(R_TG, X.rotation().matrix(), atol=TOL)
        np.testing.assert_allclose(p_TG, X.translation(), atol=TOL)
        R_TE, p_TE, nu_e = gf.ee_in_target(R_TG, p_TG, R_GE, p_GE, nu_r, V_G)
        X_TE = X @ RigidTransform(RotationMatrix(R_GE), p_GE)
        np.testing.assert_allclose(R_TE, X_TE.rotation().matrix(), atol=TOL)
        np.testing.assert_allclose(p_TE, X_TE.translation(), atol=TOL)
        # Drake: E's velocity in T = G's velocity in T composed with E's velocity in G (all expressed in T)
        R_TE_ = X_TE.rotation().matrix()
        V_TG_T = SpatialVelocity(R_TG @ V_G[3:], R_TG @ V_G[:3])
        V_GE_T = SpatialVelocity(R_TE_ @ nu_r[3:], R_TE_ @ nu_r[:3])
        V_TE_T = V_TG_T.ComposeWithMovingFrameVelocity(R_TG @ p_GE, V_GE_T)
        np.testing.assert_allclose(nu_e, _body_twist_of(V_TE_T, R_TE_), atol=TOL)
        back = gf.ee_in_grasp(R_TG, p_TG, R_TE, p_TE, nu_e, V_G)
        for got, want in zip(back, (R_GE, p_GE, nu_r)):
            np.testing.assert_allclose(got, want, atol=TOL)


def test_momentum_moves_like_drakes_spatial_momentum(draw):
    for _ in range(5):
        R_TG, p_TG = _pose(draw)
        h_G = draw.normal(size=6)  # [p; L about Go] in G
        L_G = SpatialMomentum(h_G[3:], h_G[:3])  # Drake: rotational first
        L_T = L_G.Rotate(RotationMatrix(R_TG)).Shift(-p_TG)  # about Go in T, then about To (p_GoTo_T = -p_TG)
        h_T = gf.momentum_in_target(R_TG, p_TG, h_G)
        np.testing.assert_allclose(h_T, np.concatenate([L_T.translational(), L_T.rotational()]), atol=TOL)
        np.testing.assert_allclose(gf.momentum_in_grasp(R_TG, p_TG, h_T), h_G, atol=TOL)


def test_the_system_moves_what_the_functions_move_and_waits_for_ready(draw):
    (R_WT, p_WT), (R_WG, p_WG), (R_TE, p_TE) = _pose(draw), _pose(draw), _pose(draw)
    V_G, nu_e, h_T = draw.normal(size=6), draw.normal(size=6), draw.normal(size=6)
    system = GraspFrameChange(RigidTransform(RotationMatrix(R_WT), p_WT), to="G", ready=True)
    ctx = system.CreateDefaultContext()
    for name, value in (("grasp_pose", pose_to_port(R_WG, p_WG)), ("grasp_twist", V_G),
                        ("ee_pose", pose_to_port(R_TE, p_TE)), ("ee_twist", nu_e), ("h", h_T), ("ready", [1.0])):
        system.GetInputPort(name).FixValue(ctx, value)
    R_TG, p_TG = gf.grasp_in_target(R_WT, p_WT, R_WG, p_WG)
    R_GE, p_GE, nu_r = gf.ee_in_grasp(R_TG, p_TG, R_TE, p_TE, nu_e, V_G)
    R, p = pose_from_port(system.GetOutputPort("ee_pose").Eval(ctx))
    np.testing.assert_allclose(R, R_GE, atol=TOL)
    np.testing.assert_allclose(p, p_GE, atol=TOL)
    np.testing.assert_allclose(system.GetOutputPort("ee_twist").Eval(ctx), nu_r, atol=TOL)
    np.testing.assert_allclose(system.GetOutputPort("h").Eval(ctx), gf.momentum_in_grasp(R_TG, p_TG, h_T), atol=TOL)
    system.GetInputPort("ready").FixValue(ctx, [0.0])  # before the observer's first frame: E at G, at rest, h = 0
    R, p = pose_from_port(system.GetOutputPort("ee_pose").Eval(ctx))
    assert np.array_equal(R, np.eye(3)) and not p.any()
    assert not system.GetOutputPort("ee_twist").Eval(ctx).any() and not system.GetOutputPort("h").Eval(ctx).any()
    with pytest.raises(ValueError, match="give 'T' or 'G'"):
        GraspFrameChange(RigidTransform(), to="W")


def test_grasp_from_ee_agrees_with_drake(draw):
    """X_WG from E's pose in T and in G: Drake's X_WT X_TE X_GE^-1, through the function and the system."""
    for _ in range(5):
        (R_WT, p_WT), (R_TE, p_TE), (R_GE, p_GE) = _pose(draw), _pose(draw), _pose(draw)
        X_WT = RigidTransform(RotationMatrix(R_WT), p_WT)
        X_WG = X_WT @ RigidTransform(RotationMatrix(R_TE), p_TE) @ RigidTransform(RotationMatrix(R_GE), p_GE).inverse()
        R_WG, p_WG = gf.grasp_from_ee(R_WT, p_WT, R_TE, p_TE, R_GE, p_GE)
        np.testing.assert_allclose(R_WG, X_WG.rotation().matrix(), atol=TOL)
        np.testing.assert_allclose(p_WG, X_WG.translation(), atol=TOL)
        system = MeasuredGrasp(X_WT)
        context = system.CreateDefaultContext()
        system.GetInputPort("ee_pose_T").FixValue(context, pose_to_port(R_TE, p_TE))
        system.GetInputPort("ee_pose_G").FixValue(context, pose_to_port(R_GE, p_GE))
        R, p = pose_from_port(system.GetOutputPort("grasp_pose").Eval(context))
        np.testing.assert_allclose(R, R_WG, atol=TOL)
        np.testing.assert_allclose(p, p_WG, atol=TOL)
