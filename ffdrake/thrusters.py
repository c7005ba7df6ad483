"""Base thrusters: the layout (each thruster's position and direction in B), the wrench they give, the split of a
base wrench into one-sided bounded thrusts (`allocate`, scipy's bounded least squares) and the propellant.

Conventions: a base wrench F_b = [force; torque about Bo] in B, the paper's f_b of (1) (linear first, dual to the
base body twist nu_b = [v_b; w_b] in B). Thrust i is f_i [N] with 0 <= f_i <= f_max; it pushes the base along the
unit direction d_i (in B) at the point p_i (in B), so F_b = B f with B's column i = [d_i; p_i x d_i].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import lsq_linear

from ffdrake.models import BASE_SIDE

G0 = 9.80665  # m/s^2: standard gravity, in the definition of the specific impulse
LAYOUTS = ("faces12",)


@dataclass(frozen=True)
class ThrusterLayout:
    """Thrusters on the base. Args:
        positions: (m, 3) points of application p_i in B [m].
        directions: (m, 3) unit directions d_i in B of the force on the base (the plume leaves along -d_i).
        f_max: the largest thrust of each [N]; each thrust lies in [0, f_max].
    """

    positions: np.ndarray
    directions: np.ndarray
    f_max: float

    def __post_init__(self) -> None:
        p, d = np.asarray(self.positions, float), np.asarray(self.directions, float)
        if p.ndim != 2 or p.shape[1] != 3 or d.shape != p.shape:
            raise ValueError(f"thruster positions {p.shape} and directions {d.shape}: give two (m, 3) arrays.")
        if not np.allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-12):
            raise ValueError("thruster directions must be unit vectors.")
        if not (np.isfinite(self.f_max) and self.f_max > 0):
            raise ValueError(f"f_max = {self.f_max}: the largest thrust must be a positive number [N].")

    @property
    def m(self) -> int:
        """Number of thrusters."""
        return len(self.positions)

    def wrench_matrix(self) -> np.ndarray:
        """B (6 x m): F_b = B f = [sum d_i f_i; sum p_i x d_i f_i], the wrench about Bo in B (paper order)."""
        d = np.asarray(self.directions, float)
        return np.vstack([d.T, np.cross(np.asarray(self.positions, float), d).T])

    def max_wrench(self) -> np.ndarray:
        """The largest force along each axis of B and torque about each [N; N m] (each alone), from `allocate`."""
        B = self.wrench_matrix()
        out = np.empty(6)
        for k in range(6):
            e = np.zeros(6)
            e[k] = 1e6
            out[k] = (B @ allocate(B, e, self.f_max))[k]
        return out


def faces12(size_m: float = BASE_SIDE, f_max: float = 10.0, lever_m: float | None = None) -> ThrusterLayout:
    """The 12-thruster layout on the faces of a cube of side `size_m` centred on Bo (default: the packaged models'
    base, Table I; a loaded model's is plant.base_cube_side): for each axis a of B and each sign s, two thrusters on
    the face at -s a/2 pushing along s a, offset by +-lever_m (default 0.4 size_m) along the next axis b (x -> y ->
    z -> x). A pair fired together gives the force 2 f along s a; fired apart, the torque about the third axis c.
    Every wrench is a non-negative combination (the layout spans R^6 positively): at most 2 f_max of force along
    each axis and 2 f_max lever_m of torque about each, on their own."""
    half = 0.5 * size_m
    lever = 0.4 * size_m if lever_m is None else lever_m
    if not 0 < lever <= half:
        raise ValueError(f"lever_m = {lever}: the offset must lie in (0, {half}] m (on the face).")
    eye = np.eye(3)
    positions, directions = [], []
    for a in range(3):
        b = (a + 1) % 3
        for s in (1.0, -1.0):
            for sigma in (1.0, -1.0):
                positions.append(-s * half * eye[a] + sigma * lever * eye[b])
                directions.append(s * eye[a])
    return ThrusterLayout(np.array(positions), np.array(directions), float(f_max))


def layout_named(name: str, *, size_m: float, f_max: float = 10.0, lever_m: float | None = None) -> ThrusterLayout:
    """The layout of LAYOUTS by name, on a base cube of side `size_m` [m] (plant.base_cube_side reads a model's)."""
    if name == "faces12":
        return faces12(size_m, f_max, lever_m)
    raise ValueError(f"thruster layout {name!r}: choose one of {LAYOUTS}.")


FUEL_WEIGHT = 1e-5  # weight of |f| in `allocate`: picks, among the thrusts that give a wrench, the least co-firing


def allocate(B: np.ndarray, wrench: np.ndarray, f_max: float, weight: np.ndarray | None = None) -> np.ndarray:
    """The thrusts f (m) with 0 <= f <= f_max that minimise |W (B f - wrench)|^2 + FUEL_WEIGHT^2 |f|^2 (W = `weight`,
    6 x 6, identity by default): scipy.optimize.lsq_linear's bounded-variable least squares (method "bvls").

    The small |f| term removes opposed thrusters firing together (B has a null space: four thrusters of one axis
    fired equally give nothing) and costs a relative wrench error of order FUEL_WEIGHT^2. Without it, a command
    the thrusters can give would be met exactly, and any other would be met by the W-orthogonal projection of the
    command onto the convex set of achievable wrenches, which contains 0, so that (W wrench) . (W B f) >= |W B f|^2:
    the achieved wrench never opposes the command (momentum_management's decrease rests on it). What the arm's
    controller feeds forward is B f, the wrench given, whatever f is. B and wrench in one frame and order (here
    [force; torque about Bo] in B)."""
    W = np.eye(6) if weight is None else np.asarray(weight, float)
    m = B.shape[1]
    A = np.vstack([W @ B, FUEL_WEIGHT * np.eye(m)])
    b = np.concatenate([W @ np.asarray(wrench, float), np.zeros(m)])
    res = lsq_linear(A, b, bounds=(0.0, f_max), method="bvls", tol=1e-12)
    return np.clip(res.x, 0.0, f_max)


def propellant_mass(total_impulse_Ns: float, isp_s: float) -> float:
    """The propellant mass [kg] that gives `total_impulse_Ns` = sum_i integral |f_i| dt [N s] at the specific impulse
    isp_s [s]: m = I / (Isp g0) (220 s: hydrazine monopropellant)."""
    if not (np.isfinite(isp_s) and isp_s > 0):
        raise ValueError(f"isp_s = {isp_s}: the specific impulse must be a positive number [s].")
    return float(total_impulse_Ns) / (isp_s * G0)
