"""The momentum decoupling control extended to a moving reference: the end effector E holds a grasp frame G that
moves (a tumbling target). Pure numeric functions, numpy in, numpy out.

Measurements (what a tip camera sees): q, qdot, the pose of E in G (R_GE, p_GE) and the twist of E relative to G,
nu_r = [v_r; w_r] in E (body twist of X_GE); they travel in `controllers.Measurements` with R_TE := R_GE,
p_TE := p_GE, nu_e := nu_r. The target's own motion (`GraspMotion`): G's body twist V_G = [v_G; w_G] relative to
the inertial frame, in G, and its time derivative A_G. Paper order (linear first) and body frames throughout.

Derivation. Let T(t) be the inertial frame that coincides with G at the instant t. Equations (1)-(30) hold for any
inertial T, so at every instant they hold for T(t), with x~ = the local coordinates of X_GE (X_TE = X_GE at t) and
the EE's inertial body twist

    nu_e = nu_r + nu_f,   nu_f = Ad_{X_EG} V_G                                                    (twist of G at E)

(Ad of (6)). The momentum about T(t), h = L v of (7), is what (46)-(48) give with these nu_e and X_TE; h-dot = 0
holds in any one inertial frame, so the first and third rows of (28) are, at every instant,

    M_e nu_e' + C_e nu_e + C_eh h + C_en v_n = f_e,    M_n v_n' + C_ne nu_e + C_nh h + C_n v_n = f_n.   (28)

The blocks M_e, C_e, M_n, C_n, C_ne, C_en and the products C_eh h, C_nh h do not depend on where the inertial frame
is (a constant change of frame multiplies L, so T of (8), by blockdiag(I, P) and h by P: C_N is congruent to
blockdiag(I, P^-T, I) and Z of footnote 3 is unchanged), which is why T(t) may move from instant to instant.
Differentiating nu_f (X_GE moves with nu_r, so d/dt Ad_{X_EG} = -ad(nu_r) Ad_{X_EG}):

    nu_f' = a_f = Ad_{X_EG} A_G - ad(nu_r) nu_f,   ad([v; w]) = [[w^, v^], [0, w^]].

The law (29)-(30) with the error of E relative to G and the feedforward of G's twist and acceleration,

    f_e = C_eh h + C_en v_n + M_e a_f + C_e nu_f - J_x~nu^T K x~ - D nu_r,                      (29a) + (30a)
    f_n = C_nh h + C_ne nu_e - D_n v_n,                                                         (29b) + (30b)
    tau = Jhat_m^T f_e + Nhat^T f_n,                                                            (26)

makes (28), with nu_r' = nu_e' - a_f,

    M_e nu_r' + C_e nu_r + D nu_r + J_x~nu^T K x~ = 0,   M_n v_n' + C_n v_n + D_n v_n = 0,      (31) with nu_r

and x~' = J_x~nu nu_r (18) for the relative pose. This is (31) with nu_e replaced by nu_r, so Sec. V goes through
unchanged: V = 1/2 nu_r^T M_e nu_r + 1/2 v_n^T M_n v_n + 1/2 x~^T K x~ (37) has, by the skew symmetry of
M_N' - 2 C_N (33) (the e-e and n-n blocks of a skew matrix are skew), V' = -nu_r^T D nu_r - v_n^T D_n v_n <= 0
(40); with the target's twist, acceleration and jerk bounded (a torque-free body's are), Lemma 1 and the double
Barbalat argument (41)-(44) give nu_r -> 0, v_n -> 0, x~ -> 0 while q stays in Q. With V_G = A_G = 0, nu_f = a_f = 0
and the law is (26), (29), (30) exactly (the feedforward adds zeros: tested bit for bit).

The PD baseline (49) gets the same feedforward: tau = Jhat_m^T (M_e a_f + C_e nu_f - J_x~nu^T K x~ - D nu_r); the
momentum term C_eh h is what it leaves uncompensated. Feedback linearization (the comparator) extends at no cost:
its commanded EE acceleration becomes a_f + J_x~nu^{-1} (x~''_d - J_x~nu' nu_r).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ffdrake import controllers as ctl
from ffdrake import dynamics as dy
from ffdrake.controllers import (DecouplingOutput, Gains, LinearTarget, Measurements, _fbar_e,
                                 representation_jacobian_dot)
from ffdrake.conventions import pose_error, representation_jacobian, skew


@dataclass(frozen=True)
class GraspMotion:
    """The grasp frame's motion relative to the inertial frame. Args:
        V_G: G's body twist [v_G; w_G] in G [m/s, rad/s]. A_G: d/dt V_G (components in G) [m/s^2, rad/s^2].
    """

    V_G: np.ndarray
    A_G: np.ndarray

    @staticmethod
    def still() -> "GraspMotion":
        return GraspMotion(V_G=np.zeros(6), A_G=np.zeros(6))


def twist_ad(nu: np.ndarray) -> np.ndarray:
    """ad(nu) for a twist nu = [v; w] (paper order): [[w^, v^], [0, w^]], so that ad(a) b is the Lie bracket."""
    A = np.zeros((6, 6))
    A[:3, :3] = skew(nu[3:])
    A[:3, 3:] = skew(nu[:3])
    A[3:, 3:] = A[:3, :3]
    return A


def reference_twist(R_GE: np.ndarray, p_GE: np.ndarray, V_G: np.ndarray) -> np.ndarray:
    """nu_f = Ad_{X_EG} V_G: the twist, in E, that E would have if it were fixed on G (body twists [v; w])."""
    R_EG = R_GE.T
    return dy.adjoint(R_EG, -R_EG @ p_GE) @ V_G


def reference_acceleration(R_GE: np.ndarray, p_GE: np.ndarray, nu_r: np.ndarray, nu_f: np.ndarray,
                           A_G: np.ndarray) -> np.ndarray:
    """a_f = d/dt nu_f = Ad_{X_EG} A_G - ad(nu_r) nu_f (components in E), with nu_r E's twist relative to G in E."""
    R_EG = R_GE.T
    return dy.adjoint(R_EG, -R_EG @ p_GE) @ A_G - twist_ad(nu_r) @ nu_f


def inertial_measurements(m: Measurements, nu_f: np.ndarray) -> Measurements:
    """The measurements as the paper's laws read them, in the inertial frame T(t) that coincides with G now: the
    same pose (X_TE = X_GE) and E's inertial body twist nu_e = nu_r + nu_f."""
    return Measurements(q=m.q, qdot=m.qdot, R_TE=m.R_TE, p_TE=m.p_TE, nu_e=m.nu_e + nu_f)


def estimate(model: dy.RobotModel, m: Measurements, g: GraspMotion) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(46)-(48) for a moving G: (h, v_n, nu_b) with h about G's current origin, in G (the inertial frame T(t)),
    from the relative measurements and G's twist."""
    return ctl.estimate(model, inertial_measurements(m, reference_twist(m.R_TE, m.p_TE, g.V_G)))


@dataclass
class Feedforward:
    """The reference's twist nu_f and acceleration a_f at E (in E), and the inertial measurements."""

    nu_f: np.ndarray
    a_f: np.ndarray
    inertial: Measurements


def feedforward(m: Measurements, g: GraspMotion) -> Feedforward:
    nu_f = reference_twist(m.R_TE, m.p_TE, g.V_G)
    return Feedforward(nu_f=nu_f, a_f=reference_acceleration(m.R_TE, m.p_TE, m.nu_e, nu_f, g.A_G),
                       inertial=inertial_measurements(m, nu_f))


def decoupling_tracking_from_terms(M_N: np.ndarray, C_N: np.ndarray, Jhat_m: np.ndarray, Nhat: np.ndarray,
                                   m: Measurements, ff: Feedforward, h: np.ndarray, v_n: np.ndarray,
                                   gains: Gains) -> DecouplingOutput:
    """The moving-reference decoupling law (see the module docstring) from the transformed dynamics (24) at the
    inertial state (any implementation):

        f_e = C_eh h + C_en v_n - J_x~nu^T K x~ - D nu_r + M_e a_f + C_e nu_f,   f_n = C_nh h + C_ne nu_e - D_n v_n,
        tau = Jhat_m^T f_e + Nhat^T f_n,

    in the order of controllers.decoupling_torque, so that it is that law bit for bit when nu_f = a_f = 0."""
    r = Nhat.shape[0]
    C = C_N
    f_e = C[0:6, 6:12] @ h + _fbar_e(m, gains)
    if r:
        f_e = f_e + C[0:6, 12:] @ v_n
        f_n = C[12:, 6:12] @ h + C[12:, 0:6] @ ff.inertial.nu_e - gains.D_n @ v_n
    else:
        f_n = np.zeros(0)
    f_e = f_e + (M_N[0:6, 0:6] @ ff.a_f + C[0:6, 0:6] @ ff.nu_f)
    tau = Jhat_m.T @ f_e + Nhat.T @ f_n if r else Jhat_m.T @ f_e
    return DecouplingOutput(tau=tau, f_e=f_e, f_n=f_n, sigma_min=dy.sigma_min(Jhat_m))


def decoupling_tracking_torque(model: dy.RobotModel, m: Measurements, g: GraspMotion, h: np.ndarray,
                               v_n: np.ndarray, gains: Gains) -> DecouplingOutput:
    """The momentum decoupling control with a moving reference G: (26), (29), (30) with the error of E relative to
    G and the feedforward of G's twist and acceleration (module docstring). `m` holds the relative measurements
    (X_GE, nu_r), `h` and `v_n` come from `estimate` (or the truth) about G's current frame."""
    ff = feedforward(m, g)
    t = ctl.measured_terms(model, ff.inertial)
    return decoupling_tracking_from_terms(t.M_N, t.C_N, t.Jhat_m, t.N[:, 6:], m, ff, h, v_n, gains)


def pd_tracking_from_terms(M_N: np.ndarray, C_N: np.ndarray, Jhat_m: np.ndarray, m: Measurements, ff: Feedforward,
                           gains: Gains) -> np.ndarray:
    """The PD baseline (49) with the feedforward: tau = Jhat_m^T (-J_x~nu^T K x~ - D nu_r + M_e a_f + C_e nu_f)."""
    return Jhat_m.T @ (_fbar_e(m, gains) + (M_N[0:6, 0:6] @ ff.a_f + C_N[0:6, 0:6] @ ff.nu_f))


def pd_tracking_torque(model: dy.RobotModel, m: Measurements, g: GraspMotion, gains: Gains) -> np.ndarray:
    """`pd_tracking_from_terms` at the state the measurements give."""
    ff = feedforward(m, g)
    t = ctl.measured_terms(model, ff.inertial)
    return pd_tracking_from_terms(t.M_N, t.C_N, t.Jhat_m, m, ff, gains)


def feedback_linearization_tracking_from_terms(M_N: np.ndarray, C_N: np.ndarray, Jhat_m: np.ndarray,
                                               Nhat: np.ndarray, m: Measurements, ff: Feedforward, h: np.ndarray,
                                               v_n: np.ndarray, gains: Gains,
                                               target: LinearTarget) -> DecouplingOutput:
    """Feedback linearization (controllers.feedback_linearization_from_terms) with a moving reference: the EE
    acceleration commanded is a_f + J_x~nu^{-1} (x~''_d - J_x~nu' nu_r), x~''_d = -Lambda_x^{-1} (D_x J_x~nu nu_r
    + K x~), so that x~ (of X_GE) obeys Lambda_x x~'' + D_x x~' + K x~ = 0; C_e and C_ne act on the inertial nu_e."""
    r = Nhat.shape[0]
    b = {**dy.named_blocks(M_N, r, "M"), **dy.named_blocks(C_N, r, "C")}
    x = pose_error(m.R_TE, m.p_TE)
    Jx = representation_jacobian(m.R_TE)
    xdd = -np.linalg.solve(target.Lambda_x, target.D_x @ (Jx @ m.nu_e) + gains.K @ x)
    a_e = np.linalg.solve(Jx, xdd - representation_jacobian_dot(m.R_TE, m.nu_e[3:]) @ m.nu_e) + ff.a_f
    nu_e = ff.inertial.nu_e
    f_e = b["M_e"] @ a_e + b["C_e"] @ nu_e + b["C_eh"] @ h
    if r:
        a_n = -np.linalg.solve(target.M_n0, gains.D_n @ v_n)
        f_e = f_e + b["C_en"] @ v_n
        f_n = b["M_n"] @ a_n + b["C_ne"] @ nu_e + b["C_nh"] @ h + b["C_n"] @ v_n
        tau = Jhat_m.T @ f_e + Nhat.T @ f_n
    else:
        f_n = np.zeros(0)
        tau = Jhat_m.T @ f_e
    return DecouplingOutput(tau=tau, f_e=f_e, f_n=f_n, sigma_min=dy.sigma_min(Jhat_m))


def feedback_linearization_tracking_torque(model: dy.RobotModel, m: Measurements, g: GraspMotion, h: np.ndarray,
                                           v_n: np.ndarray, gains: Gains,
                                           target: LinearTarget) -> DecouplingOutput:
    """`feedback_linearization_tracking_from_terms` at the state the measurements give."""
    ff = feedforward(m, g)
    t = ctl.measured_terms(model, ff.inertial)
    return feedback_linearization_tracking_from_terms(t.M_N, t.C_N, t.Jhat_m, t.N[:, 6:], m, ff, h, v_n, gains,
                                                      target)
