"""The control laws and the momentum estimator as pure numeric functions (numpy in, numpy out).

Measurements are what a real robot has: joint angles q and rates qdot, and the end-effector pose in the target
frame (R_TE, p_TE) with its body twist nu_e = [v_e; w_e] in E (a tip camera looking at the target). None of these
functions reads the base state: the base pose in T follows from q and the EE pose, the base twist from (48).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ffdrake import dynamics as dy
from ffdrake.conventions import pose_error, quaternion_eta_eps, representation_jacobian, skew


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


def base_twist(J: np.ndarray, m: Measurements) -> np.ndarray:
    """(48): the base body twist nu_b = J_b^{-1} (nu_e - J_m qdot) from the EE Jacobian J = [J_b J_m] of (3) at q
    and the measured rates. Raises SingularConfigurationError if J_b is singular (non-finite measurements)."""
    try:
        return np.linalg.solve(J[:, :6], m.nu_e - J[:, 6:] @ m.qdot)
    except np.linalg.LinAlgError:
        raise dy.singular_matrix_error("J_b", m.q) from None


def estimate(model: dy.RobotModel, m: Measurements) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The momentum estimator (46)-(48): returns (h, v_n, nu_b).

    nu_b = J_b^{-1} (nu_e - J_m qdot) (48); h = L_b nu_b + L_m qdot (46) with L of (7); v_n = N v (47)."""
    R_TB, p_TB = base_pose_in_target(model, m.q, m.R_TE, m.p_TE)
    kin = model.kinematics(R_TB, p_TB, m.q, np.concatenate([np.zeros(6), m.qdot]))
    H = dy.mass_matrix(kin)
    J = dy.ee_jacobian(kin)
    nu_b = base_twist(J, m)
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


def measured_terms(model: dy.RobotModel, m: Measurements) -> dy.Terms:
    """dynamics.evaluate at the state the measurements give: X_TB from q and the EE pose, the base twist from
    (48). Raises SingularConfigurationError as evaluate does."""
    R_TB, p_TB = base_pose_in_target(model, m.q, m.R_TE, m.p_TE)
    kin0 = model.kinematics(R_TB, p_TB, m.q, np.concatenate([np.zeros(6), m.qdot]))
    nu_b = base_twist(dy.ee_jacobian(kin0), m)
    return dy.evaluate(model, R_TB, p_TB, m.q, np.concatenate([nu_b, m.qdot]))


def decoupling_torque(model: dy.RobotModel, m: Measurements, h: np.ndarray, v_n: np.ndarray,
                      gains: Gains) -> DecouplingOutput:
    """The momentum decoupling control: (15)-(17) for r = 0, (26), (29), (30) for r > 0.

    f_e = C_eh h + C_en v_n - J_x~nu^T K x~ - D nu_e;  f_n = C_nh h + C_ne nu_e - D_n v_n;
    tau = Jhat_m^T f_e + Nhat^T f_n.  The base twist in C_N comes from (48)."""
    t = measured_terms(model, m)
    return decoupling_from_blocks(t.Jhat_m, t.N, t.C_N, m, h, v_n, gains)


def decoupling_from_blocks(Jhat_m: np.ndarray, N: np.ndarray, C_N: np.ndarray, m: Measurements, h: np.ndarray,
                           v_n: np.ndarray, gains: Gains) -> DecouplingOutput:
    """decoupling_torque from Section IV's matrices at the state: Jhat_m (12), N (23; r x (6 + n), no rows for
    r = 0) and C_N (24b), whatever computed them (ffdrake.dynamics, or a peer's terms: ffdrake.pinocchio_peer)."""
    C = C_N
    f_e = C[0:6, 6:12] @ h + _fbar_e(m, gains)
    if N.shape[0]:
        f_e = f_e + C[0:6, 12:] @ v_n
        f_n = C[12:, 6:12] @ h + C[12:, 0:6] @ m.nu_e - gains.D_n @ v_n
        tau = Jhat_m.T @ f_e + N[:, 6:].T @ f_n  # N's joint block is Nhat (27)
    else:
        f_n = np.zeros(0)
        tau = Jhat_m.T @ f_e
    return DecouplingOutput(tau=tau, f_e=f_e, f_n=f_n, sigma_min=dy.sigma_min(Jhat_m))


@dataclass(frozen=True)
class LinearTarget:
    """The linear closed loop imposed by feedback linearization: Lambda_x x~'' + D_x x~' + K x~ = 0 and
    M_n0 v_n' + D_n v_n = 0, with constant Lambda_x = J_x0^-T M_e0 J_x0^-1, D_x = J_x0^-T D J_x0^-1 and M_n0
    taken at the initial state (J_x0 = J_x~nu there), so the three controllers share K, D, D_n and the nominal
    bandwidth. Args: Lambda_x, D_x (6x6), M_n0 (r x r)."""

    Lambda_x: np.ndarray
    D_x: np.ndarray
    M_n0: np.ndarray

    @staticmethod
    def at(model: dy.RobotModel, m: Measurements, gains: Gains) -> "LinearTarget":
        R_TB, p_TB = base_pose_in_target(model, m.q, m.R_TE, m.p_TE)
        b = dy.evaluate(model, R_TB, p_TB, m.q, np.zeros(6 + model.n)).blocks()
        Jx_inv = np.linalg.inv(representation_jacobian(m.R_TE))
        return LinearTarget(Lambda_x=Jx_inv.T @ b["M_e"] @ Jx_inv, D_x=Jx_inv.T @ gains.D @ Jx_inv, M_n0=b["M_n"])


def representation_jacobian_dot(R_TE: np.ndarray, w_e: np.ndarray) -> np.ndarray:
    """d/dt J_x~nu for (18): blockdiag(R_TE [w_e]^, eta-dot I + [eps-dot]^), eta-dot = -eps.w_e / 2,
    eps-dot = (eta I + [eps]^) w_e / 2 (quaternion kinematics with the body angular velocity w_e)."""
    eta, eps = quaternion_eta_eps(R_TE)
    eta_dot = -0.5 * eps @ w_e
    eps_dot = 0.5 * (eta * w_e + np.cross(eps, w_e))
    Jd = np.zeros((6, 6))
    Jd[:3, :3] = R_TE @ skew(w_e)
    Jd[3:, 3:] = eta_dot * np.eye(3) + skew(eps_dot)
    return Jd


def feedback_linearization_torque(model: dy.RobotModel, m: Measurements, h: np.ndarray, v_n: np.ndarray,
                                  gains: Gains, target: LinearTarget) -> DecouplingOutput:
    """Exact operational-space feedback linearization [11] with momentum, from (28) with h-dot = 0:

        f_e = M_e a_e + C_e nu_e + C_eh h + C_en v_n,   f_n = M_n a_n + C_ne nu_e + C_nh h + C_n v_n,
        tau = Jhat_m^T f_e + Nhat^T f_n                                  (26)

    make nu_e-dot = a_e and v_n-dot = a_n exactly; with
        a_e = J_x~nu^-1 (x~''_d - J_x~nu-dot nu_e),  x~''_d = -Lambda_x^-1 (D_x J_x~nu nu_e + K x~),
        a_n = -M_n0^-1 D_n v_n
    the pose error obeys the linear ODE Lambda_x x~'' + D_x x~' + K x~ = 0 (and M_n0 v_n' + D_n v_n = 0)."""
    t = measured_terms(model, m)
    return feedback_linearization_from_terms(t.M_N, t.C_N, t.Jhat_m, t.N[:, 6:], m, h, v_n, gains, target)


def feedback_linearization_from_terms(M_N: np.ndarray, C_N: np.ndarray, Jhat_m: np.ndarray, Nhat: np.ndarray,
                                      m: Measurements, h: np.ndarray, v_n: np.ndarray, gains: Gains,
                                      target: LinearTarget) -> DecouplingOutput:
    """`feedback_linearization_torque` from the transformed dynamics (24) at the state (any implementation)."""
    r = Nhat.shape[0]
    b = {**dy.named_blocks(M_N, r, "M"), **dy.named_blocks(C_N, r, "C")}
    x = pose_error(m.R_TE, m.p_TE)
    Jx = representation_jacobian(m.R_TE)
    xdd = -np.linalg.solve(target.Lambda_x, target.D_x @ (Jx @ m.nu_e) + gains.K @ x)
    a_e = np.linalg.solve(Jx, xdd - representation_jacobian_dot(m.R_TE, m.nu_e[3:]) @ m.nu_e)
    f_e = b["M_e"] @ a_e + b["C_e"] @ m.nu_e + b["C_eh"] @ h
    if r:
        a_n = -np.linalg.solve(target.M_n0, gains.D_n @ v_n)
        f_e = f_e + b["C_en"] @ v_n
        f_n = b["M_n"] @ a_n + b["C_ne"] @ m.nu_e + b["C_nh"] @ h + b["C_n"] @ v_n
        tau = Jhat_m.T @ f_e + Nhat.T @ f_n
    else:
        f_n = np.zeros(0)
        tau = Jhat_m.T @ f_e
    return DecouplingOutput(tau=tau, f_e=f_e, f_n=f_n, sigma_min=dy.sigma_min(Jhat_m))


# ---------------------------------------------------------------------------------------------------------------
# Base thrusters: the decoupling control with the full (28), h-dot != 0.


@dataclass
class ThrustCompensation:
    """What a known base wrench F_b adds to the decoupling law (see `thrust_compensation`): the torque tau (n) and
    its parts f_e (6) and f_n (r), and h_dot (6, the momentum rate it causes, about To in T)."""

    tau: np.ndarray
    f_e: np.ndarray
    f_n: np.ndarray
    h_dot: np.ndarray


def thrust_compensation(t: dy.Terms, R_TB: np.ndarray, p_TB: np.ndarray, F_b: np.ndarray) -> ThrustCompensation:
    """The decoupling law's extra terms for a known base wrench F_b = [force; torque about Bo] in B (the achieved
    thrust), from (28) with h-dot != 0. `t` = dynamics.evaluate at the state, with the base pose X_TB = (R_TB, p_TB).

    With the base actuated, (1) reads H v' + S v = [F_b; tau]. Transformed by T_N^-T as (24), and with tau of (26)
    (which gives T_N^-T [0; tau] = [f_e; -A J_b H_b^-1 J_b^T f_e; f_n], the right side of (28)), the wrench adds
    g = T_N^-T [F_b; 0] = (T_N^-1)[:6, :]^T F_b = [g_e; g_h; g_n]:

        M_e nu_e' + M_eh h' + C_e nu_e + C_eh h + C_en v_n = f_e + g_e            (28, first row)
        M_eh^T nu_e' + M_h h' + C_he nu_e + C_h h + C_hn v_n = -A J_b H_b^-1 J_b^T f_e + g_h
        M_n v_n' + C_ne nu_e + C_nh h + C_n v_n = f_n + g_n                       (M_nh = 0, (23))

    Inserting the first row into the second no longer gives h' = 0 but h' = G F_b (the wrench moved to To in T,
    momentum_management.wrench_to_target; the internal f_e cancels as before), so the term M_eh h' of the first row
    no longer vanishes. The law (29) extended by

        f_e += M_eh h' - g_e,   f_n += -g_n,   h' = G F_b,   tau += Jhat_m^T (M_eh h' - g_e) - Nhat^T g_n

    leaves (31a)-(31b) exactly as without thrust: the end effector and the null-space motion do not feel F_b. For
    F_b = 0 every extra term is zero and the law is the paper's. `thrust_compensation_torque` computes the same
    torque from q alone."""
    F_b = np.asarray(F_b, dtype=float)
    r = t.r
    b = t.blocks()
    h_dot = dy.adjoint_inverse_transpose(R_TB, p_TB) @ F_b
    g = t.T_N_inv[:6, :].T @ F_b
    f_e = b["M_eh"] @ h_dot - g[0:6]
    f_n = -g[12:12 + r]
    return ThrustCompensation(tau=t.Jhat_m.T @ f_e + t.N[:, 6:].T @ f_n, f_e=f_e, f_n=f_n, h_dot=h_dot)


def thrust_compensation_matrix(H: np.ndarray, T_N_inv: np.ndarray) -> np.ndarray:
    """Gamma (n x 6) with tau_c = Gamma F_b, the torque of `thrust_compensation`, from H and T_N^-1 evaluated with
    the base frame as the reference (X_TB = identity, where G = I): Gamma = (H T_N^-1)[6:, 6:12].

    Why: the extra terms make the wrench change the generalized acceleration by the delta with J delta = 0 (no EE
    acceleration), N delta = 0 (no null-space acceleration) and L delta = h' = G F_b, i.e. delta = T_N^-1 [0; G F_b;
    0], which the generalized force H delta = [F_b; tau_c] produces. delta, hence tau_c, depends on q alone (the
    frame of h cancels), so it can be computed in B."""
    return (H @ T_N_inv)[6:, 6:12]


def thrust_compensation_torque(model: dy.RobotModel, q: np.ndarray, F_b: np.ndarray) -> np.ndarray:
    """tau_c = Gamma(q) F_b of `thrust_compensation_matrix` (reference path: dynamics.evaluate in B)."""
    n = model.n
    t = dy.evaluate(model, np.eye(3), np.zeros(3), q, np.zeros(6 + n))
    return thrust_compensation_matrix(t.H, t.T_N_inv) @ np.asarray(F_b, dtype=float)


def compensated_decoupling_torque(model: dy.RobotModel, m: Measurements, h: np.ndarray, v_n: np.ndarray,
                                  gains: Gains, F_b: np.ndarray) -> DecouplingOutput:
    """The decoupling law (26), (29), (30) with the thrust terms of `thrust_compensation` for the achieved base
    wrench F_b ([force; torque about Bo] in B): tau = tau_paper + Jhat_m^T (M_eh h' - g_e) - Nhat^T g_n."""
    out = decoupling_torque(model, m, h, v_n, gains)
    R_TB, p_TB = base_pose_in_target(model, m.q, m.R_TE, m.p_TE)
    c = thrust_compensation(measured_terms(model, m), R_TB, p_TB, F_b)
    return DecouplingOutput(tau=out.tau + c.tau, f_e=out.f_e + c.f_e, f_n=out.f_n + c.f_n, sigma_min=out.sigma_min)
