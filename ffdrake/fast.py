"""Fast evaluation of Sections II-IV, the estimator (46)-(48) and both control laws: numba kernels.

`FastModel(model)` packs a `dynamics.RobotModel` into flat arrays once (the *model*) and preallocates every work
array (the *data*, Pinocchio-style); its methods compute exactly the quantities of `dynamics.evaluate` and of
`controllers.estimate / pd_torque / decoupling_torque`, in the same conventions (v = [v_b; w_b; qdot] with the base
body twist in B, the EE twist [v_e; w_e] in E, everything else in the target frame T given X_TB), agreeing with them
to round-off. The kernels are @njit(cache=True) functions with explicit loops over the chain (bodies parents first)
and over 3x3 entries; n, r and the chain's topology are data, so one compilation serves every model.

Costs (N = 6 + n): the body Jacobians O(n N), H and S O(n N^2) (each body's rows and columns restricted to its
ancestors' joints), the null-space terms O(r N^2), T_N's LU O(N^3). Where the reference forms matrices only to apply
them, the kernels apply them to vectors instead:

* estimate: h = A^{-T} J_b^{-T} (H_top v) (no L), and Z from [J; H_top], whose null space with the normalisation of
  footnote 3 equals that of T = [J; L] = diag(I, A^{-T} J_b^{-T}) [J; H_top]: Z and N depend on q alone.
* decoupling_torque: f_e and f_n need C_N only times [0; h; v_n] and [nu_e; h; 0]; with C_N = T_N^{-T} (S T_N^{-1}
  + H d/dt T_N^{-1}) and d/dt T_N^{-1} = -T_N^{-1} (d/dt T_N) T_N^{-1}, C_N u costs three solves with one LU of
  T_N and three matrix-vector products; T_N^{-1} itself is never formed.
* pd_torque and sigma_min: J and H at q only; sigma_min by one-sided Jacobi on the 6 rows of Jhat_m.

`terms` forms everything (for tests and logging), with T_N^{-1} from the LU of T_N (equal to [T^#, Z^T] of
Appendix A: T_N [T^#, Z^T] = I since T Z^T = 0 and N T^# = 0).

The singularity checks of `dynamics.evaluate` are kept: sigma_min(Jhat_m) <= 1e-9 raises SingularConfigurationError,
and so does cond_2(T_s) > 1e12; the kernels bound cond_2 <= ||T_s||_F ||U^{-1}||_F ||L^{-1}||_F (T_s = P^T L U)
and only when that bound exceeds 1e12 is cond_2 itself computed (one-sided Jacobi), so the decision is the
reference's. (Where the reference's np.linalg.solve would raise LinAlgError on an exactly singular T_s, this raises
SingularConfigurationError.)

All methods go through one jitted entry point, `_run`, compiled once per process for every model (n, r are data)
on the first FastModel(...): ~21 s of CPU without numba's on-disk cache (ffdrake/__pycache__), ~0.4 s with it (the
Drake systems call it through ffdrake.systems._kernels.packed_into, ~9 s more once).
Every call is self-contained: it writes its results into new arrays and leaves nothing in the shared work arrays
that a later call reads; and it holds the GIL throughout (no nogil), so one FastModel may serve several systems.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ffdrake import controllers as ctl
from ffdrake import dynamics as dy

SIGMA_FLOOR = 1e-9  # dynamics.evaluate's default sigma_floor
COND_LIMIT = 1e12  # dynamics.evaluate's limit on cond(T_s)

# Kernel status codes.
OK, SINGULAR_JHAT, SINGULAR_TS, SINGULAR = 0, 1, 2, 3

# The N x N work matrices (MM[...]).
iH, iS, iTN, iTNd, iTi, iTid, iMN, iCN, iLU, iX, iY, iHd = range(12)
_NMAT = 12


# ---------------------------------------------------------------------------------------------------------------
# The packed model and data.


@njit(cache=True)
def _model(mi, mf):
    """Views of the packed model: ints mi = [nb, n, r, ee, parent(nb), joint(nb), ncol(nb), cols(nb x N), split(N)],
    floats mf = [R_PF, R_MC, I_C (nb x 3 x 3 x 3), p_PF, axis_F, p_MC, com (nb x 4 x 3), mass (nb), R_CE; p_CE (4 x 3)].
    cols[k, :ncol[k]] are the columns of v that body k's Jacobians depend on (0..5, then its ancestors' joints,
    ascending); split = [the 12 columns of T_s, the r redundant columns] (dynamics._split_columns)."""
    nb, n, r, ee = mi[0], mi[1], mi[2], mi[3]
    N = 6 + n
    o = 4
    par = mi[o:o + nb]
    o += nb
    jnt = mi[o:o + nb]
    o += nb
    ncol = mi[o:o + nb]
    o += nb
    cols = mi[o:o + nb * N].reshape((nb, N))
    o += nb * N
    split = mi[o:o + N]
    f = 0
    mR = mf[f:f + nb * 27].reshape((nb, 3, 3, 3))
    f += nb * 27
    mv = mf[f:f + nb * 12].reshape((nb, 4, 3))
    f += nb * 12
    mass = mf[f:f + nb]
    f += nb
    mE = mf[f:f + 12].reshape((4, 3))
    return nb, n, r, ee, par, jnt, ncol, cols, split, mR, mv, mass, mE


def _work_len(nb: int, n: int, r: int) -> int:
    N = 6 + n
    return (36 * nb + 12 * n + 18 + 12 * (nb + 1) * N + _NMAT * N * N + 6 * r * N + 3 * r * r + 24 * r + 288 + 18 * n
            + 36 + 90 + 3 * N + 10 * N)


@njit(cache=True)
def _work(wf, wi, nb, n, r):
    """Views of the work buffers (the data). Per body k: KR[k] = (R, I about the CoM) in the reference frame,
    KV[k] = (p, c, w, v of the origin, c_dot, origin of the joint frame F); per joint JV[j] = (axis, origin, their
    rates); EE = (R_E rows, p_E, w_E, v_E); BJ[k] = (Jw, Jv, Jw_dot, Jv_dot) (3 x N each; BJ[nb]: the EE point);
    MM the N x N matrices (iH, iS, ...); ZZ = (Z, Z_dot, Z H, Z H_dot, N, rhs) (r x N); GG = (G, G_dot, LU of G)
    (r x r); WW (12 x r); SQ (12 x 12: T_s, scratch); JX = (H_b^{-1} H_bm, Jhat_m, Jacobi copy) (6 x n); B6 (6 x 6);
    S3 3x3 scratch (0-1 _fk_pos, 3-4 _coriolis, 5-6 _momentum, 7 base rotation); P3 (3 x N) per-body products;
    VEC (10 x N) vectors (0: v, 1-4 scratch, 7: base position, 8: _fbar); piv (4 x N) LU pivots."""
    N = 6 + n
    o = 0
    KR = wf[o:o + nb * 18].reshape((nb, 2, 3, 3))
    o += nb * 18
    KV = wf[o:o + nb * 18].reshape((nb, 6, 3))
    o += nb * 18
    JV = wf[o:o + n * 12].reshape((n, 4, 3))
    o += n * 12
    EE = wf[o:o + 18].reshape((6, 3))
    o += 18
    BJ = wf[o:o + (nb + 1) * 12 * N].reshape((nb + 1, 4, 3, N))
    o += (nb + 1) * 12 * N
    MM = wf[o:o + _NMAT * N * N].reshape((_NMAT, N, N))
    o += _NMAT * N * N
    ZZ = wf[o:o + 6 * r * N].reshape((6, r, N))
    o += 6 * r * N
    GG = wf[o:o + 3 * r * r].reshape((3, r, r))
    o += 3 * r * r
    WW = wf[o:o + 24 * r].reshape((2, 12, r))
    o += 24 * r
    SQ = wf[o:o + 288].reshape((2, 12, 12))
    o += 288
    JX = wf[o:o + 18 * n].reshape((3, 6, n))
    o += 18 * n
    B6 = wf[o:o + 36].reshape((6, 6))
    o += 36
    S3 = wf[o:o + 90].reshape((10, 3, 3))
    o += 90
    P3 = wf[o:o + 3 * N].reshape((3, N))
    o += 3 * N
    VEC = wf[o:o + 10 * N].reshape((10, N))
    o += 10 * N
    piv = wi[0:4 * N].reshape((4, N))
    return KR, KV, JV, EE, BJ, MM, ZZ, GG, WW, SQ, JX, B6, S3, P3, VEC, piv, o


# ---------------------------------------------------------------------------------------------------------------
# Kinematics (RobotModel.kinematics), split into a position and a velocity pass.


@njit(cache=True)
def _fk_pos(par, jnt, mR, mv, mE, ee, R0, p0, q, KR, KV, JV, EE, S3):
    """Poses of every body with the base at (R0, p0): R, p, c, I_R, the joint axes and origins, and E's pose
    (S3[0:2] scratch). Per body: R_F = R_P R_PF, o = p_P + R_P p_PF, R_M = R_F Rot(axis, q_j) (Rodrigues),
    R = R_M R_MC, p = o + R_M p_MC (as RobotModel.kinematics)."""
    nb = par.shape[0]
    RF = S3[0]
    RM = S3[1]
    for i in range(3):
        KV[0, 0, i] = p0[i]
        KV[0, 5, i] = p0[i]
        for j in range(3):
            KR[0, 0, i, j] = R0[i, j]
    for k in range(1, nb):
        P = par[k]
        jn = jnt[k]
        for i in range(3):
            for j in range(3):
                RF[i, j] = KR[P, 0, i, 0] * mR[k, 0, 0, j] + KR[P, 0, i, 1] * mR[k, 0, 1, j] + \
                    KR[P, 0, i, 2] * mR[k, 0, 2, j]
            KV[k, 5, i] = KV[P, 0, i] + (KR[P, 0, i, 0] * mv[k, 0, 0] + KR[P, 0, i, 1] * mv[k, 0, 1]
                                         + KR[P, 0, i, 2] * mv[k, 0, 2])
        if jn >= 0:
            a0, a1, a2 = mv[k, 1, 0], mv[k, 1, 1], mv[k, 1, 2]
            s = np.sin(q[jn])
            c1 = 1.0 - np.cos(q[jn])
            # Rot = I + s K + (1 - cos) K^2, K = [a]^ (dynamics._axis_rotation), into RM
            RM[0, 0] = 1.0 + c1 * (-a2 * a2 - a1 * a1)
            RM[0, 1] = -s * a2 + c1 * (a1 * a0)
            RM[0, 2] = s * a1 + c1 * (a2 * a0)
            RM[1, 0] = s * a2 + c1 * (a0 * a1)
            RM[1, 1] = 1.0 + c1 * (-a2 * a2 - a0 * a0)
            RM[1, 2] = -s * a0 + c1 * (a2 * a1)
            RM[2, 0] = -s * a1 + c1 * (a0 * a2)
            RM[2, 1] = s * a0 + c1 * (a1 * a2)
            RM[2, 2] = 1.0 + c1 * (-a1 * a1 - a0 * a0)
            for i in range(3):
                JV[jn, 0, i] = RF[i, 0] * a0 + RF[i, 1] * a1 + RF[i, 2] * a2
                JV[jn, 1, i] = KV[k, 5, i]
                r0, r1, r2 = RF[i, 0], RF[i, 1], RF[i, 2]
                for j in range(3):  # row i of R_F Rot, in place (row i of R_F is saved)
                    RF[i, j] = r0 * RM[0, j] + r1 * RM[1, j] + r2 * RM[2, j]
        # RF now holds R_M
        for i in range(3):
            for j in range(3):
                KR[k, 0, i, j] = RF[i, 0] * mR[k, 1, 0, j] + RF[i, 1] * mR[k, 1, 1, j] + RF[i, 2] * mR[k, 1, 2, j]
            KV[k, 0, i] = KV[k, 5, i] + (RF[i, 0] * mv[k, 2, 0] + RF[i, 1] * mv[k, 2, 1] + RF[i, 2] * mv[k, 2, 2])
    for k in range(nb):
        for i in range(3):  # c = p + R com; I_R = (R I) R^T
            KV[k, 1, i] = KV[k, 0, i] + (KR[k, 0, i, 0] * mv[k, 3, 0] + KR[k, 0, i, 1] * mv[k, 3, 1]
                                         + KR[k, 0, i, 2] * mv[k, 3, 2])
            for j in range(3):
                RF[i, j] = KR[k, 0, i, 0] * mR[k, 2, 0, j] + KR[k, 0, i, 1] * mR[k, 2, 1, j] + \
                    KR[k, 0, i, 2] * mR[k, 2, 2, j]
        for i in range(3):
            for j in range(3):
                KR[k, 1, i, j] = RF[i, 0] * KR[k, 0, j, 0] + RF[i, 1] * KR[k, 0, j, 1] + RF[i, 2] * KR[k, 0, j, 2]
    for i in range(3):
        for j in range(3):
            EE[i, j] = KR[ee, 0, i, 0] * mE[0, j] + KR[ee, 0, i, 1] * mE[1, j] + KR[ee, 0, i, 2] * mE[2, j]
        EE[3, i] = KV[ee, 0, i] + (KR[ee, 0, i, 0] * mE[3, 0] + KR[ee, 0, i, 1] * mE[3, 1]
                                   + KR[ee, 0, i, 2] * mE[3, 2])


@njit(cache=True)
def _fk_vel(par, jnt, ee, v, KR, KV, JV, EE):
    """Velocities for v = [v_b; w_b; qdot] (after _fk_pos): w, v_o, c_dot per body, axis and origin rates per joint,
    and w_E, v_E."""
    nb = par.shape[0]
    R0 = KR[0, 0]
    for i in range(3):
        KV[0, 2, i] = R0[i, 0] * v[3] + R0[i, 1] * v[4] + R0[i, 2] * v[5]
        KV[0, 3, i] = R0[i, 0] * v[0] + R0[i, 1] * v[1] + R0[i, 2] * v[2]
    for k in range(1, nb):
        P = par[k]
        jn = jnt[k]
        o = KV[k, 5]
        wP = KV[P, 2]
        pP = KV[P, 0]
        d0, d1, d2 = o[0] - pP[0], o[1] - pP[1], o[2] - pP[2]
        od0 = KV[P, 3, 0] + (wP[1] * d2 - wP[2] * d1)
        od1 = KV[P, 3, 1] + (wP[2] * d0 - wP[0] * d2)
        od2 = KV[P, 3, 2] + (wP[0] * d1 - wP[1] * d0)
        wk = KV[k, 2]
        if jn >= 0:
            a = JV[jn, 0]
            qd = v[6 + jn]
            for i in range(3):
                wk[i] = wP[i] + a[i] * qd
            JV[jn, 2, 0] = wP[1] * a[2] - wP[2] * a[1]
            JV[jn, 2, 1] = wP[2] * a[0] - wP[0] * a[2]
            JV[jn, 2, 2] = wP[0] * a[1] - wP[1] * a[0]
            JV[jn, 3, 0] = od0
            JV[jn, 3, 1] = od1
            JV[jn, 3, 2] = od2
        else:
            for i in range(3):
                wk[i] = wP[i]
        pk = KV[k, 0]
        d0, d1, d2 = pk[0] - o[0], pk[1] - o[1], pk[2] - o[2]
        KV[k, 3, 0] = od0 + (wk[1] * d2 - wk[2] * d1)
        KV[k, 3, 1] = od1 + (wk[2] * d0 - wk[0] * d2)
        KV[k, 3, 2] = od2 + (wk[0] * d1 - wk[1] * d0)
    for k in range(nb):
        w = KV[k, 2]
        d0, d1, d2 = KV[k, 1, 0] - KV[k, 0, 0], KV[k, 1, 1] - KV[k, 0, 1], KV[k, 1, 2] - KV[k, 0, 2]
        KV[k, 4, 0] = KV[k, 3, 0] + (w[1] * d2 - w[2] * d1)
        KV[k, 4, 1] = KV[k, 3, 1] + (w[2] * d0 - w[0] * d2)
        KV[k, 4, 2] = KV[k, 3, 2] + (w[0] * d1 - w[1] * d0)
    w = KV[ee, 2]
    d0, d1, d2 = EE[3, 0] - KV[ee, 0, 0], EE[3, 1] - KV[ee, 0, 1], EE[3, 2] - KV[ee, 0, 2]
    for i in range(3):
        EE[4, i] = w[i]
    EE[5, 0] = KV[ee, 3, 0] + (w[1] * d2 - w[2] * d1)
    EE[5, 1] = KV[ee, 3, 1] + (w[2] * d0 - w[0] * d2)
    EE[5, 2] = KV[ee, 3, 2] + (w[0] * d1 - w[1] * d0)


@njit(cache=True)
def _body_jacobians(cols, ncol, ee, only_ee, KR, KV, JV, EE, BJ, with_dot):
    """Jw, Jv (and their rates) of the angular velocity and the CoM velocity of every body into BJ[k], and into
    BJ[nb] those of the EE point p_E (on body ee); with only_ee, only the latter. Active columns only (0..5 and
    the ancestors' joints); the others stay zero from the allocation. Base columns: Jw = R_B, Jv = [R_B,
    -[x - p_B]^ R_B]; joint columns: Jw = a_j, Jv = a_j x (x - o_j); their rates as RobotModel.kinematics."""
    nb = KR.shape[0]
    w0, w1, w2 = KV[0, 2, 0], KV[0, 2, 1], KV[0, 2, 2]
    for k in range(nb if only_ee else 0, nb + 1):
        kc = ee if k == nb else k
        if k == nb:
            x0, x1, x2 = EE[3, 0], EE[3, 1], EE[3, 2]
            y0, y1, y2 = EE[5, 0], EE[5, 1], EE[5, 2]
        else:
            x0, x1, x2 = KV[k, 1, 0], KV[k, 1, 1], KV[k, 1, 2]
            y0, y1, y2 = KV[k, 4, 0], KV[k, 4, 1], KV[k, 4, 2]
        d0, d1, d2 = x0 - KV[0, 0, 0], x1 - KV[0, 0, 1], x2 - KV[0, 0, 2]
        e0, e1, e2 = y0 - KV[0, 3, 0], y1 - KV[0, 3, 1], y2 - KV[0, 3, 2]
        for i in range(3):  # the base columns
            r0, r1, r2 = KR[0, 0, 0, i], KR[0, 0, 1, i], KR[0, 0, 2, i]
            BJ[k, 0, 0, 3 + i] = r0
            BJ[k, 0, 1, 3 + i] = r1
            BJ[k, 0, 2, 3 + i] = r2
            BJ[k, 1, 0, i] = r0
            BJ[k, 1, 1, i] = r1
            BJ[k, 1, 2, i] = r2
            BJ[k, 1, 0, 3 + i] = -(d1 * r2 - d2 * r1)
            BJ[k, 1, 1, 3 + i] = -(d2 * r0 - d0 * r2)
            BJ[k, 1, 2, 3 + i] = -(d0 * r1 - d1 * r0)
            if with_dot:
                rd0 = w1 * r2 - w2 * r1
                rd1 = w2 * r0 - w0 * r2
                rd2 = w0 * r1 - w1 * r0
                BJ[k, 2, 0, 3 + i] = rd0
                BJ[k, 2, 1, 3 + i] = rd1
                BJ[k, 2, 2, 3 + i] = rd2
                BJ[k, 3, 0, i] = rd0
                BJ[k, 3, 1, i] = rd1
                BJ[k, 3, 2, i] = rd2
                BJ[k, 3, 0, 3 + i] = -(e1 * r2 - e2 * r1) - (d1 * rd2 - d2 * rd1)
                BJ[k, 3, 1, 3 + i] = -(e2 * r0 - e0 * r2) - (d2 * rd0 - d0 * rd2)
                BJ[k, 3, 2, 3 + i] = -(e0 * r1 - e1 * r0) - (d0 * rd1 - d1 * rd0)
        for ic in range(6, ncol[kc]):  # the ancestors' joints
            col = cols[kc, ic]
            j = col - 6
            a0, a1, a2 = JV[j, 0, 0], JV[j, 0, 1], JV[j, 0, 2]
            f0, f1, f2 = x0 - JV[j, 1, 0], x1 - JV[j, 1, 1], x2 - JV[j, 1, 2]
            BJ[k, 0, 0, col] = a0
            BJ[k, 0, 1, col] = a1
            BJ[k, 0, 2, col] = a2
            BJ[k, 1, 0, col] = a1 * f2 - a2 * f1
            BJ[k, 1, 1, col] = a2 * f0 - a0 * f2
            BJ[k, 1, 2, col] = a0 * f1 - a1 * f0
            if with_dot:
                b0, b1, b2 = JV[j, 2, 0], JV[j, 2, 1], JV[j, 2, 2]
                g0, g1, g2 = y0 - JV[j, 3, 0], y1 - JV[j, 3, 1], y2 - JV[j, 3, 2]
                BJ[k, 2, 0, col] = b0
                BJ[k, 2, 1, col] = b1
                BJ[k, 2, 2, col] = b2
                BJ[k, 3, 0, col] = (b1 * f2 - b2 * f1) + (a1 * g2 - a2 * g1)
                BJ[k, 3, 1, col] = (b2 * f0 - b0 * f2) + (a2 * g0 - a0 * g2)
                BJ[k, 3, 2, col] = (b0 * f1 - b1 * f0) + (a0 * g1 - a1 * g0)


@njit(cache=True)
def _ee_jacobian(cols, ncol, ee, EE, BJ, J, Jd, with_J, with_dot):
    """J = [R_E^T Jv_E; R_E^T Jw_E] of (3) into rows 0:6 of J (with_J), and J_dot (dynamics.ee_jacobian_dot) into
    rows 0:6 of Jd (with_dot), from the EE point's Jacobians BJ[nb]: d/dt (R_E^T x) = R_E^T (x_dot - w_E x x)."""
    N = J.shape[1]
    e = BJ.shape[0] - 1
    for i in range(6):
        for c in range(N):
            if with_J:
                J[i, c] = 0.0
            if with_dot:
                Jd[i, c] = 0.0
    w0, w1, w2 = EE[4, 0], EE[4, 1], EE[4, 2]
    for ic in range(ncol[ee]):
        col = cols[ee, ic]
        if with_J:
            for i in range(3):
                J[i, col] = EE[0, i] * BJ[e, 1, 0, col] + EE[1, i] * BJ[e, 1, 1, col] + EE[2, i] * BJ[e, 1, 2, col]
                J[3 + i, col] = (EE[0, i] * BJ[e, 0, 0, col] + EE[1, i] * BJ[e, 0, 1, col]
                                 + EE[2, i] * BJ[e, 0, 2, col])
        if with_dot:
            a0, a1, a2 = BJ[e, 0, 0, col], BJ[e, 0, 1, col], BJ[e, 0, 2, col]
            b0, b1, b2 = BJ[e, 1, 0, col], BJ[e, 1, 1, col], BJ[e, 1, 2, col]
            u0 = BJ[e, 3, 0, col] - (w1 * b2 - w2 * b1)
            u1 = BJ[e, 3, 1, col] - (w2 * b0 - w0 * b2)
            u2 = BJ[e, 3, 2, col] - (w0 * b1 - w1 * b0)
            s0 = BJ[e, 2, 0, col] - (w1 * a2 - w2 * a1)
            s1 = BJ[e, 2, 1, col] - (w2 * a0 - w0 * a2)
            s2 = BJ[e, 2, 2, col] - (w0 * a1 - w1 * a0)
            for i in range(3):
                Jd[i, col] = EE[0, i] * u0 + EE[1, i] * u1 + EE[2, i] * u2
                Jd[3 + i, col] = EE[0, i] * s0 + EE[1, i] * s1 + EE[2, i] * s2


# ---------------------------------------------------------------------------------------------------------------
# Equations (1), (7): H, S, L, L_dot from the body Jacobians.


@njit(cache=True)
def _mass_matrix(cols, ncol, mass, KR, BJ, H, P):
    """H = sum_k Jw^T I Jw + m Jv^T Jv (dynamics.mass_matrix), upper triangle then mirrored."""
    N = H.shape[0]
    for a in range(N):
        for b in range(N):
            H[a, b] = 0.0
    for k in range(KR.shape[0]):
        nc = ncol[k]
        I = KR[k, 1]
        m = mass[k]
        Jw = BJ[k, 0]
        Jv = BJ[k, 1]
        for ib in range(nc):
            cb = cols[k, ib]
            x0, x1, x2 = Jw[0, cb], Jw[1, cb], Jw[2, cb]
            for i in range(3):
                P[i, ib] = I[i, 0] * x0 + I[i, 1] * x1 + I[i, 2] * x2
        for ia in range(nc):
            ca = cols[k, ia]
            w0, w1, w2 = Jw[0, ca], Jw[1, ca], Jw[2, ca]
            v0, v1, v2 = m * Jv[0, ca], m * Jv[1, ca], m * Jv[2, ca]
            for ib in range(ia, nc):
                cb = cols[k, ib]
                H[ca, cb] += (w0 * P[0, ib] + w1 * P[1, ib] + w2 * P[2, ib]
                              + v0 * Jv[0, cb] + v1 * Jv[1, cb] + v2 * Jv[2, cb])
    for a in range(N):
        for b in range(a + 1, N):
            H[b, a] = H[a, b]


@njit(cache=True)
def _coriolis(cols, ncol, mass, KR, KV, BJ, S, P, S3):
    """S = sum_k Jw^T (I Jw_dot + B_k Jw) + m Jv^T Jv_dot, B_k = ([w]^ I - I [w]^ - [I w]^) / 2
    (dynamics.coriolis_matrix)."""
    N = S.shape[0]
    for a in range(N):
        for b in range(N):
            S[a, b] = 0.0
    B = S3[3]
    T = S3[4]
    for k in range(KR.shape[0]):
        nc = ncol[k]
        I = KR[k, 1]
        w = KV[k, 2]
        m = mass[k]
        for j in range(3):  # B = [w]^ I, T = its copy ([w] I)^T = -I [w]
            a0, a1, a2 = I[0, j], I[1, j], I[2, j]
            B[0, j] = w[1] * a2 - w[2] * a1
            B[1, j] = w[2] * a0 - w[0] * a2
            B[2, j] = w[0] * a1 - w[1] * a0
            for i in range(3):
                T[i, j] = B[i, j]
        Iw0 = I[0, 0] * w[0] + I[0, 1] * w[1] + I[0, 2] * w[2]
        Iw1 = I[1, 0] * w[0] + I[1, 1] * w[1] + I[1, 2] * w[2]
        Iw2 = I[2, 0] * w[0] + I[2, 1] * w[1] + I[2, 2] * w[2]
        for i in range(3):
            for j in range(3):
                B[i, j] = 0.5 * (B[i, j] + T[j, i])
        B[0, 1] += 0.5 * Iw2
        B[0, 2] -= 0.5 * Iw1
        B[1, 0] -= 0.5 * Iw2
        B[1, 2] += 0.5 * Iw0
        B[2, 0] += 0.5 * Iw1
        B[2, 1] -= 0.5 * Iw0
        Jw = BJ[k, 0]
        Jv = BJ[k, 1]
        Jwd = BJ[k, 2]
        Jvd = BJ[k, 3]
        for ib in range(nc):
            cb = cols[k, ib]
            x0, x1, x2 = Jwd[0, cb], Jwd[1, cb], Jwd[2, cb]
            y0, y1, y2 = Jw[0, cb], Jw[1, cb], Jw[2, cb]
            for i in range(3):
                P[i, ib] = (I[i, 0] * x0 + I[i, 1] * x1 + I[i, 2] * x2) + (B[i, 0] * y0 + B[i, 1] * y1 + B[i, 2] * y2)
        for ia in range(nc):
            ca = cols[k, ia]
            w0, w1, w2 = Jw[0, ca], Jw[1, ca], Jw[2, ca]
            v0, v1, v2 = m * Jv[0, ca], m * Jv[1, ca], m * Jv[2, ca]
            for ib in range(nc):
                cb = cols[k, ib]
                S[ca, cb] += (w0 * P[0, ib] + w1 * P[1, ib] + w2 * P[2, ib]
                              + v0 * Jvd[0, cb] + v1 * Jvd[1, cb] + v2 * Jvd[2, cb])


@njit(cache=True)
def _momentum(cols, ncol, mass, KR, KV, BJ, L, Ld, with_dot, S3):
    """L (dynamics.momentum_matrix_direct) into rows 6:12 of L, and L_dot (dynamics.momentum_matrix_dot) into rows
    6:12 of Ld: L = sum_k [m Jv; I Jw + m [c]^ Jv], L_dot with I_dot = [w]^ I - I [w]^."""
    N = L.shape[1]
    for i in range(6, 12):
        for c in range(N):
            L[i, c] = 0.0
            if with_dot:
                Ld[i, c] = 0.0
    Id = S3[5]
    T = S3[6]
    for k in range(KR.shape[0]):
        I = KR[k, 1]
        m = mass[k]
        c = KV[k, 1]
        if with_dot:
            w = KV[k, 2]
            cd = KV[k, 4]
            for j in range(3):  # T = [w]^ I
                a0, a1, a2 = I[0, j], I[1, j], I[2, j]
                T[0, j] = w[1] * a2 - w[2] * a1
                T[1, j] = w[2] * a0 - w[0] * a2
                T[2, j] = w[0] * a1 - w[1] * a0
            for i in range(3):
                for j in range(3):
                    Id[i, j] = T[i, j] + T[j, i]  # [w] I - I [w] = [w] I + ([w] I)^T
        Jw = BJ[k, 0]
        Jv = BJ[k, 1]
        Jwd = BJ[k, 2]
        Jvd = BJ[k, 3]
        for ic in range(ncol[k]):
            col = cols[k, ic]
            a0, a1, a2 = Jw[0, col], Jw[1, col], Jw[2, col]
            b0, b1, b2 = Jv[0, col], Jv[1, col], Jv[2, col]
            L[6, col] += m * b0
            L[7, col] += m * b1
            L[8, col] += m * b2
            L[9, col] += (I[0, 0] * a0 + I[0, 1] * a1 + I[0, 2] * a2) + m * (c[1] * b2 - c[2] * b1)
            L[10, col] += (I[1, 0] * a0 + I[1, 1] * a1 + I[1, 2] * a2) + m * (c[2] * b0 - c[0] * b2)
            L[11, col] += (I[2, 0] * a0 + I[2, 1] * a1 + I[2, 2] * a2) + m * (c[0] * b1 - c[1] * b0)
            if with_dot:
                e0, e1, e2 = Jwd[0, col], Jwd[1, col], Jwd[2, col]
                f0, f1, f2 = Jvd[0, col], Jvd[1, col], Jvd[2, col]
                Ld[6, col] += m * f0
                Ld[7, col] += m * f1
                Ld[8, col] += m * f2
                for i in range(3):
                    Ld[9 + i, col] += (Id[i, 0] * a0 + Id[i, 1] * a1 + Id[i, 2] * a2
                                       + I[i, 0] * e0 + I[i, 1] * e1 + I[i, 2] * e2)
                Ld[9, col] += m * ((cd[1] * b2 - cd[2] * b1) + (c[1] * f2 - c[2] * f1))
                Ld[10, col] += m * ((cd[2] * b0 - cd[0] * b2) + (c[2] * f0 - c[0] * f2))
                Ld[11, col] += m * ((cd[0] * b1 - cd[1] * b0) + (c[0] * f1 - c[1] * f0))


# ---------------------------------------------------------------------------------------------------------------
# Dense linear algebra on small matrices: LU with partial pivoting (as LAPACK getrf/getrs), one-sided Jacobi SVD.


@njit(cache=True)
def _lu(A, piv):
    """In-place LU with partial pivoting of the square A (P A = L U); False on an exactly zero pivot."""
    m = A.shape[0]
    for k in range(m):
        p = k
        amax = abs(A[k, k])
        for i in range(k + 1, m):
            x = abs(A[i, k])
            if x > amax:
                amax = x
                p = i
        piv[k] = p
        if amax == 0.0:
            return False
        if p != k:
            for j in range(m):
                t = A[k, j]
                A[k, j] = A[p, j]
                A[p, j] = t
        inv = 1.0 / A[k, k]
        for i in range(k + 1, m):
            lik = A[i, k] * inv
            A[i, k] = lik
            for j in range(k + 1, m):
                A[i, j] -= lik * A[k, j]
    return True


@njit(cache=True)
def _lu_solve(A, piv, B):
    """B <- A^{-1} B for B (m x k), with A holding `_lu`'s factors."""
    m = A.shape[0]
    nr = B.shape[1]
    for k in range(m):
        p = piv[k]
        if p != k:
            for j in range(nr):
                t = B[k, j]
                B[k, j] = B[p, j]
                B[p, j] = t
    for i in range(m):
        for l in range(i):
            a = A[i, l]
            for j in range(nr):
                B[i, j] -= a * B[l, j]
    for i in range(m - 1, -1, -1):
        for l in range(i + 1, m):
            a = A[i, l]
            for j in range(nr):
                B[i, j] -= a * B[l, j]
        inv = 1.0 / A[i, i]
        for j in range(nr):
            B[i, j] *= inv


@njit(cache=True)
def _lu_solve_v(A, piv, b):
    """b <- A^{-1} b."""
    m = A.shape[0]
    for k in range(m):
        p = piv[k]
        if p != k:
            t = b[k]
            b[k] = b[p]
            b[p] = t
    for i in range(m):
        s = b[i]
        for l in range(i):
            s -= A[i, l] * b[l]
        b[i] = s
    for i in range(m - 1, -1, -1):
        s = b[i]
        for l in range(i + 1, m):
            s -= A[i, l] * b[l]
        b[i] = s / A[i, i]


@njit(cache=True)
def _lu_solve_tv(A, piv, b):
    """b <- A^{-T} b (A = P^T L U, so A^T = U^T L^T P)."""
    m = A.shape[0]
    for i in range(m):
        s = b[i]
        for l in range(i):
            s -= A[l, i] * b[l]
        b[i] = s / A[i, i]
    for i in range(m - 1, -1, -1):
        s = b[i]
        for l in range(i + 1, m):
            s -= A[l, i] * b[l]
        b[i] = s
    for k in range(m - 1, -1, -1):
        p = piv[k]
        if p != k:
            t = b[k]
            b[k] = b[p]
            b[p] = t


@njit(cache=True)
def _sv_extremes(A, W):
    """(smallest, largest) singular value of A (m x n, m <= n) by one-sided Jacobi on its rows (W: m x n scratch,
    may be A itself): rotate pairs of rows until all are mutually orthogonal; the singular values are then the row
    norms."""
    m, n = A.shape
    for i in range(m):
        for j in range(n):
            W[i, j] = A[i, j]
    for sweep in range(40):
        rotated = False
        for i in range(m - 1):
            for j in range(i + 1, m):
                al = 0.0
                be = 0.0
                ga = 0.0
                for l in range(n):
                    x = W[i, l]
                    y = W[j, l]
                    al += x * x
                    be += y * y
                    ga += x * y
                if abs(ga) > 1e-15 * np.sqrt(al * be):
                    rotated = True
                    zeta = (be - al) / (2.0 * ga)
                    if zeta >= 0.0:
                        t = 1.0 / (zeta + np.sqrt(1.0 + zeta * zeta))
                    else:
                        t = -1.0 / (-zeta + np.sqrt(1.0 + zeta * zeta))
                    c = 1.0 / np.sqrt(1.0 + t * t)
                    s = c * t
                    for l in range(n):
                        x = W[i, l]
                        y = W[j, l]
                        W[i, l] = c * x - s * y
                        W[j, l] = s * x + c * y
        if not rotated:
            break
    smin = np.inf
    smax = 0.0
    for i in range(m):
        s2 = 0.0
        for l in range(n):
            s2 += W[i, l] * W[i, l]
        smin = min(smin, s2)
        smax = max(smax, s2)
    return np.sqrt(smin), np.sqrt(smax)


@njit(cache=True)
def _matmul(A, B, C):
    """C = A @ B (square N x N)."""
    N = A.shape[0]
    for i in range(N):
        for j in range(N):
            C[i, j] = 0.0
        for l in range(N):
            a = A[i, l]
            for j in range(N):
                C[i, j] += a * B[l, j]


@njit(cache=True)
def _matmul_tn(A, B, C):
    """C = A^T @ B (square N x N)."""
    N = A.shape[0]
    for i in range(N):
        for j in range(N):
            C[i, j] = 0.0
    for l in range(N):
        for i in range(N):
            a = A[l, i]
            for j in range(N):
                C[i, j] += a * B[l, j]


# ---------------------------------------------------------------------------------------------------------------
# Section IV: Jhat_m, the null space, N and their rates.


@njit(cache=True)
def _nullspace(split, TN, TNd, H, S, with_dot, with_cond, SQ, piv12, pivr, WW, ZZ, GG, Hd):
    """Z and Z_dot of footnote 3 from T = rows 0:12 of TN (and T_dot = rows 0:12 of TNd), N = (Z H Z^T)^{-1} Z H (23)
    into rows 12: of TN and N_dot (dynamics.nullspace_matrix_dot) into rows 12: of TNd. With with_cond, the check
    of dynamics.evaluate: SINGULAR_TS if cond_2(T_s) > 1e12, decided on the bound
    ||T_s||_F ||U^{-1}||_F ||L^{-1}||_F >= ||T_s||_F ||T_s^{-1}||_F >= cond_2 and, only when that bound exceeds 1e12,
    on cond_2 itself (Jacobi)."""
    N = TN.shape[0]
    r = N - 12
    Ts = SQ[0]
    fro2 = 0.0
    for i in range(12):
        for jj in range(12):
            x = TN[i, split[jj]]
            Ts[i, jj] = x
            fro2 += x * x
    if not _lu(Ts, piv12):
        return SINGULAR_TS
    bound = 0.0
    if with_cond:  # ||U^{-1}||_F^2 ||L^{-1}||_F^2 >= ||T_s^{-1}||_F^2, at a third of the cost of T_s^{-1}
        x = SQ[1, 0]
        lsum = 0.0
        usum = 0.0
        for j in range(12):
            for i in range(j, 12):  # L x = e_j (unit lower)
                s = 1.0 if i == j else 0.0
                for l in range(j, i):
                    s -= Ts[i, l] * x[l]
                x[i] = s
                lsum += s * s
            for i in range(j, -1, -1):  # U x = e_j
                s = 1.0 if i == j else 0.0
                for l in range(i + 1, j + 1):
                    s -= Ts[i, l] * x[l]
                s /= Ts[i, i]
                x[i] = s
                usum += s * s
        bound = fro2 * lsum * usum
    if with_cond and bound > COND_LIMIT * COND_LIMIT:
        Tc = SQ[1]
        for i in range(12):
            for jj in range(12):
                Tc[i, jj] = TN[i, split[jj]]
        smin, smax = _sv_extremes(Tc, Tc)
        if not smax <= COND_LIMIT * smin:
            return SINGULAR_TS
    W = WW[0]
    for i in range(12):
        for t in range(r):
            W[i, t] = TN[i, split[12 + t]]
    _lu_solve(Ts, piv12, W)
    Z = ZZ[0]
    for t in range(r):
        for jj in range(12):
            Z[t, split[jj]] = -W[jj, t]
        for u in range(r):
            Z[t, split[12 + u]] = 1.0 if t == u else 0.0
    # Products with Z and Z_dot use their structure (Z = -W^T on the columns of T_s and I on the redundant ones,
    # Z_dot zero on the redundant ones): O(r n N) instead of O(r N^2); the same sums as the dense products bar the
    # exact zeros and ones.
    ZH = ZZ[2]
    for t in range(r):
        for b in range(N):
            ZH[t, b] = H[split[12 + t], b]
        for jj in range(12):
            w = W[jj, t]
            c = split[jj]
            for b in range(N):
                ZH[t, b] -= w * H[c, b]
    G = GG[0]
    Gl = GG[2]
    for t in range(r):
        for u in range(r):
            s = ZH[t, split[12 + u]]
            for jj in range(12):
                s -= ZH[t, split[jj]] * W[jj, u]
            G[t, u] = s
            Gl[t, u] = s
    if not _lu(Gl, pivr):
        return SINGULAR
    Nm = ZZ[4]
    for t in range(r):
        for b in range(N):
            Nm[t, b] = ZH[t, b]
    _lu_solve(Gl, pivr, Nm)
    for t in range(r):
        for b in range(N):
            TN[12 + t, b] = Nm[t, b]
    if with_dot:
        R2 = WW[1]
        for i in range(12):
            for t in range(r):
                s = TNd[i, split[12 + t]]
                for jj in range(12):
                    s -= TNd[i, split[jj]] * W[jj, t]
                R2[i, t] = s
        _lu_solve(Ts, piv12, R2)
        Zd = ZZ[1]
        for t in range(r):
            for jj in range(12):
                Zd[t, split[jj]] = -R2[jj, t]  # Z_s = -W^T, W_dot = T_s^{-1} (T_dot_r - T_dot_s W)
            for u in range(r):
                Zd[t, split[12 + u]] = 0.0
        for a in range(N):
            for b in range(N):
                Hd[a, b] = S[a, b] + S[b, a]
        ZHd = ZZ[3]
        rhs = ZZ[5]
        for t in range(r):
            for b in range(N):
                ZHd[t, b] = Hd[split[12 + t], b]
                rhs[t, b] = 0.0
            for jj in range(12):
                w = W[jj, t]
                wd = Zd[t, split[jj]]
                c = split[jj]
                for b in range(N):
                    ZHd[t, b] -= w * Hd[c, b]
                    rhs[t, b] += wd * H[c, b]  # (Z_dot H)[t]
        Gd = GG[1]
        for t in range(r):
            for u in range(r):
                s = ZHd[t, split[12 + u]]
                for jj in range(12):
                    c = split[jj]
                    s += Zd[t, c] * ZH[u, c] - ZHd[t, c] * W[jj, u] + ZH[t, c] * Zd[u, c]
                Gd[t, u] = s
        for t in range(r):
            for b in range(N):
                s = ZHd[t, b] + rhs[t, b]
                for u in range(r):
                    s -= Gd[t, u] * Nm[u, b]
                rhs[t, b] = s
        _lu_solve(Gl, pivr, rhs)
        for t in range(r):
            for b in range(N):
                TNd[12 + t, b] = rhs[t, b]
    return OK


@njit(cache=True)
def quaternion(R):
    """(w, x, y, z) of the unit quaternion of R, w >= 0 (Shepperd's method: conventions._quat_from_R; equal to
    Drake's RotationMatrix.ToQuaternion to rounding)."""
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
def _fbar(RTE, pTE, nue, K, D, out, y):
    """f_bar_e = -J_x~nu^T K x~ - D nu_e of (17)/(30a), x~ = [p_TE; 2 eps] (controllers._fbar_e); y scratch."""
    eta, e0, e1, e2 = quaternion(RTE)
    for i in range(3):
        y[i] = pTE[i]
    y[3], y[4], y[5] = 2.0 * e0, 2.0 * e1, 2.0 * e2  # x~
    for i in range(6):
        s = 0.0
        for j in range(6):
            s += K[i, j] * y[j]
        y[6 + i] = s
    for i in range(6):
        y[i] = y[6 + i]  # y = K x~
    for i in range(3):
        out[i] = -(RTE[0, i] * y[0] + RTE[1, i] * y[1] + RTE[2, i] * y[2])
    # (eta I + [eps]^)^T y = eta y - eps x y
    out[3] = -(eta * y[3] - (e1 * y[5] - e2 * y[4]))
    out[4] = -(eta * y[4] - (e2 * y[3] - e0 * y[5]))
    out[5] = -(eta * y[5] - (e0 * y[4] - e1 * y[3]))
    for i in range(6):
        s = 0.0
        for j in range(6):
            s += D[i, j] * nue[j]
        out[i] -= s


@njit(cache=True)
def _CN_times(LU, piv, TNd, H, S, u, a, d, y):
    """y <- C_N u = T_N^{-T} (S a - H T_N^{-1} T_N_dot a) with a = T_N^{-1} u (LU: T_N's factors); a, d scratch."""
    N = H.shape[0]
    for i in range(N):
        a[i] = u[i]
    _lu_solve_v(LU, piv, a)
    for i in range(N):
        s = 0.0
        for j in range(N):
            s += TNd[i, j] * a[j]
        d[i] = s
    _lu_solve_v(LU, piv, d)  # d = -(d/dt T_N^{-1}) u
    for i in range(N):
        s = 0.0
        for j in range(N):
            s += S[i, j] * a[j] - H[i, j] * d[j]
        y[i] = s
    _lu_solve_tv(LU, piv, y)


# ---------------------------------------------------------------------------------------------------------------
# The one entry point. (A single jitted entry keeps the first compilation short: numba types and lowers every
# entry with all it calls, so seven entries would compile the shared helpers' call sites seven times. Flags passed
# to helpers are runtime values, not literals, so that each helper is compiled once.)

(MODE_CHECK, MODE_EE_POSE, MODE_EE_STATE, MODE_SIGMA, MODE_PD, MODE_ESTIMATE, MODE_TERMS, MODE_DECOUPLING,
 MODE_TRUTH) = range(9)


@njit(cache=True)
def _terms_out(MM, JX, ZZ, piv, out):
    """T_N^{-1}, its rate, M_N and C_N (24) after the state terms (in _run); everything copied into out (H, S, T_N,
    T_N_dot, T_N^{-1}, its rate, M_N, C_N (N x N each), Jhat_m (6 x n), Z (r x N))."""
    N = MM.shape[1]
    H = MM[iH]
    S = MM[iS]
    TN = MM[iTN]
    TNd = MM[iTNd]
    LU = MM[iLU]
    Ti = MM[iTi]
    Tid = MM[iTid]
    X = MM[iX]
    Y = MM[iY]
    for i in range(N):
        for j in range(N):
            LU[i, j] = TN[i, j]
            Ti[i, j] = 1.0 if i == j else 0.0
    if not _lu(LU, piv[0]):
        return SINGULAR
    _lu_solve(LU, piv[0], Ti)
    _matmul(TNd, Ti, X)
    _matmul(Ti, X, Tid)
    for i in range(N):
        for j in range(N):
            Tid[i, j] = -Tid[i, j]
    MN = MM[iMN]
    CN = MM[iCN]
    _matmul(H, Ti, Y)
    _matmul_tn(Ti, Y, MN)
    for i in range(N):
        for j in range(i + 1, N):
            s = 0.5 * (MN[i, j] + MN[j, i])
            MN[i, j] = s
            MN[j, i] = s
    _matmul(S, Ti, Y)
    _matmul(H, Tid, X)
    for i in range(N):
        for j in range(N):
            Y[i, j] += X[i, j]
    _matmul_tn(Ti, Y, CN)
    o = 0
    for m in (iH, iS, iTN, iTNd, iTi, iTid, iMN, iCN):
        for i in range(N):
            for j in range(N):
                out[o] = MM[m, i, j]
                o += 1
    Jh = JX[1]
    for i in range(6):
        for j in range(Jh.shape[1]):
            out[o] = Jh[i, j]
            o += 1
    Z = ZZ[0]
    for t in range(Z.shape[0]):
        for j in range(N):
            out[o] = Z[t, j]
            o += 1
    return OK


@njit(cache=True)
def _estimate(MM, B6, VEC, piv, qd, RTE, pTE, nue, h, nub):
    """(48) and (46) from J (rows 0:6 of TN) and H (neither depends on the base pose); v = [nu_b; qdot] into
    VEC[0], and T' = [J; H_top] into rows 0:12 of TN for Z (the same null space as T = [J; L])."""
    TN = MM[iTN]
    H = MM[iH]
    N = H.shape[0]
    n = N - 6
    # (48): nu_b = J_b^{-1} (nu_e - J_m qdot)
    for i in range(6):
        s = nue[i]
        for j in range(n):
            s -= TN[i, 6 + j] * qd[j]
        nub[i] = s
        for j in range(6):
            B6[i, j] = TN[i, j]
    if not _lu(B6, piv[3]):
        return SINGULAR
    _lu_solve_v(B6, piv[3], nub)
    v = VEC[0]
    for i in range(6):
        v[i] = nub[i]
    for j in range(n):
        v[6 + j] = qd[j]
    # (46) with L of (7): h = A^{-T} J_b^{-T} (H_top v)
    lam = VEC[1]
    for i in range(6):
        s = 0.0
        for j in range(N):
            s += H[i, j] * v[j]
        lam[i] = s
    _lu_solve_tv(B6, piv[3], lam)
    for i in range(3):
        h[i] = RTE[i, 0] * lam[0] + RTE[i, 1] * lam[1] + RTE[i, 2] * lam[2]
    for i in range(3):
        lam[i] = RTE[i, 0] * lam[3] + RTE[i, 1] * lam[4] + RTE[i, 2] * lam[5]
    h[3] = pTE[1] * h[2] - pTE[2] * h[1] + lam[0]
    h[4] = pTE[2] * h[0] - pTE[0] * h[2] + lam[1]
    h[5] = pTE[0] * h[1] - pTE[1] * h[0] + lam[2]
    for i in range(6):
        for j in range(N):
            TN[6 + i, j] = H[i, j]
    return OK


@njit(cache=True)
def _decoupling(MM, JX, VEC, piv, RTE, pTE, nue, h, vn, K, D, Dn, tau, fe, fn):
    """(26), (29), (30) (r > 0) or (15)-(17) (r = 0) after the state terms (in _run)."""
    N = MM.shape[1]
    n = N - 6
    r = N - 12
    TN = MM[iTN]
    LU = MM[iLU]
    for i in range(N):
        for j in range(N):
            LU[i, j] = TN[i, j]
    if not _lu(LU, piv[0]):
        return SINGULAR
    H = MM[iH]
    S = MM[iS]
    TNd = MM[iTNd]
    u = VEC[1]
    a = VEC[2]
    d = VEC[3]
    y = VEC[4]
    _fbar(RTE, pTE, nue, K, D, fe, VEC[8])
    # f_e = C_eh h + C_en v_n + f_bar: rows e of C_N [0; h; v_n]
    for i in range(6):
        u[i] = 0.0
        u[6 + i] = h[i]
    for t in range(r):
        u[12 + t] = vn[t]
    _CN_times(LU, piv[0], TNd, H, S, u, a, d, y)
    for i in range(6):
        fe[i] += y[i]
    Jh = JX[1]
    for j in range(n):
        s = 0.0
        for i in range(6):
            s += Jh[i, j] * fe[i]
        tau[j] = s
    if r > 0:
        # f_n = C_ne nu_e + C_nh h - D_n v_n: rows n of C_N [nu_e; h; 0]
        for i in range(6):
            u[i] = nue[i]
        for t in range(r):
            u[12 + t] = 0.0
        _CN_times(LU, piv[0], TNd, H, S, u, a, d, y)
        for t in range(r):
            s = y[12 + t]
            for l in range(r):
                s -= Dn[t, l] * vn[l]
            fn[t] = s
        # tau += Nhat^T f_n, Nhat = N's joint block (27)
        for j in range(n):
            s = 0.0
            for t in range(r):
                s += TN[12 + t, 6 + j] * fn[t]
            tau[j] += s
    return OK


@njit(cache=True)
def _run(mode, mi, mf, wf, wi, q, qd, R, p, x, h, vn, K, D, Dn, o1, o2, o3, oR):
    """Every public method (mode). Inputs: q, qd (n); R, p: the base pose X_TB (ee_state, terms, truth) or the
    measured EE pose X_TE (pd, estimate, decoupling); x: v (ee_state, terms, truth) or nu_e; h, v_n; gains K, D,
    D_n. Outputs o1, o2, o3, oR per mode. Returns (status, sigma_min, 0.0), or the work length for MODE_CHECK."""
    nb, n, r, ee, par, jnt, ncol, cols, split, mR, mv, mass, mE = _model(mi, mf)
    KR, KV, JV, EE, BJ, MM, ZZ, GG, WW, SQ, JX, B6, S3, P3, VEC, piv, end = _work(wf, wi, nb, n, r)
    if mode == MODE_CHECK:
        return OK, 0.0, float(end)
    yes = mode >= 0  # True and False as runtime values (see above)
    no = mode < 0
    H = MM[iH]
    S = MM[iS]
    TN = MM[iTN]
    TNd = MM[iTNd]
    Jh = JX[1]
    # Positions: the base at X_TB (ee_state, terms) or at the identity (J and H do not depend on the base pose).
    R0 = S3[7]
    p0 = VEC[7]
    if mode == MODE_EE_STATE or mode == MODE_TERMS or mode == MODE_TRUTH:
        for i in range(3):
            for j in range(3):
                R0[i, j] = R[i, j]
            p0[i] = p[i]
    else:
        for i in range(3):
            for j in range(3):
                R0[i, j] = 1.0 if i == j else 0.0
            p0[i] = 0.0
    _fk_pos(par, jnt, mR, mv, mE, ee, R0, p0, q, KR, KV, JV, EE, S3)
    if mode == MODE_EE_POSE:
        for i in range(3):
            for j in range(3):
                oR[i, j] = EE[i, j]
            o1[i] = EE[3, i]
        return OK, 0.0, 0.0
    v = VEC[0]
    if mode == MODE_DECOUPLING:
        # X_TB = X_TE X_BE(q)^{-1}, then the positions again at X_TB
        for i in range(3):
            for j in range(3):
                R0[i, j] = R[i, 0] * EE[j, 0] + R[i, 1] * EE[j, 1] + R[i, 2] * EE[j, 2]  # R_TE R_BE^T
        for i in range(3):
            p0[i] = p[i] - (R0[i, 0] * EE[3, 0] + R0[i, 1] * EE[3, 1] + R0[i, 2] * EE[3, 2])
        _fk_pos(par, jnt, mR, mv, mE, ee, R0, p0, q, KR, KV, JV, EE, S3)
        # (48): nu_b = J_b^{-1} (nu_e - J_m qdot) from J (q only), and the state v = [nu_b; qdot]
        _body_jacobians(cols, ncol, ee, yes, KR, KV, JV, EE, BJ, no)
        _ee_jacobian(cols, ncol, ee, EE, BJ, TN, TNd, yes, no)
        for i in range(6):
            s = x[i]
            for j in range(n):
                s -= TN[i, 6 + j] * qd[j]
            v[i] = s
            for j in range(6):
                B6[i, j] = TN[i, j]
        if not _lu(B6, piv[3]):
            return SINGULAR, 0.0, 0.0
        _lu_solve_v(B6, piv[3], v)
        for j in range(n):
            v[6 + j] = qd[j]
    elif mode == MODE_EE_STATE or mode == MODE_TERMS or mode == MODE_TRUTH:
        for j in range(6 + n):
            v[j] = x[j]
    if mode == MODE_EE_STATE:
        _fk_vel(par, jnt, ee, v, KR, KV, JV, EE)
        for i in range(3):  # nu_e = [R_E^T v_E; R_E^T w_E]
            for j in range(3):
                oR[i, j] = EE[i, j]
            o1[i] = EE[3, i]
            o2[i] = EE[0, i] * EE[5, 0] + EE[1, i] * EE[5, 1] + EE[2, i] * EE[5, 2]
            o2[3 + i] = EE[0, i] * EE[4, 0] + EE[1, i] * EE[4, 1] + EE[2, i] * EE[4, 2]
        return OK, 0.0, 0.0
    # Velocities (terms, decoupling) and the Jacobians; H, and for terms and decoupling S, J_dot, L, L_dot.
    wd = mode == MODE_TERMS or mode == MODE_DECOUPLING
    if wd:
        _fk_vel(par, jnt, ee, v, KR, KV, JV, EE)
    _body_jacobians(cols, ncol, ee, no, KR, KV, JV, EE, BJ, wd)
    _ee_jacobian(cols, ncol, ee, EE, BJ, TN, TNd, mode != MODE_DECOUPLING, wd)  # J is there already
    _mass_matrix(cols, ncol, mass, KR, BJ, H, P3)
    if mode != MODE_ESTIMATE:  # Jhat_m = J_m - J_b H_b^{-1} H_bm (12)
        X = JX[0]
        for i in range(6):
            for j in range(6):
                B6[i, j] = H[i, j]
            for j in range(n):
                X[i, j] = H[i, 6 + j]
        if not _lu(B6, piv[3]):
            return SINGULAR, 0.0, 0.0
        _lu_solve(B6, piv[3], X)
        for i in range(6):
            for j in range(n):
                s = TN[i, 6 + j]
                for l in range(6):
                    s -= TN[i, l] * X[l, j]
                Jh[i, j] = s
    if mode == MODE_SIGMA:
        return OK, _sv_extremes(Jh, JX[2])[0], 0.0
    if mode == MODE_PD:  # (49): tau = Jhat_m^T f_bar_e
        fb = VEC[1]
        _fbar(R, p, x, K, D, fb, VEC[8])
        for j in range(n):
            s = 0.0
            for i in range(6):
                s += Jh[i, j] * fb[i]
            o1[j] = s
        return OK, 0.0, 0.0
    if mode == MODE_ESTIMATE:
        if _estimate(MM, B6, VEC, piv, qd, R, p, x, o1, o3) != OK:
            return SINGULAR, 0.0, 0.0
        if r > 0:  # (47): v_n = N v, Z from T' = [J; H_top]
            if _nullspace(split, TN, TNd, H, S, no, no, SQ, piv[1], piv[2], WW, ZZ, GG, MM[iHd]) != OK:
                return SINGULAR, 0.0, 0.0
            for t in range(r):
                s = 0.0
                for j in range(6 + n):
                    s += TN[12 + t, j] * v[j]
                o2[t] = s
        return OK, 0.0, 0.0
    if mode == MODE_TRUTH:  # o1 = [h = L v (6); v_n = N v (r); nu_e = J v (6)], o2 = p_TE, oR = R_TE, sigma_min
        _momentum(cols, ncol, mass, KR, KV, BJ, TN, TNd, no, S3)
        sig = _sv_extremes(Jh, JX[2])[0]
        if r > 0:  # N from T = [J; L] (dynamics.nullspace_basis, nullspace_matrix)
            st = _nullspace(split, TN, TNd, H, S, no, no, SQ, piv[1], piv[2], WW, ZZ, GG, MM[iHd])
            if st != OK:
                return st, sig, 0.0
        for i in range(6):
            a = 0.0
            b = 0.0
            for j in range(6 + n):
                a += TN[6 + i, j] * v[j]
                b += TN[i, j] * v[j]
            o1[i] = a
            o1[6 + r + i] = b
        for t in range(r):
            a = 0.0
            for j in range(6 + n):
                a += TN[12 + t, j] * v[j]
            o1[6 + t] = a
        for i in range(3):
            for j in range(3):
                oR[i, j] = EE[i, j]
            o2[i] = EE[3, i]
        return OK, sig, 0.0
    _coriolis(cols, ncol, mass, KR, KV, BJ, S, P3, S3)
    _momentum(cols, ncol, mass, KR, KV, BJ, TN, TNd, yes, S3)
    sig = _sv_extremes(Jh, JX[2])[0]
    if not sig > SIGMA_FLOOR:
        return SINGULAR_JHAT, sig, 0.0
    if r > 0:
        st = _nullspace(split, TN, TNd, H, S, yes, yes, SQ, piv[1], piv[2], WW, ZZ, GG, MM[iHd])
        if st != OK:
            return st, sig, 0.0
    if mode == MODE_TERMS:
        return _terms_out(MM, JX, ZZ, piv, o1), sig, 0.0
    return _decoupling(MM, JX, VEC, piv, R, p, x, h, vn, K, D, Dn, o1, o2, o3), sig, 0.0


# ---------------------------------------------------------------------------------------------------------------
# The model object.


_F8 = np.dtype(np.float64)


def _vec(x, size: int, name: str) -> np.ndarray:
    """x as a C-contiguous float64 vector of length `size` (no copy when it is one already). The kernels do not
    check bounds, so every input's shape is checked here."""
    if type(x) is not np.ndarray or x.dtype != _F8 or not x.flags.c_contiguous:
        x = np.ascontiguousarray(x, dtype=np.float64)
    if x.shape != (size,):
        raise ValueError(f"{name} has shape {x.shape}; expected ({size},).")
    return x


def _mat(x, rows: int, cols: int, name: str) -> np.ndarray:
    """x as a C-contiguous float64 rows x cols matrix (no copy when it is one already)."""
    if type(x) is not np.ndarray or x.dtype != _F8 or not x.flags.c_contiguous:
        x = np.ascontiguousarray(x, dtype=np.float64)
    if x.shape != (rows, cols):
        raise ValueError(f"{name} has shape {x.shape}; expected ({rows}, {cols}).")
    return x


class FastModel:
    """A `dynamics.RobotModel` packed for the numba kernels, with its preallocated work arrays (see the module
    docstring). Methods mirror `dynamics.evaluate` and `controllers.estimate / pd_torque / decoupling_torque`."""

    def __init__(self, model: dy.RobotModel):
        self.model = model
        n, r = model.n, model.r
        nb = len(model.bodies) + 1
        N = 6 + n
        self.n, self.r, self.nb = n, r, nb
        par = np.full(nb, -1, dtype=np.int64)
        jnt = np.full(nb, -1, dtype=np.int64)
        for k, b in enumerate(model.bodies, start=1):
            if not 0 <= b.parent < k:
                raise ValueError(f"body {k} has parent {b.parent}: bodies must come after their parents.")
            par[k] = b.parent
            jnt[k] = -1 if b.joint is None else b.joint
        cols = np.zeros((nb, N), dtype=np.int64)
        ncol = np.zeros(nb, dtype=np.int64)
        for k in range(nb):
            c = list(range(6)) + [6 + j for j in range(n) if model._ancestors[k, j]]
            cols[k, :len(c)] = c
            ncol[k] = len(c)
        sq, red = dy._split_columns(n, model.redundant)
        split = np.concatenate([sq, red]).astype(np.int64)
        self._mi = np.concatenate([[nb, n, r, model.ee_body], par, jnt, ncol, cols.ravel(), split]).astype(np.int64)
        mR = np.zeros((nb, 3, 3, 3))
        mv = np.zeros((nb, 4, 3))
        mass = np.zeros(nb)
        mR[0, 2], mv[0, 3], mass[0] = model.base_I_B, model.base_com_B, model.base_mass
        for k, b in enumerate(model.bodies, start=1):
            mR[k] = (b.R_PF, b.R_MC, b.I_C)
            mv[k] = (b.p_PF, b.axis_F, b.p_MC, b.com_C)
            mass[k] = b.mass
        mE = np.vstack([model.R_CE, model.p_CE])
        self._mf = np.concatenate([mR.ravel(), mv.ravel(), mass, mE.ravel()]).astype(np.float64)
        self._wf = np.zeros(_work_len(nb, n, r))
        self._wi = np.zeros(4 * N, dtype=np.int64)
        # the packed model and work arrays: the first arguments of every kernel (systems._kernels)
        self.kernel_args = (self._mi, self._mf, self._wf, self._wi)
        self._z1 = np.zeros(0)
        self._z2 = np.zeros((0, 0))
        self._eye = np.eye(3)
        self._zero3 = np.zeros(3)
        if self._call(MODE_CHECK)[2] != self._wf.size:
            raise AssertionError("ffdrake.fast: the work layout and its length disagree")

    def _call(self, mode, q=None, qd=None, R=None, p=None, x=None, h=None, vn=None, K=None, D=None, Dn=None,
              o1=None, o2=None, o3=None, oR=None):
        z1, z2 = self._z1, self._z2
        return _run(mode, self._mi, self._mf, self._wf, self._wi,
                    z1 if q is None else q, z1 if qd is None else qd, self._eye if R is None else R,
                    self._zero3 if p is None else p, z1 if x is None else x, z1 if h is None else h,
                    z1 if vn is None else vn, z2 if K is None else K, z2 if D is None else D,
                    z2 if Dn is None else Dn, z1 if o1 is None else o1, z1 if o2 is None else o2,
                    z1 if o3 is None else o3, z2 if oR is None else oR)

    # -- kinematics ---------------------------------------------------------------------------------------------

    def ee_pose_in_base(self, q) -> tuple[np.ndarray, np.ndarray]:
        """(R_BE, p_BE): the EE pose in the base frame (RobotModel.ee_pose_in_base)."""
        R, p = np.empty((3, 3)), np.empty(3)
        self._call(MODE_EE_POSE, q=_vec(q, self.n, "q"), o1=p, oR=R)
        return R, p

    def ee_state(self, R_TB, p_TB, q, v) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(R_TE, p_TE, nu_e = [v_e; w_e] in E) at the state (base pose X_TB, q, v = [v_b; w_b; qdot])."""
        R, p, nu = np.empty((3, 3)), np.empty(3), np.empty(6)
        self._call(MODE_EE_STATE, q=_vec(q, self.n, "q"), R=_mat(R_TB, 3, 3, "R_TB"), p=_vec(p_TB, 3, "p_TB"),
                   x=_vec(v, 6 + self.n, "v"), o1=p, o2=nu, oR=R)
        return R, p, nu

    def sigma_min(self, q) -> float:
        """sigma_min(Jhat_m(q)) (dynamics.sigma_min of dynamics.generalized_jacobian)."""
        st, s, _ = self._call(MODE_SIGMA, q=_vec(q, self.n, "q"))
        if st != OK:
            raise np.linalg.LinAlgError("Singular matrix")
        return float(s)

    # -- everything ---------------------------------------------------------------------------------------------

    def terms(self, R_TB, p_TB, q, v) -> dict[str, np.ndarray]:
        """The matrices of `dynamics.evaluate` (same names and meaning): H, S, J, J_dot, L, L_dot, T, Jhat_m, Z, N,
        T_N, T_N_inv, T_N_inv_dot, M_N, C_N; new arrays (views into one new buffer). Raises
        SingularConfigurationError as evaluate does."""
        n, r = self.n, self.r
        N = 6 + n
        q = _vec(q, n, "q")
        out = np.empty(8 * N * N + 6 * n + r * N)
        st, sig, _ = self._call(MODE_TERMS, q=q, R=_mat(R_TB, 3, 3, "R_TB"), p=_vec(p_TB, 3, "p_TB"),
                                x=_vec(v, 6 + n, "v"), o1=out)
        self.check_status(st, sig, q)
        H, S, TN, TNd, Ti, Tid, MN, CN = out[:8 * N * N].reshape(8, N, N)
        return {
            "H": H, "S": S, "J": TN[0:6], "J_dot": TNd[0:6], "L": TN[6:12], "L_dot": TNd[6:12], "T": TN[0:12],
            "Jhat_m": out[8 * N * N:8 * N * N + 6 * n].reshape(6, n), "Z": out[8 * N * N + 6 * n:].reshape(r, N),
            "N": TN[12:], "T_N": TN, "T_N_inv": Ti, "T_N_inv_dot": Tid, "M_N": MN, "C_N": CN,
        }

    def check_status(self, status: int, sigma: float, q: np.ndarray) -> None:
        """Raise as dynamics.evaluate does for a kernel's status (nothing for OK)."""
        if status == OK:
            return
        if status == SINGULAR_JHAT:
            raise dy.SingularConfigurationError(
                f"sigma_min(Jhat_m) = {sigma:.3g} <= {SIGMA_FLOOR:g} at q = {np.round(q, 6).tolist()}: the "
                "generalized Jacobian is rank deficient; start from (or stay in) a non-singular configuration.")
        if status == SINGULAR_TS:
            raise dy.SingularConfigurationError(
                f"T_s (T without the columns of redundant joints {[j + 1 for j in self.model.redundant]}) is "
                f"singular at q = {np.round(q, 6).tolist()}; choose other redundant joints.")
        raise np.linalg.LinAlgError("Singular matrix")

    # -- estimator and control laws -----------------------------------------------------------------------------

    def _measurements(self, m: ctl.Measurements):
        n = self.n
        return (_vec(m.q, n, "q"), _vec(m.qdot, n, "qdot"), _mat(m.R_TE, 3, 3, "R_TE"), _vec(m.p_TE, 3, "p_TE"),
                _vec(m.nu_e, 6, "nu_e"))

    def estimate(self, m: ctl.Measurements) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(h, v_n, nu_b) of (46)-(48) (controllers.estimate)."""
        q, qd, R, p, nu = self._measurements(m)
        h, vn, nub = np.empty(6), np.empty(self.r), np.empty(6)
        z1, z2 = self._z1, self._z2
        st, _, _ = _run(MODE_ESTIMATE, self._mi, self._mf, self._wf, self._wi, q, qd, R, p, nu, z1, z1, z2, z2, z2,
                        h, vn, nub, z2)
        if st != OK:
            raise np.linalg.LinAlgError("Singular matrix")
        return h, vn, nub

    def pd_torque(self, m: ctl.Measurements, gains: ctl.Gains) -> np.ndarray:
        """The baseline (49) (controllers.pd_torque)."""
        q, qd, R, p, nu = self._measurements(m)
        tau = np.empty(self.n)
        z1, z2 = self._z1, self._z2
        st, _, _ = _run(MODE_PD, self._mi, self._mf, self._wf, self._wi, q, qd, R, p, nu, z1, z1,
                        _mat(gains.K, 6, 6, "K"), _mat(gains.D, 6, 6, "D"), z2, tau, z1, z1, z2)
        if st != OK:
            raise np.linalg.LinAlgError("Singular matrix")
        return tau

    def decoupling_torque(self, m: ctl.Measurements, h, v_n, gains: ctl.Gains) -> ctl.DecouplingOutput:
        """The momentum decoupling control (controllers.decoupling_torque); raises SingularConfigurationError as
        dynamics.evaluate does."""
        q, qd, R, p, nu = self._measurements(m)
        r = self.r
        tau, f_e, f_n = np.empty(self.n), np.empty(6), np.empty(r)
        st, sig, _ = _run(MODE_DECOUPLING, self._mi, self._mf, self._wf, self._wi, q, qd, R, p, nu, _vec(h, 6, "h"),
                          _vec(v_n, r, "v_n"), _mat(gains.K, 6, 6, "K"), _mat(gains.D, 6, 6, "D"),
                          _mat(gains.D_n, r, r, "D_n"), tau, f_e, f_n, self._z2)
        self.check_status(st, sig, q)
        return ctl.DecouplingOutput(tau=tau, f_e=f_e, f_n=f_n, sigma_min=float(sig))
