"""Fast evaluation of Sections II-IV, the estimator (46)-(48) and both control laws: numba kernels.

`FastModel(model)` packs a `dynamics.RobotModel` into flat arrays once (the *model*) and preallocates every work
array (the *data*, Pinocchio-style; named views in `buffers`); its methods compute exactly the quantities of
`dynamics.evaluate` and of `controllers.estimate / pd_torque / decoupling_torque`, in the same conventions (v = [v_b;
w_b; qdot] with the base body twist in B, the EE twist [v_e; w_e] in E, everything else in the target frame T given
X_TB), agreeing with them to round-off. The kernels are @njit(cache=True) functions with explicit loops over the
chain (bodies parents first) and over 3x3 entries; n, r and the chain's topology are data, so one compilation
serves every model. Modules by topic: `rotations`, `linalg`, `kinematics`, `terms` (the dynamics terms), `laws`
(the estimator and the control laws), `buffers` (the named views) and `entry` (the entry point `evaluate`, and
`estimate_into`, `law_into` with fewer arguments).

The kinematics are computed in the base frame B (J, J_dot, H, S, Jhat_m, N do not depend on the base pose) and
only L, L_dot and the EE pose are carried to T by X_TB: L = X H_top with H_top, the first six rows of H, the momentum
matrix in B about Bo. Costs (N = 6 + n): the columns of v as spatial velocities O(N), H and S O(N^2) from each
subtree's spatial inertia and Coriolis term (the composite-rigid-body recursion, with S's factorization that of
dynamics.coriolis_matrix: terms.composites), the null-space terms O(r N^2), T_N's LU O(N^3). Where the reference
forms matrices only to apply them, the kernels apply them to vectors instead:

* estimate: h = L v and v_n = N v with Z and N from T = [J; L], the terms the decoupling law and the measured terms
  start from (X_TB, J, (48), H, L, Z, N: entry._measured); they stay in the work arrays for the next call
  (fast.memo).
* decoupling_torque: f_e and f_n need C_N only times [0; h; v_n] and [nu_e; h; 0]; with C_N = T_N^{-T} (S T_N^{-1}
  + H d/dt T_N^{-1}) and d/dt T_N^{-1} = -T_N^{-1} (d/dt T_N) T_N^{-1}, C_N u costs three solves with one LU of
  T_N and three matrix-vector products; T_N^{-1} itself is never formed.
* pd_torque and sigma_min: J and H at q only; sigma_min from the smallest eigenvalue of the 6 x 6 Jhat_m Jhat_m^T
  (Householder tridiagonalization, then Newton on its characteristic polynomial) where sigma_min > ||Jhat_m||_F / 30
  (relative error <~ n eps cond^2), else by one-sided Jacobi on the 6 rows of Jhat_m (linalg.sigma_min_rows).

`terms` forms everything (for tests and logging), with T_N^{-1} from the LU of T_N (equal to [T^#, Z^T] of
Appendix A: T_N [T^#, Z^T] = I since T Z^T = 0 and N T^# = 0).

The singularity checks of `dynamics.evaluate` are kept: sigma_min(Jhat_m) <= SIGMA_FLOOR raises
SingularConfigurationError, and so does cond_2(T_s) > COND_LIMIT; the kernels bound cond_2 <= ||T_s||_F ||U^{-1}||_F
||L^{-1}||_F (T_s = P^T L U) and only when that bound exceeds the limit is cond_2 itself computed (one-sided
Jacobi), so the decision is the reference's. Any other singular matrix of a solve (J_b, H_b, Z H Z^T, T_N) raises
SingularConfigurationError too, worded in ffdrake.dynamics as the reference path words it.

`entry.evaluate` is compiled once per process for every model on the first FastModel(...): tens of seconds of CPU
without numba's on-disk cache (ffdrake/fast/__pycache__), well under a second with it (the Drake systems call it
through ffdrake.systems._kernels.packed_into, compiled once more). Numba keys a cache entry on the contents of its own module
file only (a SHA-256 since numba 0.68), while an entry's cached machine code holds copies of the kernels it calls
from other modules; so `clear_stale_caches` (at import) keeps one digest of all the kernel modules and, when it
changes, deletes their cache files: an edit of one kernel module recompiles them all instead of leaving stale
copies in the entries' caches.
Every call is self-contained: it writes its results into new arrays, and what a later call reads from the shared
work arrays is what it would compute itself, bit for bit: the poses at q (kinematics.positions_at, kept with the q
they are at and used again only at the same q) and the estimator's terms (fast.memo: kept with the measurements they
are at, used by the next call only, if it is `decoupling_torque` or `measured_terms` at the same measurements). It
holds the GIL throughout (no nogil), so one FastModel may serve several systems (the Drake systems share one for the
estimator and the law: systems.estimator.MomentumEstimator's `workspace`).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from ffdrake import controllers as ctl
from ffdrake import dynamics as dy
from ffdrake.fast.buffers import (MODEL_FLOATS, MODEL_INTS, WORK_GROUPS, WORK_INTS, Work, model_int_length,
                                  model_length, split_arrays, work_lengths, work_views)
from ffdrake.fast.entry import (MODE_DECOUPLING, MODE_EE_POSE, MODE_EE_STATE, MODE_ESTIMATE, MODE_JOINT_TERMS,
                                MODE_MEASURED_TERMS, MODE_PD, MODE_SIGMA, MODE_TERMS, MODE_TRUTH, TERMS_OUT,
                                estimate_into, evaluate, law_into)
from ffdrake.fast.status import OK, SINGULAR_JHAT, SINGULAR_MATRIX, SINGULAR_TS


def clear_stale_caches(files: list[Path], digest_file: Path) -> bool:
    """Delete numba's cache files (*.nbi, *.nbc in each file's __pycache__, of that module) of every file of
    `files` unless `digest_file` holds the SHA-256 of their contents (see the module docstring), then record it;
    True if it deleted. Nothing if the folders cannot be written (a read-only installation, whose files do not
    change)."""
    h = hashlib.sha256()
    for f in files:
        h.update(f.read_bytes())
    digest = h.hexdigest()
    try:
        if digest_file.read_text() == digest:
            return False
    except OSError:
        pass
    try:
        for f in files:
            for cached in f.parent.glob(f"__pycache__/{f.stem}.*.nb[ic]"):
                cached.unlink(missing_ok=True)
        digest_file.parent.mkdir(exist_ok=True)
        digest_file.write_text(digest)
    except OSError:
        return False
    return True


# every module of compiled kernels (systems._kernels calls entry.evaluate)
KERNEL_FILES = sorted(Path(__file__).parent.glob("*.py")) + [Path(__file__).parents[1] / "systems" / "_kernels.py"]
clear_stale_caches(KERNEL_FILES, Path(__file__).parent / "__pycache__" / "kernel_sources.sha256")

__all__ = ["FastModel", "OK", "MODE_DECOUPLING", "MODE_EE_POSE", "MODE_EE_STATE", "MODE_ESTIMATE",
           "MODE_JOINT_TERMS", "MODE_MEASURED_TERMS", "MODE_PD", "MODE_SIGMA", "MODE_TERMS", "MODE_TRUTH", "evaluate"]

_F8 = np.dtype(np.float64)


def _vec(x, size: int, name: str) -> np.ndarray:
    """x as a writeable C-contiguous float64 vector of length `size` (no copy when it is one already). The kernels
    do not check bounds, so every input's shape is checked here; a read-only array (a port's value) is copied, since
    numba would compile the entry point once more for it."""
    if x.__class__ is np.ndarray and x.dtype is _F8 and x.shape == (size,) and x.flags.carray:
        return x  # (flags.carray: C-contiguous, aligned and writeable, as numba types the arrays it was compiled for)
    x = np.array(x, dtype=np.float64, order="C")
    if x.shape != (size,):
        raise ValueError(f"{name} has shape {x.shape}; expected ({size},).")
    return x


def _mat(x, rows: int, cols: int, name: str) -> np.ndarray:
    """x as a writeable C-contiguous float64 rows x cols matrix (no copy when it is one already; as `_vec`)."""
    if x.__class__ is not np.ndarray or x.dtype is not _F8 or x.shape != (rows, cols) or not x.flags.carray:
        x = np.array(x, dtype=np.float64, order="C")
        if x.shape != (rows, cols):
            raise ValueError(f"{name} has shape {x.shape}; expected ({rows}, {cols}).")
    return x


def _shape(shape: str, nb: int, n: int) -> tuple[int, ...]:
    """A shape of the declarations of `buffers` and TERMS_OUT as numbers."""
    sizes = {"nb": nb, "nb + 1": nb + 1, "n": n, "N": 6 + n, "r": n - 6}
    return tuple(sizes[d] if d in sizes else int(d) for d in shape.split(" x "))


def _pack(parts: dict[str, np.ndarray], declared, nb: int, n: int, dtype) -> np.ndarray:
    """The arrays of `parts` flattened in the order of the declaration `declared` ((name, shape), ...)."""
    for name, shape in declared:
        if parts[name].shape != _shape(shape, nb, n):
            raise AssertionError(f"ffdrake.fast: {name} has shape {parts[name].shape}, declared {shape}")
    return np.concatenate([np.ravel(parts[name]) for name, _ in declared]).astype(dtype)


class FastModel:
    """A `dynamics.RobotModel` packed for the numba kernels, with its preallocated work arrays (see the module
    docstring). Methods mirror `dynamics.evaluate` and `controllers.estimate / pd_torque / decoupling_torque`."""

    def __init__(self, model: dy.RobotModel):
        self.model = model
        n, r = model.n, model.r
        nb = len(model.bodies) + 1
        N = 6 + n
        self.n, self.r, self.nb = n, r, nb
        parent = np.full(nb, -1, dtype=np.int64)
        joint = np.full(nb, -1, dtype=np.int64)
        for k, b in enumerate(model.bodies, start=1):
            if not 0 <= b.parent < k:
                raise ValueError(f"body {k} has parent {b.parent}: bodies must come after their parents.")
            parent[k] = b.parent
            joint[k] = -1 if b.joint is None else b.joint
        cols = np.zeros((nb, N), dtype=np.int64)
        ncol = np.zeros(nb, dtype=np.int64)
        for k in range(nb):
            c = list(range(6)) + [6 + j for j in range(n) if model._ancestors[k, j]]
            cols[k, :len(c)] = c
            ncol[k] = len(c)
        sq, red = dy._split_columns(n, model.redundant)
        body_of = np.zeros(N, dtype=np.int64)
        body_of[6 + joint[joint >= 0]] = np.nonzero(joint >= 0)[0]
        ints = {"parent": parent, "joint": joint, "ncol": ncol, "cols": cols, "split": np.concatenate([sq, red]),
                "body_of": body_of}
        mi = np.concatenate([[nb, n, r, model.ee_body], _pack(ints, MODEL_INTS, nb, n, np.int64)])
        eye = np.broadcast_to(np.eye(3), (nb, 3, 3))
        bodies = [None] + list(model.bodies)  # the base (body 0): identity frames
        floats = {
            "R_PF": eye.copy(), "R_MC": eye.copy(), "I_C": np.array([model.base_I_B] + [b.I_C for b in bodies[1:]]),
            "p_PF": np.array([np.zeros(3)] + [b.p_PF for b in bodies[1:]]),
            "axis_F": np.array([np.zeros(3)] + [b.axis_F for b in bodies[1:]]),
            "p_MC": np.array([np.zeros(3)] + [b.p_MC for b in bodies[1:]]),
            "com_C": np.array([model.base_com_B] + [b.com_C for b in bodies[1:]]),
            "mass": np.array([model.base_mass] + [b.mass for b in bodies[1:]], dtype=float),
            "R_CE": np.asarray(model.R_CE, dtype=float), "p_CE": np.asarray(model.p_CE, dtype=float),
        }
        for k, b in enumerate(model.bodies, start=1):
            floats["R_PF"][k], floats["R_MC"][k] = b.R_PF, b.R_MC
        mf = _pack(floats, MODEL_FLOATS, nb, n, np.float64)
        assert mi.size == model_int_length(nb, n) and mf.size == model_length(nb, n)
        nf, ni = work_lengths(nb, n)
        # the packed model and work arrays, in two arrays (the model first: buffers.split_arrays) for the lean
        # entries; as four views, the first arguments of every other kernel (systems._kernels)
        self._ints = np.concatenate([mi, np.zeros(ni, dtype=np.int64)])
        self._floats = np.concatenate([mf, np.zeros(nf)])
        self._mi, self._wi = self._ints[:mi.size], self._ints[mi.size:]
        self._mf, self._wf = self._floats[:mf.size], self._floats[mf.size:]
        self.kernel_args = (self._mi, self._mf, self._wf, self._wi)
        self._arrays = (self._ints, self._floats)
        self._check_work_layout()
        z1, z2 = np.zeros(0), np.zeros((0, 0))
        self._z1, self._z2 = z1, z2
        self._last = [None] * 8  # the arrays of the last call (_measurements, _gains)
        self._estimated = [None, None]  # h, v_n of the last estimate (kept alive: their identities are not reused)
        self._law_size = n + 6 + r
        self._terms_at, o = [], 0  # (name, first entry, last entry + 1, shape) of TERMS_OUT in `terms`' buffer
        for name, shape in TERMS_OUT:
            dims = _shape(shape, nb, n)
            self._terms_at.append((name, o, o + int(np.prod(dims)), dims))
            o += int(np.prod(dims))
        self._terms_size = o
        self._square_names = [name for name, shape in TERMS_OUT if shape == "N x N"]
        assert [name for name, _ in TERMS_OUT[:len(self._square_names)]] == self._square_names
        self._square_end = len(self._square_names) * N * N

    def _check_work_layout(self) -> None:
        """The kernels' views of the work arrays (buffers.work_views) are those the declarations describe, and
        buffers.split_arrays cuts the model's and work arrays where they are."""
        views, used = work_views(self._wf, self._wi, self.nb, self.n)
        declared = [(len(members), shape) for _, shape, members in WORK_GROUPS] + [(1, s) for _, s in WORK_INTS]
        offsets = {"f": 0, "i": 0}
        for (name, (count, shape)), view in zip(zip(Work._fields, declared), views):
            kind = "f" if view.dtype == np.float64 else "i"
            base = self._wf if kind == "f" else self._wi
            start = (view.__array_interface__["data"][0] - base.__array_interface__["data"][0]) // view.itemsize
            dims = _shape(shape, self.nb, self.n)
            if view.shape not in (dims, (count,) + dims) or start != offsets[kind]:
                raise AssertionError(f"ffdrake.fast: the work buffer {name} is not where buffers declares it")
            offsets[kind] += view.size
        if used != self._wf.size or offsets["i"] != self._wi.size:
            raise AssertionError("ffdrake.fast: the work layout and its length disagree")
        cuts = [(a.__array_interface__["data"][0], a.size) for a in split_arrays(self._ints, self._floats)]
        if cuts != [(a.__array_interface__["data"][0], a.size) for a in self.kernel_args]:
            raise AssertionError("ffdrake.fast: split_arrays does not cut the model's and work arrays where they are")

    # -- kinematics ---------------------------------------------------------------------------------------------

    def ee_pose_in_base(self, q) -> tuple[np.ndarray, np.ndarray]:
        """(R_BE, p_BE): the EE pose in the base frame (RobotModel.ee_pose_in_base)."""
        R, p = np.empty((3, 3)), np.empty(3)
        z1, z2 = self._z1, self._z2
        evaluate(MODE_EE_POSE, *self.kernel_args, _vec(q, self.n, "q"), z1, z1, z2, z1, R, p, z1, z1, z1, z2, z2,
                 z2, z1, z1, z1, z1, z1)
        return R, p

    def ee_state(self, R_TB, p_TB, q, v) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(R_TE, p_TE, nu_e = [v_e; w_e] in E) at the state (base pose X_TB, q, v = [v_b; w_b; qdot])."""
        R, p, nu = np.empty((3, 3)), np.empty(3), np.empty(6)
        z1, z2 = self._z1, self._z2
        evaluate(MODE_EE_STATE, *self.kernel_args, _vec(q, self.n, "q"), z1, _vec(v, 6 + self.n, "v"),
                 _mat(R_TB, 3, 3, "R_TB"), _vec(p_TB, 3, "p_TB"), R, p, nu, z1, z1, z2, z2, z2, z1, z1, z1, z1, z1)
        return R, p, nu

    def sigma_min(self, q) -> float:
        """sigma_min(Jhat_m(q)) (dynamics.sigma_min of dynamics.generalized_jacobian)."""
        z1, z2 = self._z1, self._z2
        q = _vec(q, self.n, "q")
        st, s = evaluate(MODE_SIGMA, *self.kernel_args, q, z1, z1, z2, z1, z2, z1, z1, z1, z1, z2, z2, z2, z1, z1,
                         z1, z1, z1)
        self.check_status(st, s, q)
        return float(s)

    # -- everything ---------------------------------------------------------------------------------------------

    def _terms(self, out: np.ndarray) -> dict[str, np.ndarray]:
        """The dict of `terms` from the kernel's output (views of out)."""
        N = 6 + self.n
        square = out[:self._square_end].reshape(-1, N, N)  # the N x N matrices first (TERMS_OUT), one reshape
        views = dict(zip(self._square_names, square))
        for name, a, b, shape in self._terms_at[len(self._square_names):]:
            views[name] = out[a:b].reshape(shape)
        TN, TNd = views["T_N"], views["T_N_dot"]
        return {**views, "J": TN[0:6], "J_dot": TNd[0:6], "L": TN[6:12], "L_dot": TNd[6:12], "T": TN[0:12],
                "N": TN[12:]}

    def terms(self, R_TB, p_TB, q, v) -> dict[str, np.ndarray]:
        """The matrices of `dynamics.evaluate` (same names and meaning): H, S, J, J_dot, L, L_dot, T, Jhat_m, Z, N,
        T_N, T_N_inv, T_N_inv_dot, M_N, C_N (and T_N_dot); new arrays (views into one new buffer). Raises
        SingularConfigurationError as evaluate does."""
        n = self.n
        z1, z2 = self._z1, self._z2
        q = _vec(q, n, "q")
        out = np.empty(self._terms_size)
        st, sig = evaluate(MODE_TERMS, *self.kernel_args, q, z1, _vec(v, 6 + n, "v"), _mat(R_TB, 3, 3, "R_TB"),
                           _vec(p_TB, 3, "p_TB"), z2, z1, z1, z1, z1, z2, z2, z2, z1, z1, z1, z1, out)
        self.check_status(st, sig, q)
        return self._terms(out)

    def joint_terms(self, q) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(T', R_BE, p_BE): T' = [J; H_top; N] (N x N: the EE Jacobian (3), the first six rows of H (2), N (23),
        all at q alone, the base at the identity) and the EE pose in B; new arrays. Raises
        SingularConfigurationError if the null-space inertia is singular."""
        n = self.n
        z1, z2 = self._z1, self._z2
        q = _vec(q, n, "q")
        out, R, p = np.empty((6 + n) * (6 + n)), np.empty((3, 3)), np.empty(3)
        st, sig = evaluate(MODE_JOINT_TERMS, *self.kernel_args, q, z1, z1, z2, z1, R, p, z1, z1, z1, z2, z2, z2, z1,
                           z1, z1, z1, out)
        self.check_status(st, sig, q)
        return out.reshape(6 + n, 6 + n), R, p

    def measured_terms(self, m: ctl.Measurements) -> dict[str, np.ndarray]:
        """`terms` at the state the measurements give (controllers.measured_terms): X_TB from q and the EE pose,
        the base twist from (48)."""
        q, qd, R, p, nu = self._measurements(m)
        z1, z2 = self._z1, self._z2
        out = np.empty(self._terms_size)
        st, sig = evaluate(MODE_MEASURED_TERMS, *self.kernel_args, q, qd, z1, z2, z1, R, p, nu, z1, z1, z2, z2, z2,
                           z1, z1, z1, z1, out)
        self.check_status(st, sig, q)
        return self._terms(out)

    def check_status(self, status: int, sigma: float, q: np.ndarray) -> None:
        """Raise as the reference path does for a kernel's status (nothing for OK): SingularConfigurationError
        worded by ffdrake.dynamics."""
        if status == OK:
            return
        raise self.error(status, sigma, q)

    def error(self, status: int, sigma: float, q: np.ndarray) -> dy.SingularConfigurationError:
        """The SingularConfigurationError of a kernel's status other than OK."""
        if status == SINGULAR_JHAT:
            return dy.rank_deficient_error(sigma, q)
        if status == SINGULAR_TS:
            return dy.singular_T_s_error(self.model.redundant, q)
        return dy.singular_matrix_error(SINGULAR_MATRIX[status], q)

    # -- estimator and control laws -----------------------------------------------------------------------------

    def _measurements(self, m: ctl.Measurements):
        """m's arrays as `_vec` / `_mat` give them; the arrays of the previous call are passed again without the
        checks when they are those very objects (their values are read anew; `_last` keeps them alive, so their
        identities are not reused)."""
        q, qd, R, p, nu = m.q, m.qdot, m.R_TE, m.p_TE, m.nu_e
        last = self._last
        if q is last[0] and qd is last[1] and R is last[2] and p is last[3] and nu is last[4]:
            return q, qd, R, p, nu
        n = self.n
        last[0:5] = _vec(q, n, "q"), _vec(qd, n, "qdot"), _mat(R, 3, 3, "R_TE"), _vec(p, 3, "p_TE"), _vec(nu, 6, "nu_e")
        return last[0], last[1], last[2], last[3], last[4]

    def _gains(self, gains: ctl.Gains, with_n: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(K, D, D_n) as `_mat` gives them (D_n with with_n, else empty), the previous call's again as
        `_measurements`."""
        K, D, Dn = gains.K, gains.D, gains.D_n if with_n else self._z2
        last = self._last
        if K is last[5] and D is last[6] and Dn is last[7]:
            return K, D, Dn
        r = self.r
        last[5:8] = _mat(K, 6, 6, "K"), _mat(D, 6, 6, "D"), _mat(Dn, r, r, "D_n") if with_n else Dn
        return last[5], last[6], last[7]

    def estimate(self, m: ctl.Measurements) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(h, v_n, nu_b) of (46)-(48) (controllers.estimate); new arrays (views into one new buffer). The terms it
        shares with the decoupling law stay in the work buffers for a `decoupling_torque` or `measured_terms` at
        the same measurements (fast.memo)."""
        q, qd, R, p, nu = self._measurements(m)
        r = self.r
        out = np.empty(12 + r)
        st, sig = estimate_into(*self._arrays, q, qd, R, p, nu, out)
        if st != OK:
            raise self.error(st, sig, q)
        est = self._estimated
        est[0], est[1] = out[:6], out[6:6 + r]
        return est[0], est[1], out[6 + r:]

    def pd_torque(self, m: ctl.Measurements, gains: ctl.Gains) -> np.ndarray:
        """The baseline (49) (controllers.pd_torque)."""
        q, qd, R, p, nu = self._measurements(m)
        K, D, _ = self._gains(gains, False)
        tau = np.empty(self.n)
        z1, z2 = self._z1, self._z2
        st, sig = law_into(MODE_PD, *self._arrays, q, qd, R, p, nu, z1, z1, K, D, z2, tau)
        self.check_status(st, sig, q)
        return tau

    def decoupling_torque(self, m: ctl.Measurements, h, v_n, gains: ctl.Gains) -> ctl.DecouplingOutput:
        """The momentum decoupling control (controllers.decoupling_torque); raises SingularConfigurationError as
        dynamics.evaluate does. tau, f_e, f_n: new arrays (views into one new buffer)."""
        q, qd, R, p, nu = self._measurements(m)
        K, D, Dn = self._gains(gains, True)
        est = self._estimated
        if h is not est[0] or v_n is not est[1]:  # (the estimator's own outputs need no check)
            h, v_n = _vec(h, 6, "h"), _vec(v_n, self.r, "v_n")
        n = self.n
        out = np.empty(self._law_size)
        st, sig = law_into(MODE_DECOUPLING, *self._arrays, q, qd, R, p, nu, h, v_n, K, D, Dn, out)
        if st != OK:
            raise self.error(st, sig, q)
        return ctl.DecouplingOutput(out[:n], out[n:n + 6], out[n + 6:], sig)
