"""ffdrake.dynamics against Drake and against finite differences: (1)-(8), (12)-(13), (20)-(28), (33), (50);
momentum conservation of a passive Drake simulation; the paper's momentum check; the singular configuration.

Every comparison is relative to a stated scale (Frobenius norms). Set FFDRAKE_TEST_MARGINS=1 and run pytest with
-s to print each measured error next to its tolerance.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import DiagramBuilder

from ffdrake import dynamics as dyn
from ffdrake.conventions import base_velocity_map, spatial_momentum_to_paper
from ffdrake.models import ChainSpec, chain_sdf
from ffdrake.plant import (
    PaperState,
    X_TB_from_world,
    add_free_floating_plant,
    get_paper_state,
    robot_model,
    set_paper_state,
)

N_STATES = 3  # random states per model

# Tolerances (relative to the scale named at each use):
# CLOSED_FORM: two independent closed-form double-precision evaluations (ffdrake's Jacobian sums, Drake's
#   recursive algorithms) of matrices of ~1e2-1e3 magnitude from O(1) kinematics. Each is accurate to ~1e-15
#   relative times the condition of the few solves involved (J_b^{-T} in (7), cond ~1e2); 1e-10 is 1e4-1e5
#   above that (measured <= 1.2e-15) and ~9 orders below any modelling error (a wrong inertia axis, a
#   missing term).
CLOSED_FORM = 1e-10
# STRUCTURAL: identities that hold exactly in exact arithmetic but are computed through solves with T_N
#   (cond(T_N) 3e3-2e4 at the drawn states): rounding ~cond * 1e-16 ~1e-12; 1e-9 leaves a margin of ~1e3
#   (measured <= 4e-13).
STRUCTURAL = 1e-9
# FD: central differences along the motion with step FD_STEP = 1e-6 s. Truncation error h^2/6 |f'''| ~1e-13
#   relative (velocities ~0.1-0.5/s); rounding error ~eps |f| / h ~1e-10 |f|, i.e. ~1e-10-1e-9 relative to |f'|
#   with |f'| ~ 0.3 |f| (measured <= 3e-9), up to ~1e-7 for T_N^{-1} and M_N, computed through solves of
#   cond(T_N) ~1e4 (measured <= 6e-8). 1e-6 relative is above all of these (by >= 16x) and far below the O(1)
#   relative error of a wrong or missing term (the former sign error of dZ/dt gave O(1) errors here).
FD_STEP = 1e-6
FD = 1e-6

MARGINS = os.environ.get("FFDRAKE_TEST_MARGINS") == "1"


def rel_err(actual, expected, scale=None) -> float:
    actual, expected = np.asarray(actual, dtype=float), np.asarray(expected, dtype=float)
    scale = np.linalg.norm(expected) if scale is None else scale
    return float(np.linalg.norm(actual - expected) / scale)


def check(err: float, tol: float, what: str) -> None:
    if MARGINS:
        print(f"    {what}: {err:.2e} (tol {tol:.0e})")
    assert err < tol, f"{what}: relative error {err:.3e} >= {tol:.0e}"


# ---------------------------------------------------------------------------------------------------------------
# One random state per case: the base pose in W, a random target frame T, and the Drake context.


@dataclass
class Case:
    robot: object
    R_WB: np.ndarray
    p_WB: np.ndarray
    q: np.ndarray
    v: np.ndarray
    X_WT: RigidTransform
    ctx: object
    motion: object  # the conftest `motion` helpers
    R_TB: np.ndarray = field(init=False)
    p_TB: np.ndarray = field(init=False)

    def __post_init__(self):
        self.R_TB, self.p_TB = X_TB_from_world(self.X_WT, self.R_WB, self.p_WB)

    @property
    def model(self) -> dyn.RobotModel:
        return self.robot.model

    @property
    def plant(self):
        return self.robot.ffp.plant

    @property
    def n(self) -> int:
        return self.robot.n

    @property
    def P(self) -> np.ndarray:
        return base_velocity_map(self.R_WB, self.n)

    def kin_W(self) -> dyn.Kinematics:
        return self.model.kinematics(self.R_WB, self.p_WB, self.q, self.v)

    def kin_T(self) -> dyn.Kinematics:
        return self.model.kinematics(self.R_TB, self.p_TB, self.q, self.v)

    def terms(self) -> dyn.Terms:
        return dyn.evaluate(self.model, self.R_TB, self.p_TB, self.q, self.v)

    def central_difference(self, fun, h: float = FD_STEP) -> np.ndarray:
        """d/dt fun(R_TB, p_TB, q) along the motion (base pose advanced by exp(t [nu_b]^), q by t qdot)."""
        plus = fun(*self.motion.advance(self.R_TB, self.p_TB, self.q, self.v, h))
        minus = fun(*self.motion.advance(self.R_TB, self.p_TB, self.q, self.v, -h))
        return (plus - minus) / (2.0 * h)


def set_drake_state(plant, ctx, R_WB, p_WB, q, v) -> None:
    """Drake's state from the paper's, written out here (independently of ffdrake.plant): positions
    [quat_WB; p_WB; q], velocities [R_WB w_b; R_WB v_b; qdot]."""
    quat = RotationMatrix(R_WB).ToQuaternion().wxyz()
    plant.SetPositions(ctx, np.concatenate([quat, p_WB, q]))
    plant.SetVelocities(ctx, np.concatenate([R_WB @ v[3:6], R_WB @ v[0:3], v[6:]]))


@pytest.fixture(params=range(N_STATES), ids=lambda k: f"state{k}")
def case(request, robot, draw, motion) -> Case:
    for _ in range(request.param + 1):  # state k is the (k+1)-th draw of the seeded generator
        R, p, q, v = draw.state(robot.model)
        X_WT = RigidTransform(RotationMatrix(draw.rotation()), draw.rng.normal(scale=2.0, size=3))
    ctx = robot.ffp.plant.CreateDefaultContext()
    set_drake_state(robot.ffp.plant, ctx, R, p, q, v)
    return Case(robot, R, p, q, v, X_WT, ctx, motion)


# ---------------------------------------------------------------------------------------------------------------
# (1)-(2): H and S against Drake; H_dot and the skew-symmetry of H_dot - 2 S.


def test_mass_matrix_equals_drake(case):
    H_drake = case.plant.CalcMassMatrix(case.ctx)
    expected = case.P @ H_drake @ case.P.T
    H_W, H_T = dyn.mass_matrix(case.kin_W()), dyn.mass_matrix(case.kin_T())
    check(rel_err(H_W, expected), CLOSED_FORM, "H (reference W) vs P H_drake P^T")
    # In the paper's body-frame coordinates H depends on q only, not on the reference frame.
    check(rel_err(H_T, expected), CLOSED_FORM, "H (reference T) vs P H_drake P^T")
    H_b, H_bm, H_m = dyn.inertia_blocks(H_W)
    assert H_b.shape == (6, 6) and H_bm.shape == (6, case.n) and H_m.shape == (case.n, case.n)
    # The locked inertia: total mass times identity in the linear block.
    np.testing.assert_allclose(H_b[:3, :3], case.model.total_mass * np.eye(3), atol=1e-10 * 441.7)


def test_bias_term_equals_drake(case):
    """S v = P C_drake + P H_drake Pdot^T v. Derivation: v_drake = P^T v, so vdot_drake = P^T vdot + Pdot^T v
    and Drake's H_d vdot_d + C_d = f_d, multiplied by P, gives H vdot + P H_d Pdot^T v + P C_d = f. With
    P^T v = [R w_b; R v_b; qdot] and Rdot = R [w_b]^: Pdot^T v = [R (w_b x w_b); R (w_b x v_b); 0]
    = [0; R_WB (w_b x v_b); 0] (Drake order, angular first)."""
    n, R, v = case.n, case.R_WB, case.v
    H_drake = case.plant.CalcMassMatrix(case.ctx)
    C_drake = case.plant.CalcBiasTerm(case.ctx)
    Pdot_T_v = np.concatenate([np.zeros(3), R @ np.cross(v[3:6], v[0:3]), np.zeros(n)])
    expected = case.P @ C_drake + case.P @ H_drake @ Pdot_T_v
    for kin, ref in ((case.kin_W(), "W"), (case.kin_T(), "T")):
        Sv = dyn.coriolis_matrix(kin) @ v
        check(rel_err(Sv, expected), CLOSED_FORM, f"S v (reference {ref}) vs P C_drake + P H_drake Pdot^T v")


def test_mass_matrix_dot_and_skew_symmetry(case):
    kin = case.kin_T()
    S = dyn.coriolis_matrix(kin)
    H_dot_fd = case.central_difference(lambda R, p, q: dyn.mass_matrix(case.model.kinematics(R, p, q, case.v)))
    scale = np.linalg.norm(H_dot_fd)
    check(rel_err(dyn.mass_matrix_dot(kin), H_dot_fd), FD, "mass_matrix_dot vs finite-difference H_dot")
    check(rel_err(dyn.mass_matrix_dot(kin, S), H_dot_fd), FD, "mass_matrix_dot(S) vs finite-difference H_dot")
    # x^T (H_dot - 2 S) x = 0 for every x (H_dot - 2 S is skew); scale |x|^2 ||H_dot||, tolerance FD (H_dot is
    # a finite difference).
    rng = np.random.default_rng(7)
    for x in [case.v, *rng.normal(size=(3, 6 + case.n))]:
        err = abs(x @ (H_dot_fd - 2.0 * S) @ x) / (x @ x * scale)
        check(err, FD, "x^T (H_dot_fd - 2 S) x")
    # Not vacuous: S alone is far from skew-symmetric.
    assert np.linalg.norm(S + S.T) > 0.1 * scale


# ---------------------------------------------------------------------------------------------------------------
# (3): the EE Jacobian; (4)-(7): momenta.


def test_ee_jacobian_equals_drake(case):
    plant = case.plant
    ee = plant.GetFrameByName("ee", case.robot.ffp.instance)
    X_WE = plant.CalcRelativeTransform(case.ctx, plant.world_frame(), ee)
    R_WE = X_WE.rotation().matrix()
    J_drake = plant.CalcJacobianSpatialVelocity(case.ctx, JacobianWrtVariable.kV, ee, np.zeros(3),
                                                plant.world_frame(), plant.world_frame())  # rows [w; v] in W
    expected = np.vstack([R_WE.T @ J_drake[3:6], R_WE.T @ J_drake[0:3]]) @ case.P.T
    kin = case.kin_W()
    check(rel_err(kin.R_RE, R_WE, scale=1.0), CLOSED_FORM, "R_WE vs Drake")
    check(rel_err(kin.p_RE, X_WE.translation(), scale=np.linalg.norm(X_WE.translation()) + 1.0), CLOSED_FORM,
          "p_WE vs Drake")
    check(rel_err(dyn.ee_jacobian(kin), expected), CLOSED_FORM, "J (reference W) vs Drake")
    # J maps to the EE body twist in E: independent of the reference frame.
    check(rel_err(dyn.ee_jacobian(case.kin_T()), expected), CLOSED_FORM, "J (reference T) vs Drake")
    # nu_e = J v equals Drake's spatial velocity of E re-expressed in E.
    V = plant.CalcJacobianSpatialVelocity(case.ctx, JacobianWrtVariable.kV, ee, np.zeros(3),
                                          plant.world_frame(), plant.world_frame()) @ plant.GetVelocities(case.ctx)
    nu_e = np.concatenate([R_WE.T @ V[3:6], R_WE.T @ V[0:3]])
    check(rel_err(dyn.ee_jacobian(kin) @ case.v, nu_e), CLOSED_FORM, "nu_e = J v vs Drake")
    # The EE pose in the base frame (RobotModel.ee_pose_in_base) vs Drake's X_BE.
    base = plant.GetBodyByName("base", case.robot.ffp.instance).body_frame()
    X_BE = plant.CalcRelativeTransform(case.ctx, base, ee)
    R_BE, p_BE = case.model.ee_pose_in_base(case.q)
    check(rel_err(R_BE, X_BE.rotation().matrix(), scale=1.0), CLOSED_FORM, "ee_pose_in_base R_BE vs Drake")
    check(rel_err(p_BE, X_BE.translation()), CLOSED_FORM, "ee_pose_in_base p_BE vs Drake")


def test_kinematics_refuses_wrong_shapes(robot):
    n = robot.n
    with pytest.raises(ValueError, match="expected"):
        robot.model.kinematics(np.eye(3), np.zeros(3), np.zeros(n + 1), np.zeros(6 + n))
    with pytest.raises(ValueError, match="expected"):
        robot.model.kinematics(np.eye(3), np.zeros(3), np.zeros(n), np.zeros(n))


def _drake_momentum_in(case, R_WA, p_WP) -> np.ndarray:
    """Drake's system momentum about point P, re-expressed in frame A as [linear; angular]."""
    h = case.plant.CalcSpatialMomentumInWorldAboutPoint(case.ctx, p_WP)
    return spatial_momentum_to_paper(R_WA, h.rotational(), h.translational())


def _drake_momentum_matrix(case, R_WA, p_WP) -> np.ndarray:
    """The 6 x (6+n) matrix of Drake's momentum about P in A, column by column (unit paper velocities)."""
    ctx = case.plant.CreateDefaultContext()
    cols = []
    for i in range(6 + case.n):
        e = np.zeros(6 + case.n)
        e[i] = 1.0
        set_drake_state(case.plant, ctx, case.R_WB, case.p_WB, case.q, e)
        h = case.plant.CalcSpatialMomentumInWorldAboutPoint(ctx, p_WP)
        cols.append(spatial_momentum_to_paper(R_WA, h.rotational(), h.translational()))
    return np.array(cols).T


def test_momentum_matrix_equals_drake(case):
    """h = L v of (7), about the origin of T and in T, with the kinematics computed in T (X_TB = X_WT^-1 X_WB):
    both L = A^-T J_b^-T [H_b H_bm] and the body-wise sum equal Drake's momentum about To re-expressed in T."""
    R_WT, p_WT = case.X_WT.rotation().matrix(), case.X_WT.translation()
    kin = case.kin_T()
    H, J = dyn.mass_matrix(kin), dyn.ee_jacobian(kin)
    L7 = dyn.momentum_matrix(kin.R_RE, kin.p_RE, J, H)
    Ld = dyn.momentum_matrix_direct(kin)
    h_drake = _drake_momentum_in(case, R_WT, p_WT)
    L_drake = _drake_momentum_matrix(case, R_WT, p_WT)
    check(rel_err(L7 @ case.v, h_drake), CLOSED_FORM, "L v (7) vs Drake momentum about To in T")
    check(rel_err(Ld @ case.v, h_drake), CLOSED_FORM, "L v (direct) vs Drake momentum about To in T")
    check(rel_err(L7, L_drake), CLOSED_FORM, "L (7) vs Drake, column by column")
    check(rel_err(Ld, L_drake), CLOSED_FORM, "L (direct) vs Drake, column by column")
    # (5): h = A^-T J_b^-T h_b.
    h_b = dyn.base_momentum(H, case.v)
    h5 = dyn.adjoint_inverse_transpose(kin.R_RE, kin.p_RE) @ np.linalg.solve(J[:, :6].T, h_b)
    check(rel_err(h5, h_drake), CLOSED_FORM, "(5) A^-T J_b^-T h_b vs Drake")
    # A^-T is the inverse transpose of A (6).
    A = dyn.adjoint(kin.R_RE, kin.p_RE)
    check(rel_err(dyn.adjoint_inverse_transpose(kin.R_RE, kin.p_RE) @ A.T, np.eye(6), scale=1.0), CLOSED_FORM,
          "A^-T A^T = I")


def test_base_momentum_equals_drake(case):
    h_b = dyn.base_momentum(dyn.mass_matrix(case.kin_W()), case.v)
    expected = _drake_momentum_in(case, case.R_WB, case.p_WB)
    check(rel_err(h_b, expected), CLOSED_FORM, "h_b (4) vs Drake momentum about Bo in B")


# ---------------------------------------------------------------------------------------------------------------
# Time derivatives along the motion.


def test_time_derivatives_equal_finite_differences(case):
    t = case.terms()
    model, v = case.model, case.v

    def J_of(R, p, q):
        return dyn.ee_jacobian(model.kinematics(R, p, q, v))

    def L_of(R, p, q):
        return dyn.momentum_matrix_direct(model.kinematics(R, p, q, v))

    def L7_of(R, p, q):
        kin = model.kinematics(R, p, q, v)
        return dyn.momentum_matrix(kin.R_RE, kin.p_RE, dyn.ee_jacobian(kin), dyn.mass_matrix(kin))

    def TNi_of(R, p, q):
        return dyn.evaluate(model, R, p, q, v).T_N_inv

    J_dot_fd = case.central_difference(J_of)
    L_dot_fd = case.central_difference(L_of)
    check(rel_err(t.J_dot, J_dot_fd), FD, "J_dot vs finite differences")
    check(rel_err(dyn.ee_jacobian_dot(case.kin_W()), J_dot_fd), FD, "J_dot (reference W) vs finite differences")
    check(rel_err(t.L_dot, L_dot_fd), FD, "L_dot vs finite differences of L (direct)")
    check(rel_err(t.L_dot, case.central_difference(L7_of)), FD, "L_dot vs finite differences of L (7)")
    check(rel_err(t.T_N_inv_dot, case.central_difference(TNi_of)), FD,
          "d/dt T_N^-1 (Terms.T_N_inv_dot) vs finite differences")


# ---------------------------------------------------------------------------------------------------------------
# Section IV: null space, T_N, its inverse and the transformed dynamics (24), (28).


def test_nullspace_and_inverse_structure(case):
    t = case.terms()
    n, r = case.n, case.model.r
    kin = t.kin
    H = t.H
    assert t.T.shape == (12, 6 + n) and t.T_N.shape == (6 + n, 6 + n) and t.r == r
    TN_norm, TNi_norm = np.linalg.norm(t.T_N), np.linalg.norm(t.T_N_inv)
    # T_N T_N^-1 = I, scale ||T_N|| ||T_N^-1||.
    check(rel_err(t.T_N @ t.T_N_inv, np.eye(6 + n), scale=TN_norm * TNi_norm), STRUCTURAL, "T_N T_N^-1 = I")
    check(rel_err(t.T_N_inv, np.linalg.inv(t.T_N)), STRUCTURAL, "T_N^-1 vs np.linalg.inv(T_N)")
    explicit = dyn.T_N_inverse_explicit(t.J, H, kin.R_RE, kin.p_RE, t.Z)
    check(rel_err(explicit, t.T_N_inv), STRUCTURAL, "T_N_inverse_explicit (50) vs T_N_inverse")
    check(rel_err(explicit, np.linalg.inv(t.T_N)), STRUCTURAL, "T_N_inverse_explicit (50) vs inv(T_N)")
    # (12)'s generalized Jacobian.
    check(rel_err(t.Jhat_m, dyn.generalized_jacobian(t.J, H)), 1e-15, "Terms.Jhat_m")
    if r == 0:
        assert t.T.shape == (12, 12) and t.Z.shape == (0, 12) and t.N.shape == (0, 12)
        check(rel_err(t.T_N_inv, np.linalg.inv(t.T)), STRUCTURAL, "6-DoF: T_N^-1 vs T^-1")
        check(rel_err(dyn.weighted_pseudoinverse(t.T, H), np.linalg.inv(t.T)), STRUCTURAL, "6-DoF: T^# = T^-1")
        return
    Z, N = t.Z, t.N
    # (21) T Z^T = 0, (22) Jhat_m Z_m^T = 0, dynamic consistency T H^-1 N^T = 0 (scales: norms of the factors).
    check(rel_err(t.T @ Z.T, 0.0, scale=np.linalg.norm(t.T) * np.linalg.norm(Z)), STRUCTURAL, "T Z^T = 0")
    check(rel_err(t.Jhat_m @ Z[:, 6:].T, 0.0, scale=np.linalg.norm(t.Jhat_m) * np.linalg.norm(Z)), STRUCTURAL,
          "Jhat_m Z_m^T = 0")
    Hi = np.linalg.inv(H)
    check(rel_err(t.T @ Hi @ N.T, 0.0, scale=np.linalg.norm(t.T) * np.linalg.norm(Hi) * np.linalg.norm(N)),
          STRUCTURAL, "T H^-1 N^T = 0")
    # Footnote 3: Z's redundant-joint columns are the identity; N (23) and its blocks.
    red = [6 + j for j in case.model.redundant]
    np.testing.assert_array_equal(Z[:, red], np.eye(r))
    check(rel_err(N, np.linalg.solve(Z @ H @ Z.T, Z @ H)), 1e-12, "N = (Z H Z^T)^-1 Z H (23)")
    check(rel_err(N[:, :6], 0.0, scale=np.linalg.norm(N)), STRUCTURAL, "N's base block = 0")
    check(rel_err(N[:, 6:], dyn.generalized_nullspace_matrix(Z, H)), STRUCTURAL, "N's joint block = Nhat (27)")
    # The inverse is [T^#, Z^T] with T^# the H-weighted pseudoinverse.
    check(rel_err(t.T_N_inv[:, 12:], Z.T), 1e-15, "T_N^-1's last columns are Z^T")


def test_transformed_inertia_is_block_diagonal_spd(case):
    t = case.terms()
    M = t.M_N
    scale = np.linalg.norm(M)
    unsym = t.T_N_inv.T @ t.H @ t.T_N_inv
    check(rel_err(M, unsym), STRUCTURAL, "M_N = T_N^-T H T_N^-1 (24a)")
    check(rel_err(M, M.T), 1e-15, "M_N symmetric")
    eig = np.linalg.eigvalsh(M)
    assert eig[0] > 1e-10 * eig[-1], f"M_N not positive definite: eigenvalues {eig}"
    if case.model.r:
        b = t.blocks()
        for name in ("M_en", "M_hn", "M_ne", "M_nh"):
            # (28): zero blocks, by T H^-1 N^T = 0; scale ||M_N||.
            check(float(np.linalg.norm(b[name]) / scale), STRUCTURAL, f"(28) block {name} = 0")
        np.testing.assert_allclose(b["M_eh"], b["M_he"].T, atol=1e-15 * scale)


def test_property_2_skew_symmetry_of_transformed_dynamics(case):
    """(33): chi^T (M_N_dot - 2 C_N) chi = 0, with M_N_dot by central differences along the motion."""
    t = case.terms()
    model, v = case.model, case.v
    M_dot = case.central_difference(lambda R, p, q: dyn.evaluate(model, R, p, q, v).M_N)
    chi = t.T_N @ v
    scale = np.linalg.norm(M_dot)
    err = abs(chi @ (M_dot - 2.0 * t.C_N) @ chi) / (chi @ chi * scale)
    check(err, FD, "chi^T (M_N_dot - 2 C_N) chi")
    # M_N_dot - 2 C_N is skew for every x (C_N from the same chi).
    for x in np.random.default_rng(3).normal(size=(3, 6 + case.n)):
        check(abs(x @ (M_dot - 2.0 * t.C_N) @ x) / (x @ x * scale), FD, "x^T (M_N_dot - 2 C_N) x")


def _accelerations(t: dyn.Terms, f: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(1): H vdot = f - S v."""
    return np.linalg.solve(t.H, f - t.S @ v)


def test_internal_force_conserves_momentum(case, rng):
    """(12)-(13), (25)-(28): an equivalent EE force f_e applied through the joints (tau = Jhat_m^T f_e, f_b = 0)
    is internal: d/dt h = L vdot + L_dot v = 0; the transformed forces are [f_e; -A J_b H_b^-1 J_b^T f_e; 0] and
    solving (28) for chi_dot gives h_dot = 0 and agrees with d/dt (T_N v)."""
    t = case.terms()
    n, v, kin = case.n, case.v, t.kin
    f_e = rng.normal(scale=10.0, size=6)
    tau = t.Jhat_m.T @ f_e
    f = np.concatenate([np.zeros(6), tau])
    vdot = _accelerations(t, f, v)
    h_dot = t.L @ vdot + t.L_dot @ v
    scale = np.linalg.norm(t.L) * np.linalg.norm(vdot) + np.linalg.norm(t.L_dot) * np.linalg.norm(v)
    check(float(np.linalg.norm(h_dot) / scale), STRUCTURAL, "h_dot = L vdot + L_dot v = 0")
    # (11)/(25): f = T_N^T [f_e; f_h; f_n] with f_h = -A J_b H_b^-1 J_b^T f_e and f_n = 0.
    A = dyn.adjoint(kin.R_RE, kin.p_RE)
    J_b = t.J[:, :6]
    f_h = -A @ J_b @ np.linalg.solve(t.H[:6, :6], J_b.T @ f_e)
    rhs = np.concatenate([f_e, f_h, np.zeros(case.model.r)])
    check(rel_err(t.T_N.T @ rhs, f), STRUCTURAL, "T_N^T [f_e; f_h; 0] = [0; Jhat_m^T f_e]")
    check(rel_err(t.T_N_inv.T @ f, rhs), STRUCTURAL, "T_N^-T f = [f_e; f_h; 0]")
    # (28) solved for chi_dot.
    chi = t.T_N @ v
    chi_dot = np.linalg.solve(t.M_N, rhs - t.C_N @ chi)
    scale28 = np.linalg.norm(np.linalg.inv(t.M_N)[6:12]) * (np.linalg.norm(rhs) + np.linalg.norm(t.C_N @ chi))
    check(float(np.linalg.norm(chi_dot[6:12]) / scale28), STRUCTURAL, "(28): h_dot = 0")
    # chi_dot = d/dt (T_N v) = T_N vdot + T_N_dot v, with T_N_dot by central differences: checks C_N chi.
    T_N_dot = case.central_difference(lambda R, p, q: dyn.evaluate(case.model, R, p, q, v).T_N)
    expected = t.T_N @ vdot + T_N_dot @ v
    check(rel_err(chi_dot, expected), FD, "(28) chi_dot vs T_N vdot + (finite-difference T_N_dot) v")


def test_forward_dynamics_equal_drake(case, rng):
    """H vdot = f - S v gives Drake's accelerations: Drake's vdot_d, mapped by vdot = P vdot_d + Pdot v_d with
    Pdot v_d = [-(w_b x v_b); 0; 0] (derivative of P = blockdiag-permuted R^T, Rdot^T = -[w_b]^ R^T)."""
    plant, n, v = case.plant, case.n, case.v
    t = case.terms()
    f = np.concatenate([rng.normal(size=6), rng.normal(scale=10.0, size=n)])  # base wrench and torques
    vdot = _accelerations(t, f, v)
    ctx = plant.CreateDefaultContext()
    set_drake_state(plant, ctx, case.R_WB, case.p_WB, case.q, v)
    plant.get_actuation_input_port().FixValue(ctx, np.zeros(plant.num_actuators()))
    plant.get_applied_generalized_force_input_port().FixValue(ctx, case.P.T @ f)  # f_drake = P^T f
    vdot_drake = plant.EvalTimeDerivatives(ctx).CopyToVector()[plant.num_positions():]
    expected = case.P @ vdot_drake - np.concatenate([np.cross(v[3:6], v[0:3]), np.zeros(3 + n)])
    check(rel_err(vdot, expected), CLOSED_FORM, "vdot from (1) vs Drake")


# ---------------------------------------------------------------------------------------------------------------
# A passive Drake simulation and the paper's momentum check.

Q0_DEG = np.array([0.0, 60.0, 0.0, -60.0, 0.0, 30.0, 0.0])
V_B0 = np.array([-2.0, 1.0, 53.0]) * 1e-3  # m/s, body frame
W_B0 = np.radians([-0.2, -3.3, 0.2])  # rad/s, body frame
H_BT_PAPER = np.array([-0.8, -0.38, 21.6])  # kg m/s
H_BR_PAPER = np.array([0.65, -19.63, 0.87])  # kg m^2/s


def _paper_initial_state() -> PaperState:
    return PaperState(R_WB=np.eye(3), p_WB=np.zeros(3), nu_b=np.concatenate([V_B0, W_B0]),
                      q=np.radians(Q0_DEG), qdot=np.zeros(7))


def test_passive_simulation_conserves_momentum():
    """Section VII's initial state, zero torques, 20 s of Drake simulation (runge_kutta3, accuracy 1e-10): the
    spatial momentum about the world origin is conserved (no gravity, no external force)."""
    builder = DiagramBuilder()
    ffp = add_free_floating_plant(builder, "free_floating_7dof")
    plant = ffp.plant
    diagram = builder.Build()
    simulator = Simulator(diagram)
    root = simulator.get_mutable_context()
    ctx = plant.GetMyMutableContextFromRoot(root)
    assert plant.num_actuators() == 7  # every joint is actuated (see test_models_and_plant): fix the input to zero
    plant.get_actuation_input_port().FixValue(ctx, np.zeros(7))
    s0 = _paper_initial_state()
    set_paper_state(ffp, ctx, s0)
    integrator = ResetIntegratorFromFlags(simulator, "runge_kutta3", 0.1)
    integrator.set_target_accuracy(1e-10)
    h0 = plant.CalcSpatialMomentumInWorldAboutPoint(ctx, np.zeros(3))
    model = robot_model(ffp)
    L_lib0 = dyn.momentum_matrix_direct(model.kinematics(s0.R_WB, s0.p_WB, s0.q, s0.v)) @ s0.v
    start = time.perf_counter()
    simulator.AdvanceTo(20.0)
    elapsed = time.perf_counter() - start
    # Error-controlled (not fixed-step) at the requested accuracy.
    assert not integrator.get_fixed_step_mode() and integrator.get_target_accuracy() == 1e-10
    h1 = plant.CalcSpatialMomentumInWorldAboutPoint(ctx, np.zeros(3))
    ang = np.linalg.norm(h1.rotational() - h0.rotational()) / np.linalg.norm(h0.rotational())
    lin = np.linalg.norm(h1.translational() - h0.translational()) / np.linalg.norm(h0.translational())
    print(f"\npassive simulation: 20 s in {elapsed:.2f} s wall, {integrator.get_num_steps_taken()} steps; "
          f"momentum drift: angular {ang:.2e}, linear {lin:.2e} (relative)")
    # 1e-8: the integrator's error control at 1e-10 keeps the local errors ~1e-10 per unit state; over ~3e3
    # steps the accumulated drift of an invariant stays ~1e-10..1e-9 (measured ~1e-11); 1e-8 is the requirement.
    assert ang < 1e-8 and lin < 1e-8, f"momentum drift angular {ang:.2e}, linear {lin:.2e}"
    # The robot really moved (the test is not vacuous) ...
    s1 = get_paper_state(ffp, ctx)
    assert np.max(np.abs(s1.q - s0.q)) > 0.1 and np.linalg.norm(s1.p_WB) > 0.5
    # ... and ffdrake's momentum (reference W, about Wo) of the final state equals the initial one.
    L_lib1 = dyn.momentum_matrix_direct(model.kinematics(s1.R_WB, s1.p_WB, s1.q, s1.v)) @ s1.v
    check(rel_err(L_lib1, L_lib0), 1e-8, "ffdrake momentum after 20 s vs before")


def test_paper_momentum_check(robot7, capsys):
    """Section VII: the initial base twist gives h_bt = [-0.8, -0.38, 21.6] kg m/s and h_br = [0.65, -19.63, 0.87]
    kg m^2/s. Table I gives no mount or axes, so the model's h_b can only approach them: within 2.5 kg m/s and
    3.5 kg m^2/s (vector difference)."""
    s = _paper_initial_state()
    kin = robot7.model.kinematics(s.R_WB, s.p_WB, s.q, s.v)
    h_b = dyn.base_momentum(dyn.mass_matrix(kin), s.v)
    d_t, d_r = np.linalg.norm(h_b[:3] - H_BT_PAPER), np.linalg.norm(h_b[3:] - H_BR_PAPER)
    with capsys.disabled():
        print(f"\nmomentum check: h_bt = {np.round(h_b[:3], 3).tolist()} kg m/s (paper {H_BT_PAPER.tolist()}, "
              f"|diff| = {d_t:.3f}); h_br = {np.round(h_b[3:], 3).tolist()} kg m^2/s (paper "
              f"{H_BR_PAPER.tolist()}, |diff| = {d_r:.3f})")
    assert d_t < 2.5, f"h_bt = {h_b[:3]} is {d_t:.3f} kg m/s from the paper's {H_BT_PAPER}"
    assert d_r < 3.5, f"h_br = {h_b[3:]} is {d_r:.3f} kg m^2/s from the paper's {H_BR_PAPER}"


# ---------------------------------------------------------------------------------------------------------------
# The singular configuration.


def test_evaluate_raises_at_singular_configuration():
    """With joint 1 mounted at the base's face centre (arm axis through the base CoM), the stretched arm at q = 0
    lies on a line through the system CoM: a free-floating singularity, where evaluate must refuse."""
    spec = ChainSpec(mount_xyz=(0.0, 0.585, 0.0), name="through_com")
    ffp = add_free_floating_plant(DiagramBuilder(), model_text=chain_sdf(spec))
    model = robot_model(ffp)
    q = np.zeros(7)
    v = np.zeros(13)
    kin = model.kinematics(np.eye(3), np.zeros(3), q, v)
    s = dyn.sigma_min(dyn.generalized_jacobian(dyn.ee_jacobian(kin), dyn.mass_matrix(kin)))
    assert s < 1e-9, f"sigma_min = {s:.3e} at the stretched through-CoM configuration"
    with pytest.raises(dyn.SingularConfigurationError, match="sigma_min"):
        dyn.evaluate(model, np.eye(3), np.zeros(3), q, v)
    # Away from it (elbow bent) evaluate works.
    terms = dyn.evaluate(model, np.eye(3), np.zeros(3), np.radians([0, 30, 0, -60, 0, 30, 0]), v)
    assert dyn.sigma_min(terms.Jhat_m) > 1e-3
