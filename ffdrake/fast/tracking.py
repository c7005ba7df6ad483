"""The tumbling target's tracking path as numba kernels: G's motion from the target's state (Euler's equations), the
camera's relative EE state, the estimator (46)-(48) with the moving G and the tracking laws (ffdrake.tracking:
decoupling, PD (49) and feedback linearization, each with the feedforward of G's twist and acceleration).

`tracking_into` is the one entry point per tick of each system (systems.target): `mode` selects the system, `u` is
its packed input, `y` its packed output (the output port's own storage); `at` says where each quantity is (rows:
u, y, the target state in u). The robot's terms come from fast.entry.evaluate on the FastModel's work arrays, and the
laws read what that call leaves in them (T_N's LU factors, H, S, d/dt T_N, Jhat_m) within the same entry call:

* decoupling: evaluate's law at the inertial twist nu_e = nu_r + nu_f is (26), (29), (30) with -D nu_e; the moving
  reference adds D nu_f (the damping acts on nu_r) and rows e of M_N [a_f; 0; 0] + C_N [nu_f; 0; 0] to f_e, and
  Jhat_m^T of that to tau; with V_G = A_G = 0 the additions are zeros (the paper's law, bit for bit).
* PD (49): f_e is the decoupling law's at h = 0, v_n = 0 (its momentum terms vanish), tau = Jhat_m^T f_e.
* feedback linearization: f = M_N [a_e; 0; a_n] + C_N [nu_e; h; v_n] (rows e and n), one product `mc_times`.

Conventions as ffdrake.tracking (paper order, linear first, body frames): V_G = [v_G; w_G] in G, A_G its rate;
nu_r = [v_r; w_r] E's twist relative to G in E; nu_f = Ad_{X_EG} V_G, a_f = Ad_{X_EG} A_G - ad(nu_r) nu_f. The
target's Drake state is layouts.TARGET_STATE ([quat_WB; p_WBo; w_WB_W; v_WBo_W], angular first, in W).

G's motion is computed once per target state: the camera's and the target-state sensor's kernels share the `grasp`
array of one TargetBody (TargetBody.kernel_data), which keeps the state it was computed at (GRASP_FIELDS). The rest
is written into each system's work arrays `tw` (floats, named views `tracking_views`) and `ti` (pivots), allocated
once: nothing is allocated in a tick.
"""

from __future__ import annotations

from collections import namedtuple

from numba import njit

from ffdrake import layouts
from ffdrake.fast.buffers import H_, Jhat_, LU_, T_N_, model_views, work_views
from ffdrake.fast.entry import evaluate
from ffdrake.fast.laws import cn_times
from ffdrake.fast.linalg import lu, lu_solve_tv, lu_solve_v
from ffdrake.fast.memo import forget
from ffdrake.fast.rotations import quaternion, rotation_from_quaternion
from ffdrake.fast.status import OK

# The systems, by `mode` of tracking_into.
MODE_GRASP, MODE_CAMERA, MODE_ESTIMATE, MODE_DECOUPLING, MODE_PD, MODE_FL = range(6)
SINGULAR_JX = 100  # status: J_x~nu of (18) singular (feedback linearization; eta = 0, E turned 180 deg from G)


def _starts(fields) -> dict[str, int]:
    out, k = {}, 0
    for name, size in fields:
        out[name] = k
        k += size
    out["size"] = k
    return out


BODY_FIELDS, GRASP_FIELDS = layouts.TARGET_BODY.fields, layouts.GRASP_CACHE.fields
_B, _G = _starts(BODY_FIELDS), _starts(GRASP_FIELDS)
B_COM, B_I, B_IINV, B_RBG, B_PBG, B_AD, BODY_SIZE = (_B[k] for k in ("com_B", "I_B", "I_B_inv", "R_BG", "p_BG",
                                                                    "Ad_GB", "size"))
(G_STATE, G_RWB, G_RWG, G_PWG, G_VB, G_AB, G_V, G_A, G_S, G_SET, GRASP_SIZE) = (
    _G[k] for k in ("state", "R_WB", "R_WG", "p_WG", "V_B", "A_B", "V_G", "A_G", "scratch", "set", "size"))
# the first entry of each field of layouts.TARGET_STATE in the state (quaternion, position, w_WB_W, v_WBo_W)
_TQ, _TP, _TW, _TV = (layouts.TARGET_STATE.start(name) for name in layouts.TARGET_STATE.names)

# What tracking_into reads from u (row 0 of `at`), in order: the measurements, the momentum, G's twist and rate
# (-1: absent); for the camera Drake's plant state (systems._kernels.STATE's order) and, in row 2, the first entry
# of the target state in u.
MEASURED = ("q", "qdot", "p_TE", "R_TE", "nu_e", "h", "v_n", "grasp_twist", "grasp_acceleration")
IN_Q, IN_QDOT, IN_P, IN_R, IN_NU, IN_H, IN_VN, IN_VG, IN_AG = range(len(MEASURED))
# Where it writes (row 1): GRASP_OUT (the sensor), systems._kernels.CAMERA (the camera: p, R, twist), or the
# estimator's / the laws' output layout's fields in order (h, v_n, nu_b; tau, f_e, f_n, sigma_min).
GRASP_OUT = ("p_WG", "R_WG", "grasp_twist", "grasp_acceleration")

# The work array's views (tracking_views), in order: (name, shape; n joints, N = 6 + n, r = n - 6).
WORK = (("R_TE", "3 x 3"), ("R_WB", "3 x 3"), ("R_GB", "3 x 3"), ("R_GE", "3 x 3"), ("p_WB", "3"), ("p_GB", "3"),
        ("p_GE", "3"), ("nu_e", "6"), ("nu_f", "6"), ("a_f", "6"), ("e6", "6"), ("f_e", "6"), ("x6", "6"),
        ("Jx", "6 x 6"), ("q", "n"), ("tau", "n"), ("f_n", "r"), ("a_n", "r"), ("zeros", "N"), ("v", "N"),
        ("w", "N"), ("c", "N"), ("fN", "N"))
Tracking = namedtuple("Tracking", tuple(name for name, _ in WORK))
WORK_INTS = 6  # ti: the pivots of J_x~nu's LU


def work_size(n: int) -> int:
    """The length of the work array `tw` for n joints (WORK)."""
    sizes = {"n": n, "N": 6 + n, "r": n - 6}
    total = 0
    for _, shape in WORK:
        k = 1
        for d in shape.split(" x "):
            k *= sizes[d] if d in sizes else int(d)
        total += k
    return total


@njit(cache=True, inline="always")
def tracking_views(tw, n):
    """The work array tw as named views (WORK, in its order)."""
    N = 6 + n
    r = n - 6
    M = tw[0:36].reshape((4, 3, 3))
    V = tw[36:45].reshape((3, 3))
    S = tw[45:81].reshape((6, 6))
    o = 81
    Jx = tw[o:o + 36].reshape((6, 6))
    o += 36
    J = tw[o:o + 2 * n].reshape((2, n))  # q, tau
    R = tw[o + 2 * n:o + 2 * n + 2 * r].reshape((2, r))  # f_n, a_n
    o += 2 * (n + r)
    NV = tw[o:o + 5 * N].reshape((5, N))
    return Tracking(M[0], M[1], M[2], M[3], V[0], V[1], V[2], S[0], S[1], S[2], S[3], S[4], S[5], Jx, J[0], J[1],
                    R[0], R[1], NV[0], NV[1], NV[2], NV[3], NV[4])


# ---------------------------------------------------------------------------------------------------------------
# G's motion and the reference's twist and acceleration at E.


@njit(cache=True)
def _mat3_tv(R, x, k, out, j):
    """out[j:j + 3] = R^T x[k:k + 3]."""
    for i in range(3):
        out[j + i] = R[0, i] * x[k] + R[1, i] * x[k + 1] + R[2, i] * x[k + 2]


@njit(cache=True)
def _cross(a, i, b, j, out, k):
    """out[k:k + 3] = a[i:i + 3] x b[j:j + 3]."""
    a0, a1, a2, b0, b1, b2 = a[i], a[i + 1], a[i + 2], b[j], b[j + 1], b[j + 2]
    out[k] = a1 * b2 - a2 * b1
    out[k + 1] = a2 * b0 - a0 * b2
    out[k + 2] = a0 * b1 - a1 * b0


@njit(cache=True)
def grasp_motion(tb, x, k, g):
    """G's pose (R_WG, p_WG), V_G and A_G at the target's Drake state x[k:k + 13] into g (GRASP_FIELDS), unless g
    holds them for this very state already (target.grasp_motion: V_B = [R^T v_WBo_W; R^T w_WB_W], w_B' by Euler's
    equations, v_B' = -w_B x (v_B + w_B x c) - w_B' x c, both mapped by the constant Ad_{X_GB})."""
    same = g[G_SET] == 1.0
    for i in range(13):
        if g[G_STATE + i] != x[k + i]:
            same = False
            g[G_STATE + i] = x[k + i]
    if same:
        return
    R = g[G_RWB:G_RWB + 9].reshape((3, 3))
    rotation_from_quaternion(x[k + _TQ:k + _TQ + 4], R)
    s = g[G_S:G_S + 6]
    _mat3_tv(R, x, k + _TV, g, G_VB)  # v_B
    _mat3_tv(R, x, k + _TW, g, G_VB + 3)  # w_B
    I, Ii = tb[B_I:B_I + 9].reshape((3, 3)), tb[B_IINV:B_IINV + 9].reshape((3, 3))
    w = g[G_VB + 3:G_VB + 6]
    for i in range(3):
        s[i] = I[i, 0] * w[0] + I[i, 1] * w[1] + I[i, 2] * w[2]  # I w
    _cross(w, 0, s, 0, s, 3)  # w x I w
    for i in range(3):  # w_B' = -I^{-1} (w x I w)
        g[G_AB + 3 + i] = -(Ii[i, 0] * s[3] + Ii[i, 1] * s[4] + Ii[i, 2] * s[5])
    _cross(w, 0, tb, B_COM, s, 0)  # w x c
    for i in range(3):
        s[i] += g[G_VB + i]  # v_B + w x c
    _cross(w, 0, s, 0, s, 3)  # w x (v_B + w x c)
    _cross(g, G_AB + 3, tb, B_COM, s, 0)  # w' x c
    for i in range(3):
        g[G_AB + i] = -s[3 + i] - s[i]
    R_BG, p_BG = tb[B_RBG:B_RBG + 9].reshape((3, 3)), tb[B_PBG:B_PBG + 3]
    R_WG = g[G_RWG:G_RWG + 9].reshape((3, 3))
    for i in range(3):
        for j in range(3):
            R_WG[i, j] = R[i, 0] * R_BG[0, j] + R[i, 1] * R_BG[1, j] + R[i, 2] * R_BG[2, j]
        g[G_PWG + i] = x[k + _TP + i] + (R[i, 0] * p_BG[0] + R[i, 1] * p_BG[1] + R[i, 2] * p_BG[2])
    Ad = tb[B_AD:B_AD + 36].reshape((6, 6))
    for i in range(6):
        sv = 0.0
        sa = 0.0
        for j in range(6):
            sv += Ad[i, j] * g[G_VB + j]
            sa += Ad[i, j] * g[G_AB + j]
        g[G_V + i] = sv
        g[G_A + i] = sa
    g[G_SET] = 1.0


@njit(cache=True)
def reference_twist(R_GE, p_GE, V, kv, nu_f):
    """nu_f = Ad_{X_EG} V_G (tracking.reference_twist) with V_G = V[kv:kv + 6]: [R_EG v_G + p^ R_EG w_G; R_EG w_G],
    p = -R_EG p_GE = the origin of G in E."""
    for i in range(3):
        nu_f[3 + i] = R_GE[0, i] * V[kv + 3] + R_GE[1, i] * V[kv + 4] + R_GE[2, i] * V[kv + 5]
        nu_f[i] = R_GE[0, i] * V[kv] + R_GE[1, i] * V[kv + 1] + R_GE[2, i] * V[kv + 2]
    p0 = -(R_GE[0, 0] * p_GE[0] + R_GE[1, 0] * p_GE[1] + R_GE[2, 0] * p_GE[2])
    p1 = -(R_GE[0, 1] * p_GE[0] + R_GE[1, 1] * p_GE[1] + R_GE[2, 1] * p_GE[2])
    p2 = -(R_GE[0, 2] * p_GE[0] + R_GE[1, 2] * p_GE[1] + R_GE[2, 2] * p_GE[2])
    w0, w1, w2 = nu_f[3], nu_f[4], nu_f[5]
    nu_f[0] += p1 * w2 - p2 * w1
    nu_f[1] += p2 * w0 - p0 * w2
    nu_f[2] += p0 * w1 - p1 * w0


@njit(cache=True)
def reference_acceleration(R_GE, p_GE, nu_r, nu_f, A, ka, a_f):
    """a_f = Ad_{X_EG} A_G - ad(nu_r) nu_f (tracking.reference_acceleration), A_G = A[ka:ka + 6]; ad(nu_r) nu_f =
    [w_r x v_f + v_r x w_f; w_r x w_f]."""
    reference_twist(R_GE, p_GE, A, ka, a_f)
    vr0, vr1, vr2, wr0, wr1, wr2 = nu_r[0], nu_r[1], nu_r[2], nu_r[3], nu_r[4], nu_r[5]
    vf0, vf1, vf2, wf0, wf1, wf2 = nu_f[0], nu_f[1], nu_f[2], nu_f[3], nu_f[4], nu_f[5]
    a_f[0] -= (wr1 * vf2 - wr2 * vf1) + (vr1 * wf2 - vr2 * wf1)
    a_f[1] -= (wr2 * vf0 - wr0 * vf2) + (vr2 * wf0 - vr0 * wf2)
    a_f[2] -= (wr0 * vf1 - wr1 * vf0) + (vr0 * wf1 - vr1 * wf0)
    a_f[3] -= wr1 * wf2 - wr2 * wf1
    a_f[4] -= wr2 * wf0 - wr0 * wf2
    a_f[5] -= wr0 * wf1 - wr1 * wf0


# ---------------------------------------------------------------------------------------------------------------
# The transformed dynamics (24) applied to vectors, from the terms evaluate leaves in the work arrays.


@njit(cache=True)
def mc_times(b, w, u, c, y):
    """y <- M_N w + C_N u = T_N^{-T} (H T_N^{-1} w + S a - H d), a = T_N^{-1} u, d = T_N^{-1} T_N_dot a (T_N's
    factors in b.LU, b.piv_N, as fast.laws.cn_times); c: N scratch; w is overwritten."""
    LU, piv, H = b.square[LU_], b.piv_N, b.square[H_]
    N = H.shape[0]
    for i in range(N):
        c[i] = w[i]
    lu_solve_v(LU, piv, c)  # T_N^{-1} w
    for i in range(N):
        s = 0.0
        for j in range(N):
            s += H[i, j] * c[j]
        w[i] = s
    lu_solve_tv(LU, piv, w)  # M_N w
    cn_times(b, u, y)
    for i in range(N):
        y[i] += w[i]


@njit(cache=True)
def _feedforward_into(b, t, D, f_e, tau):
    """f_e += D nu_f + rows e of (M_N [a_f; 0; 0] + C_N [nu_f; 0; 0]); tau += Jhat_m^T of that (the moving
    reference's addition to the decoupling law's f_e at the inertial nu_e)."""
    N = t.w.shape[0]
    for i in range(N):
        t.w[i] = t.a_f[i] if i < 6 else 0.0
        t.v[i] = t.nu_f[i] if i < 6 else 0.0
    mc_times(b, t.w, t.v, t.c, t.fN)
    Jh = b.joint_blocks[Jhat_]
    for i in range(6):
        s = t.fN[i]
        for j in range(6):
            s += D[i, j] * t.nu_f[j]
        t.e6[i] = s
        f_e[i] += s
    for j in range(tau.shape[0]):
        s = 0.0
        for i in range(6):
            s += Jh[i, j] * t.e6[i]
        tau[j] += s


@njit(cache=True)
def _feedback_linearization(b, t, ti, R, p, nu_r, h, v_n, K, Dn, Linv, Dx, Mn0inv, tau, f_e, f_n):
    """Feedback linearization with the moving reference (tracking.feedback_linearization_tracking_from_terms):
    a_e = J_x~nu^{-1} (x~''_d - J_x~nu' nu_r) + a_f, x~''_d = -Lambda_x^{-1} (D_x J_x~nu nu_r + K x~), a_n = -M_n0^{-1}
    D_n v_n; f = M_N [a_e; 0; a_n] + C_N [nu_e; h; v_n]; tau = Jhat_m^T f_e + Nhat^T f_n. SINGULAR_JX if J_x~nu is
    singular."""
    eta, e0, e1, e2 = quaternion(R)
    x, Jx, e6 = t.x6, t.Jx, t.e6
    for i in range(3):
        x[i] = p[i]
    x[3], x[4], x[5] = 2.0 * e0, 2.0 * e1, 2.0 * e2
    for i in range(6):
        for j in range(6):
            Jx[i, j] = 0.0
    for i in range(3):
        for j in range(3):
            Jx[i, j] = R[i, j]
        Jx[3 + i, 3 + i] = eta
    Jx[3, 4], Jx[3, 5], Jx[4, 3], Jx[4, 5], Jx[5, 3], Jx[5, 4] = -e2, e1, e2, -e0, -e1, e0
    for i in range(6):  # e6 = D_x (J_x nu_r) + K x~
        s = 0.0
        for j in range(6):
            jn = 0.0
            for l in range(6):
                jn += Jx[j, l] * nu_r[l]
            s += Dx[i, j] * jn + K[i, j] * x[j]
        e6[i] = s
    for i in range(6):  # x~''_d
        s = 0.0
        for j in range(6):
            s -= Linv[i, j] * e6[j]
        t.w[i] = s
    # - J_x~nu' nu_r: blockdiag(R [w_r]^, eta' I + [eps']^), eta' = -eps.w_r / 2, eps' = (eta w_r + eps x w_r) / 2
    w0, w1, w2 = nu_r[3], nu_r[4], nu_r[5]
    c0, c1, c2 = w1 * nu_r[2] - w2 * nu_r[1], w2 * nu_r[0] - w0 * nu_r[2], w0 * nu_r[1] - w1 * nu_r[0]
    for i in range(3):
        t.w[i] -= R[i, 0] * c0 + R[i, 1] * c1 + R[i, 2] * c2
    etad = -0.5 * (e0 * w0 + e1 * w1 + e2 * w2)
    d0 = 0.5 * (eta * w0 + (e1 * w2 - e2 * w1))
    d1 = 0.5 * (eta * w1 + (e2 * w0 - e0 * w2))
    d2 = 0.5 * (eta * w2 + (e0 * w1 - e1 * w0))
    t.w[3] -= etad * w0 + (d1 * w2 - d2 * w1)
    t.w[4] -= etad * w1 + (d2 * w0 - d0 * w2)
    t.w[5] -= etad * w2 + (d0 * w1 - d1 * w0)
    if not lu(Jx, ti):
        return SINGULAR_JX
    lu_solve_v(Jx, ti, t.w[0:6])
    N = t.w.shape[0]
    r = N - 12
    for i in range(6):
        t.w[i] += t.a_f[i]
        t.w[6 + i] = 0.0
        t.v[i] = t.nu_e[i]
        t.v[6 + i] = h[i]
    for k in range(r):  # a_n = -M_n0^{-1} (D_n v_n)
        s = 0.0
        for j in range(r):
            s += Dn[k, j] * v_n[j]
        t.a_n[k] = s
    for k in range(r):
        s = 0.0
        for l in range(r):
            s -= Mn0inv[k, l] * t.a_n[l]
        t.w[12 + k] = s
        t.v[12 + k] = v_n[k]
    mc_times(b, t.w, t.v, t.c, t.fN)
    Jh, TN = b.joint_blocks[Jhat_], b.square[T_N_]
    for i in range(6):
        f_e[i] = t.fN[i]
    for k in range(r):
        f_n[k] = t.fN[12 + k]
    for j in range(tau.shape[0]):
        s = 0.0
        for i in range(6):
            s += Jh[i, j] * f_e[i]
        for k in range(r):
            s += TN[12 + k, 6 + j] * f_n[k]
        tau[j] = s
    return OK


# ---------------------------------------------------------------------------------------------------------------
# The entry point.


@njit(cache=True)
def _write_pose(R, p, y, ip, iR):
    """A pose port (layouts.POSE: y[ip:ip + 3] = p, y[iR:iR + 9] = R column-major)."""
    for i in range(3):
        y[ip + i] = p[i]
        for j in range(3):
            y[iR + j * 3 + i] = R[i, j]


@njit(cache=True, inline="always")
def _robot_work(mi, mf, wf, wi):
    """The FastModel's work arrays as named views (fast.buffers.work_views), the memo cleared (fast.memo: the
    caller writes them)."""
    m = model_views(mi, mf)
    b, _ = work_views(wf, wi, m.nb, m.n)
    forget(b)
    return b


@njit(cache=True)
def tracking_into(mode, fmode, mi, mf, wf, wi, tb, g, tw, ti, K, D, Dn, Linv, Dx, Mn0inv, z1, z2, at, u, y):
    """The evaluation of one tracking system (see the module docstring) by `mode`; `fmode` is the mode of
    fast.entry.evaluate it calls (a runtime value: a constant would be typed as a literal and compile evaluate once
    more). mi, mf, wf, wi: FastModel.kernel_args; tb: the packed TargetBody, g: its shared grasp array; tw, ti: the
    system's work arrays; gains K, D, Dn; feedback linearization's Lambda_x^{-1}, D_x, M_n0^{-1}; z1, z2: empty
    arrays. Returns (status, sigma_min): fast.status codes or SINGULAR_JX; sigma_min for the laws, else 0."""
    u_at, y_at = at[0], at[1]
    if mode == MODE_GRASP:
        grasp_motion(tb, u, at[2, 0], g)
        _write_pose(g[G_RWG:G_RWG + 9].reshape((3, 3)), g[G_PWG:G_PWG + 3], y, y_at[0], y_at[1])
        for i in range(6):
            y[y_at[2] + i] = g[G_V + i]
            y[y_at[3] + i] = g[G_A + i]
        return OK, 0.0
    n = mi[1]
    r = n - 6
    t = tracking_views(tw, n)
    if mode == MODE_CAMERA:
        # X_GB = X_WG^{-1} X_WB from both states, the EE state in G (evaluate), nu_r = nu_e - Ad_{X_EG} V_G
        grasp_motion(tb, u, at[2, 0], g)
        R_WG, p_WG = g[G_RWG:G_RWG + 9].reshape((3, 3)), g[G_PWG:G_PWG + 3]
        iqt, ip, ij, iw, iv, ijd = u_at[0], u_at[1], u_at[2], u_at[3], u_at[4], u_at[5]
        rotation_from_quaternion(u[iqt:iqt + 4], t.R_WB)
        for i in range(3):
            t.p_WB[i] = u[ip + i] - p_WG[i]
        for i in range(3):
            t.v[i] = t.R_WB[0, i] * u[iv] + t.R_WB[1, i] * u[iv + 1] + t.R_WB[2, i] * u[iv + 2]
            t.v[3 + i] = t.R_WB[0, i] * u[iw] + t.R_WB[1, i] * u[iw + 1] + t.R_WB[2, i] * u[iw + 2]
            t.p_GB[i] = R_WG[0, i] * t.p_WB[0] + R_WG[1, i] * t.p_WB[1] + R_WG[2, i] * t.p_WB[2]
            for j in range(3):
                t.R_GB[i, j] = (R_WG[0, i] * t.R_WB[0, j] + R_WG[1, i] * t.R_WB[1, j]
                                + R_WG[2, i] * t.R_WB[2, j])
        for j in range(n):
            t.q[j] = u[ij + j]
            t.v[6 + j] = u[ijd + j]
        ke = y_at[2]
        nu = y[ke:ke + 6]
        st, _ = evaluate(fmode, mi, mf, wf, wi, t.q, z1, t.v, t.R_GB, t.p_GB, t.R_GE, t.p_GE, nu, z1, z1, z2, z2, z2,
                         z1, z1, z1, z1, z1)
        reference_twist(t.R_GE, t.p_GE, g, G_V, t.nu_f)
        for i in range(6):
            nu[i] -= t.nu_f[i]
        _write_pose(t.R_GE, t.p_GE, y, y_at[0], y_at[1])
        return st, 0.0
    # the measurements: X_GE, nu_r; nu_f, a_f and the inertial twist nu_e = nu_r + nu_f
    R = t.R_TE
    iq, iqd, ip, iR, inu = u_at[IN_Q], u_at[IN_QDOT], u_at[IN_P], u_at[IN_R], u_at[IN_NU]
    for i in range(3):  # R_GE of the pose port (column-major)
        for j in range(3):
            R[i, j] = u[iR + j * 3 + i]
    qm, qdm, pm, nu_r = u[iq:iq + n], u[iqd:iqd + n], u[ip:ip + 3], u[inu:inu + 6]
    reference_twist(R, pm, u, u_at[IN_VG], t.nu_f)
    for i in range(6):
        t.nu_e[i] = nu_r[i] + t.nu_f[i]
    if mode == MODE_ESTIMATE:
        kh, kv, kb = y_at[0], y_at[1], y_at[2]
        st, _ = evaluate(fmode, mi, mf, wf, wi, qm, qdm, z1, z2, z1, R, pm, t.nu_e, y[kh:kh + 6], y[kv:kv + r], z2,
                         z2, z2, z1, z1, z1, y[kb:kb + 6], z1)
        return st, 0.0
    reference_acceleration(R, pm, nu_r, t.nu_f, u, u_at[IN_AG], t.a_f)
    if mode == MODE_PD:
        for i in range(6 + n):
            t.zeros[i] = 0.0
        h, v_n = t.zeros[0:6], t.zeros[6:6 + r]
    else:
        ih, iv = u_at[IN_H], u_at[IN_VN]
        h, v_n = u[ih:ih + 6], u[iv:iv + r]
    if mode == MODE_DECOUPLING:
        kt, ke, kn = y_at[0], y_at[1], y_at[2]
        tau, f_e, f_n = y[kt:kt + n], y[ke:ke + 6], y[kn:kn + r]
    else:
        tau, f_e, f_n = t.tau, t.f_e, t.f_n
    st, sig = evaluate(fmode, mi, mf, wf, wi, qm, qdm, z1, z2, z1, R, pm, t.nu_e, h, v_n, K, D, Dn, tau, f_e, f_n,
                       z1, z1)
    if st != OK:
        return st, sig
    b = _robot_work(mi, mf, wf, wi)
    if mode == MODE_DECOUPLING:
        _feedforward_into(b, t, D, f_e, tau)
        y[y_at[3]] = sig
        return OK, sig
    if mode == MODE_PD:  # the decoupling law's f_e at h = 0, v_n = 0, through Jhat_m^T alone
        _feedforward_into(b, t, D, f_e, tau)
        Jh = b.joint_blocks[Jhat_]
        kt = y_at[0]
        for j in range(n):
            s = 0.0
            for i in range(6):
                s += Jh[i, j] * f_e[i]
            y[kt + j] = s
        return OK, sig
    kt, ke, kn = y_at[0], y_at[1], y_at[2]
    st = _feedback_linearization(b, t, ti, R, pm, nu_r, h, v_n, K, Dn, Linv, Dx,
                                 Mn0inv, y[kt:kt + n], y[ke:ke + 6], y[kn:kn + r])
    y[y_at[3]] = sig
    return st, sig
