"""Frames and orderings, and tested helpers between Drake's and the paper's conventions.

Drake orders a free body's generalized velocities as [w_WB_W; v_WBo_W]: angular first, then linear, both
expressed in the world frame W. The paper (and every function of `ffdrake.dynamics`) uses the base *body twist*
nu_b = [v_b; w_b]: linear first, then angular, both expressed in the base frame B, with v = [nu_b; qdot].
Wrenches and momenta follow their twists: the paper's momentum h_b = [linear; angular about Bo], in B.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RotationMatrix


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b over the last axis of 3-vectors or (..., 3) arrays (np.cross costs ~50 us of dispatch per call)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def skew(w: np.ndarray) -> np.ndarray:
    """[w]^: the 3x3 matrix with skew(w) @ x == cross(w, x)."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def base_velocity_map(R_WB: np.ndarray, n: int) -> np.ndarray:
    """P with v_paper = P @ v_drake, for v_drake = [w_WB_W; v_WBo_W; qdot] and v_paper = [v_b; w_b; qdot] (B).

    P is orthogonal, so v_drake = P.T @ v_paper; generalized forces map the same way (f_paper = P @ f_drake),
    and H_paper = P @ H_drake @ P.T.
    """
    P = np.zeros((6 + n, 6 + n))
    P[0:3, 3:6] = R_WB.T
    P[3:6, 0:3] = R_WB.T
    P[6:, 6:] = np.eye(n)
    return P


def drake_to_paper_velocity(R_WB: np.ndarray, v_drake: np.ndarray) -> np.ndarray:
    """[w_WB_W; v_WBo_W; qdot] (Drake) -> [v_b; w_b; qdot] (paper, body frame B)."""
    v = np.asarray(v_drake, dtype=float)
    return np.concatenate([R_WB.T @ v[3:6], R_WB.T @ v[0:3], v[6:]])


def paper_to_drake_velocity(R_WB: np.ndarray, v_paper: np.ndarray) -> np.ndarray:
    """[v_b; w_b; qdot] (paper, body frame B) -> [w_WB_W; v_WBo_W; qdot] (Drake)."""
    v = np.asarray(v_paper, dtype=float)
    return np.concatenate([R_WB @ v[3:6], R_WB @ v[0:3], v[6:]])


def spatial_to_body_twist(R_WF: np.ndarray, w_WF_W: np.ndarray, v_WFo_W: np.ndarray) -> np.ndarray:
    """Drake's spatial velocity of frame F (w, v in W) -> the paper's body twist [v; w] in F."""
    return np.concatenate([R_WF.T @ v_WFo_W, R_WF.T @ w_WF_W])


def spatial_momentum_to_paper(R_WA: np.ndarray, L_W: np.ndarray, p_W: np.ndarray) -> np.ndarray:
    """Drake's SpatialMomentum about a point (angular L_W, linear p_W, in W) -> [linear; angular] in frame A."""
    return np.concatenate([R_WA.T @ p_W, R_WA.T @ L_W])


def quaternion_wxyz_normalized(q: np.ndarray, *, tol: float = 1e-6) -> np.ndarray:
    """A unit quaternion [w, x, y, z]: normalises one within `tol` of unit norm, refuses anything else."""
    q = np.asarray(q, dtype=float)
    norm = float(np.linalg.norm(q))
    if not np.isfinite(norm) or abs(norm - 1.0) > tol:
        raise ValueError(
            f"base quaternion {q.tolist()} has norm {norm:.6g}; give a unit quaternion [w, x, y, z] "
            f"(norm within {tol} of 1 is normalised)."
        )
    return q / norm


def rotation_from_quaternion(q: np.ndarray) -> np.ndarray:
    """The rotation matrix of the quaternion q in Drake's order [w, x, y, z] (scalar first), normalised first (any
    nonzero norm): Drake's RotationMatrix(Quaternion(q / |q|)). Compiled: fast.rotations.rotation_from_quaternion."""
    q = np.asarray(q, dtype=float)
    return RotationMatrix(Quaternion(q / np.sqrt(q @ q))).matrix()


# Below this angle [rad] the coefficients sin(t)/t and (1 - cos t)/t^2 of exp([w]^) are their Taylor series to t^2:
# the series' error (t^4/120) is below 1e-18 there, while (1 - cos t)/t^2 itself cancels to ~1e-16/t^2 relative.
SMALL_ANGLE = 1e-4


def _rodrigues(K: np.ndarray, a: float, b: float) -> np.ndarray:
    """I + a K + b K^2: Rodrigues' formula, the one home of the rotation of an axis and angle."""
    return np.eye(3) + a * K + b * (K @ K)


def rotation_from_axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    """exp(angle [axis]^): the rotation by `angle` [rad] (any sign) about the unit vector `axis`, as Drake's
    RotationMatrix(AngleAxis(angle, axis)), by Rodrigues' I + sin K + (1 - cos) K^2 with K = [axis]^ (this rounding,
    not Eigen's, is the one the region-Q figures of `ffdrake reproduce` were computed with). Compiled:
    fast.rotations.axis_rotation."""
    return _rodrigues(skew(axis), np.sin(angle), 1.0 - np.cos(angle))


def rotation_from_rotation_vector(w: np.ndarray) -> np.ndarray:
    """exp([w]^): the rotation by |w| [rad] about w / |w| (the identity at w = 0), as Drake's
    RotationMatrix(AngleAxis(|w|, w / |w|)), by Rodrigues' I + (sin t / t) [w]^ + ((1 - cos t) / t^2) [w]^2 with
    t = |w|, the coefficients by their Taylor series below SMALL_ANGLE. Compiled:
    fast.rotations.rotation_from_rotation_vector."""
    th = float(np.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]))
    if th < SMALL_ANGLE:
        a, b = 1.0 - th * th / 6.0, 0.5 - th * th / 24.0
    else:
        a, b = np.sin(th) / th, (1.0 - np.cos(th)) / (th * th)
    return _rodrigues(skew(w), a, b)


def pose_error(R_TE: np.ndarray, p_TE: np.ndarray) -> np.ndarray:
    """The local coordinates x~ of the EE pose in the target frame: [p_TE; 2 eps] with eps the vector part of the
    unit quaternion of R_TE (scalar part eta >= 0). The factor 2 makes the small-angle rotational stiffness of
    (17) equal to K_r."""
    eta, eps = quaternion_eta_eps(R_TE)
    return np.concatenate([p_TE, 2.0 * eps])


def representation_jacobian(R_TE: np.ndarray) -> np.ndarray:
    """J_x~nu of (18): d/dt x~ = J_x~nu @ nu_e for x~ = pose_error(...) and nu_e = [v_e; w_e] in E.

    d/dt p_TE = R_TE v_e and d/dt (2 eps) = (eta I + [eps]^) w_e.
    """
    eta, eps = quaternion_eta_eps(R_TE)
    J = np.zeros((6, 6))
    J[0:3, 0:3] = R_TE
    J[3:6, 3:6] = eta * np.eye(3) + skew(eps)
    return J


def quaternion_eta_eps(R: np.ndarray) -> tuple[float, np.ndarray]:
    """(eta, eps) of the unit quaternion of R with eta >= 0 (Drake's RotationMatrix.ToQuaternion, canonical)."""
    q = RotationMatrix(np.asarray(R, dtype=float)).ToQuaternion().wxyz()
    return float(q[0]), q[1:]
