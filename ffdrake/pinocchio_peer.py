"""A peer of the momentum decoupling law (26), (29), (30), written as a Pinocchio user would: Pinocchio's
algorithms give the terms, numpy does Section IV.

Pinocchio gives H of (2) (`crba`), the Coriolis matrix (`computeCoriolisMatrix`), the EE Jacobian J of (3) and its
time derivative (`computeJointJacobiansTimeVariation`, then `getFrameJacobian` and `getFrameJacobianTimeVariation`
in LOCAL), and the centroidal momentum map A_g with its time variation (`computeCentroidalMapTimeVariation`).
Numpy, through ffdrake.dynamics' one-equation helpers, builds T = [J; L] (8), Z (footnote 3), N (23), T_N (20),
C_N (24b) and the law.

Conventions. The free flyer's configuration is [p_TB; quaternion (x, y, z, w) of R_TB], with Pinocchio's world
frame taken as the target frame T. Its velocity is [v; w] in the base's local frame, linear first, which is the
paper's nu_b = [v_b; w_b] in B. So Pinocchio's v is the paper's v = [v_b; w_b; qdot] (the revolute joints in the
order of q), and H, the Coriolis matrix and the LOCAL frame Jacobian of E (the body twist [v_e; w_e] in E) are the
paper's matrices with no change of coordinates. data.oMf[E] is X_TE. The momentum about To in T is L v, where
L = [[I, 0], [[c]^, I]] A_g moves the map from the CoM c to To (7). Pinocchio's dA_g differentiates that map at a
fixed point that coincides with the CoM, so L_dot = [[I, 0], [[c]^, I]] dA_g, with no c_dot term.

The Coriolis factorization (`coriolis=`). The law uses S itself, not only S v (docs/robot-model.md, "Which
Coriolis factorization S"):
- "pinocchio": Pinocchio's own C (`computeCoriolisMatrix`);
- "ffdrake": ffdrake's body-wise S (`dynamics.coriolis_matrix`) evaluated on Pinocchio's joint Jacobians and their
  time variation, one rigid body per Pinocchio joint (`body_coriolis_matrix`).
The two are one factorization: they agree to round-off (as docs/robot-model.md asserts at one state), and so do
the torques; `coriolis_difference` measures both differences at a state.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from types import SimpleNamespace

import numpy as np

from ffdrake import controllers as ctl
from ffdrake import dynamics as dy
from ffdrake.conventions import skew
from ffdrake.errors import UsageError
from ffdrake.fast import FastModel

try:
    import pinocchio as pin
except ImportError:  # an optional extra: the module imports without it, its functions refuse to run
    pin = None

CORIOLIS = ("ffdrake", "pinocchio")
BASE_JOINT = 1  # the free flyer's Pinocchio joint id (0 is the universe)
IDENTITY_POSE = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])  # a free flyer's [p; quaternion x, y, z, w]


def pinocchio_model(model: dy.RobotModel) -> tuple[pin.Model, int]:
    """(the chain of `model` as a Pinocchio model, the id of its frame "ee" = E).

    The base is a free flyer (joint BASE_JOINT, velocity [v_b; w_b] in B) carrying the base inertia. Each revolute
    joint of q becomes a JointModelRevoluteUnaligned about axis_F, placed at the parent-side frame F, in the order
    of q. A welded body's inertia joins its parent joint's. E is an OP_FRAME on E's body's joint. Raises UsageError
    where Pinocchio is not installed."""
    if pin is None:
        raise UsageError("Pinocchio is not installed: pip install 'ffdrake[pinocchio]' (the package pin), or run "
                         "without the Pinocchio peer.")
    pm = pin.Model()
    pm.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "base")
    pm.appendBodyToJoint(BASE_JOINT, pin.Inertia(model.base_mass, model.base_com_B, model.base_I_B),
                         pin.SE3.Identity())
    frame = {0: (BASE_JOINT, pin.SE3.Identity())}  # body -> (its Pinocchio joint, the body frame in that joint's)
    for k, b in enumerate(model.bodies, start=1):
        parent, X_JP = frame[b.parent]
        X_JF, X_MC = X_JP * pin.SE3(b.R_PF, b.p_PF), pin.SE3(b.R_MC, b.p_MC)
        if b.joint is None:
            frame[k] = (parent, X_JF * X_MC)
        else:
            joint = pm.addJoint(parent, pin.JointModelRevoluteUnaligned(b.axis_F), X_JF, model.joint_names[b.joint])
            if pm.joints[joint].idx_v != 6 + b.joint:
                raise ValueError(f"pinocchio_model: joint {model.joint_names[b.joint]} comes out of the order of q; "
                                 "order the bodies so that their joints follow q.")
            frame[k] = (joint, X_MC)
        pm.appendBodyToJoint(frame[k][0], frame[k][1].act(pin.Inertia(b.mass, b.com_C, b.I_C)), pin.SE3.Identity())
    joint_E, X_JC = frame[model.ee_body]
    ee = pm.addFrame(pin.Frame("ee", joint_E, X_JC * pin.SE3(model.R_CE, model.p_CE), pin.FrameType.OP_FRAME))
    return pm, ee


@dataclass
class PeerTerms:
    """The terms Pinocchio gives at one state, in the paper's coordinates (target frame T): the state as
    Pinocchio's configuration x and the paper's v = [v_b; w_b; qdot]; H (2), J and J_dot (3), L and L_dot (7), the
    Coriolis factorization S chosen, and the EE pose (R_TE, p_TE)."""

    x: np.ndarray
    v: np.ndarray
    H: np.ndarray
    J: np.ndarray
    J_dot: np.ndarray
    L: np.ndarray
    L_dot: np.ndarray
    S: np.ndarray
    R_TE: np.ndarray
    p_TE: np.ndarray


@dataclass
class Transformed:
    """Section IV at one state: Jhat_m (12) and sigma_min of it (32), N (23), T_N^{-1} (20) and C_N (24b)."""

    Jhat_m: np.ndarray
    sigma_min: float
    N: np.ndarray
    T_N_inv: np.ndarray
    C_N: np.ndarray


class PinocchioPeer:
    """A `dynamics.RobotModel` as a Pinocchio model and data, with the decoupling law on Pinocchio's terms."""

    def __init__(self, model: dy.RobotModel):
        self.model = model
        self.pin_model, self.ee_frame = pinocchio_model(model)
        self.data = self.pin_model.createData()
        pm = self.pin_model
        joints = range(1, pm.njoints)
        self._masses = np.array([pm.inertias[i].mass for i in joints])
        self._levers = np.array([pm.inertias[i].lever for i in joints])
        self._I_C = np.array([pm.inertias[i].inertia for i in joints])  # about each joint's CoM, in its frame
        support = np.zeros((len(joints), pm.nv))  # columns of the joints on each joint's path to the root
        for row, i in enumerate(joints):
            for s in pm.supports[i][1:]:
                support[row, pm.joints[s].idx_v:pm.joints[s].idx_v + pm.joints[s].nv] = 1.0
        self._support = support[:, None, :]
        self._lower = np.tril_indices(pm.nv, -1)

    def configuration(self, R_TB: np.ndarray, p_TB: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Pinocchio's configuration [p_TB; quaternion (x, y, z, w) of R_TB; q]."""
        X_TB = pin.SE3(np.asarray(R_TB, dtype=float), np.asarray(p_TB, dtype=float))
        return np.concatenate([pin.SE3ToXYZQUAT(X_TB), q])

    def terms(self, R_TB: np.ndarray, p_TB: np.ndarray, q: np.ndarray, v: np.ndarray, *,
              coriolis: str = "pinocchio") -> PeerTerms:
        """The terms at the state (base pose X_TB, q, v = [v_b; w_b; qdot], paper order, base twist in B), with
        the Coriolis factorization `coriolis` (one of CORIOLIS)."""
        if coriolis not in CORIOLIS:
            raise ValueError(f"coriolis={coriolis!r}: give one of {list(CORIOLIS)}.")
        pm, d, ee = self.pin_model, self.data, self.ee_frame
        x = self.configuration(R_TB, p_TB, q)
        v = np.asarray(v, dtype=float)
        H = pin.crba(pm, d, x).copy()
        H[self._lower] = H.T[self._lower]  # crba fills the upper triangle
        pin.computeJointJacobiansTimeVariation(pm, d, x, v)
        pin.updateFramePlacements(pm, d)
        J = pin.getFrameJacobian(pm, d, ee, pin.LOCAL)
        J_dot = pin.getFrameJacobianTimeVariation(pm, d, ee, pin.LOCAL)
        S = self.body_coriolis_matrix(v) if coriolis == "ffdrake" else pin.computeCoriolisMatrix(pm, d, x, v).copy()
        dA_g = pin.computeCentroidalMapTimeVariation(pm, d, x, v)
        X = np.eye(6)  # momentum about the CoM to about To, in T
        X[3:, :3] = skew(d.com[0])
        X_TE = d.oMf[ee]
        return PeerTerms(H=H, S=S, J=J, J_dot=J_dot, L=X @ d.Ag, L_dot=X @ dA_g, R_TE=X_TE.rotation.copy(),
                         p_TE=X_TE.translation.copy(), x=x, v=v)

    def body_coriolis_matrix(self, v: np.ndarray) -> np.ndarray:
        """ffdrake's S (dynamics.coriolis_matrix) on Pinocchio's bodies, one per joint with its inertia (welded
        bodies merged), after computeJointJacobiansTimeVariation at v: from each joint's WORLD Jacobian J0 = [v_O;
        w] (v_O the velocity of the point at To) and its time variation, the CoM Jacobian J_v = J0_v - [c]^ J_w
        and J_v_dot = J0_v_dot - [c_dot]^ J_w - [c]^ J_w_dot."""
        d = self.data
        J0 = self._support * d.J
        J0_dot = self._support * d.dJ
        joints = range(1, self.pin_model.njoints)
        R = np.array([d.oMi[i].rotation for i in joints])
        c = np.array([d.oMi[i].translation for i in joints]) + np.einsum("kij,kj->ki", R, self._levers)
        Jw, Jw_dot = J0[:, 3:], J0_dot[:, 3:]
        c_x = skew_stack(c)
        Jv = J0[:, :3] - c_x @ Jw
        c_dot = Jv @ v
        Jv_dot = J0_dot[:, :3] - skew_stack(c_dot) @ Jw - c_x @ Jw_dot
        bodies = SimpleNamespace(masses=self._masses, Jv=Jv, Jv_dot=Jv_dot, Jw=Jw, Jw_dot=Jw_dot, w=Jw @ v,
                                 I_R=np.einsum("kij,kjl,kml->kim", R, self._I_C, R))
        return dy.coriolis_matrix(bodies)

    def measured_terms(self, m: ctl.Measurements, *, coriolis: str = "pinocchio") -> PeerTerms:
        """The terms at the state the measurements give (controllers.measured_terms): X_TB = X_TE X_BE(q)^{-1}
        with X_BE from Pinocchio's kinematics at the identity base pose, the base twist from (48)."""
        pm, d = self.pin_model, self.data
        pin.computeJointJacobians(pm, d, np.concatenate([IDENTITY_POSE, m.q]))  # the base at the identity: world = B
        X_BE = pin.updateFramePlacement(pm, d, self.ee_frame)
        J = pin.getFrameJacobian(pm, d, self.ee_frame, pin.LOCAL)  # J of (3) depends on q alone
        X_TB = pin.SE3(np.asarray(m.R_TE, dtype=float), np.asarray(m.p_TE, dtype=float)) * X_BE.inverse()
        v = np.concatenate([ctl.base_twist(J, m), m.qdot])
        return self.terms(X_TB.rotation, X_TB.translation, m.q, v, coriolis=coriolis)

    def decoupling_torque(self, m: ctl.Measurements, h: np.ndarray, v_n: np.ndarray, gains: ctl.Gains, *,
                          coriolis: str = "pinocchio") -> ctl.DecouplingOutput:
        """The momentum decoupling control (26), (29), (30) on Pinocchio's terms (controllers.decoupling_torque:
        the same arguments and output); `coriolis` chooses the factorization (CORIOLIS). Raises
        SingularConfigurationError where sigma_min(Jhat_m) <= dynamics.SIGMA_FLOOR."""
        t = self.measured_terms(m, coriolis=coriolis)
        return decoupling_from_terms(transformed(t, t.S, self.model.redundant, m.q), m, h, v_n, gains)


def skew_stack(w: np.ndarray) -> np.ndarray:
    """[w_k]^ for each row w_k of w (k x 3 -> k x 3 x 3)."""
    out = np.zeros(w.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2], out[..., 1, 2] = -w[..., 2], w[..., 1], -w[..., 0]
    out[..., 1, 0], out[..., 2, 0], out[..., 2, 1] = w[..., 2], -w[..., 1], w[..., 0]
    return out


def transformed(t: PeerTerms, S: np.ndarray, redundant: tuple[int, ...], q: np.ndarray) -> Transformed:
    """Section IV from the terms, with the Coriolis factorization S: Jhat_m (12), Z (footnote 3), N (23) and its
    rate (with H_dot = S + S^T), T_N (20), T_N^{-1} and its rate -T_N^{-1} T_N_dot T_N^{-1}, C_N (24b).
    Raises SingularConfigurationError where sigma_min(Jhat_m) <= dynamics.SIGMA_FLOOR (q names the state)."""
    H = t.H
    T, T_dot = np.vstack([t.J, t.L]), np.vstack([t.J_dot, t.L_dot])
    Jh = dy.generalized_jacobian(t.J, H)
    s = dy.sigma_min(Jh)
    if not s > dy.SIGMA_FLOOR:
        raise dy.rank_deficient_error(s, q)
    N = np.zeros((0, H.shape[0]))
    T_N, T_N_dot = T, T_dot
    if redundant:
        Z = dy.nullspace_basis(T, redundant)
        N = dy.nullspace_matrix(Z, H)
        N_dot = dy.nullspace_matrix_dot(Z, dy.nullspace_basis_dot(T, T_dot, redundant), H, S + S.T)
        T_N, T_N_dot = np.vstack([T, N]), np.vstack([T_dot, N_dot])
    T_N_inv = np.linalg.inv(T_N)
    C_N = T_N_inv.T @ (S @ T_N_inv - H @ (T_N_inv @ T_N_dot @ T_N_inv))
    return Transformed(Jhat_m=Jh, sigma_min=s, N=N, T_N_inv=T_N_inv, C_N=C_N)


def coupling_torque(x: Transformed, C_N: np.ndarray, nu_e: np.ndarray, h: np.ndarray,
                    v_n: np.ndarray) -> np.ndarray:
    """The part of the law's torque that C_N gives: Jhat_m^T (C_eh h + C_en v_n) + Nhat^T (C_nh h + C_ne nu_e),
    (26) with (29); linear in C_N."""
    tau = x.Jhat_m.T @ (C_N[0:6, 6:12] @ h)
    if x.N.shape[0]:
        tau += x.Jhat_m.T @ (C_N[0:6, 12:] @ v_n) + x.N[:, 6:].T @ (C_N[12:, 6:12] @ h + C_N[12:, 0:6] @ nu_e)
    return tau


def decoupling_from_terms(x: Transformed, m: ctl.Measurements, h: np.ndarray, v_n: np.ndarray,
                          gains: ctl.Gains) -> ctl.DecouplingOutput:
    """The law (26), (29), (30) from Section IV's matrices of the peer's terms (controllers.decoupling_from_blocks,
    the same law as ffdrake's)."""
    return ctl.decoupling_from_blocks(x.Jhat_m, x.N, x.C_N, m, h, v_n, gains)


def coriolis_difference(peer: PinocchioPeer, m: ctl.Measurements, h: np.ndarray, v_n: np.ndarray,
                        gains: ctl.Gains) -> dict[str, float]:
    """How far Pinocchio's C and ffdrake's S part at the measured state, and what that does to the law:
    C_rel = |C - S|_F / |S|_F; tau_rel = |tau(C) - tau(S)| / |tau(S)|; predicted_rel = |coupling_torque with
    T_N^{-T} (C - S) T_N^{-1}| / |tau(S)|, the difference the law's linearity in C_N predicts; residual_rel =
    |tau(C) - tau(S) - predicted| / |tau(S)|; tau_norm = |tau(S)| [N m] (2-norms)."""
    t = peer.measured_terms(m, coriolis="ffdrake")
    C = pin.computeCoriolisMatrix(peer.pin_model, peer.data, t.x, t.v).copy()
    r = peer.model.redundant
    x_S, x_C = transformed(t, t.S, r, m.q), transformed(t, C, r, m.q)
    tau_S = decoupling_from_terms(x_S, m, h, v_n, gains).tau
    tau_C = decoupling_from_terms(x_C, m, h, v_n, gains).tau
    predicted = coupling_torque(x_S, x_S.T_N_inv.T @ (C - t.S) @ x_S.T_N_inv, m.nu_e, h, v_n)
    scale = float(np.linalg.norm(tau_S))
    return {"C_rel": float(np.linalg.norm(C - t.S) / np.linalg.norm(t.S)),
            "tau_rel": float(np.linalg.norm(tau_C - tau_S)) / scale,
            "predicted_rel": float(np.linalg.norm(predicted)) / scale,
            "residual_rel": float(np.linalg.norm(tau_C - tau_S - predicted)) / scale, "tau_norm": scale}


def time_peer(peer: PinocchioPeer, fast: FastModel, m: ctl.Measurements, h: np.ndarray, v_n: np.ndarray,
              gains: ctl.Gains, *, timer: Callable[..., dict], repeats: int, number: int) -> dict:
    """Cost [us] of one evaluation of the decoupling law at the measurements m (with h, v_n given), timed back to
    back in one call: the peer with either factorization, ffdrake's compiled law (`fast`, a FastModel of the same
    model) and its numpy reference (controllers.decoupling_torque, number / 10 calls); the peer's parts: its
    terms (`PinocchioPeer.measured_terms`, Pinocchio's C), Section IV (`transformed`, numpy) and each Pinocchio
    algorithm it calls. `timer(fn, repeats=, number=)` is benchmark.time_call (a dict with median, min, max
    over `repeats` timings of `number` calls each). Also: the medians' ratios to the compiled law, the largest
    torque difference of each variant from the compiled law (relative to its norm) and the load average (os)."""
    pm, d, model = peer.pin_model, peer.data, peer.model
    t = peer.measured_terms(m)
    x, v, ee = t.x, t.v, peer.ee_frame
    slow = max(number // 10, 1)

    def jacobians():
        pin.computeJointJacobiansTimeVariation(pm, d, x, v)
        pin.updateFramePlacements(pm, d)
        return pin.getFrameJacobian(pm, d, ee, pin.LOCAL), pin.getFrameJacobianTimeVariation(pm, d, ee, pin.LOCAL)

    load_before = list(os.getloadavg())
    laws = {f"peer_{c}": partial(peer.decoupling_torque, m, h, v_n, gains, coriolis=c) for c in CORIOLIS}
    laws["ffdrake_fast"] = partial(fast.decoupling_torque, m, h, v_n, gains)
    us = {name: timer(fn, repeats=repeats, number=number) for name, fn in laws.items()}
    us["ffdrake_reference"] = timer(partial(ctl.decoupling_torque, model, m, h, v_n, gains), repeats=repeats,
                                    number=slow)
    us["peer_measured_terms"] = timer(partial(peer.measured_terms, m), repeats=repeats, number=number)
    us["peer_section_iv"] = timer(partial(transformed, t, t.S, model.redundant, m.q), repeats=repeats,
                                  number=number)
    us["pin_crba"] = timer(partial(pin.crba, pm, d, x), repeats=repeats, number=number)
    us["pin_coriolis_matrix"] = timer(partial(pin.computeCoriolisMatrix, pm, d, x, v), repeats=repeats,
                                      number=number)
    us["pin_frame_jacobian_and_rate"] = timer(jacobians, repeats=repeats, number=number)
    us["pin_centroidal_map_and_rate"] = timer(partial(pin.computeCentroidalMapTimeVariation, pm, d, x, v),
                                              repeats=repeats, number=number)
    fast_tau = laws["ffdrake_fast"]().tau
    return {"us": us,
            "over_fast": {k: u["median"] / us["ffdrake_fast"]["median"] for k, u in us.items()},
            "tau_rel_to_fast": {k: float(np.abs(fn().tau - fast_tau).max() / np.linalg.norm(fast_tau))
                                for k, fn in laws.items() if k != "ffdrake_fast"},
            "load_average_before": load_before, "load_average_after": list(os.getloadavg())}
