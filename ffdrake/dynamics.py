"""Free-floating dynamics of Sections II-IV: pure numeric functions, numpy in, numpy out.

Conventions (see `ffdrake.conventions`): generalized velocities v = [nu_b; qdot] with the base body twist
nu_b = [v_b; w_b] (linear, angular) in the base frame B; the end-effector twist nu_e = [v_e; w_e] in E; the
momentum h = [linear; angular about To] in the target frame T. All kinematics is computed in an inertial
reference frame R given by the base pose X_RB; with R = T (as the controllers do) h = L v is the paper's (7).

`RobotModel` is the model (built once from a plant by `ffdrake.plant.robot_model`); `RobotModel.kinematics`
fills a `Kinematics` record at one state, and the functions below build the paper's matrices from it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ffdrake.conventions import cross, rotation_from_axis_angle, skew
from ffdrake.errors import SingularConfigurationError

SIGMA_FLOOR = 1e-9  # evaluate's default floor: sigma_min(Jhat_m) at or below it is a singular configuration
COND_LIMIT = 1e12  # evaluate's limit on cond_2(T_s) (footnote 3)


@dataclass
class ChainBody:
    """A body of the serial chain after the base. Args:
        parent: index of the parent body (0 is the base).
        joint: index into q of its revolute joint, or None for a weld.
        R_PF, p_PF: pose of the joint's parent-side frame F in the parent body frame.
        axis_F: unit joint axis in F.
        R_MC, p_MC: pose of the child body frame C in the joint's child-side frame M.
        mass [kg], com_C [m] in C, I_C [kg m^2] rotational inertia about the CoM, in C.
    """

    parent: int
    joint: int | None
    R_PF: np.ndarray
    p_PF: np.ndarray
    axis_F: np.ndarray
    R_MC: np.ndarray
    p_MC: np.ndarray
    mass: float
    com_C: np.ndarray
    I_C: np.ndarray


@dataclass
class RobotModel:
    """A free-floating serial chain: base (body 0) plus `bodies`, and the end-effector frame E.

    Args:
        base_mass, base_com_B, base_I_B: the base's inertia (about its CoM, in B).
        bodies: the other bodies, parents before children.
        ee_body: index of E's body (0 is the base; bodies[k] is index k + 1).
        R_CE, p_CE: pose of E in that body's frame.
        joint_names, q_lower, q_upper: per joint, in the order of q.
        redundant: indices (into q) of the joints whose columns form T_r in footnote 3 (r = n - 6 of them).
    """

    base_mass: float
    base_com_B: np.ndarray
    base_I_B: np.ndarray
    bodies: list[ChainBody]
    ee_body: int
    R_CE: np.ndarray
    p_CE: np.ndarray
    joint_names: list[str]
    q_lower: np.ndarray
    q_upper: np.ndarray
    redundant: tuple[int, ...] = ()
    _ancestors: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        n = self.n
        if n < 6:
            raise ValueError(
                f"the model has {n} revolute joints; the free-floating controllers need at least 6 (give a model "
                "with 6 or more revolute joints)."
            )
        if len(self.redundant) != n - 6 or len(set(self.redundant)) != n - 6:
            raise ValueError(f"redundant joints {self.redundant}: need {n - 6} distinct joint indices for n = {n}.")
        if any(not 0 <= j < n for j in self.redundant):
            raise ValueError(f"redundant joints {self.redundant}: indices must lie in 0..{n - 1}.")
        anc = np.zeros((len(self.bodies) + 1, n), dtype=bool)
        for k, b in enumerate(self.bodies, start=1):
            anc[k] = anc[b.parent]
            if b.joint is not None:
                anc[k, b.joint] = True
        self._ancestors = anc

    @property
    def n(self) -> int:
        """Number of joints."""
        return len(self.joint_names)

    @property
    def r(self) -> int:
        """Degree of redundancy r = n - 6."""
        return self.n - 6

    @property
    def total_mass(self) -> float:
        return self.base_mass + sum(b.mass for b in self.bodies)

    def ee_pose_in_base(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(R_BE, p_BE): the EE pose in the base frame (forward kinematics)."""
        R = [np.eye(3)]
        p = [np.zeros(3)]
        for b in self.bodies:
            R_F = R[b.parent] @ b.R_PF
            o = p[b.parent] + R[b.parent] @ b.p_PF
            R_M = R_F if b.joint is None else R_F @ rotation_from_axis_angle(b.axis_F, q[b.joint])
            R.append(R_M @ b.R_MC)
            p.append(o + R_M @ b.p_MC)
        e = self.ee_body
        return R[e] @ self.R_CE, p[e] + R[e] @ self.p_CE

    def kinematics(self, R_RB: np.ndarray, p_RB: np.ndarray, q: np.ndarray, v: np.ndarray) -> Kinematics:
        """Poses, velocities, Jacobians and their time derivatives of every body, in the reference frame R.

        Args:
            R_RB, p_RB: the base pose in R. q: joint angles [rad]. v: [v_b; w_b; qdot] (paper order, body frame).
        """
        n = self.n
        q = np.asarray(q, dtype=float)
        v = np.asarray(v, dtype=float)
        if q.shape != (n,) or v.shape != (6 + n,):
            raise ValueError(f"kinematics: q has shape {q.shape} and v {v.shape}; expected ({n},) and ({6 + n},).")
        nb = len(self.bodies) + 1
        R = np.empty((nb, 3, 3))
        p = np.empty((nb, 3))
        w = np.empty((nb, 3))
        vo = np.empty((nb, 3))  # velocity of each body's origin
        axes = np.zeros((n, 3))
        axes_dot = np.zeros((n, 3))
        origins = np.zeros((n, 3))
        origins_dot = np.zeros((n, 3))
        R[0], p[0] = R_RB, p_RB
        w[0] = R_RB @ v[3:6]
        vo[0] = R_RB @ v[0:3]
        qd = v[6:]
        for k, b in enumerate(self.bodies, start=1):
            P = b.parent
            R_F = R[P] @ b.R_PF
            o = p[P] + R[P] @ b.p_PF
            o_dot = vo[P] + cross(w[P], o - p[P])
            if b.joint is None:
                R_M = R_F
                w[k] = w[P]
            else:
                j = b.joint
                a = R_F @ b.axis_F
                R_M = R_F @ rotation_from_axis_angle(b.axis_F, q[j])
                w[k] = w[P] + a * qd[j]
                axes[j], origins[j], origins_dot[j] = a, o, o_dot
                axes_dot[j] = cross(w[P], a)
            R[k] = R_M @ b.R_MC
            p[k] = o + R_M @ b.p_MC
            vo[k] = o_dot + cross(w[k], p[k] - o)
        masses = np.array([self.base_mass] + [b.mass for b in self.bodies])
        com_local = np.array([self.base_com_B] + [b.com_C for b in self.bodies])
        I_local = np.array([self.base_I_B] + [b.I_C for b in self.bodies])
        c = p + np.einsum("kij,kj->ki", R, com_local)
        c_dot = vo + cross(w, c - p)
        I_R = np.einsum("kij,kjl,kml->kim", R, I_local, R)
        # Jacobians of [w_k; v_ck] (in R) with respect to v, and their time derivatives.
        Jw = np.zeros((nb, 3, 6 + n))
        Jv = np.zeros((nb, 3, 6 + n))
        Jw_dot = np.zeros((nb, 3, 6 + n))
        Jv_dot = np.zeros((nb, 3, 6 + n))
        RB = R_RB
        RB_dot = skew(w[0]) @ RB
        for k in range(nb):
            Jw[k, :, 3:6] = RB
            Jv[k, :, 0:3] = RB
            Jv[k, :, 3:6] = -skew(c[k] - p[0]) @ RB
            Jw_dot[k, :, 3:6] = RB_dot
            Jv_dot[k, :, 0:3] = RB_dot
            Jv_dot[k, :, 3:6] = -skew(c_dot[k] - vo[0]) @ RB - skew(c[k] - p[0]) @ RB_dot
            m = self._ancestors[k]
            Jw[k, :, 6:][:, m] = axes[m].T
            Jv[k, :, 6:][:, m] = cross(axes[m], c[k] - origins[m]).T
            Jw_dot[k, :, 6:][:, m] = axes_dot[m].T
            Jv_dot[k, :, 6:][:, m] = (
                cross(axes_dot[m], c[k] - origins[m]) + cross(axes[m], c_dot[k] - origins_dot[m])
            ).T
        e = self.ee_body
        R_E = R[e] @ self.R_CE
        p_E = p[e] + R[e] @ self.p_CE
        vE = vo[e] + cross(w[e], p_E - p[e])
        return Kinematics(
            model=self, q=q, v=v, R=R, p=p, w=w, c=c, c_dot=c_dot, masses=masses, I_R=I_R,
            Jw=Jw, Jv=Jv, Jw_dot=Jw_dot, Jv_dot=Jv_dot, axes=axes, axes_dot=axes_dot, origins=origins,
            origins_dot=origins_dot, R_RE=R_E, p_RE=p_E, w_E=w[e], v_E=vE,
        )


@dataclass
class Kinematics:
    """One state's kinematics in the reference frame R (see `RobotModel.kinematics`). Per body k (0 = base):
    R[k], p[k] its pose; w[k] its angular velocity; c[k], c_dot[k] its CoM and CoM velocity; I_R[k] its inertia
    about the CoM in R; Jw[k], Jv[k] (3 x (6+n)) with w_k = Jw v and c_dot_k = Jv v, and their time derivatives.
    Per joint j: axes[j], origins[j] in R and their rates. The EE frame: R_RE, p_RE, w_E, v_E (in R)."""

    model: RobotModel
    q: np.ndarray
    v: np.ndarray
    R: np.ndarray
    p: np.ndarray
    w: np.ndarray
    c: np.ndarray
    c_dot: np.ndarray
    masses: np.ndarray
    I_R: np.ndarray
    Jw: np.ndarray
    Jv: np.ndarray
    Jw_dot: np.ndarray
    Jv_dot: np.ndarray
    axes: np.ndarray
    axes_dot: np.ndarray
    origins: np.ndarray
    origins_dot: np.ndarray
    R_RE: np.ndarray
    p_RE: np.ndarray
    w_E: np.ndarray
    v_E: np.ndarray


# ---------------------------------------------------------------------------------------------------------------
# Equation (1)-(2): inertia and Coriolis matrices.


def mass_matrix(kin: Kinematics) -> np.ndarray:
    """H of (1): sum over bodies of Jw^T I Jw + m Jv^T Jv, in the paper's coordinates v = [v_b; w_b; qdot]."""
    H = np.einsum("kai,kab,kbj->ij", kin.Jw, kin.I_R, kin.Jw)
    H += np.einsum("k,kai,kaj->ij", kin.masses, kin.Jv, kin.Jv)
    return 0.5 * (H + H.T)


def coriolis_matrix(kin: Kinematics) -> np.ndarray:
    """S of (1), the body-wise spatial-vector form: S = sum_k Jw^T (I Jw_dot + B_k Jw) + m Jv^T Jv_dot with
    B_k = (1/2)([w]^ I - I [w]^ - [I w]^), so that S v is the bias term and H_dot - 2 S is skew-symmetric."""
    S = np.einsum("k,kai,kaj->ij", kin.masses, kin.Jv, kin.Jv_dot)
    for k in range(len(kin.masses)):
        I, w = kin.I_R[k], kin.w[k]
        B = 0.5 * (skew(w) @ I - I @ skew(w) - skew(I @ w))
        S += kin.Jw[k].T @ (I @ kin.Jw_dot[k] + B @ kin.Jw[k])
    return S


def mass_matrix_dot(kin: Kinematics, S: np.ndarray | None = None) -> np.ndarray:
    """H_dot = S + S^T (the property that makes H_dot - 2S skew-symmetric)."""
    S = coriolis_matrix(kin) if S is None else S
    return S + S.T


def inertia_blocks(H: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(H_b, H_bm, H_m) of (2): locked inertia, coupling inertia, manipulator inertia."""
    return H[:6, :6], H[:6, 6:], H[6:, 6:]


# ---------------------------------------------------------------------------------------------------------------
# Equation (3): the end-effector Jacobian.


def ee_jacobian(kin: Kinematics) -> np.ndarray:
    """J = [J_b J_m] of (3): nu_e = J v with nu_e = [v_e; w_e] the EE body twist in E."""
    Jw, Jv = _ee_world_jacobian(kin)
    RT = kin.R_RE.T
    return np.vstack([RT @ Jv, RT @ Jw])


def ee_jacobian_dot(kin: Kinematics) -> np.ndarray:
    """d/dt J along the motion (same layout as `ee_jacobian`)."""
    Jw, Jv = _ee_world_jacobian(kin)
    Jw_dot, Jv_dot = _ee_world_jacobian_dot(kin)
    RT = kin.R_RE.T
    RT_dot = -RT @ skew(kin.w_E)
    return np.vstack([RT_dot @ Jv + RT @ Jv_dot, RT_dot @ Jw + RT @ Jw_dot])


def _ee_world_jacobian(kin: Kinematics) -> tuple[np.ndarray, np.ndarray]:
    m = kin.model
    e = m.ee_body
    RB = kin.R[0]
    n = m.n
    Jw = np.zeros((3, 6 + n))
    Jv = np.zeros((3, 6 + n))
    Jw[:, 3:6] = RB
    Jv[:, 0:3] = RB
    Jv[:, 3:6] = -skew(kin.p_RE - kin.p[0]) @ RB
    mask = m._ancestors[e]
    Jw[:, 6:][:, mask] = kin.axes[mask].T
    Jv[:, 6:][:, mask] = cross(kin.axes[mask], kin.p_RE - kin.origins[mask]).T
    return Jw, Jv


def _ee_world_jacobian_dot(kin: Kinematics) -> tuple[np.ndarray, np.ndarray]:
    m = kin.model
    mask = m._ancestors[m.ee_body]
    RB = kin.R[0]
    RB_dot = skew(kin.w[0]) @ RB
    n = m.n
    vB = RB @ kin.v[0:3]
    Jw_dot = np.zeros((3, 6 + n))
    Jv_dot = np.zeros((3, 6 + n))
    Jw_dot[:, 3:6] = RB_dot
    Jv_dot[:, 0:3] = RB_dot
    Jv_dot[:, 3:6] = -skew(kin.v_E - vB) @ RB - skew(kin.p_RE - kin.p[0]) @ RB_dot
    Jw_dot[:, 6:][:, mask] = kin.axes_dot[mask].T
    Jv_dot[:, 6:][:, mask] = (
        cross(kin.axes_dot[mask], kin.p_RE - kin.origins[mask])
        + cross(kin.axes[mask], kin.v_E - kin.origins_dot[mask])
    ).T
    return Jw_dot, Jv_dot


# ---------------------------------------------------------------------------------------------------------------
# Equations (4)-(8): momentum and the transformation T.


def base_momentum(H: np.ndarray, v: np.ndarray) -> np.ndarray:
    """h_b = H_b nu_b + H_bm qdot of (4): [linear; angular about Bo] in B."""
    return H[:6, :] @ v


def adjoint(R_TE: np.ndarray, p_TE: np.ndarray) -> np.ndarray:
    """A of (6): [[R, [p]^ R], [0, R]] for the EE pose (R_TE, p_TE) in the target frame."""
    A = np.zeros((6, 6))
    A[:3, :3] = R_TE
    A[:3, 3:] = skew(p_TE) @ R_TE
    A[3:, 3:] = R_TE
    return A


def adjoint_inverse_transpose(R_TE: np.ndarray, p_TE: np.ndarray) -> np.ndarray:
    """A^{-T}: maps a wrench or momentum at E (in E) to the same about To (in T)."""
    M = np.zeros((6, 6))
    M[:3, :3] = R_TE
    M[3:, :3] = skew(p_TE) @ R_TE
    M[3:, 3:] = R_TE
    return M


def world_to_frame(R_WT: np.ndarray, p_WT: np.ndarray) -> np.ndarray:
    """The 6x6 map of a wrench or momentum about Wo in W to the same about To in T, for the frame X_WT = (R_WT,
    p_WT): adjoint_inverse_transpose of X_TW."""
    return adjoint_inverse_transpose(R_WT.T, -R_WT.T @ p_WT)


def momentum_matrix(R_TE: np.ndarray, p_TE: np.ndarray, J: np.ndarray, H: np.ndarray) -> np.ndarray:
    """L = A^{-T} J_b^{-T} [H_b H_bm] of (7), so that h = L v (momentum about To, in T). Only q and the EE pose
    enter: L_bar = J_b^{-T} [H_b H_bm] depends on q alone."""
    Lbar = np.linalg.solve(J[:, :6].T, H[:6, :])
    return adjoint_inverse_transpose(R_TE, p_TE) @ Lbar


def momentum_matrix_direct(kin: Kinematics) -> np.ndarray:
    """L computed body by body (sum of m c_dot and I w + m c x c_dot about the origin of R): equal to (7) when
    R is the target frame; used for its time derivative and as an independent check."""
    L = np.zeros((6, 6 + kin.model.n))
    L[:3] = np.einsum("k,kai->ai", kin.masses, kin.Jv)
    L[3:] = np.einsum("kab,kbi->ai", kin.I_R, kin.Jw)
    for k in range(len(kin.masses)):
        L[3:] += kin.masses[k] * skew(kin.c[k]) @ kin.Jv[k]
    return L


def momentum_matrix_dot(kin: Kinematics) -> np.ndarray:
    """d/dt L along the motion, from `momentum_matrix_direct`."""
    Ld = np.zeros((6, 6 + kin.model.n))
    Ld[:3] = np.einsum("k,kai->ai", kin.masses, kin.Jv_dot)
    for k in range(len(kin.masses)):
        I, w, m = kin.I_R[k], kin.w[k], kin.masses[k]
        I_dot = skew(w) @ I - I @ skew(w)
        Ld[3:] += I_dot @ kin.Jw[k] + I @ kin.Jw_dot[k]
        Ld[3:] += m * (skew(kin.c_dot[k]) @ kin.Jv[k] + skew(kin.c[k]) @ kin.Jv_dot[k])
    return Ld


def transformation(J: np.ndarray, L: np.ndarray) -> np.ndarray:
    """T = [J; L] of (8): [nu_e; h] = T v."""
    return np.vstack([J, L])


def generalized_jacobian(J: np.ndarray, H: np.ndarray) -> np.ndarray:
    """The generalized Jacobian Jhat_m = J_m - J_b H_b^{-1} H_bm of (12)."""
    return J[:, 6:] - J[:, :6] @ np.linalg.solve(H[:6, :6], H[:6, 6:])


def generalized_inertia(H: np.ndarray) -> np.ndarray:
    """Hhat_m = H_m - H_bm^T H_b^{-1} H_bm (Section IV)."""
    H_b, H_bm, H_m = inertia_blocks(H)
    return H_m - H_bm.T @ np.linalg.solve(H_b, H_bm)


def sigma_min(Jhat_m: np.ndarray) -> float:
    """Smallest singular value of the generalized Jacobian: the measure of the region Q (32)."""
    return float(np.linalg.svd(Jhat_m, compute_uv=False)[-1])


# ---------------------------------------------------------------------------------------------------------------
# Section IV: the null space, T_N and its inverse.


def _split_columns(n: int, redundant: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    red = np.array([6 + j for j in redundant], dtype=int)
    sq = np.array([i for i in range(6 + n) if i not in set(red.tolist())], dtype=int)
    return sq, red


def nullspace_basis(T: np.ndarray, redundant: tuple[int, ...]) -> np.ndarray:
    """Z of footnote 3: Z = [-T_r^T T_s^{-T}, I] after reordering T = [T_s T_r], with T_r the columns of the
    `redundant` joints. Normalisation: Z's redundant-joint columns are the identity, so v_n is the rate [rad/s]
    of the redundant joints in the null-space motion Z^T v_n and D_n is in N m s / rad."""
    n = T.shape[1] - 6
    sq, red = _split_columns(n, redundant)
    Z = np.zeros((len(red), 6 + n))
    if len(red):
        Z[:, sq] = -np.linalg.solve(T[:, sq], T[:, red]).T
        Z[:, red] = np.eye(len(red))
    return Z


def nullspace_basis_dot(T: np.ndarray, T_dot: np.ndarray, redundant: tuple[int, ...]) -> np.ndarray:
    """d/dt Z for `nullspace_basis`."""
    n = T.shape[1] - 6
    sq, red = _split_columns(n, redundant)
    Zd = np.zeros((len(red), 6 + n))
    if len(red):
        W = np.linalg.solve(T[:, sq], T[:, red])  # Z_s = -W^T
        Zd[:, sq] = -np.linalg.solve(T[:, sq], T_dot[:, red] - T_dot[:, sq] @ W).T
    return Zd


def nullspace_matrix(Z: np.ndarray, H: np.ndarray) -> np.ndarray:
    """The dynamically consistent null-space matrix N = (Z H Z^T)^{-1} Z H of (23)."""
    return np.linalg.solve(Z @ H @ Z.T, Z @ H)


def nullspace_matrix_dot(Z: np.ndarray, Z_dot: np.ndarray, H: np.ndarray, H_dot: np.ndarray) -> np.ndarray:
    """d/dt N for (23)."""
    G = Z @ H @ Z.T
    G_dot = Z_dot @ H @ Z.T + Z @ H_dot @ Z.T + Z @ H @ Z_dot.T
    N = np.linalg.solve(G, Z @ H)
    return np.linalg.solve(G, Z_dot @ H + Z @ H_dot - G_dot @ N)


def generalized_nullspace_matrix(Z: np.ndarray, H: np.ndarray) -> np.ndarray:
    """Nhat = (Z_m Hhat_m Z_m^T)^{-1} Z_m Hhat_m of (27); equal to N's joint block (N's base block is zero)."""
    Zm = Z[:, 6:]
    Hh = generalized_inertia(H)
    return np.linalg.solve(Zm @ Hh @ Zm.T, Zm @ Hh)


def T_N(T: np.ndarray, N: np.ndarray) -> np.ndarray:
    """T_N = [T; N] of (20): [nu_e; h; v_n] = T_N v."""
    return np.vstack([T, N])


def weighted_pseudoinverse(T: np.ndarray, H: np.ndarray) -> np.ndarray:
    """T^# = H^{-1} T^T (T H^{-1} T^T)^{-1} (Appendix A)."""
    HiTt = np.linalg.solve(H, T.T)
    return HiTt @ np.linalg.inv(T @ HiTt)


def T_N_inverse(T: np.ndarray, Z: np.ndarray, H: np.ndarray) -> np.ndarray:
    """T_N^{-1} = [T^#, Z^T] (Appendix A), with T^# the H-weighted pseudoinverse."""
    return np.hstack([weighted_pseudoinverse(T, H), Z.T])


def T_N_inverse_explicit(J: np.ndarray, H: np.ndarray, R_TE: np.ndarray, p_TE: np.ndarray,
                         Z: np.ndarray) -> np.ndarray:
    """T_N^{-1} = [T^#, Z^T] with T^# in the explicit form (50)."""
    H_b, H_bm, _ = inertia_blocks(H)
    J_b, J_m = J[:, :6], J[:, 6:]
    Jh = generalized_jacobian(J, H)
    Hh = generalized_inertia(H)
    HhiJt = np.linalg.solve(Hh, Jh.T)
    Jh_pinv = HhiJt @ np.linalg.inv(Jh @ HhiJt)
    A = adjoint(R_TE, p_TE)
    G = J_b @ np.linalg.solve(H_b, J_b.T) @ A.T  # J_b H_b^{-1} J_b^T A^T
    top = np.hstack([-np.linalg.solve(H_b, H_bm) @ Jh_pinv, np.linalg.solve(J_b, J_m) @ Jh_pinv @ G])
    bottom = np.hstack([Jh_pinv, -Jh_pinv @ G])
    return np.hstack([np.vstack([top, bottom]), Z.T])


def T_N_inverse_dot(T_N_inv: np.ndarray, T_N_dot: np.ndarray) -> np.ndarray:
    """d/dt T_N^{-1} = -T_N^{-1} (d/dt T_N) T_N^{-1} (forward-mode, no finite differences)."""
    return -T_N_inv @ T_N_dot @ T_N_inv


# ---------------------------------------------------------------------------------------------------------------
# Equations (24) and (28): the transformed dynamics.


def transformed_dynamics(H: np.ndarray, S: np.ndarray, T_N_inv: np.ndarray,
                         T_N_inv_dot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(M_N, C_N) of (24): M_N = T_N^{-T} H T_N^{-1}, C_N = T_N^{-T} (S T_N^{-1} + H d/dt T_N^{-1})."""
    Ti_T = T_N_inv.T
    M_N = Ti_T @ H @ T_N_inv
    C_N = Ti_T @ (S @ T_N_inv + H @ T_N_inv_dot)
    return 0.5 * (M_N + M_N.T), C_N


BLOCKS = ("e", "h", "n")


def named_blocks(X: np.ndarray, r: int, prefix: str) -> dict[str, np.ndarray]:
    """The blocks of M_N or C_N named as in (28): prefix + "_e", "_eh", "_en", "_he", "_h", "_hn", "_ne", ...
    (rows then columns; diagonal blocks carry one letter)."""
    sl = {"e": slice(0, 6), "h": slice(6, 12), "n": slice(12, 12 + r)}
    out = {}
    for a in BLOCKS:
        for b in BLOCKS:
            name = f"{prefix}_{a}" if a == b else f"{prefix}_{a}{b}"
            out[name] = X[sl[a], sl[b]]
    return out


# ---------------------------------------------------------------------------------------------------------------
# One call for everything at a state.


@dataclass
class Terms:
    """Every matrix of Sections II-IV at one state, in the target frame T (see `evaluate`)."""

    kin: Kinematics
    H: np.ndarray
    S: np.ndarray
    J: np.ndarray
    J_dot: np.ndarray
    L: np.ndarray
    L_dot: np.ndarray
    T: np.ndarray
    Jhat_m: np.ndarray
    Z: np.ndarray
    N: np.ndarray
    T_N: np.ndarray
    T_N_inv: np.ndarray
    T_N_inv_dot: np.ndarray
    M_N: np.ndarray
    C_N: np.ndarray

    @property
    def r(self) -> int:
        return self.Z.shape[0]

    def blocks(self) -> dict[str, np.ndarray]:
        """M_N's and C_N's blocks named as in (28)."""
        return {**named_blocks(self.M_N, self.r, "M"), **named_blocks(self.C_N, self.r, "C")}


def evaluate(model: RobotModel, R_TB: np.ndarray, p_TB: np.ndarray, q: np.ndarray, v: np.ndarray,
             *, sigma_floor: float = SIGMA_FLOOR) -> Terms:
    """All terms at the state (base pose X_TB in the target frame T, q, v = [v_b; w_b; qdot]).

    Raises SingularConfigurationError when sigma_min(Jhat_m) <= sigma_floor or T_s is singular."""
    kin = model.kinematics(R_TB, p_TB, q, v)
    H = mass_matrix(kin)
    S = coriolis_matrix(kin)
    J = ee_jacobian(kin)
    J_dot = ee_jacobian_dot(kin)
    L = momentum_matrix_direct(kin)
    L_dot = momentum_matrix_dot(kin)
    T = transformation(J, L)
    Jh = generalized_jacobian(J, H)
    s = sigma_min(Jh)
    if not s > sigma_floor:
        raise rank_deficient_error(s, q, sigma_floor)
    T_dot = transformation(J_dot, L_dot)
    Z = nullspace_basis(T, model.redundant)
    if model.r:
        sq, _ = _split_columns(model.n, model.redundant)
        if np.linalg.cond(T[:, sq]) > COND_LIMIT:
            raise singular_T_s_error(model.redundant, q)
    Z_dot = nullspace_basis_dot(T, T_dot, model.redundant)
    H_dot = S + S.T
    N = nullspace_matrix(Z, H) if model.r else np.zeros((0, 6 + model.n))
    N_dot = nullspace_matrix_dot(Z, Z_dot, H, H_dot) if model.r else N
    TN = T_N(T, N)
    TN_inv = T_N_inverse(T, Z, H)
    TN_inv_dot = T_N_inverse_dot(TN_inv, np.vstack([T_dot, N_dot]))
    M_N, C_N = transformed_dynamics(H, S, TN_inv, TN_inv_dot)
    return Terms(kin=kin, H=H, S=S, J=J, J_dot=J_dot, L=L, L_dot=L_dot, T=T, Jhat_m=Jh, Z=Z, N=N, T_N=TN,
                 T_N_inv=TN_inv, T_N_inv_dot=TN_inv_dot, M_N=M_N, C_N=C_N)


# ---------------------------------------------------------------------------------------------------------------
# The singular configurations: one wording for the reference functions and the compiled kernels (ffdrake.fast).

# A matrix that a solve needs, by the name the kernels report: (what it is, what to do).
SINGULAR_MATRICES = {
    "J_b": ("J_b, the base block of the EE Jacobian in (48)",
            "J_b maps the base twist to the EE twist and is invertible for finite q; check the measurements "
            "(q, qdot, ee_pose, ee_twist) for non-finite values"),
    "H_b": ("H_b, the locked inertia of (2)",
            "H_b is positive definite for a model with positive masses and inertias; check the model"),
    "Z H Z^T": ("Z H Z^T, the null-space inertia of (23)",
                "it is positive definite for a model with positive masses and inertias; check the model"),
    "T_N": ("T_N = [J; L; N] of (20)",
            "start from (or stay in) a non-singular configuration, or choose other redundant joints"),
}


def _at_q(q: np.ndarray) -> str:
    return f"at q = {np.round(np.asarray(q, dtype=float), 6).tolist()}"


def rank_deficient_error(sigma: float, q: np.ndarray,
                         sigma_floor: float = SIGMA_FLOOR) -> SingularConfigurationError:
    """The error of a rank-deficient generalized Jacobian (12): sigma_min(Jhat_m) <= sigma_floor at q."""
    return SingularConfigurationError(
        f"sigma_min(Jhat_m) = {sigma:.3g} <= {sigma_floor:g} {_at_q(q)}: the generalized Jacobian is rank "
        "deficient; start from (or stay in) a non-singular configuration.")


def singular_T_s_error(redundant: tuple[int, ...], q: np.ndarray) -> SingularConfigurationError:
    """The error of a singular T_s (footnote 3): cond_2(T_s) > COND_LIMIT at q."""
    return SingularConfigurationError(
        f"T_s (T without the columns of redundant joints {[j + 1 for j in redundant]}) is singular {_at_q(q)}; "
        "choose other redundant joints.")


def singular_matrix_error(name: str, q: np.ndarray) -> SingularConfigurationError:
    """The error of a singular matrix of SINGULAR_MATRICES (by name) in a solve at q."""
    what, advice = SINGULAR_MATRICES[name]
    return SingularConfigurationError(f"{what} is singular {_at_q(q)}; {advice}.")
