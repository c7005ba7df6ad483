"""ffdrake.conventions: Drake <-> paper velocity maps, the pose error x~ and its representation Jacobian (18),
and the quaternion check."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.common.eigen_geometry import AngleAxis, Quaternion
from pydrake.math import RotationMatrix

from ffdrake.fast import rotations as kernels

from ffdrake.conventions import (
    base_velocity_map,
    cross,
    drake_to_paper_velocity,
    paper_to_drake_velocity,
    pose_error,
    quaternion_wxyz_normalized,
    representation_jacobian,
    rotation_from_axis_angle,
    rotation_from_quaternion,
    rotation_from_rotation_vector,
    SMALL_ANGLE,
    skew,
    spatial_momentum_to_paper,
    spatial_to_body_twist,
)

# Pure double-precision algebra on O(1) numbers (rotations, velocities ~1): results agree to a few ulps
# (~1e-15); 1e-13 leaves a margin of ~100 ulps and still catches any wrong sign, order or transpose (O(1) errors).
EXACT = 1e-13


def test_skew_is_the_cross_product(rng):
    for _ in range(5):
        a, b = rng.normal(size=3), rng.normal(size=3)
        np.testing.assert_allclose(skew(a) @ b, np.cross(a, b), atol=EXACT)
        np.testing.assert_allclose(skew(a), -skew(a).T, atol=0.0)
        np.testing.assert_allclose(cross(a, b), np.cross(a, b), atol=EXACT)
    A, B = rng.normal(size=(4, 3)), rng.normal(size=(4, 3))  # over the last axis, as dynamics uses it
    np.testing.assert_allclose(cross(A, B), np.cross(A, B), atol=EXACT)


@pytest.mark.parametrize("n", [6, 7])
def test_drake_and_paper_velocities_are_inverse(draw, n):
    for _ in range(5):
        R = draw.rotation()
        v = draw.rng.normal(size=6 + n)
        # EXACT: each map is one 3x3 rotation product per block, so a round trip is exact to a few ulps.
        np.testing.assert_allclose(paper_to_drake_velocity(R, drake_to_paper_velocity(R, v)), v, atol=EXACT)
        np.testing.assert_allclose(drake_to_paper_velocity(R, paper_to_drake_velocity(R, v)), v, atol=EXACT)


@pytest.mark.parametrize("n", [6, 7])
def test_base_velocity_map_is_orthogonal_and_maps_as_stated(draw, n):
    for _ in range(5):
        R = draw.rotation()
        P = base_velocity_map(R, n)
        assert P.shape == (6 + n, 6 + n)
        # EXACT: P is a permutation of rotation blocks; P P^T = I to the orthonormality of R (few ulps).
        np.testing.assert_allclose(P @ P.T, np.eye(6 + n), atol=EXACT)
        np.testing.assert_allclose(P.T @ P, np.eye(6 + n), atol=EXACT)
        w_W, v_W, qdot = draw.rng.normal(size=3), draw.rng.normal(size=3), draw.rng.normal(size=n)
        v_drake = np.concatenate([w_W, v_W, qdot])
        # The statement written out: [w_WB_W; v_WBo_W; qdot] -> [v_b; w_b; qdot] = [R^T v_W; R^T w_W; qdot].
        v_paper = np.concatenate([R.T @ v_W, R.T @ w_W, qdot])
        np.testing.assert_allclose(P @ v_drake, v_paper, atol=EXACT)
        np.testing.assert_allclose(P @ v_drake, drake_to_paper_velocity(R, v_drake), atol=EXACT)
        np.testing.assert_allclose(P.T @ v_paper, paper_to_drake_velocity(R, v_paper), atol=EXACT)


def test_drake_generalized_velocities_are_angular_first_in_world(robot7, draw):
    """The premise of the maps, checked on Drake itself: with v_drake = paper_to_drake_velocity(R_WB, v), Drake's
    spatial velocity of the base is (w = R_WB w_b, v = R_WB v_b) and the joint rates are qdot, in joint order."""
    plant, ctx, n = robot7.ffp.plant, robot7.context, robot7.n
    R, p, q, v = draw.state(robot7.model)
    quat = RotationMatrix(R).ToQuaternion().wxyz()
    plant.SetPositions(ctx, np.concatenate([quat, p, q]))
    plant.SetVelocities(ctx, paper_to_drake_velocity(R, v))
    base = plant.get_body(list(plant.GetFloatingBaseBodies())[0])
    V_WB = plant.EvalBodySpatialVelocityInWorld(ctx, base)
    X_WB = plant.EvalBodyPoseInWorld(ctx, base)
    # EXACT: Drake copies the state; the only arithmetic is the quaternion <-> matrix round trip (few ulps).
    np.testing.assert_allclose(X_WB.rotation().matrix(), R, atol=EXACT)
    np.testing.assert_allclose(X_WB.translation(), p, atol=EXACT)
    np.testing.assert_allclose(V_WB.rotational(), R @ v[3:6], atol=EXACT)
    np.testing.assert_allclose(V_WB.translational(), R @ v[0:3], atol=EXACT)
    for i, name in enumerate(robot7.model.joint_names):
        joint = plant.GetJointByName(name, robot7.ffp.instance)
        assert joint.GetOnePosition(ctx) == pytest.approx(q[i], abs=0.0)
        assert joint.GetOneVelocity(ctx) == pytest.approx(v[6 + i], abs=0.0)
    assert len(robot7.model.joint_names) == n == 7


def test_spatial_to_body_twist_and_momentum_to_paper(draw):
    R = draw.rotation()
    a, b = draw.rng.normal(size=3), draw.rng.normal(size=3)
    np.testing.assert_allclose(spatial_to_body_twist(R, a, b), np.concatenate([R.T @ b, R.T @ a]), atol=EXACT)
    np.testing.assert_allclose(spatial_momentum_to_paper(R, a, b), np.concatenate([R.T @ b, R.T @ a]), atol=EXACT)


def _axis_angle(axis, angle):
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    return RotationMatrix(AngleAxis(angle, axis)).matrix()


def _poses(draw):
    """Random poses plus rotations that exercise each branch of Shepperd's method (trace largest, and each of
    R_xx, R_yy, R_zz largest: 2.6 rad about x, y, z), and a generic large rotation. Rotations with eta < 0.15
    (within ~17 deg of a half turn, where the sign choice eta >= 0 makes x~ jump) are skipped."""
    rots = [draw.rotation() for _ in range(6)]
    rots += [_axis_angle(e, 2.6) for e in np.eye(3)]
    rots += [_axis_angle([1.0, -2.0, 0.5], 2.9), np.eye(3)]
    out = []
    for R in rots:
        eta = np.sqrt(max(0.0, 1.0 + np.trace(R))) / 2.0
        if eta >= 0.15:
            out.append((R, draw.rng.normal(size=3)))
    return out


def test_pose_error_matches_drake_quaternion(draw):
    for R, p in _poses(draw):
        x = pose_error(R, p)
        quat = RotationMatrix(R).ToQuaternion()
        wxyz = quat.wxyz() * (1.0 if quat.w() >= 0 else -1.0)
        # EXACT: two closed-form quaternion extractions of the same O(1) matrix.
        np.testing.assert_allclose(x[:3], p, atol=0.0)
        np.testing.assert_allclose(x[3:], 2.0 * wxyz[1:], atol=EXACT)
    # A small turn theta about a: 2 eps = 2 sin(theta/2) a.
    a = np.array([0.3, -0.4, 0.5]) / np.linalg.norm([0.3, -0.4, 0.5])
    np.testing.assert_allclose(pose_error(_axis_angle(a, 0.01), np.zeros(3))[3:], 2 * np.sin(0.005) * a, atol=EXACT)
    np.testing.assert_allclose(pose_error(np.eye(3), np.zeros(3)), np.zeros(6), atol=0.0)


def test_pose_error_rate_is_representation_jacobian_times_twist(draw, motion):
    """(18): d/dt x~ = J_x~nu(x~) nu_e, with x~ differentiated by central differences along the motion
    X_TE(t) = X_TE exp(t [nu_e]^) (nu_e the EE body twist, constant)."""
    h = 1e-6
    for R, p in _poses(draw):
        nu = draw.rng.normal(size=6)
        dRp, dpp = motion.se3_exp(nu, h)
        dRm, dpm = motion.se3_exp(nu, -h)
        fd = (pose_error(R @ dRp, p + R @ dpp) - pose_error(R @ dRm, p + R @ dpm)) / (2 * h)
        analytic = representation_jacobian(R) @ nu
        # x~ is O(1) and computed to ~1e-16, so the rounding error of the difference quotient is ~1e-16 / h =
        # 1e-10; the truncation error is h^2/6 |x~'''| ~ 1e-13. 1e-8 absolute (on O(1) rates) is 100x above both
        # and far below the O(1) error of a wrong block or a missing factor 2.
        np.testing.assert_allclose(fd, analytic, atol=1e-8, err_msg=f"R_TE =\n{R}")


def test_quaternion_normalization(rng):
    u = rng.normal(size=4)
    u /= np.linalg.norm(u)
    out = quaternion_wxyz_normalized(u * (1.0 + 1e-9))
    # 1e-15: normalising by the computed norm leaves a unit vector to ~1 ulp, along the same direction.
    assert abs(np.linalg.norm(out) - 1.0) < 1e-15
    np.testing.assert_allclose(out, u, atol=1e-15)
    np.testing.assert_allclose(quaternion_wxyz_normalized(u), u, atol=1e-15)
    for bad in (2.0 * u, 0.5 * u, np.zeros(4), np.full(4, np.nan), u * (1.0 + 1e-5)):
        with pytest.raises(ValueError, match="norm"):
            quaternion_wxyz_normalized(bad)
    # The tolerance is adjustable.
    np.testing.assert_allclose(quaternion_wxyz_normalized(u * (1.0 + 1e-5), tol=1e-4), u, atol=1e-15)


def test_motion_helper_is_the_se3_exponential(draw, motion):
    """The test helper used for finite differences along motions: exp(t nu) is a one-parameter group,
    R is a rotation, and (R, p) is the flow of the constant body twist nu (d/dt at t = 0 is nu)."""
    nu = draw.rng.normal(size=6)
    R1, p1 = motion.se3_exp(nu, 0.3)
    R2, p2 = motion.se3_exp(nu, 0.5)
    R3, p3 = motion.se3_exp(nu, 0.8)
    # EXACT: closed-form trigonometric expressions of O(1) numbers.
    np.testing.assert_allclose(R1 @ R1.T, np.eye(3), atol=EXACT)
    np.testing.assert_allclose(R1 @ R2, R3, atol=EXACT)
    np.testing.assert_allclose(p1 + R1 @ p2, p3, atol=EXACT)
    h = 1e-6
    (Rp, pp), (Rm, pm) = motion.se3_exp(nu, h), motion.se3_exp(nu, -h)
    # Central difference of O(1) values with step 1e-6: error ~1e-10 (see the pose-error test).
    np.testing.assert_allclose((pp - pm) / (2 * h), nu[:3], atol=1e-8)
    np.testing.assert_allclose((Rp - Rm) / (2 * h), skew(nu[3:]), atol=1e-8)
    # Below 1e-4 rad the helper uses Taylor coefficients: they agree with the closed form there (whose
    # cancellation error at 0.9e-4 rad is ~1e-16 on these O(1e-8) terms); 1e-12 absolute.
    w = nu[3:] / np.linalg.norm(nu[3:])
    phi = 0.9e-4 * w
    th, K = 0.9e-4, skew(phi)
    R_closed = np.eye(3) + np.sin(th) / th * K + (1 - np.cos(th)) / th**2 * K @ K
    V_closed = np.eye(3) + (1 - np.cos(th)) / th**2 * K + (th - np.sin(th)) / th**3 * K @ K
    R_t, p_t = motion.se3_exp(np.concatenate([nu[:3], w]), 0.9e-4)
    np.testing.assert_allclose(R_t, R_closed, atol=1e-12)
    np.testing.assert_allclose(p_t, V_closed @ (nu[:3] * 0.9e-4), atol=1e-12)


# The rotations (conventions' numpy references and fast.rotations' kernels) against Drake's RotationMatrix of an
# AngleAxis / a Quaternion, and the kernel quaternion against RotationMatrix.ToQuaternion. Every entry is O(1) and
# formed by a handful of products and sums of O(1) numbers, each rounded to half an ulp (1.1e-16): the two
# computations agree to a few ulps (measured: below 1.3e-15); ROTATION = 1e-14 leaves a margin of ~8x while any wrong
# sign, transpose, order of [w, x, y, z] or missing half angle is an O(angle) error.
ROTATION = 1e-14


def _edge_angles():
    """Zero, tiny (below 1e-8, where 1 - cos t rounds to 0), both sides of SMALL_ANGLE, a generic angle, and
    near and at a half turn."""
    return [0.0, 1e-300, 1e-12, 1e-9, 3e-8, SMALL_ANGLE * (1 - 1e-12), SMALL_ANGLE, SMALL_ANGLE * (1 + 1e-12),
            0.3, 2.0, np.pi - 1e-9, np.pi]


def _axes(rng):
    return [e for e in np.eye(3)] + [a / np.linalg.norm(a) for a in rng.normal(size=(4, 3))]


def _drake_axis_angle(axis, angle):
    return RotationMatrix(AngleAxis(angle, axis)).matrix()


def test_rotation_vector_matches_drake_angle_axis(rng):
    cases = [(a, t) for a in _axes(rng) for t in _edge_angles()]
    cases += [(a / np.linalg.norm(a), np.linalg.norm(a)) for a in rng.normal(size=(20, 3)) * 1.5]
    for axis, th in cases:
        w = th * axis
        expected = _drake_axis_angle(axis, th)
        np.testing.assert_allclose(rotation_from_rotation_vector(w), expected, rtol=0, atol=ROTATION,
                                   err_msg=f"w = {w}")
        np.testing.assert_allclose(kernels.rotation_from_rotation_vector(w), expected, rtol=0, atol=ROTATION,
                                   err_msg=f"w = {w}")
    assert np.array_equal(rotation_from_rotation_vector(np.zeros(3)), np.eye(3))
    assert np.array_equal(kernels.rotation_from_rotation_vector(np.zeros(3)), np.eye(3))


def test_rotation_vector_keeps_the_second_order_term_of_tiny_angles():
    """Below SMALL_ANGLE the Taylor coefficients keep the second-order term [w]^2 / 2 to relative precision, where
    (1 - cos t) / t^2 would have cancelled (Drake's AngleAxis loses it the same way, so this is checked apart)."""
    w = 1e-6 * np.array([0.6, -0.8, 0.0])
    K = skew(w)
    for R in (rotation_from_rotation_vector(w), kernels.rotation_from_rotation_vector(w)):
        # With w_2 = 0, R[0, 1] = b K^2[0, 1] alone (no 1 beside it to round against): the Taylor b is exact to
        # 1e-16 relative, while (1 - cos t) / t^2 at t = 1e-6 is off by ~2e-4 relative (1.1e-16 / 5e-13).
        np.testing.assert_allclose(R[0, 1], (K @ K)[0, 1] / 2, rtol=1e-9)


def test_axis_angle_matches_drake_angle_axis(rng):
    angles = _edge_angles() + [-a for a in _edge_angles()] + list(rng.uniform(-2 * np.pi, 2 * np.pi, size=8))
    for axis in _axes(rng):
        for angle in angles:
            expected = _drake_axis_angle(axis, angle)
            np.testing.assert_allclose(rotation_from_axis_angle(axis, angle), expected, rtol=0, atol=ROTATION,
                                       err_msg=f"axis {axis}, angle {angle}")
            R = np.empty((3, 3))
            kernels.axis_rotation(axis[0], axis[1], axis[2], angle, R)
            # The kernel writes the same products and sums as the numpy reference: equal to rounding.
            np.testing.assert_allclose(R, expected, rtol=0, atol=ROTATION, err_msg=f"axis {axis}, angle {angle}")


def _quaternions(rng):
    """Random unit quaternions scaled by 0.3-3 (the functions normalise any nonzero norm), both signs of w, the
    identity, and the half turns (w = 0) about each axis."""
    out = [np.array([1.0, 0, 0, 0]), np.array([-2.0, 0, 0, 0])] + [np.concatenate([[0.0], e]) for e in np.eye(3)]
    for q in rng.normal(size=(20, 4)):
        out.append(q / np.linalg.norm(q) * rng.uniform(0.3, 3.0))
    out.append(np.array([1e-9, 1.0, -2.0, 0.5]))  # near a half turn
    return out


def test_rotation_from_quaternion_matches_drake(rng):
    for q in _quaternions(rng):
        expected = RotationMatrix(Quaternion(q / np.linalg.norm(q))).matrix()
        np.testing.assert_allclose(rotation_from_quaternion(q), expected, rtol=0, atol=ROTATION, err_msg=f"q = {q}")
        R = np.empty((3, 3))
        kernels.rotation_from_quaternion(q, R)
        np.testing.assert_allclose(R, expected, rtol=0, atol=ROTATION, err_msg=f"q = {q}")
        # Drake's order is [w, x, y, z]: the scalar part is the cosine of half the angle.
        assert abs(np.trace(expected) - (4 * (q[0] / np.linalg.norm(q)) ** 2 - 1)) < ROTATION


def test_kernel_quaternion_matches_drake_to_quaternion(rng):
    """Each branch of Shepperd's method (trace largest, R_xx, R_yy, R_zz largest), near half turns, the identity."""
    rots = [np.eye(3)] + [_drake_axis_angle(e, t) for e in np.eye(3) for t in (2.6, np.pi - 1e-7)]
    rots += [_drake_axis_angle(a, t) for a in _axes(rng) for t in (1e-9, 0.3, 2.0, 3.1)]
    for R in rots:
        expected = RotationMatrix(R).ToQuaternion().wxyz()
        expected = expected if expected[0] >= 0 else -expected
        np.testing.assert_allclose(np.array(kernels.quaternion(R)), expected, rtol=0, atol=ROTATION,
                                   err_msg=f"R =\n{R}")
