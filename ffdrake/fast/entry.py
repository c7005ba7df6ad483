"""The one compiled entry point, `evaluate`, of every FastModel method and of the systems' kernels.

A single jitted entry keeps the first compilation short: numba types and lowers every entry with all it calls, so
one entry per method would compile the shared kernels' call sites once each. Flags passed to the kernels are
runtime values (`yes`, `no`), not literals, so that each kernel is compiled once; and callers pass `mode` as a
runtime value too (numba would type a constant as a literal and compile `evaluate` once more for each).
`estimate_into` and `law_into` are FastModel's way in for the estimator and the laws: they call `evaluate` with
fewer arguments from Python (numba's dispatch costs ~0.1 us an argument) and reuse its compiled code.

Arguments, each with one meaning; which a mode reads (in) and writes (out):

    mode             in                                          out
    EE_POSE          q                                           R_TE, p_TE <- X_BE (the EE pose in B)
    EE_STATE         q, v, R_TB, p_TB                            R_TE, p_TE, nu_e
    SIGMA            q                                           (returns sigma_min(Jhat_m))
    PD               q, R_TE, p_TE, nu_e, K, D                   tau (49)
    ESTIMATE         q, qdot, R_TE, p_TE, nu_e                   h, v_n, nu_b (46)-(48)
    TERMS            q, v, R_TB, p_TB                            terms (TERMS_OUT)
    MEASURED_TERMS   q, qdot, R_TE, p_TE, nu_e                   terms, at X_TB from X_TE and q, nu_b from (48)
    DECOUPLING       q, qdot, R_TE, p_TE, nu_e, h, v_n, K, D, D_n  tau, f_e, f_n (26), (29), (30)
    TRUTH            q, v, R_TB, p_TB                            h = L v, v_n = N v, nu_e = J v, R_TE, p_TE
    JOINT_TERMS      q                                           terms <- [J; H_top; N] (N x N), R_TE, p_TE <- X_BE

(JOINT_TERMS: what depends on q alone, at the identity base pose: J (3), the first six rows of H (2) and N (23)
from T' = [J; H_top], whose null space is that of T = [J; L]; the momentum-aware observer's terms.)
(ESTIMATE, MEASURED_TERMS and DECOUPLING start from the same terms, `_measured`; ESTIMATE leaves them for the next
call, and MEASURED_TERMS or DECOUPLING at the same measurements starts from them: fast.memo.)
(q, qdot: n; v = [v_b; w_b; qdot] with the base body twist in B; X_TB, X_TE: the base and EE poses in T; nu_e =
[v_e; w_e] in E; h (6) about To in T; v_n (r); gains K, D (6 x 6), D_n (r x r); the unused arguments are empty
arrays.) Returns (status, sigma_min): sigma_min for SIGMA, TERMS, MEASURED_TERMS, DECOUPLING and TRUTH, else 0.
"""

from __future__ import annotations

from numba import njit

from ffdrake.dynamics import SIGMA_FLOOR
from ffdrake.fast.buffers import (C_N_, H_, Jhat_, Jhat_copy_, M_N_, R0_, R_E_, S_, T_N_, T_N_dot_, T_N_inv_,
                                  T_N_inv_dot_, Z_, a_, d_, p0_, p_E_, v_, v_E_, w_E_)
from ffdrake.fast.buffers import cut, model_views, split_arrays, work_views
from ffdrake.fast.kinematics import (column_rates, columns, ee_jacobian, joint_columns, positions_at,
                                     velocities)
from ffdrake.fast.laws import base_twist, decoupling_law, pd_law
from ffdrake.fast.linalg import sigma_min_rows
from ffdrake.fast.memo import forget, recall, remember
from ffdrake.fast.status import OK, SINGULAR_HB, SINGULAR_JB, SINGULAR_JHAT
from ffdrake.fast.terms import (composites, coriolis_matrix, generalized_jacobian, mass_and_coriolis, mass_matrix,
                                momentum_rows, nullspace, nullspace_checks, nullspace_rows, subtree_inertias,
                                subtree_rates, transformed_dynamics)

(MODE_EE_POSE, MODE_EE_STATE, MODE_SIGMA, MODE_PD, MODE_ESTIMATE, MODE_TERMS, MODE_MEASURED_TERMS, MODE_DECOUPLING,
 MODE_TRUTH, MODE_JOINT_TERMS) = range(10)

# The output `terms`, in order: (name, shape; N = 6 + n, r = n - 6).
TERMS_OUT = (("H", "N x N"), ("S", "N x N"), ("T_N", "N x N"), ("T_N_dot", "N x N"), ("T_N_inv", "N x N"),
             ("T_N_inv_dot", "N x N"), ("M_N", "N x N"), ("C_N", "N x N"), ("Jhat_m", "6 x n"), ("Z", "r x N"))


@njit(cache=True)
def _copy_terms(b, out):
    """The matrices of TERMS_OUT, in its order, into out."""
    H, S, T_N, T_N_dot, T_N_inv = b.square[H_], b.square[S_], b.square[T_N_], b.square[T_N_dot_], b.square[T_N_inv_]
    T_N_inv_dot, M_N = b.square[T_N_inv_dot_], b.square[M_N_]
    C_N, Jhat, Z = b.square[C_N_], b.joint_blocks[Jhat_], b.null_rows[Z_]
    o = 0
    for M in (H, S, T_N, T_N_dot, T_N_inv, T_N_inv_dot, M_N, C_N, Jhat, Z):
        for i in range(M.shape[0]):
            for j in range(M.shape[1]):
                out[o] = M[i, j]
                o += 1


@njit(cache=True, inline="always")
def _sigma_min(b):
    """sigma_min(Jhat_m) (linalg.sigma_min_rows; b.Jhat_copy, b.a, b.d scratch)."""
    return sigma_min_rows(b.joint_blocks[Jhat_], b.joint_blocks[Jhat_copy_], b.vectors[a_], b.vectors[d_])


@njit(cache=True)
def _times_v(T, row, v):
    """(T v)[row] (the rows of T_N: J v, L v, N v)."""
    s = 0.0
    for j in range(v.shape[0]):
        s += T[row, j] * v[j]
    return s


@njit(cache=True)
def _ee_pose_in_target(b, R_TE, p_TE):
    """X_TE = X_TB X_BE: the EE pose in T from X_TB (b.R0, b.p0) and the EE pose in B."""
    R0, p0, RE, pE = b.rotations[R0_], b.points[p0_], b.rotations[R_E_], b.points[p_E_]
    for i in range(3):
        for j in range(3):
            R_TE[i, j] = R0[i, 0] * RE[0, j] + R0[i, 1] * RE[1, j] + R0[i, 2] * RE[2, j]
        p_TE[i] = p0[i] + (R0[i, 0] * pE[0] + R0[i, 1] * pE[1] + R0[i, 2] * pE[2])


@njit(cache=True, inline="always")
def _measured(m, b, q, qdot, R_TE, p_TE, nu_e, yes, no):
    """The terms the estimator and the measured modes share, at the measurements: the poses at q, X_TB = X_TE
    X_BE(q)^{-1} (in b.R0, b.p0), the columns, J (3), the base twist (48) and v = [nu_b; qdot] (b.v), the
    subtrees' inertias, H (1), L (7), and (r > 0) Z and N (23) from T = [J; L] (terms.nullspace_rows). Returns
    SINGULAR_JB (then nothing after (48) is computed), nullspace_rows' status (SINGULAR_TS, SINGULAR_G: the rest
    is in b) or OK."""
    n, r = m.n, m.r
    R0, p0, vb, RE, pE = b.rotations[R0_], b.points[p0_], b.vectors[v_], b.rotations[R_E_], b.points[p_E_]
    positions_at(m, b, q)
    for i in range(3):
        for j in range(3):
            R0[i, j] = R_TE[i, 0] * RE[j, 0] + R_TE[i, 1] * RE[j, 1] + R_TE[i, 2] * RE[j, 2]  # R_TE R_BE^T
    for i in range(3):
        p0[i] = p_TE[i] - (R0[i, 0] * pE[0] + R0[i, 1] * pE[1] + R0[i, 2] * pE[2])
    columns(m, b)
    ee_jacobian(m, b, yes, no)
    if not base_twist(b, qdot, nu_e, vb[0:6]):
        return SINGULAR_JB
    for j in range(n):
        vb[6 + j] = qdot[j]
    subtree_inertias(m, b)
    mass_matrix(m, b)
    momentum_rows(b, vb, yes, no)
    if r > 0:
        return nullspace_rows(m, b)
    return OK


@njit(cache=True, inline="always")
def _law_terms(m, b, st, yes, no):
    """After `_measured` (its status st, not SINGULAR_JB): the rest of the state terms of the measured modes, with
    the checks of dynamics.evaluate in its order: the velocities, the columns' rates, J_dot, the subtrees' rates,
    S, Jhat_m (12) (SINGULAR_HB), L_dot, sigma_min(Jhat_m) (SINGULAR_JHAT at or below SIGMA_FLOOR), and (r > 0)
    the cond_2(T_s) check (SINGULAR_TS), st, and N_dot (terms.nullspace_checks). Returns (status, sigma_min)."""
    vb = b.vectors[v_]
    velocities(m, b, vb)
    column_rates(m, b)
    ee_jacobian(m, b, no, yes)
    subtree_rates(m, b)
    coriolis_matrix(m, b)
    if not generalized_jacobian(b):
        return SINGULAR_HB, 0.0
    momentum_rows(b, vb, no, yes)
    sig = _sigma_min(b)
    if not sig > SIGMA_FLOOR:
        return SINGULAR_JHAT, sig
    if m.r > 0:
        st = nullspace_checks(m, b, st, yes, yes)
    return st, sig


@njit(cache=True)
def evaluate(mode, mi, mf, wf, wi, q, qdot, v, R_TB, p_TB, R_TE, p_TE, nu_e, h, v_n, K, D, D_n, tau, f_e, f_n,
             nu_b, terms):
    """Every FastModel method and system kernel, by `mode` (see the module docstring)."""
    m = model_views(mi, mf)
    b, _ = work_views(wf, wi, m.nb, m.n)
    n, r = m.n, m.r
    yes = mode >= 0  # True and False as runtime values (see the module docstring)
    no = mode < 0
    TN = b.square[T_N_]
    R0, p0, vb, RE, pE = b.rotations[R0_], b.points[p0_], b.vectors[v_], b.rotations[R_E_], b.points[p_E_]
    # The measured modes: the estimator's terms (`_measured`), left by the estimator for the next call (the memo);
    # a law or the measured terms at the same measurements start from them.
    consumer = mode == MODE_DECOUPLING or mode == MODE_MEASURED_TERMS
    recalled = consumer and recall(b, q, qdot, R_TE, p_TE, nu_e)
    forget(b)
    if mode == MODE_ESTIMATE or consumer:
        st = OK if recalled else _measured(m, b, q, qdot, R_TE, p_TE, nu_e, yes, no)
        if st == SINGULAR_JB:
            return st, 0.0
        if mode == MODE_ESTIMATE:  # (46), (47): h = L v, v_n = N v
            if st != OK:
                return st, 0.0
            for i in range(6):
                h[i] = _times_v(TN, 6 + i, vb)
                nu_b[i] = vb[i]
            for t in range(r):
                v_n[t] = _times_v(TN, 12 + t, vb)
            remember(b, q, qdot, R_TE, p_TE, nu_e)
            return OK, 0.0
        st, sig = _law_terms(m, b, st, yes, no)
        if st != OK:
            return st, sig
        if mode == MODE_MEASURED_TERMS:
            st = transformed_dynamics(b)
            if st == OK:
                _copy_terms(b, terms)
            return st, sig
        return decoupling_law(b, R_TE, p_TE, nu_e, h, v_n, K, D, D_n, tau, f_e, f_n), sig
    # The other modes: the kinematics in B (the base at the identity; only L, L_dot and the EE pose in T depend on
    # X_TB), X_TB in (R0, p0): given (the state modes) or the identity.
    state = mode == MODE_EE_STATE or mode == MODE_TERMS or mode == MODE_TRUTH
    positions_at(m, b, q)
    if mode == MODE_EE_POSE:
        for i in range(3):
            for j in range(3):
                R_TE[i, j] = RE[i, j]
            p_TE[i] = pE[i]
        return OK, 0.0
    for i in range(3):
        for j in range(3):
            R0[i, j] = R_TB[i, j] if state else (1.0 if i == j else 0.0)
        p0[i] = p_TB[i] if state else 0.0
    if state:
        for j in range(6 + n):
            vb[j] = v[j]
    if mode == MODE_EE_STATE:
        velocities(m, b, vb)
        _ee_pose_in_target(b, R_TE, p_TE)
        for i in range(3):  # nu_e = [R_E^T v_E; R_E^T w_E]
            nu_e[i] = RE[0, i] * b.points[v_E_][0] + RE[1, i] * b.points[v_E_][1] + RE[2, i] * b.points[v_E_][2]
            nu_e[3 + i] = RE[0, i] * b.points[w_E_][0] + RE[1, i] * b.points[w_E_][1] + RE[2, i] * b.points[w_E_][2]
        return OK, 0.0
    # Velocities (TERMS) and the Jacobians; H (and S); Jhat_m (all but JOINT_TERMS).
    rates = mode == MODE_TERMS
    if rates:
        velocities(m, b, vb)
    joint_columns(m, b, rates)
    ee_jacobian(m, b, yes, rates)
    composites(m, b, rates)
    mass_and_coriolis(m, b, rates)
    if mode == MODE_JOINT_TERMS:
        H = b.square[H_]
        for i in range(6):
            for j in range(6 + n):
                TN[6 + i, j] = H[i, j]
        if r > 0:
            st = nullspace(m, b, no, no)
            if st != OK:
                return st, 0.0
        o = 0
        for i in range(6 + n):
            for j in range(6 + n):
                terms[o] = TN[i, j]
                o += 1
        for i in range(3):
            for j in range(3):
                R_TE[i, j] = RE[i, j]
            p_TE[i] = pE[i]
        return OK, 0.0
    if not generalized_jacobian(b):
        return SINGULAR_HB, 0.0
    if mode == MODE_SIGMA:
        return OK, _sigma_min(b)
    if mode == MODE_PD:
        pd_law(b, R_TE, p_TE, nu_e, K, D, tau)
        return OK, 0.0
    if mode == MODE_TRUTH:
        momentum_rows(b, vb, yes, no)
        sig = _sigma_min(b)
        if r > 0:  # N from T = [J; L] (dynamics.nullspace_basis, nullspace_matrix)
            st = nullspace(m, b, no, no)
            if st != OK:
                return st, sig
        for i in range(6):
            h[i] = _times_v(TN, 6 + i, vb)
            nu_e[i] = _times_v(TN, i, vb)
        for t in range(r):
            v_n[t] = _times_v(TN, 12 + t, vb)
        _ee_pose_in_target(b, R_TE, p_TE)
        return OK, sig
    momentum_rows(b, vb, yes, yes)  # TERMS
    sig = _sigma_min(b)
    if not sig > SIGMA_FLOOR:
        return SINGULAR_JHAT, sig
    if r > 0:
        st = nullspace(m, b, yes, yes)
        if st != OK:
            return st, sig
    st = transformed_dynamics(b)
    if st == OK:
        _copy_terms(b, terms)
    return st, sig


@njit(cache=True)
def estimate_into(ints, floats, q, qdot, R_TE, p_TE, nu_e, out):
    """evaluate's MODE_ESTIMATE with fewer arguments (numba's dispatch costs ~0.1 us an argument): the packed model
    and work arrays as FastModel's two (buffers.split_arrays), (h, v_n, nu_b) into out = [h; v_n; nu_b] (12 + r).
    Returns evaluate's (status, sigma_min)."""
    mi, mf, wf, wi = split_arrays(ints, floats)
    r = mi[2]
    z1 = out[0:0]
    z2 = cut(out, 0, (0, 0))
    mode = MODE_ESTIMATE + 0 * r  # a runtime value, not the literal (see the module docstring)
    return evaluate(mode, mi, mf, wf, wi, q, qdot, z1, z2, z1, R_TE, p_TE, nu_e, out[0:6], out[6:6 + r], z2, z2, z2,
                    z1, z1, z1, out[6 + r:12 + r], z1)


@njit(cache=True)
def law_into(mode, ints, floats, q, qdot, R_TE, p_TE, nu_e, h, v_n, K, D, D_n, out):
    """evaluate's MODE_PD (h, v_n, D_n unused) and MODE_DECOUPLING with fewer arguments (as estimate_into): tau
    into out (PD: n), or [tau; f_e; f_n] (DECOUPLING: n + 6 + r). Returns evaluate's (status, sigma_min)."""
    mi, mf, wf, wi = split_arrays(ints, floats)
    n, r = mi[1], mi[2]
    z1 = out[0:0]
    if mode == MODE_PD:
        return evaluate(mode, mi, mf, wf, wi, q, qdot, z1, cut(out, 0, (0, 0)), z1, R_TE, p_TE, nu_e, z1, z1, K, D,
                        cut(out, 0, (0, 0)), out[0:n], z1, z1, z1, z1)
    return evaluate(mode, mi, mf, wf, wi, q, qdot, z1, cut(out, 0, (0, 0)), z1, R_TE, p_TE, nu_e, h, v_n, K, D, D_n,
                    out[0:n], out[n:n + 6], out[n + 6:n + 6 + r], z1, z1)
