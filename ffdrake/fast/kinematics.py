"""Kinematics kernels (RobotModel.kinematics, dynamics.ee_jacobian / ee_jacobian_dot) in the base frame B (the base
at the identity): a position pass, a velocity pass, the columns of v as spatial velocities and the EE Jacobian, on
the named buffers `b` (buffers.Work) of the model `m` (buffers.Model). Bodies come parents first; explicit loops
over the chain and over 3x3 entries.

Column c of v moves every body it moves (the base's six columns all of them, a joint's column its body's subtree)
by one spatial velocity s_c = [w; v_Bo] (angular, then the velocity of the point at Bo), so a body's Jacobians are
s_c on its columns: the angular velocity's Jw = s_w, a point x's velocity Jv = s_v - x x s_w. Base columns: s =
[0; e_i] (v_b) and [e_i; 0] (w_b); a joint's: [a; o x a] (axis a, origin o); rates s_dot = [a_dot; o_dot x a +
o x a_dot], with a_dot = w_P x a (P: the joint's parent body) and, for the base, e_i's rate w_b x e_i."""

from __future__ import annotations

import numpy as np
from numba import njit

from ffdrake.fast.buffers import (I_, I_C_, M3a_, M3b_, R_, R_E_, R_MC_, R_PF_, T_N_, T_N_dot_, axis_, axis_F_,
                                  axis_dot_, c_, c_dot_, com_C_, o_F_, origin_, origin_dot_, p_, p_E_, p_MC_, p_PF_,
                                  s_, s_dot_, v_E_, v_o_, w_, w_E_)
from ffdrake.fast.rotations import axis_rotation


@njit(cache=True)
def positions(m, b, q):
    """Poses in B of every body (the base at the identity): R, p, c, I, the joint axes and origins, and E's pose.
    Per body: R_F = R_P R_PF, o = p_P + R_P p_PF, R_M = R_F Rot(axis, q_j), R = R_M R_MC, p = o + R_M p_MC (as
    RobotModel.kinematics)."""
    nb, ee, parent, joint, R_PF, p_PF = m.nb, m.ee, m.parent, m.joint, m.frames[R_PF_], m.vectors[p_PF_]
    axis_F = m.vectors[axis_F_]
    R_MC, p_MC, com_C, I_C, R_CE = m.frames[R_MC_], m.vectors[p_MC_], m.vectors[com_C_], m.frames[I_C_], m.R_CE
    p_CE = m.p_CE
    R, p, o_F, I, c = b.frames[R_], b.body_vectors[p_], b.body_vectors[o_F_], b.frames[I_], b.body_vectors[c_]
    M3a, M3b = b.rotations[M3a_], b.rotations[M3b_]
    axis, origin, R_E, p_E = b.joint_vectors[axis_], b.joint_vectors[origin_], b.rotations[R_E_], b.points[p_E_]
    RF = M3a
    RM = M3b
    for i in range(3):
        p[0, i] = 0.0
        o_F[0, i] = 0.0
        for j in range(3):
            R[0, i, j] = 1.0 if i == j else 0.0
    for k in range(1, nb):
        P = parent[k]
        jn = joint[k]
        for i in range(3):
            for j in range(3):
                RF[i, j] = R[P, i, 0] * R_PF[k, 0, j] + R[P, i, 1] * R_PF[k, 1, j] + R[P, i, 2] * R_PF[k, 2, j]
            o_F[k, i] = p[P, i] + (R[P, i, 0] * p_PF[k, 0] + R[P, i, 1] * p_PF[k, 1] + R[P, i, 2] * p_PF[k, 2])
        if jn >= 0:
            a0, a1, a2 = axis_F[k, 0], axis_F[k, 1], axis_F[k, 2]
            axis_rotation(a0, a1, a2, q[jn], RM)
            for i in range(3):
                axis[jn, i] = RF[i, 0] * a0 + RF[i, 1] * a1 + RF[i, 2] * a2
                origin[jn, i] = o_F[k, i]
                r0, r1, r2 = RF[i, 0], RF[i, 1], RF[i, 2]
                for j in range(3):  # row i of R_F Rot, in place (row i of R_F is saved)
                    RF[i, j] = r0 * RM[0, j] + r1 * RM[1, j] + r2 * RM[2, j]
        # RF now holds R_M
        for i in range(3):
            for j in range(3):
                R[k, i, j] = RF[i, 0] * R_MC[k, 0, j] + RF[i, 1] * R_MC[k, 1, j] + RF[i, 2] * R_MC[k, 2, j]
            p[k, i] = o_F[k, i] + (RF[i, 0] * p_MC[k, 0] + RF[i, 1] * p_MC[k, 1] + RF[i, 2] * p_MC[k, 2])
    for k in range(nb):
        for i in range(3):  # c = p + R com; I_R = (R I) R^T
            c[k, i] = p[k, i] + (R[k, i, 0] * com_C[k, 0] + R[k, i, 1] * com_C[k, 1] + R[k, i, 2] * com_C[k, 2])
            for j in range(3):
                RF[i, j] = R[k, i, 0] * I_C[k, 0, j] + R[k, i, 1] * I_C[k, 1, j] + R[k, i, 2] * I_C[k, 2, j]
        for i in range(3):
            for j in range(3):
                I[k, i, j] = RF[i, 0] * R[k, j, 0] + RF[i, 1] * R[k, j, 1] + RF[i, 2] * R[k, j, 2]
    for i in range(3):
        for j in range(3):
            R_E[i, j] = R[ee, i, 0] * R_CE[0, j] + R[ee, i, 1] * R_CE[1, j] + R[ee, i, 2] * R_CE[2, j]
        p_E[i] = p[ee, i] + (R[ee, i, 0] * p_CE[0] + R[ee, i, 1] * p_CE[1] + R[ee, i, 2] * p_CE[2])


@njit(cache=True)
def _posed_at(b, q):
    """True if the poses in b are those at q (an earlier call's: q equal to b.q_posed bit for bit, signed zeros
    included); else False, with q recorded in b.q_posed (the caller computes the poses at it)."""
    qp = b.q_posed
    same = b.posed[0] == 1
    for j in range(q.shape[0]):
        x, y = q[j], qp[j]
        if not (x == y and np.copysign(1.0, x) == np.copysign(1.0, y)):
            same = False
        qp[j] = x
    b.posed[0] = 1
    return same


@njit(cache=True, inline="always")
def positions_at(m, b, q):
    """`positions` at q, skipped when b holds the poses at q already (an earlier call's, for the kernels sharing b)."""
    if not _posed_at(b, q):
        positions(m, b, q)


@njit(cache=True)
def velocities(m, b, v):
    """Velocities in B for v = [v_b; w_b; qdot] (after `positions`): w, v_o, c_dot per body, axis and origin rates per
    joint, and w_E, v_E."""
    nb, parent, joint, ee, w = m.nb, m.parent, m.joint, m.ee, b.body_vectors[w_]
    v_o, p, o_F, axis = b.body_vectors[v_o_], b.body_vectors[p_], b.body_vectors[o_F_], b.joint_vectors[axis_]
    axis_dot, origin_dot, c = b.joint_vectors[axis_dot_], b.joint_vectors[origin_dot_], b.body_vectors[c_]
    c_dot, p_E, w_E, v_E = b.body_vectors[c_dot_], b.points[p_E_], b.points[w_E_], b.points[v_E_]
    for i in range(3):  # the base at the identity
        w[0, i] = v[3 + i]
        v_o[0, i] = v[i]
    for k in range(1, nb):
        P = parent[k]
        jn = joint[k]
        o = o_F[k]
        wP = w[P]
        pP = p[P]
        d0, d1, d2 = o[0] - pP[0], o[1] - pP[1], o[2] - pP[2]
        od0 = v_o[P, 0] + (wP[1] * d2 - wP[2] * d1)
        od1 = v_o[P, 1] + (wP[2] * d0 - wP[0] * d2)
        od2 = v_o[P, 2] + (wP[0] * d1 - wP[1] * d0)
        wk = w[k]
        if jn >= 0:
            a = axis[jn]
            qd = v[6 + jn]
            for i in range(3):
                wk[i] = wP[i] + a[i] * qd
            axis_dot[jn, 0] = wP[1] * a[2] - wP[2] * a[1]
            axis_dot[jn, 1] = wP[2] * a[0] - wP[0] * a[2]
            axis_dot[jn, 2] = wP[0] * a[1] - wP[1] * a[0]
            origin_dot[jn, 0] = od0
            origin_dot[jn, 1] = od1
            origin_dot[jn, 2] = od2
        else:
            for i in range(3):
                wk[i] = wP[i]
        pk = p[k]
        d0, d1, d2 = pk[0] - o[0], pk[1] - o[1], pk[2] - o[2]
        v_o[k, 0] = od0 + (wk[1] * d2 - wk[2] * d1)
        v_o[k, 1] = od1 + (wk[2] * d0 - wk[0] * d2)
        v_o[k, 2] = od2 + (wk[0] * d1 - wk[1] * d0)
    for k in range(nb):
        wk = w[k]
        d0, d1, d2 = c[k, 0] - p[k, 0], c[k, 1] - p[k, 1], c[k, 2] - p[k, 2]
        c_dot[k, 0] = v_o[k, 0] + (wk[1] * d2 - wk[2] * d1)
        c_dot[k, 1] = v_o[k, 1] + (wk[2] * d0 - wk[0] * d2)
        c_dot[k, 2] = v_o[k, 2] + (wk[0] * d1 - wk[1] * d0)
    we = w[ee]
    d0, d1, d2 = p_E[0] - p[ee, 0], p_E[1] - p[ee, 1], p_E[2] - p[ee, 2]
    for i in range(3):
        w_E[i] = we[i]
    v_E[0] = v_o[ee, 0] + (we[1] * d2 - we[2] * d1)
    v_E[1] = v_o[ee, 1] + (we[2] * d0 - we[0] * d2)
    v_E[2] = v_o[ee, 2] + (we[0] * d1 - we[1] * d0)


@njit(cache=True)
def columns(m, b):
    """The spatial velocities s (6 x N, [w; v_Bo] in B) of the columns of v into b.s (after `positions`): see the
    module docstring."""
    n, s = m.n, b.columns[s_]
    axis, origin = b.joint_vectors[axis_], b.joint_vectors[origin_]
    for c in range(6):
        for i in range(6):
            s[i, c] = 0.0
    for i in range(3):  # v_b along e_i: [0; e_i]; w_b about e_i: [e_i; 0]
        s[3 + i, i] = 1.0
        s[i, 3 + i] = 1.0
    for j in range(n):
        c = 6 + j
        a0, a1, a2 = axis[j, 0], axis[j, 1], axis[j, 2]
        o0, o1, o2 = origin[j, 0], origin[j, 1], origin[j, 2]
        s[0, c], s[1, c], s[2, c] = a0, a1, a2
        s[3, c] = o1 * a2 - o2 * a1
        s[4, c] = o2 * a0 - o0 * a2
        s[5, c] = o0 * a1 - o1 * a0


@njit(cache=True)
def column_rates(m, b):
    """The rates s_dot of the columns' spatial velocities into b.s_dot (after `velocities`): the base's, of e_i's
    rate w_b x e_i ([0; w_b x e_i] for v_b, [w_b x e_i; v_b x e_i] for w_b, the rate of Bo x e_i), and each
    joint's (see the module docstring)."""
    n, sd, w, v_o = m.n, b.columns[s_dot_], b.body_vectors[w_], b.body_vectors[v_o_]
    axis, origin = b.joint_vectors[axis_], b.joint_vectors[origin_]
    axis_dot, origin_dot = b.joint_vectors[axis_dot_], b.joint_vectors[origin_dot_]
    w0, w1, w2 = w[0, 0], w[0, 1], w[0, 2]
    u0, u1, u2 = v_o[0, 0], v_o[0, 1], v_o[0, 2]
    for c in range(6):
        for i in range(6):
            sd[i, c] = 0.0
    # w_b x e_0 = (0, w2, -w1), x e_1 = (-w2, 0, w0), x e_2 = (w1, -w0, 0)
    sd[4, 0], sd[5, 0] = w2, -w1
    sd[3, 1], sd[5, 1] = -w2, w0
    sd[3, 2], sd[4, 2] = w1, -w0
    sd[1, 3], sd[2, 3] = w2, -w1
    sd[0, 4], sd[2, 4] = -w2, w0
    sd[0, 5], sd[1, 5] = w1, -w0
    sd[4, 3], sd[5, 3] = u2, -u1
    sd[3, 4], sd[5, 4] = -u2, u0
    sd[3, 5], sd[4, 5] = u1, -u0
    for j in range(n):
        c = 6 + j
        a0, a1, a2 = axis[j, 0], axis[j, 1], axis[j, 2]
        o0, o1, o2 = origin[j, 0], origin[j, 1], origin[j, 2]
        b0, b1, b2 = axis_dot[j, 0], axis_dot[j, 1], axis_dot[j, 2]
        e0, e1, e2 = origin_dot[j, 0], origin_dot[j, 1], origin_dot[j, 2]
        sd[0, c], sd[1, c], sd[2, c] = b0, b1, b2
        sd[3, c] = (e1 * a2 - e2 * a1) + (o1 * b2 - o2 * b1)
        sd[4, c] = (e2 * a0 - e0 * a2) + (o2 * b0 - o0 * b2)
        sd[5, c] = (e0 * a1 - e1 * a0) + (o0 * b1 - o1 * b0)


@njit(cache=True, inline="always")
def joint_columns(m, b, with_dot):
    """`columns`, and `column_rates` with with_dot."""
    columns(m, b)
    if with_dot:
        column_rates(m, b)


@njit(cache=True)
def ee_jacobian(m, b, with_J, with_dot):
    """J = [R_E^T Jv_E; R_E^T Jw_E] of (3) into rows 0:6 of b.T_N (with_J), and J_dot (dynamics.ee_jacobian_dot)
    into rows 0:6 of b.T_N_dot (with_dot), from the columns (joint_columns) at the EE point p_E: Jw_E = s_w,
    Jv_E = s_v - p_E x s_w, their rates s_w_dot and s_v_dot - p_E x s_w_dot - v_E x s_w, and d/dt (R_E^T x) =
    R_E^T (x_dot - w_E x x)."""
    ee, ncol, cols, T_N, T_N_dot = m.ee, m.ncol, m.cols, b.square[T_N_], b.square[T_N_dot_]
    R_E, w_E, p_E, v_E, s, sd = b.rotations[R_E_], b.points[w_E_], b.points[p_E_], b.points[v_E_], b.columns[s_], \
        b.columns[s_dot_]
    J, Jd, RE = T_N, T_N_dot, R_E
    N = J.shape[1]
    for i in range(6):
        for c in range(N):
            if with_J:
                J[i, c] = 0.0
            if with_dot:
                Jd[i, c] = 0.0
    x0, x1, x2 = p_E[0], p_E[1], p_E[2]
    w0, w1, w2 = w_E[0], w_E[1], w_E[2]
    y0, y1, y2 = v_E[0], v_E[1], v_E[2]
    for ic in range(ncol[ee]):
        col = cols[ee, ic]
        a0, a1, a2 = s[0, col], s[1, col], s[2, col]
        b0 = s[3, col] - (x1 * a2 - x2 * a1)  # Jv_E = s_v - p_E x s_w
        b1 = s[4, col] - (x2 * a0 - x0 * a2)
        b2 = s[5, col] - (x0 * a1 - x1 * a0)
        if with_J:
            for i in range(3):
                J[i, col] = RE[0, i] * b0 + RE[1, i] * b1 + RE[2, i] * b2
                J[3 + i, col] = RE[0, i] * a0 + RE[1, i] * a1 + RE[2, i] * a2
        if with_dot:
            e0, e1, e2 = sd[0, col], sd[1, col], sd[2, col]
            f0 = sd[3, col] - (x1 * e2 - x2 * e1) - (y1 * a2 - y2 * a1)
            f1 = sd[4, col] - (x2 * e0 - x0 * e2) - (y2 * a0 - y0 * a2)
            f2 = sd[5, col] - (x0 * e1 - x1 * e0) - (y0 * a1 - y1 * a0)
            u0 = f0 - (w1 * b2 - w2 * b1)
            u1 = f1 - (w2 * b0 - w0 * b2)
            u2 = f2 - (w0 * b1 - w1 * b0)
            t0 = e0 - (w1 * a2 - w2 * a1)
            t1 = e1 - (w2 * a0 - w0 * a2)
            t2 = e2 - (w0 * a1 - w1 * a0)
            for i in range(3):
                Jd[i, col] = RE[0, i] * u0 + RE[1, i] * u1 + RE[2, i] * u2
                Jd[3 + i, col] = RE[0, i] * t0 + RE[1, i] * t1 + RE[2, i] * t2
