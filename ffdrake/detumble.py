"""Detumbling after capture: the servicer holding the target rigidly at E, its joined dynamics and momentum, and the
computed-torque joint hold with thruster momentum dumping (pure numeric functions, numpy in, numpy out).

Conventions: the paper's. v = [nu_b; qdot] with the base body twist nu_b = [v_b; w_b] in B (linear first);
nu_e = [v_e; w_e] the EE body twist in E; wrenches and momenta [force; torque] / [linear; angular] dual to them
(F_b in B about Bo, the payload's in E about Eo); h about To in T. Frames: B the base, E the end effector, G the
target's grasp frame, P the target's body frame (target.TargetBody's "B"), Pcm its CoM, T the inertial frame.

The payload. Once the gripper has closed, the target is rigidly attached to E at the grasp X_EG0 (the pose of G in
E at closing), so X_EP = X_EG0 X_GP. Its spatial inertia about Eo in E (`payload_inertia`), with c = p_EPcm and
I_c its rotational inertia about Pcm in E, is

    M_P = [[m I, -m [c]^], [m [c]^, I_c - m [c]^ [c]^]],   [p_P; l_P] = M_P nu_e,

p_P its linear momentum and l_P its angular momentum about Eo. Newton-Euler in E about the moving point Eo gives the
wrench F_P (in E at Eo) that E must exert on it:

    F_P = M_P nu_e' + g_P(nu_e),   g_P = [w_e x p_P; w_e x l_P + v_e x p_P]   (the gyroscopic term).

The joined dynamics. The servicer obeys (1), H v' + S v = f + J^T F_E, where F_E = -F_P is the payload's reaction
on E and J^T maps a wrench at E to generalized forces (dual to nu_e = J v of (3), F_E . nu_e = (J^T F_E) . v).
With nu_e' = J v' + J' v (the time derivative of (3)):

    H_J v' + c_J = f,   H_J = H + J^T M_P J,   c_J = S v + J^T (M_P J' v + g_P(J v)),   f = [F_b; tau]   (J1)

in the servicer's coordinates, partitioned as (2): H_J = [[H_Jb, H_Jbm], [H_Jbm^T, H_Jm]], c_J = [c_b; c_m].

The joined momentum. The servicer's h about To in T is (7), h = L v = A^-T J_b^-T h_b of (5) with h_b of (4);
A^-T J_b^-T = G(X_TB) = momentum_management.wrench_to_target (J_b = Ad_{X_EB}, A = Ad_{X_TE}). The payload's
momentum at Eo in E, M_P nu_e, is A^-T M_P nu_e about To in T = G(X_TB) J_b^T M_P nu_e. So

    h_J = G(X_TB) (H[:6] v + J_b^T M_P J v) = G(X_TB) H_J[:6] v   (J2)

(4) and (5) applied to the joined system: H_J's base rows are its locked inertia and coupling, as H's are the
servicer's. Only the base wrench changes it: dh_J/dt = G(X_TB) F_b (the joint torques are internal).

The law (`joint_hold_torque`): the thrusters drive h_J to zero, momentum_management.dumping_thrusts(h = h_J, h_cmd =
0); the arm holds its configuration at the grasp, q_hold (where the capture law kept it in Q), by the computed-torque
joint law

    qdd_des = -K_p (q - q_hold) - K_d qdot,
    vdot_b = H_Jb^-1 (F_b - c_b - H_Jbm qdd_des),   tau = H_Jbm^T vdot_b + H_Jm qdd_des + c_m,

the rows of (J1) solved for the base acceleration given the known base wrench F_b the thrusters give, then for the
torques. The controller (systems.detumble.DetumbleController) reads the payload's reaction from a wrist force-torque
sensor at E instead of the rigid model: the servicer alone obeys H v' + S v = f + J^T F_E with F_E the measured
wrench on E (in E at Eo), so the same solve runs with H and the bias S v - J^T F_E (`wrist_bias`) (J3). A rigid
grasp gives F_E = -(M_P nu_e' + g_P), with which (J3) is (J1): the two agree (tests/test_detumble.py). (J3) does not
assume the grasp rigid, and so stays stable on the stiff spring-damper the gripper closes, for K_d / K_p above the
lag with which its torque reaches the payload's (HoldGains): (J1) fed the arm's light links the torques that would
move 800 kg rigidly, and diverged within milliseconds of the closing. Then tau is
clipped to [-tau_max, tau_max] joint by joint (`saturated` says whether any joint was clipped:
then qdd differs from qdd_des). Unsaturated, each joint obeys qdd = qdd_des exactly and q - q_hold decays as a
damped oscillator; the joined system, rigid once q = q_hold, is brought to rest by the thrusters alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ffdrake.conventions import skew
from ffdrake.dynamics import adjoint_inverse_transpose
from ffdrake.errors import ScenarioError
from ffdrake.target import TargetBody
from ffdrake.thrusters import ThrusterLayout


def payload_inertia(body: TargetBody, R_EG: np.ndarray, p_EG: np.ndarray) -> np.ndarray:
    """M_P (6 x 6): the target's spatial inertia about Eo in E for the grasp X_EG0 = (R_EG, p_EG), paper order
    (linear first): [[m I, -m [c]^], [m [c]^, I_c - m [c]^ [c]^]] with c = p_EPcm, I_c about Pcm in E."""
    R_EP = R_EG @ body.R_BG.T
    p_EP = p_EG - R_EP @ body.p_BG
    c = p_EP + R_EP @ body.com_B
    m = body.mass
    C = skew(c)
    M = np.empty((6, 6))
    M[:3, :3] = m * np.eye(3)
    M[:3, 3:] = -m * C
    M[3:, :3] = m * C
    M[3:, 3:] = R_EP @ body.I_B @ R_EP.T - m * C @ C
    return M


def gyroscopic_wrench(M_P: np.ndarray, nu_e: np.ndarray) -> np.ndarray:
    """g_P(nu_e) = [w x p; w x l + v x p] with [p; l] = M_P nu_e (in E at Eo): the payload's Newton-Euler wrench
    at zero acceleration of the body twist nu_e = [v; w]."""
    h = M_P @ nu_e
    W, V = skew(nu_e[3:]), skew(nu_e[:3])  # 3 x 3 products: cheaper than np.cross on 3-vectors
    return np.concatenate([W @ h[:3], W @ h[3:] + V @ h[:3]])


def joined_dynamics(H: np.ndarray, S: np.ndarray, J: np.ndarray, J_dot: np.ndarray, v: np.ndarray,
                    M_P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(H_J, c_J) of (J1) in the module docstring: H_J = H + J^T M_P J, c_J = S v + J^T (M_P J' v + g_P(J v)), from
    the servicer's H, S of (1), J of (3) and its time derivative at v = [nu_b; qdot] (paper order)."""
    nu_e = J @ v
    H_J = H + J.T @ M_P @ J
    c_J = S @ v + J.T @ (M_P @ (J_dot @ v) + gyroscopic_wrench(M_P, nu_e))
    return 0.5 * (H_J + H_J.T), c_J


def joined_momentum(R_TB: np.ndarray, p_TB: np.ndarray, H_top: np.ndarray, J: np.ndarray, v: np.ndarray,
                    M_P: np.ndarray) -> np.ndarray:
    """h_J of (J2): the joined momentum [linear; angular about To] in T, the servicer's (5) plus the payload's, from
    H's first six rows H_top (2), J (3), v = [nu_b; qdot] and the base pose X_TB."""
    h_b = H_top @ v + J[:, :6].T @ (M_P @ (J @ v))
    return adjoint_inverse_transpose(R_TB, p_TB) @ h_b


def joined_com(R_TB: np.ndarray, p_TB: np.ndarray, H_top: np.ndarray, J: np.ndarray, M_P: np.ndarray) -> np.ndarray:
    """p_TC: the joined system's CoM in T, read off the joined spatial inertia about Bo in B, M = H_top[:, :6] +
    J_b^T M_P J_b (J_b = J[:, :6]; paper order, so M[:3, 3:] = -m [p_BC]^)."""
    Jb = J[:, :6]
    M = H_top[:, :6] + Jb.T @ M_P @ Jb
    top = M[:3, 3:] / -M[0, 0]
    return p_TB + R_TB @ np.array([top[2, 1], top[0, 2], top[1, 0]])


def wrist_bias(S: np.ndarray, v: np.ndarray, J: np.ndarray, F_E: np.ndarray) -> np.ndarray:
    """The bias of (J3), S v - J^T F_E: the servicer's of (1) with the measured wrench F_E on E ([force; torque
    about Eo] in E, paper order) moved to the other side, for joint_hold_torque with the servicer's own H."""
    return S @ v - J.T @ F_E


@dataclass(frozen=True)
class HoldGains:
    """K_p = k_p I [1/s^2] and K_d = k_d I [1/s] of the joint hold. The default (0.1, 2: K_d / K_p = 20 s, well
    above the ~7 s lag with which (J3) read a tick late reaches the payload's torques) holds; 4 and 4 diverge."""

    k_p: float = 0.1
    k_d: float = 2.0

    def __post_init__(self) -> None:
        if not (self.k_p > 0 and self.k_d > 0):
            raise ValueError(f"hold gains k_p = {self.k_p}, k_d = {self.k_d}: both must be positive.")


@dataclass
class HoldOutput:
    """What `joint_hold_torque` gives: tau (n) [N m] after clipping, saturated (whether any joint was clipped),
    qdd_des (n) [rad/s^2] and the base acceleration vdot_b (6, paper order, in B) of the unclipped law."""

    tau: np.ndarray
    saturated: bool
    qdd_des: np.ndarray
    vdot_b: np.ndarray


def joint_hold_torque(H_J: np.ndarray, c_J: np.ndarray, F_b: np.ndarray, q: np.ndarray, qdot: np.ndarray,
                      q_hold: np.ndarray, gains: HoldGains, tau_max: np.ndarray) -> HoldOutput:
    """The computed-torque joint hold of the module docstring: qdd_des = -K_p (q - q_hold) - K_d qdot; vdot_b =
    H_Jb^-1 (F_b - c_b - H_Jbm qdd_des); tau = H_Jbm^T vdot_b + H_Jm qdd_des + c_m, clipped to +-tau_max [N m]
    per joint. F_b: the base wrench the thrusters give ([force; torque about Bo] in B)."""
    qdd = -gains.k_p * (q - q_hold) - gains.k_d * qdot
    vdot_b = np.linalg.solve(H_J[:6, :6], F_b - c_J[:6] - H_J[:6, 6:] @ qdd)
    tau = H_J[6:, :6] @ vdot_b + H_J[6:, 6:] @ qdd + c_J[6:]
    clipped = np.minimum(np.maximum(tau, -tau_max), tau_max)
    return HoldOutput(tau=clipped, saturated=bool((clipped != tau).any()), qdd_des=qdd, vdot_b=vdot_b)


def minimum_duration(h_J: np.ndarray, layout: ThrusterLayout, p_TC: np.ndarray, p_TB: np.ndarray) -> float:
    """A lower bound [s] on the time the thrusters need to bring the joined momentum h_J (about To in T) to zero:
    the larger of |p| / F and |L_C| / (N + d F), with p the linear momentum, L_C = L_To - p_TC x p the angular
    momentum about the joined CoM C (at p_TC in T), F = |f| and N = |n| the corners of the boxes of layout.max_wrench()
    (the largest force along each axis of B and torque about each; the bound assumes the achievable forces and
    torques lie in those boxes, as faces12's do) and d = |p_TC - p_TB| the lever of the force about C (constant while
    the arm is held). No other wrench acts on the joined system, so its linear momentum changes at most at F and its
    angular momentum about C at most at N + d F."""
    h = np.asarray(h_J, dtype=float)
    w = layout.max_wrench()
    F, N = float(np.linalg.norm(w[:3])), float(np.linalg.norm(w[3:]))
    d = float(np.linalg.norm(np.asarray(p_TC) - np.asarray(p_TB)))
    L_C = h[3:] - np.cross(p_TC, h[:3])
    return max(float(np.linalg.norm(h[:3])) / F, float(np.linalg.norm(L_C)) / (N + d * F))


def check_duration(duration_s: float, t_min_s: float) -> None:
    """Raise ScenarioError when duration_s is shorter than minimum_duration's bound t_min_s."""
    if duration_s < t_min_s:
        raise ScenarioError(f"scenario: duration_s = {duration_s:g} s is shorter than the {t_min_s:.3g} s the "
                            "thrusters need at least to bring the joined momentum to zero; give a longer duration "
                            "or stronger thrusters (f_max_N).")
