"""The control laws and the momentum estimator as pure numeric functions (numpy in, numpy out).

Measurements are what a real robot has: joint angles q and rates qdot, and the end-effector pose in the target
frame (R_TE, p_TE) with its body twist nu_e = [v_e; w_e] in E (a tip camera looking at the target). None of these
functions reads the base state: the base pose in T follows from q and the EE pose, the base twist from (48).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ffdrake import dynamics as dy
from ffdrake.conventions import pose_error, representation_jacobian


@dataclass(frozen=True)
class Gains:
    """Gains of (17)/(30) and (49). Args:
        K: 6x6 stiffness on x~ = [p_TE; 2 eps] [N/m, N m/rad]; symmetric positive definite.
        D: 6x6 damping on nu_e = [v_e; w_e] [N s/m, N m s/rad]; symmetric positive definite.
        D_n: r x r null-space damping on v_n [N m s/rad] (Z normalised as in dynamics.nullspace_basis).
    """

    K: np.ndarray
    D: np.ndarray
    D_n: np.ndarray

    @staticmethod
    def diagonal(K_t: float, K_r: float, D_t: float, D_r: float, D_n: float, r: int) -> "Gains":
        """Gains with translational/rotational blocks K_t I, K_r I, D_t I, D_r I and D_n I (r x r)."""
        K = np.diag([K_t] * 3 + [K_r] * 3)
        D = np.diag([D_t] * 3 + [D_r] * 3)
        return Gains(K=K, D=D, D_n=D_n * np.eye(r))

    def check(self, r: int) -> None:
        """Raise ValueError unless K, D (6x6) and D_n (r x r) are symmetric positive definite."""
        for name, M, size in (("K", self.K, 6), ("D", self.D, 6), ("D_n", self.D_n, r)):
            M = np.asarray(M, dtype=float)
            if M.shape != (size, size):
                raise ValueError(f"gain {name} has shape {M.shape}; expected ({size}, {size}).")
            if size and (not np.allclose(M, M.T) or np.linalg.eigvalsh(0.5 * (M + M.T)).min() <= 0):
                raise ValueError(f"gain {name} must be symmetric positive definite; eigenvalues "
                                 f"{np.linalg.eigvalsh(0.5 * (M + M.T)).round(6).tolist()}.")


@dataclass
class Measurements:
    """Args: q, qdot [rad, rad/s]; R_TE, p_TE: EE pose in T; nu_e: EE body twist [v_e; w_e] in E."""

    q: np.ndarray
    qdot: np.ndarray
    R_TE: np.ndarray
    p_TE: np.ndarray
    nu_e: np.ndarray


def base_pose_in_target(model: dy.RobotModel, q: np.ndarray, R_TE: np.ndarray,
                        p_TE: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """X_TB = X_TE X_BE(q)^{-1}: the base pose in T from q and the measured EE pose."""
    R_BE, p_BE = model.ee_pose_in_base(q)
    R_TB = R_TE @ R_BE.T
    return R_TB, p_TE - R_TB @ p_BE


def estimate(model: dy.RobotModel, m: Measurements) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The momentum estimator (46)-(48): returns (h, v_n, nu_b).

    nu_b = J_b^{-1} (nu_e - J_m qdot) (48); h = L_b nu_b + L_m qdot (46) with L of (7); v_n = N v (47)."""
    R_TB, p_TB = base_pose_in_target(model, m.q, m.R_TE, m.p_TE)
    kin = model.kinematics(R_TB, p_TB, m.q, np.concatenate([np.zeros(6), m.qdot]))
    H = dy.mass_matrix(kin)
    J = dy.ee_jacobian(kin)
    nu_b = np.linalg.solve(J[:, :6], m.nu_e - J[:, 6:] @ m.qdot)
    v = np.concatenate([nu_b, m.qdot])
    L = dy.momentum_matrix(m.R_TE, m.p_TE, J, H)
    h = L @ v
    if model.r:
        Z = dy.nullspace_basis(dy.transformation(J, L), model.redundant)
        v_n = dy.nullspace_matrix(Z, H) @ v
    else:
        v_n = np.zeros(0)
    return h, v_n, nu_b


def pd_torque(model: dy.RobotModel, m: Measurements, gains: Gains) -> np.ndarray:
    """The baseline (49): tau = Jhat_m^T (-J_x~nu^T K x~ - D nu_e)."""
    kin = model.kinematics(np.eye(3), np.zeros(3), m.q, np.zeros(6 + model.n))
    Jh = dy.generalized_jacobian(dy.ee_jacobian(kin), dy.mass_matrix(kin))
    return Jh.T @ _fbar_e(m, gains)


def _fbar_e(m: Measurements, gains: Gains) -> np.ndarray:
    """f_bar_e = -J_x~nu^T K x~ - D nu_e of (17) / (30a)."""
    x = pose_error(m.R_TE, m.p_TE)
    return -representation_jacobian(m.R_TE).T @ (gains.K @ x) - gains.D @ m.nu_e


@dataclass
class DecouplingOutput:
    """The decoupling law's torque and its parts (for logging): tau, f_e, f_n, sigma_min(Jhat_m)."""

    tau: np.ndarray
    f_e: np.ndarray
    f_n: np.ndarray
    sigma_min: float


def decoupling_torque(model: dy.RobotModel, m: Measurements, h: np.ndarray, v_n: np.ndarray,
                      gains: Gains) -> DecouplingOutput:
    """The momentum decoupling control: (15)-(17) for r = 0, (26), (29), (30) for r > 0.

    f_e = C_eh h + C_en v_n - J_x~nu^T K x~ - D nu_e;  f_n = C_nh h + C_ne nu_e - D_n v_n;
    tau = Jhat_m^T f_e + Nhat^T f_n.  The base twist in C_N comes from (48)."""
    R_TB, p_TB = base_pose_in_target(model, m.q, m.R_TE, m.p_TE)
    kin0 = model.kinematics(R_TB, p_TB, m.q, np.concatenate([np.zeros(6), m.qdot]))
    J = dy.ee_jacobian(kin0)
    nu_b = np.linalg.solve(J[:, :6], m.nu_e - J[:, 6:] @ m.qdot)
    t = dy.evaluate(model, R_TB, p_TB, m.q, np.concatenate([nu_b, m.qdot]))
    C = t.C_N
    f_e = C[0:6, 6:12] @ h + _fbar_e(m, gains)
    if model.r:
        f_e = f_e + C[0:6, 12:] @ v_n
        f_n = C[12:, 6:12] @ h + C[12:, 0:6] @ m.nu_e - gains.D_n @ v_n
        tau = t.Jhat_m.T @ f_e + t.N[:, 6:].T @ f_n  # N's joint block is Nhat (27)
    else:
        f_n = np.zeros(0)
        tau = t.Jhat_m.T @ f_e
    return DecouplingOutput(tau=tau, f_e=f_e, f_n=f_n, sigma_min=dy.sigma_min(t.Jhat_m))
