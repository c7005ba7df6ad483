"""The packed model and the work buffers of the kernels, as named views (numba namedtuples).

The model is two flat arrays (ints `mi`, floats `mf`) packed once by `FastModel`; the work buffers (the *data*,
Pinocchio-style) are two flat arrays (floats `wf`, ints `wi`) allocated once. `model_views` and `work_views` cut
them into named arrays, in the order of MODEL_INTS / MODEL_FLOATS and WORK (the declarations below, which
`FastModel` packs and sizes from): a kernel reads `w.H`, `m.axis_F[k]`, never an offset.
"""

from __future__ import annotations

from collections import namedtuple

from numba import carray, njit, types
from numba.extending import intrinsic

# The packed model, in packing order: (name, shape in nb bodies (the base is body 0), n joints, N = 6 + n).
MODEL_INTS = (("parent", "nb"), ("joint", "nb"), ("ncol", "nb"), ("cols", "nb x N"), ("split", "N"),
              ("body_of", "N"))
MODEL_FLOATS = (("R_PF", "nb x 3 x 3"), ("R_MC", "nb x 3 x 3"), ("I_C", "nb x 3 x 3"), ("p_PF", "nb x 3"),
                ("axis_F", "nb x 3"), ("p_MC", "nb x 3"), ("com_C", "nb x 3"), ("mass", "nb"), ("R_CE", "3 x 3"),
                ("p_CE", "3"))
# mi starts with [nb, n, r, ee]. parent, joint (-1: none) per body; cols[k, :ncol[k]] are the columns of v that
# body k's Jacobians depend on (0..5, then its ancestors' joints, ascending); split = [the 12 columns of T_s, the r
# redundant columns] (dynamics._split_columns); body_of[c] is the body column c moves first (the base, 0, for the six
# base columns; the body of joint c - 6). Per body: the joint frame F in the parent (R_PF, p_PF), the unit
# axis in F, the body frame C in the joint's child frame M (R_MC, p_MC), the inertia about the CoM in C, the CoM in
# C, the mass (body 0: the base, identity frames). E in its body's frame: R_CE, p_CE.
# The model as views: the ints; frames = (R_PF, R_MC, I_C) and vectors = (p_PF, axis_F, p_MC, com_C), each nb x ...;
# mass, R_CE, p_CE.
Model = namedtuple("Model", ("nb", "n", "r", "N", "ee") + tuple(name for name, _ in MODEL_INTS)
                   + ("frames", "vectors", "mass", "R_CE", "p_CE"))

# The work buffers, in allocation order: groups of members of one shape (r = N - 12). The kinematics are in the base
# frame B (the base at the identity: H, S, J, J_dot, Jhat_m and N do not depend on the base pose), the momentum rows
# of T_N in the target frame T (X_TB in R0, p0). A kernel reads a member as b.<group>[<member>_] (b.square[H_] is
# H), or b.<group> for a group of one.
WORK_GROUPS = (  # (group, shape of each member, members)
    # per body: rotation, inertia about the CoM; of the body's subtree (composite): the inertia about Bo and the
    # angular block of the Coriolis term (terms.composites)
    ("frames", "nb x 3 x 3", ("R", "I", "I_c", "B_c")),
    # per body: origin, CoM, angular velocity, origin and CoM velocity, joint frame origin; of the subtree: the first
    # moment m c and its rate m c_dot
    ("body_vectors", "nb x 3", ("p", "c", "w", "v_o", "c_dot", "o_F", "mc", "mc_dot")),
    # per body: the subtree's mass
    ("body_masses", "nb", ("m_c",)),
    # per joint: axis, origin, their rates
    ("joint_vectors", "n x 3", ("axis", "origin", "axis_dot", "origin_dot")),
    # E's rotation in B, X_TB's rotation; 3x3 scratch
    ("rotations", "3 x 3", ("R_E", "R0", "M3a", "M3b")),
    # E's position and velocities in B; X_TB's translation
    ("points", "3", ("p_E", "w_E", "v_E", "p0")),
    # the columns of v as spatial velocities [w; v_Bo] in B (the base's and each joint's motion), and their rates
    ("columns", "6 x N", ("s", "s_dot")),
    # rows 0:6 of T_N (T_N_dot) hold J (J_dot), rows 6:12 L (L_dot), rows 12: N (N_dot); LU: T_N's factors
    ("square", "N x N", ("H", "S", "T_N", "T_N_dot", "T_N_inv", "T_N_inv_dot", "M_N", "C_N", "LU", "X", "Y", "H_dot")),
    # Z, Z_dot, Z H, Z H_dot, N (before its copy into T_N), the right-hand side of N_dot
    ("null_rows", "r x N", ("Z", "Z_dot", "ZH", "ZH_dot", "N_rows", "N_rhs")),
    # G = Z H Z^T, its rate, its LU factors
    ("null_inertia", "r x r", ("G", "G_dot", "G_lu")),
    # W = T_s^{-1} T_r (Z = -W^T on T_s's columns), its rate
    ("split_columns", "12 x r", ("W", "W_dot")),
    # T_s's LU factors; its copy for cond_2
    ("squares12", "12 x 12", ("T_s", "T_s_copy")),
    # H_b^{-1} H_bm and Jhat_m of (12), Jacobi scratch
    ("joint_blocks", "6 x n", ("Hb_inv_Hbm", "Jhat", "Jhat_copy")),
    # LU factors of J_b (48) or H_b (12)
    ("A6", "6 x 6", ("A6",)),
    # v = [nu_b; qdot] and scratch vectors (u2, a2, d2, y2: laws.cn_times2's second right-hand side)
    ("vectors", "N", ("v", "u", "a", "d", "y", "u2", "a2", "d2", "y2")),
    # f_bar's scratch
    ("f12", "12", ("f12",)),
    # the q of the poses in the buffers above (kinematics.positions), when `posed`
    ("q_posed", "n", ("q_posed",)),
    # the memo's key (memo.py): the measurements q, qdot and R_TE (row by row), p_TE, nu_e that the estimator's
    # terms in the buffers above are at, when `memo`
    ("memo_joints", "n", ("q_memo", "qdot_memo")),
    ("memo_ee", "18", ("ee_memo",)),
)
# LU pivots; posed[0] = 1 once the poses at q_posed are in the buffers; memo[0] = 1 while the estimator's terms at
# the memo's key are in them (memo.py)
WORK_INTS = (("piv_N", "N"), ("piv_12", "12"), ("piv_r", "r"), ("piv_6", "6"), ("posed", "1"), ("memo", "1"))
WORK_FLOATS = tuple((name, shape) for _, shape, members in WORK_GROUPS for name in members)  # member by member
Work = namedtuple("Work", tuple(group for group, _, _ in WORK_GROUPS) + tuple(name for name, _ in WORK_INTS))

# The index of each member in its group (numba reads module-level ints as constants; checked below).
R_, I_, I_c_, B_c_ = range(4)  # frames
p_, c_, w_, v_o_, c_dot_, o_F_, mc_, mc_dot_ = range(8)  # body_vectors
axis_, origin_, axis_dot_, origin_dot_ = range(4)  # joint_vectors
R_E_, R0_, M3a_, M3b_ = range(4)  # rotations
p_E_, w_E_, v_E_, p0_ = range(4)  # points
s_, s_dot_ = range(2)  # columns
H_, S_, T_N_, T_N_dot_, T_N_inv_, T_N_inv_dot_, M_N_, C_N_, LU_, X_, Y_, H_dot_ = range(12)  # square
Z_, Z_dot_, ZH_, ZH_dot_, N_rows_, N_rhs_ = range(6)  # null_rows
G_, G_dot_, G_lu_ = range(3)  # null_inertia
W_, W_dot_ = range(2)  # split_columns
T_s_, T_s_copy_ = range(2)  # squares12
Hb_inv_Hbm_, Jhat_, Jhat_copy_ = range(3)  # joint_blocks
v_, u_, a_, d_, y_, u2_, a2_, d2_, y2_ = range(9)  # vectors
q_memo_, qdot_memo_ = range(2)  # memo_joints
R_PF_, R_MC_, I_C_ = range(3)  # Model.frames
p_PF_, axis_F_, p_MC_, com_C_ = range(4)  # Model.vectors


def _check_indices() -> None:
    """The member indices above are the positions in WORK_GROUPS and MODEL_FLOATS."""
    groups = [members for _, _, members in WORK_GROUPS if len(members) > 1]
    groups += [("R_PF", "R_MC", "I_C"), ("p_PF", "axis_F", "p_MC", "com_C")]
    for members in groups:
        for k, name in enumerate(members):
            if globals()[name + "_"] != k:
                raise AssertionError(f"ffdrake.fast.buffers: {name}_ is not the index of {name}")


_check_indices()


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


def model_int_length(nb: int, n: int) -> int:
    """The number of ints of the packed model (with its header [nb, n, r, ee])."""
    return 4 + sum(_count(s, nb, n) for _, s in MODEL_INTS)


@intrinsic
def _address(typingctx, a, offset):
    """The address of a[offset] (a: a contiguous 1-D array) as a typed pointer, for `numba.carray`."""
    sig = types.CPointer(a.dtype)(a, offset)

    def codegen(context, builder, signature, args):
        data = context.make_array(signature.args[0])(context, builder, args[0]).data
        return builder.gep(data, [args[1]])

    return sig, codegen


@njit(cache=True, inline="always")
def cut(a, offset, shape):
    """The C-contiguous view of shape `shape` of the contiguous 1-D a from a[offset]: an array without a reference
    count of its own (numba.carray: it does not keep `a` alive; the caller holds `a` for as long as it is used),
    so that neither cutting it (no reshape) nor passing it to the kernels (no reference counting) costs more
    than its pointer and shape."""
    return carray(_address(a, offset), shape)


@njit(cache=True, inline="always")
def split_arrays(ints, floats):
    """(mi, mf, wf, wi) from FastModel's two arrays ints = [mi; wi] and floats = [mf; wf], cut by `cut` (ints and
    floats alive while they are used); the model's lengths are model_int_length's and model_length's (FastModel
    checks them)."""
    nb, n = ints[0], ints[1]
    N = 6 + n
    n_mi = 4 + 3 * nb + nb * N + 2 * N
    n_mf = 40 * nb + 12
    return (cut(ints, 0, (n_mi,)), cut(floats, 0, (n_mf,)), cut(floats, n_mf, (floats.shape[0] - n_mf,)),
            cut(ints, n_mi, (ints.shape[0] - n_mi,)))


@njit(cache=True, inline="always")
def model_views(mi, mf) -> Model:
    """The packed model (mi, mf) as named views (see MODEL_INTS, MODEL_FLOATS), cut by `cut` (mi and mf are the
    caller's arguments, alive while the views are used). Arrays of one shape are cut from one block (indexing for
    its members)."""
    nb, n, r, ee = mi[0], mi[1], mi[2], mi[3]
    N = 6 + n
    o = 4
    parent = cut(mi, o, (nb,))
    o += nb
    joint = cut(mi, o, (nb,))
    o += nb
    ncol = cut(mi, o, (nb,))
    o += nb
    cols = cut(mi, o, (nb, N))
    o += nb * N
    split = cut(mi, o, (N,))
    o += N
    body_of = cut(mi, o, (N,))
    R3 = cut(mf, 0, (3, nb, 3, 3))
    f = nb * 27
    v3 = cut(mf, f, (4, nb, 3))
    f += nb * 12
    mass = cut(mf, f, (nb,))
    f += nb
    R_CE = cut(mf, f, (3, 3))
    f += 9
    p_CE = cut(mf, f, (3,))
    return Model(nb, n, r, N, ee, parent, joint, ncol, cols, split, body_of, R3, v3, mass, R_CE, p_CE)


@njit(cache=True, inline="always")
def work_views(wf, wi, nb, n):
    """The work buffers (wf, wi) as named views (see WORK_FLOATS, WORK_INTS), and the number of floats used; cut
    by shape as model_views (wf and wi alive while the views are used)."""
    N = 6 + n
    r = N - 12
    o = 0
    B33 = cut(wf, o, (4, nb, 3, 3))
    o += 4 * nb * 9
    B3 = cut(wf, o, (8, nb, 3))
    o += 8 * nb * 3
    Bm = cut(wf, o, (nb,))
    o += nb
    J3 = cut(wf, o, (4, n, 3))
    o += 4 * n * 3
    M33 = cut(wf, o, (4, 3, 3))
    o += 36
    V3 = cut(wf, o, (4, 3))
    o += 12
    Col = cut(wf, o, (2, 6, N))
    o += 2 * 6 * N
    NN = cut(wf, o, (12, N, N))
    o += 12 * N * N
    RN = cut(wf, o, (6, r, N))
    o += 6 * r * N
    RR = cut(wf, o, (3, r, r))
    o += 3 * r * r
    TR = cut(wf, o, (2, 12, r))
    o += 2 * 12 * r
    TS = cut(wf, o, (2, 12, 12))
    o += 2 * 144
    SN = cut(wf, o, (3, 6, n))
    o += 3 * 6 * n
    A6 = cut(wf, o, (6, 6))
    o += 36
    VN = cut(wf, o, (9, N))
    o += 9 * N
    f12 = cut(wf, o, (12,))
    o += 12
    q_posed = cut(wf, o, (n,))
    o += n
    memo_joints = cut(wf, o, (2, n))
    o += 2 * n
    memo_ee = cut(wf, o, (18,))
    o += 18
    piv_N = cut(wi, 0, (N,))
    piv_12 = cut(wi, N, (12,))
    piv_r = cut(wi, N + 12, (r,))
    piv_6 = cut(wi, N + 12 + r, (6,))
    posed = cut(wi, N + 18 + r, (1,))
    memo = cut(wi, N + 19 + r, (1,))
    return Work(B33, B3, Bm, J3, M33, V3, Col, NN, RN, RR, TR, TS, SN, A6, VN, f12, q_posed, memo_joints, memo_ee,
                piv_N, piv_12, piv_r, piv_6, posed, memo), o
