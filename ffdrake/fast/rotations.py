"""Rotations in the compiled path, one kernel each: the quaternion of a rotation matrix, the rotation matrix of a
quaternion (Drake's order [w, x, y, z]) and Rodrigues' formula, for an axis and angle or a rotation vector. Their
numpy references are in ffdrake.conventions (Drake's RotationMatrix, Quaternion, and Rodrigues' formula with the
same rounding as here)."""

from __future__ import annotations

import numpy as np
from numba import njit

from ffdrake.conventions import SMALL_ANGLE


@njit(cache=True)
def quaternion(R):
    """(w, x, y, z) of the unit quaternion of R, w >= 0, by Shepperd's method: the compiled counterpart of Drake's
    RotationMatrix.ToQuaternion (conventions.quaternion_eta_eps), equal to it to rounding."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    k = 0
    best = tr
    if R[0, 0] > best:
        k = 1
        best = R[0, 0]
    if R[1, 1] > best:
        k = 2
        best = R[1, 1]
    if R[2, 2] > best:
        k = 3
    if k == 0:
        s = 2.0 * np.sqrt(1.0 + tr)
        w, x, y, z = 0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s
    elif k == 1:
        s = 2.0 * np.sqrt(1.0 + 2 * R[0, 0] - tr)
        w, x, y, z = (R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s
    elif k == 2:
        s = 2.0 * np.sqrt(1.0 + 2 * R[1, 1] - tr)
        w, x, y, z = (R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s
    else:
        s = 2.0 * np.sqrt(1.0 + 2 * R[2, 2] - tr)
        w, x, y, z = (R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s
    if w < 0:
        return -w, -x, -y, -z
    return w, x, y, z


@njit(cache=True)
def rotation_from_quaternion(x, R):
    """R <- the rotation matrix of the quaternion x[0:4] = (w, x, y, z), normalised first
    (conventions.rotation_from_quaternion)."""
    nrm = np.sqrt(x[0] ** 2 + x[1] ** 2 + x[2] ** 2 + x[3] ** 2)
    w, a, b, c = x[0] / nrm, x[1] / nrm, x[2] / nrm, x[3] / nrm
    R[0, 0] = 1 - 2 * (b * b + c * c)
    R[0, 1] = 2 * (a * b - w * c)
    R[0, 2] = 2 * (a * c + w * b)
    R[1, 0] = 2 * (a * b + w * c)
    R[1, 1] = 1 - 2 * (a * a + c * c)
    R[1, 2] = 2 * (b * c - w * a)
    R[2, 0] = 2 * (a * c - w * b)
    R[2, 1] = 2 * (b * c + w * a)
    R[2, 2] = 1 - 2 * (a * a + b * b)


@njit(cache=True, inline="always")
def _rodrigues(k0, k1, k2, a, b, R):
    """R <- I + a K + b K^2 with K = [k]^, entry by entry (conventions._rodrigues)."""
    R[0, 0] = 1.0 + b * (-k2 * k2 - k1 * k1)
    R[0, 1] = -a * k2 + b * (k1 * k0)
    R[0, 2] = a * k1 + b * (k2 * k0)
    R[1, 0] = a * k2 + b * (k0 * k1)
    R[1, 1] = 1.0 + b * (-k2 * k2 - k0 * k0)
    R[1, 2] = -a * k0 + b * (k2 * k1)
    R[2, 0] = -a * k1 + b * (k0 * k2)
    R[2, 1] = a * k0 + b * (k1 * k2)
    R[2, 2] = 1.0 + b * (-k1 * k1 - k0 * k0)


@njit(cache=True)
def axis_rotation(a0, a1, a2, angle, R):
    """R <- the rotation by `angle` about the unit axis (a0, a1, a2): Rodrigues' I + sin K + (1 - cos) K^2 with
    K = [a]^ (conventions.rotation_from_axis_angle)."""
    _rodrigues(a0, a1, a2, np.sin(angle), 1.0 - np.cos(angle), R)


@njit(cache=True)
def rotation_from_rotation_vector(w):
    """exp([w]^), a new 3x3 array: Rodrigues' formula with the Taylor coefficients below SMALL_ANGLE
    (conventions.rotation_from_rotation_vector)."""
    th = np.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    if th < SMALL_ANGLE:
        a, b = 1.0 - th * th / 6.0, 0.5 - th * th / 24.0
    else:
        a, b = np.sin(th) / th, (1.0 - np.cos(th)) / (th * th)
    R = np.empty((3, 3))
    _rodrigues(w[0], w[1], w[2], a, b, R)
    return R
