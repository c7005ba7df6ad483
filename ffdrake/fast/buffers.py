"""The packed model and the work buffers of the kernels, as named views (numba namedtuples).

The model is two flat arrays (ints `mi`, floats `mf`) packed once by `FastModel`; the work buffers (the *data*,
Pinocchio-style) are two flat arrays (floats `wf`, ints `wi`) allocated once. `model_views` and `work_views` cut
them into named arrays, in the order of MODEL_INTS / MODEL_FLOATS and WORK (the declarations below, which
`FastModel` packs and sizes from): a kernel reads `w.H`, `m.axis_F[k]`, never an offset.
"""

from __future__ import annotations

from collections import namedtuple

from numba import njit

# The packed model, in packing order: (name, shape in nb bodies (the base is body 0), n joints, N = 6 + n).
MODEL_INTS = (("parent", "nb"), ("joint", "nb"), ("ncol", "nb"), ("cols", "nb x N"), ("split", "N"))
MODEL_FLOATS = (("R_PF", "nb x 3 x 3"), ("R_MC", "nb x 3 x 3"), ("I_C", "nb x 3 x 3"), ("p_PF", "nb x 3"),
                ("axis_F", "nb x 3"), ("p_MC", "nb x 3"), ("com_C", "nb x 3"), ("mass", "nb"), ("R_CE", "3 x 3"),
                ("p_CE", "3"))
# mi starts with [nb, n, r, ee]. parent, joint (-1: none) per body; cols[k, :ncol[k]] are the columns of v that
# body k's Jacobians depend on (0..5, then its ancestors' joints, ascending); split = [the 12 columns of T_s, the r
# redundant columns] (dynamics._split_columns). Per body: the joint frame F in the parent (R_PF, p_PF), the unit
# axis in F, the body frame C in the joint's child frame M (R_MC, p_MC), the inertia about the CoM in C, the CoM in
# C, the mass (body 0: the base, identity frames). E in its body's frame: R_CE, p_CE.
Model = namedtuple("Model", ("nb", "n", "r", "N", "ee") + tuple(name for name, _ in MODEL_INTS + MODEL_FLOATS))

# The work buffers, in allocation order: (name, shape; r = N - 12). In the reference frame R of the call (T, or
# the base frame for the quantities that depend on q alone):
WORK_FLOATS = (
    ("R", "nb x 3 x 3"), ("I", "nb x 3 x 3"),  # per body: rotation, inertia about the CoM
    ("p", "nb x 3"), ("c", "nb x 3"), ("w", "nb x 3"), ("v_o", "nb x 3"), ("c_dot", "nb x 3"),
    ("o_F", "nb x 3"),  # per body: origin, CoM, angular velocity, origin and CoM velocity, joint frame origin
    ("axis", "n x 3"), ("origin", "n x 3"), ("axis_dot", "n x 3"), ("origin_dot", "n x 3"),  # per joint
    ("R_E", "3 x 3"), ("p_E", "3"), ("w_E", "3"), ("v_E", "3"),  # the EE frame
    # Jacobians of each body's angular velocity and CoM velocity, and their rates; row nb: the EE point p_E
    ("Jw", "nb + 1 x 3 x N"), ("Jv", "nb + 1 x 3 x N"), ("Jw_dot", "nb + 1 x 3 x N"), ("Jv_dot", "nb + 1 x 3 x N"),
    # rows 0:6 of T_N (and T_N_dot) hold J (J_dot), rows 6:12 L (L_dot), rows 12: N (N_dot); LU: T_N's factors
    ("H", "N x N"), ("S", "N x N"), ("T_N", "N x N"), ("T_N_dot", "N x N"), ("T_N_inv", "N x N"),
    ("T_N_inv_dot", "N x N"), ("M_N", "N x N"), ("C_N", "N x N"), ("LU", "N x N"), ("X", "N x N"), ("Y", "N x N"),
    ("H_dot", "N x N"),
    # the null space: Z, Z_dot, Z H, Z H_dot, N (before its copy into T_N), the rate's right-hand side
    ("Z", "r x N"), ("Z_dot", "r x N"), ("ZH", "r x N"), ("ZH_dot", "r x N"), ("N_rows", "r x N"),
    ("N_rhs", "r x N"),
    ("G", "r x r"), ("G_dot", "r x r"), ("G_lu", "r x r"),  # G = Z H Z^T, its rate, its LU factors
    ("W", "12 x r"), ("W_dot", "12 x r"),  # W = T_s^{-1} T_r (Z = -W^T on T_s's columns), its rate
    ("T_s", "12 x 12"), ("T_s_copy", "12 x 12"),  # T_s's LU factors; its copy for cond_2
    ("Hb_inv_Hbm", "6 x n"), ("Jhat", "6 x n"), ("Jhat_copy", "6 x n"),  # (12) and the Jacobi scratch
    ("A6", "6 x 6"),  # LU factors of J_b (48) or H_b (12)
    ("R0", "3 x 3"), ("M3a", "3 x 3"), ("M3b", "3 x 3"),  # the base rotation; 3x3 scratch
    ("P", "3 x N"),  # per-body products (I Jw)
    ("v", "N"), ("p0", "3"), ("u", "N"), ("a", "N"), ("d", "N"), ("y", "N"), ("f12", "12"),  # vectors
)
WORK_INTS = (("piv_N", "N"), ("piv_12", "12"), ("piv_r", "r"), ("piv_6", "6"))
Work = namedtuple("Work", tuple(name for name, _ in WORK_FLOATS + WORK_INTS))


def _count(shape: str, nb: int, n: int) -> int:
    """The number of entries of a shape of the declarations above."""
    N = 6 + n
    sizes = {"nb": nb, "nb + 1": nb + 1, "n": n, "N": N, "r": N - 12}
    out = 1
    for dim in shape.split(" x "):
        out *= sizes[dim] if dim in sizes else int(dim)
    return out


def work_lengths(nb: int, n: int) -> tuple[int, int]:
    """(floats, ints) of the work buffers."""
    return (sum(_count(s, nb, n) for _, s in WORK_FLOATS), sum(_count(s, nb, n) for _, s in WORK_INTS))


def model_length(nb: int, n: int) -> int:
    """The number of floats of the packed model."""
    return sum(_count(s, nb, n) for _, s in MODEL_FLOATS)


@njit(cache=True)
def model_views(mi, mf) -> Model:
    """The packed model (mi, mf) as named views (see MODEL_INTS, MODEL_FLOATS)."""
    nb, n, r, ee = mi[0], mi[1], mi[2], mi[3]
    N = 6 + n
    o = 4
    parent = mi[o:o + nb]
    o += nb
    joint = mi[o:o + nb]
    o += nb
    ncol = mi[o:o + nb]
    o += nb
    cols = mi[o:o + nb * N].reshape((nb, N))
    o += nb * N
    split = mi[o:o + N]
    f = 0
    R_PF = mf[f:f + nb * 9].reshape((nb, 3, 3))
    f += nb * 9
    R_MC = mf[f:f + nb * 9].reshape((nb, 3, 3))
    f += nb * 9
    I_C = mf[f:f + nb * 9].reshape((nb, 3, 3))
    f += nb * 9
    p_PF = mf[f:f + nb * 3].reshape((nb, 3))
    f += nb * 3
    axis_F = mf[f:f + nb * 3].reshape((nb, 3))
    f += nb * 3
    p_MC = mf[f:f + nb * 3].reshape((nb, 3))
    f += nb * 3
    com_C = mf[f:f + nb * 3].reshape((nb, 3))
    f += nb * 3
    mass = mf[f:f + nb]
    f += nb
    R_CE = mf[f:f + 9].reshape((3, 3))
    f += 9
    p_CE = mf[f:f + 3]
    return Model(nb, n, r, N, ee, parent, joint, ncol, cols, split, R_PF, R_MC, I_C, p_PF, axis_F, p_MC, com_C,
                 mass, R_CE, p_CE)


@njit(cache=True)
def _take3(wf, o, a, b, c):
    return wf[o:o + a * b * c].reshape((a, b, c)), o + a * b * c


@njit(cache=True)
def _take2(wf, o, a, b):
    return wf[o:o + a * b].reshape((a, b)), o + a * b


@njit(cache=True)
def _take1(wf, o, a):
    return wf[o:o + a], o + a


@njit(cache=True)
def work_views(wf, wi, nb, n):
    """The work buffers (wf, wi) as named views (see WORK_FLOATS, WORK_INTS), and the number of floats used."""
    N = 6 + n
    r = N - 12
    o = 0
    R, o = _take3(wf, o, nb, 3, 3)
    I, o = _take3(wf, o, nb, 3, 3)
    p, o = _take2(wf, o, nb, 3)
    c, o = _take2(wf, o, nb, 3)
    w, o = _take2(wf, o, nb, 3)
    v_o, o = _take2(wf, o, nb, 3)
    c_dot, o = _take2(wf, o, nb, 3)
    o_F, o = _take2(wf, o, nb, 3)
    axis, o = _take2(wf, o, n, 3)
    origin, o = _take2(wf, o, n, 3)
    axis_dot, o = _take2(wf, o, n, 3)
    origin_dot, o = _take2(wf, o, n, 3)
    R_E, o = _take2(wf, o, 3, 3)
    p_E, o = _take1(wf, o, 3)
    w_E, o = _take1(wf, o, 3)
    v_E, o = _take1(wf, o, 3)
    Jw, o = _take3(wf, o, nb + 1, 3, N)
    Jv, o = _take3(wf, o, nb + 1, 3, N)
    Jw_dot, o = _take3(wf, o, nb + 1, 3, N)
    Jv_dot, o = _take3(wf, o, nb + 1, 3, N)
    H, o = _take2(wf, o, N, N)
    S, o = _take2(wf, o, N, N)
    T_N, o = _take2(wf, o, N, N)
    T_N_dot, o = _take2(wf, o, N, N)
    T_N_inv, o = _take2(wf, o, N, N)
    T_N_inv_dot, o = _take2(wf, o, N, N)
    M_N, o = _take2(wf, o, N, N)
    C_N, o = _take2(wf, o, N, N)
    LU, o = _take2(wf, o, N, N)
    X, o = _take2(wf, o, N, N)
    Y, o = _take2(wf, o, N, N)
    H_dot, o = _take2(wf, o, N, N)
    Z, o = _take2(wf, o, r, N)
    Z_dot, o = _take2(wf, o, r, N)
    ZH, o = _take2(wf, o, r, N)
    ZH_dot, o = _take2(wf, o, r, N)
    N_rows, o = _take2(wf, o, r, N)
    N_rhs, o = _take2(wf, o, r, N)
    G, o = _take2(wf, o, r, r)
    G_dot, o = _take2(wf, o, r, r)
    G_lu, o = _take2(wf, o, r, r)
    W, o = _take2(wf, o, 12, r)
    W_dot, o = _take2(wf, o, 12, r)
    T_s, o = _take2(wf, o, 12, 12)
    T_s_copy, o = _take2(wf, o, 12, 12)
    Hb_inv_Hbm, o = _take2(wf, o, 6, n)
    Jhat, o = _take2(wf, o, 6, n)
    Jhat_copy, o = _take2(wf, o, 6, n)
    A6, o = _take2(wf, o, 6, 6)
    R0, o = _take2(wf, o, 3, 3)
    M3a, o = _take2(wf, o, 3, 3)
    M3b, o = _take2(wf, o, 3, 3)
    P, o = _take2(wf, o, 3, N)
    v, o = _take1(wf, o, N)
    p0, o = _take1(wf, o, 3)
    u, o = _take1(wf, o, N)
    a, o = _take1(wf, o, N)
    d, o = _take1(wf, o, N)
    y, o = _take1(wf, o, N)
    f12, o = _take1(wf, o, 12)
    k = 0
    piv_N, k = _take1(wi, k, N)
    piv_12, k = _take1(wi, k, 12)
    piv_r, k = _take1(wi, k, r)
    piv_6, k = _take1(wi, k, 6)
    return Work(R, I, p, c, w, v_o, c_dot, o_F, axis, origin, axis_dot, origin_dot, R_E, p_E, w_E, v_E, Jw, Jv,
                Jw_dot, Jv_dot, H, S, T_N, T_N_dot, T_N_inv, T_N_inv_dot, M_N, C_N, LU, X, Y, H_dot, Z, Z_dot, ZH,
                ZH_dot, N_rows, N_rhs, G, G_dot, G_lu, W, W_dot, T_s, T_s_copy, Hb_inv_Hbm, Jhat, Jhat_copy, A6, R0,
                M3a, M3b, P, v, p0, u, a, d, y, f12, piv_N, piv_12, piv_r, piv_6), o
