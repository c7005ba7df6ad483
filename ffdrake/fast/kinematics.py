"""Kinematics kernels (RobotModel.kinematics, dynamics.ee_jacobian / ee_jacobian_dot): a position pass, a velocity
pass, the body Jacobians and the EE Jacobian, on the named buffers `b` (buffers.Work) of the model `m`
(buffers.Model). Bodies come parents first; explicit loops over the chain and over 3x3 entries."""

from __future__ import annotations

from numba import njit

from ffdrake.fast.buffers import (I_, I_C_, Jv_, Jv_dot_, Jw_, Jw_dot_, M3a_, M3b_, R0_, R_, R_E_, R_MC_, R_PF_, T_N_,
                                  T_N_dot_, axis_, axis_F_, axis_dot_, c_, c_dot_, com_C_, o_F_, origin_, origin_dot_,
                                  p0_, p_, p_E_, p_MC_, p_PF_, v_E_, v_o_, w_, w_E_)
from ffdrake.fast.rotations import axis_rotation


@njit(cache=True)
def positions(m, b, q):
    """Poses of every body with the base at (b.R0, b.p0): R, p, c, I, the joint axes and origins, and E's pose.
    Per body: R_F = R_P R_PF, o = p_P + R_P p_PF, R_M = R_F Rot(axis, q_j), R = R_M R_MC, p = o + R_M p_MC (as
    RobotModel.kinematics)."""
    nb, ee, parent, joint, R_PF, p_PF = m.nb, m.ee, m.parent, m.joint, m.frames[R_PF_], m.vectors[p_PF_]
    axis_F = m.vectors[axis_F_]
    R_MC, p_MC, com_C, I_C, R_CE = m.frames[R_MC_], m.vectors[p_MC_], m.vectors[com_C_], m.frames[I_C_], m.R_CE
    p_CE = m.p_CE
    R, p, o_F, I, c = b.frames[R_], b.body_vectors[p_], b.body_vectors[o_F_], b.frames[I_], b.body_vectors[c_]
    M3a, M3b, p0, R0 = b.rotations[M3a_], b.rotations[M3b_], b.points[p0_], b.rotations[R0_]
    axis, origin, R_E, p_E = b.joint_vectors[axis_], b.joint_vectors[origin_], b.rotations[R_E_], b.points[p_E_]
    RF = M3a
    RM = M3b
    for i in range(3):
        p[0, i] = p0[i]
        o_F[0, i] = p0[i]
        for j in range(3):
            R[0, i, j] = R0[i, j]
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
def velocities(m, b, v):
    """Velocities for v = [v_b; w_b; qdot] (after `positions`): w, v_o, c_dot per body, axis and origin rates per
    joint, and w_E, v_E."""
    nb, parent, joint, ee, R, w = m.nb, m.parent, m.joint, m.ee, b.frames[R_], b.body_vectors[w_]
    v_o, p, o_F, axis = b.body_vectors[v_o_], b.body_vectors[p_], b.body_vectors[o_F_], b.joint_vectors[axis_]
    axis_dot, origin_dot, c = b.joint_vectors[axis_dot_], b.joint_vectors[origin_dot_], b.body_vectors[c_]
    c_dot, p_E, w_E, v_E = b.body_vectors[c_dot_], b.points[p_E_], b.points[w_E_], b.points[v_E_]
    R0 = R[0]
    for i in range(3):
        w[0, i] = R0[i, 0] * v[3] + R0[i, 1] * v[4] + R0[i, 2] * v[5]
        v_o[0, i] = R0[i, 0] * v[0] + R0[i, 1] * v[1] + R0[i, 2] * v[2]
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


@njit(cache=True, inline="always")
def _base_column(Jw, Jv, k, i, r0, r1, r2):
    """Base column i of body k's Jacobians (or of their rates): the base's angular velocity w_b[i] turns the body at
    r (Jw[k, :, 3 + i]) and its linear velocity v_b[i] moves it along r (Jv[k, :, i]), r = R0's column i."""
    Jw[k, 0, 3 + i] = r0
    Jw[k, 1, 3 + i] = r1
    Jw[k, 2, 3 + i] = r2
    Jv[k, 0, i] = r0
    Jv[k, 1, i] = r1
    Jv[k, 2, i] = r2


@njit(cache=True)
def body_jacobians(m, b, only_ee, with_dot):
    """Jw, Jv (and their rates) of the angular velocity and the CoM velocity of every body k into b.Jw[k], ...,
    and into row nb those of the EE point p_E (on body ee); with only_ee, only the latter. Active columns only
    (0..5 and the ancestors' joints); the others stay zero from the allocation. Base columns: Jw = R_B,
    Jv = [R_B, -[x - p_B]^ R_B]; joint columns: Jw = a_j, Jv = a_j x (x - o_j); their rates as
    RobotModel.kinematics."""
    nb, ee, cols, ncol, Jw, Jv = m.nb, m.ee, m.cols, m.ncol, b.jacobians[Jw_], b.jacobians[Jv_]
    Jw_dot, Jv_dot, R = b.jacobians[Jw_dot_], b.jacobians[Jv_dot_], b.frames[R_]
    p, w, v_o, c = b.body_vectors[p_], b.body_vectors[w_], b.body_vectors[v_o_], b.body_vectors[c_]
    c_dot, p_E, v_E, axis = b.body_vectors[c_dot_], b.points[p_E_], b.points[v_E_], b.joint_vectors[axis_]
    origin = b.joint_vectors[origin_]
    axis_dot, origin_dot = b.joint_vectors[axis_dot_], b.joint_vectors[origin_dot_]
    R0, p, w, v_o, c, c_dot, p_E, v_E = R[0], p, w, v_o, c, c_dot, p_E, v_E
    w0, w1, w2 = w[0, 0], w[0, 1], w[0, 2]
    for k in range(nb if only_ee else 0, nb + 1):
        kc = ee if k == nb else k
        if k == nb:
            x0, x1, x2 = p_E[0], p_E[1], p_E[2]
            y0, y1, y2 = v_E[0], v_E[1], v_E[2]
        else:
            x0, x1, x2 = c[k, 0], c[k, 1], c[k, 2]
            y0, y1, y2 = c_dot[k, 0], c_dot[k, 1], c_dot[k, 2]
        d0, d1, d2 = x0 - p[0, 0], x1 - p[0, 1], x2 - p[0, 2]
        e0, e1, e2 = y0 - v_o[0, 0], y1 - v_o[0, 1], y2 - v_o[0, 2]
        for i in range(3):  # the base columns
            r0, r1, r2 = R0[0, i], R0[1, i], R0[2, i]
            _base_column(Jw, Jv, k, i, r0, r1, r2)
            Jv[k, 0, 3 + i] = -(d1 * r2 - d2 * r1)
            Jv[k, 1, 3 + i] = -(d2 * r0 - d0 * r2)
            Jv[k, 2, 3 + i] = -(d0 * r1 - d1 * r0)
            if with_dot:
                rd0 = w1 * r2 - w2 * r1
                rd1 = w2 * r0 - w0 * r2
                rd2 = w0 * r1 - w1 * r0
                _base_column(Jw_dot, Jv_dot, k, i, rd0, rd1, rd2)
                Jv_dot[k, 0, 3 + i] = -(e1 * r2 - e2 * r1) - (d1 * rd2 - d2 * rd1)
                Jv_dot[k, 1, 3 + i] = -(e2 * r0 - e0 * r2) - (d2 * rd0 - d0 * rd2)
                Jv_dot[k, 2, 3 + i] = -(e0 * r1 - e1 * r0) - (d0 * rd1 - d1 * rd0)
        for ic in range(6, ncol[kc]):  # the ancestors' joints
            col = cols[kc, ic]
            j = col - 6
            a0, a1, a2 = axis[j, 0], axis[j, 1], axis[j, 2]
            f0, f1, f2 = x0 - origin[j, 0], x1 - origin[j, 1], x2 - origin[j, 2]
            Jw[k, 0, col] = a0
            Jw[k, 1, col] = a1
            Jw[k, 2, col] = a2
            Jv[k, 0, col] = a1 * f2 - a2 * f1
            Jv[k, 1, col] = a2 * f0 - a0 * f2
            Jv[k, 2, col] = a0 * f1 - a1 * f0
            if with_dot:
                b0, b1, b2 = axis_dot[j, 0], axis_dot[j, 1], axis_dot[j, 2]
                g0, g1, g2 = y0 - origin_dot[j, 0], y1 - origin_dot[j, 1], y2 - origin_dot[j, 2]
                Jw_dot[k, 0, col] = b0
                Jw_dot[k, 1, col] = b1
                Jw_dot[k, 2, col] = b2
                Jv_dot[k, 0, col] = (b1 * f2 - b2 * f1) + (a1 * g2 - a2 * g1)
                Jv_dot[k, 1, col] = (b2 * f0 - b0 * f2) + (a2 * g0 - a0 * g2)
                Jv_dot[k, 2, col] = (b0 * f1 - b1 * f0) + (a0 * g1 - a1 * g0)


@njit(cache=True)
def ee_jacobian(m, b, with_J, with_dot):
    """J = [R_E^T Jv_E; R_E^T Jw_E] of (3) into rows 0:6 of b.T_N (with_J), and J_dot (dynamics.ee_jacobian_dot)
    into rows 0:6 of b.T_N_dot (with_dot), from the EE point's Jacobians (row nb of b.Jw, ...):
    d/dt (R_E^T x) = R_E^T (x_dot - w_E x x)."""
    nb, ee, ncol, cols, T_N, T_N_dot = m.nb, m.ee, m.ncol, m.cols, b.square[T_N_], b.square[T_N_dot_]
    R_E, w_E, Jws = b.rotations[R_E_], b.points[w_E_], b.jacobians[Jw_]
    Jvs, Jw_dots, Jv_dots = b.jacobians[Jv_], b.jacobians[Jw_dot_], b.jacobians[Jv_dot_]
    J, Jd, RE = T_N, T_N_dot, R_E
    N = J.shape[1]
    e = nb
    for i in range(6):
        for c in range(N):
            if with_J:
                J[i, c] = 0.0
            if with_dot:
                Jd[i, c] = 0.0
    w0, w1, w2 = w_E[0], w_E[1], w_E[2]
    Jw, Jv, Jw_dot, Jv_dot = Jws[e], Jvs[e], Jw_dots[e], Jv_dots[e]
    for ic in range(ncol[ee]):
        col = cols[ee, ic]
        if with_J:
            for i in range(3):
                J[i, col] = RE[0, i] * Jv[0, col] + RE[1, i] * Jv[1, col] + RE[2, i] * Jv[2, col]
                J[3 + i, col] = RE[0, i] * Jw[0, col] + RE[1, i] * Jw[1, col] + RE[2, i] * Jw[2, col]
        if with_dot:
            a0, a1, a2 = Jw[0, col], Jw[1, col], Jw[2, col]
            b0, b1, b2 = Jv[0, col], Jv[1, col], Jv[2, col]
            u0 = Jv_dot[0, col] - (w1 * b2 - w2 * b1)
            u1 = Jv_dot[1, col] - (w2 * b0 - w0 * b2)
            u2 = Jv_dot[2, col] - (w0 * b1 - w1 * b0)
            s0 = Jw_dot[0, col] - (w1 * a2 - w2 * a1)
            s1 = Jw_dot[1, col] - (w2 * a0 - w0 * a2)
            s2 = Jw_dot[2, col] - (w0 * a1 - w1 * a0)
            for i in range(3):
                Jd[i, col] = RE[0, i] * u0 + RE[1, i] * u1 + RE[2, i] * u2
                Jd[3 + i, col] = RE[0, i] * s0 + RE[1, i] * s1 + RE[2, i] * s2
