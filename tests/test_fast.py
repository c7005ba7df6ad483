"""ffdrake.fast against the reference implementation (ffdrake.dynamics.evaluate, ffdrake.controllers.*).

Tolerance: every comparison is norm-wise, max|fast - ref| <= RTOL max|ref| with RTOL = 1e-10. Both sides evaluate
the same formulas in double precision with backward-stable dense kernels (LU with partial pivoting, Jacobi or
LAPACK SVD), differing only in the order of the sums and in how the linear systems are solved (the fast path solves
with one LU of T_N where the reference forms T^#, and applies C_N to vectors). Their difference is therefore
bounded by a small multiple of eps * kappa, kappa the condition number of the systems involved: T_s (footnote 3),
T_N, and the null-space inertia Z H Z^T. Measured over 300 random states of each model it stays below 3 eps kappa
(eps = 2.2e-16). The test states below are drawn with kappa <= 1e5 and sigma_min(Jhat_m) >= 0.05 (redrawn
otherwise), so the expected difference is <~ 1e-11 and 1e-10 leaves a margin of ten, while any error in a formula
(a sign, a frame, a missing term) shows as a relative difference of order one.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np
import pytest
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import DiagramBuilder

from ffdrake import controllers as ctl
from ffdrake import dynamics as dy
from ffdrake import fast, layouts, models
from ffdrake.plant import add_free_floating_plant, robot_model

RTOL = 1e-10
KAPPA_MAX = 1e5
SIGMA_MIN = 0.05
N_STATES = 3
Q0_DEG = np.array([0.0, 60.0, 0.0, -60.0, 0.0, 30.0, 0.0])  # the paper's q(0)
TERMS = ("H", "S", "J", "J_dot", "L", "L_dot", "T", "Jhat_m", "Z", "N", "T_N", "T_N_inv", "T_N_inv_dot", "M_N",
         "C_N")


def rel_err(a, b) -> float:
    """max|a - b| / max|b| (0 for empty arrays); shapes must agree."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert a.shape == b.shape, (a.shape, b.shape)
    if b.size == 0:
        return 0.0
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def assert_close(a, b, what: str) -> None:
    e = rel_err(a, b)
    assert e <= RTOL, f"{what}: relative difference {e:.2e} > {RTOL:g}"


@dataclass
class State:
    """A random state (base pose X_TB, q, v), the reference terms and the measurements built from them."""

    R: np.ndarray
    p: np.ndarray
    q: np.ndarray
    v: np.ndarray
    terms: dy.Terms
    m: ctl.Measurements


@dataclass
class Case:
    name: str
    model: dy.RobotModel
    fm: fast.FastModel
    states: list[State]
    gains: ctl.Gains
    rng: np.random.Generator


def q_paper(model: dy.RobotModel) -> np.ndarray:
    """The paper's q(0) for the 7-DoF arm; without joint 3 (welded) for the 6-DoF one; repeated for a chain."""
    q = np.deg2rad(Q0_DEG)
    if model.n == 6:
        return np.delete(q, 2)
    return np.resize(q, model.n)


def kappa(model: dy.RobotModel, t: dy.Terms) -> float:
    """max(cond T_s, cond T_N, cond Z H Z^T): the conditioning that bounds the fast/reference difference."""
    k = np.linalg.cond(t.T_N)
    if model.r:
        sq, _ = dy._split_columns(model.n, model.redundant)
        k = max(k, np.linalg.cond(t.T[:, sq]), np.linalg.cond(t.Z @ t.H @ t.Z.T))
    return float(k)


def draw_states(model: dy.RobotModel, rng: np.random.Generator, count: int) -> list[State]:
    """Realistic states: q(0) + N(0, 0.3 rad), a uniform random base orientation and a N(0, 1 m) position, base
    twist N(0, 0.05) (m/s, rad/s), joint rates N(0, 0.1 rad/s); redrawn unless well conditioned (see the top)."""
    out = []
    q0 = q_paper(model)
    n = model.n
    for _ in range(200):
        q = q0 + rng.normal(scale=0.3, size=n)
        quat = rng.normal(size=4)
        R = RotationMatrix(Quaternion(quat / np.linalg.norm(quat))).matrix()
        p = rng.normal(size=3)
        v = np.concatenate([rng.normal(scale=0.05, size=6), rng.normal(scale=0.1, size=n)])
        try:
            t = dy.evaluate(model, R, p, q, v)
        except dy.SingularConfigurationError:
            continue
        if dy.sigma_min(t.Jhat_m) < SIGMA_MIN or kappa(model, t) > KAPPA_MAX:
            continue
        kin = t.kin
        m = ctl.Measurements(q=q, qdot=v[6:].copy(), R_TE=kin.R_RE, p_TE=kin.p_RE, nu_e=t.J @ v)
        out.append(State(R, p, q, v, t, m))
        if len(out) == count:
            return out
    raise RuntimeError(f"only {len(out)} well-conditioned states found for the {model.n}-joint model")


def gains_for(r: int) -> ctl.Gains:
    """Gains of distinct diagonal entries (a transposed gain shows), D_n of size r."""
    return ctl.Gains(K=np.diag([300.0, 250.0, 200.0, 80.0, 60.0, 50.0]),
                     D=np.diag([150.0, 120.0, 100.0, 40.0, 30.0, 25.0]),
                     D_n=np.diag(np.linspace(5.0, 8.0, r)) if r else np.zeros((0, 0)))


def _chain_model(n: int) -> dy.RobotModel:
    ffp = add_free_floating_plant(DiagramBuilder(), model_text=models.chain_sdf(models.generated_chain(n)))
    return robot_model(ffp)


@pytest.fixture(scope="module", params=("free_floating_7dof", "free_floating_6dof", "chain_12"))
def case(request) -> Case:
    if request.param == "free_floating_7dof":
        model = request.getfixturevalue("robot7").model
    elif request.param == "free_floating_6dof":
        model = request.getfixturevalue("robot6").model
    else:
        model = _chain_model(12)
        assert model.n == 12 and model.redundant == (2, 3, 4, 5, 6, 7)
    rng = np.random.default_rng(20240611)
    return Case(request.param, model, fast.FastModel(model), draw_states(model, rng, N_STATES), gains_for(model.r),
                rng)


# ---------------------------------------------------------------------------------------------------------------


def test_terms_match_evaluate(case):
    r, N = case.model.r, 6 + case.model.n
    for s in case.states:
        f = case.fm.terms(s.R, s.p, s.q, s.v)
        assert set(TERMS) <= set(f)
        for name in TERMS:
            assert_close(f[name], getattr(s.terms, name), name)
        assert f["Z"].shape == f["N"].shape == (r, N)
        for name, sl in (("C_eh", np.s_[0:6, 6:12]), ("C_en", np.s_[0:6, 12:]), ("C_nh", np.s_[12:, 6:12]),
                         ("C_ne", np.s_[12:, 0:6])):  # the blocks the law uses, each on its own scale
            assert_close(f["C_N"][sl], s.terms.C_N[sl], name)


def test_ee_state_pose_and_sigma_min(case):
    model, fm = case.model, case.fm
    for s in case.states:
        R_TE, p_TE, nu_e = fm.ee_state(s.R, s.p, s.q, s.v)
        assert_close(R_TE, s.terms.kin.R_RE, "R_TE")
        assert_close(p_TE, s.terms.kin.p_RE, "p_TE")
        assert_close(nu_e, s.terms.J @ s.v, "nu_e")
        R_BE, p_BE = fm.ee_pose_in_base(s.q)
        R_ref, p_ref = model.ee_pose_in_base(s.q)
        assert_close(R_BE, R_ref, "R_BE")
        assert_close(p_BE, p_ref, "p_BE")
        assert_close(fm.sigma_min(s.q), dy.sigma_min(s.terms.Jhat_m), "sigma_min")


def test_estimate(case):
    for s in case.states:
        h, v_n, nu_b = case.fm.estimate(s.m)
        h_ref, v_n_ref, nu_b_ref = ctl.estimate(case.model, s.m)
        assert_close(h, h_ref, "h")
        assert_close(v_n, v_n_ref, "v_n")
        assert_close(nu_b, nu_b_ref, "nu_b")
        assert v_n.shape == (case.model.r,)
        # and the estimates are the true values (exact measurements): nu_b, h = L v, v_n = N v
        assert_close(nu_b, s.v[:6], "nu_b (true)")
        assert_close(h, s.terms.L @ s.v, "h (true)")
        assert_close(v_n, s.terms.N @ s.v, "v_n (true)")


def test_pd_torque(case):
    for s in case.states:
        assert_close(case.fm.pd_torque(s.m, case.gains), ctl.pd_torque(case.model, s.m, case.gains), "tau (PD)")


def test_decoupling_torque(case):
    r = case.model.r
    for s in case.states:
        h, v_n, _ = ctl.estimate(case.model, s.m)
        # the estimated (true) momentum, and arbitrary h, v_n so that every C_N block counts
        for h_in, v_n_in in ((h, v_n), (case.rng.normal(scale=50.0, size=6), case.rng.normal(scale=0.2, size=r))):
            out = case.fm.decoupling_torque(s.m, h_in, v_n_in, case.gains)
            ref = ctl.decoupling_torque(case.model, s.m, h_in, v_n_in, case.gains)
            assert_close(out.tau, ref.tau, "tau")
            assert_close(out.f_e, ref.f_e, "f_e")
            assert_close(out.f_n, ref.f_n, "f_n")
            assert out.f_n.shape == (r,)
            assert_close(out.sigma_min, ref.sigma_min, "sigma_min")


def test_truth_kernel(case):
    """The truth monitor's compiled evaluation (packed_into, MODE_TRUTH; T = W here) against L v, N v, J v, the EE
    pose error, the rotation vector of R_TE, the base quaternion and sigma_min of the reference; the entries of the
    roll-pitch-yaw (which the monitor fills with pydrake) are left alone."""
    from ffdrake.plant import PaperState, paper_state_to_vector
    from ffdrake.systems import _kernels as kern
    fm, n, r = case.fm, case.model.n, case.model.r
    state, signals = layouts.plant_state(n), layouts.truth(r)
    for s in case.states:
        t = s.terms
        x = paper_state_to_vector(PaperState(R_WB=s.R, p_WB=s.p, nu_b=s.v[:6], q=s.q, qdot=s.v[6:]))
        y = np.full(signals.size, np.nan)
        st, sig = kern.packed_into(*kern.packed_arguments(fast.MODE_TRUTH, fm.kernel_args, n, state, signals,
                                                          X_WT=RigidTransform()), x, y)
        got = signals.unpack(y)
        assert st == fast.OK and sig == got["sigma_min"][0]
        aa = RotationMatrix(t.kin.R_RE).ToAngleAxis()
        for name, b in (("ee_position_error", t.kin.p_RE), ("ee_position_error_norm", [np.linalg.norm(t.kin.p_RE)]),
                        ("ee_orientation_error", aa.axis() * aa.angle()), ("base_position", s.p),
                        ("base_quaternion", RotationMatrix(s.R).ToQuaternion().wxyz()), ("h_true", t.L @ s.v),
                        ("v_n_true", t.N @ s.v), ("sigma_min", [dy.sigma_min(t.Jhat_m)]), ("nu_e_true", t.J @ s.v)):
            assert_close(got[name], b, name)
        assert np.all(np.isnan(got["base_rpy"]))


def test_packed_system_kernels_equal_the_methods(case):
    """systems._kernels.packed_into, as the systems call it on their packed input port, gives what the FastModel
    methods give (the same kernel on the same numbers: bit for bit; the camera reads Drake's state vector, whose
    quaternion round trip costs rounding only), so its offsets into u and y are right."""
    from ffdrake.plant import PaperState, paper_state_to_vector
    from ffdrake.systems import _kernels as kern
    from ffdrake.systems.common import pose_to_port
    fm, n, r, g = case.fm, case.model.n, case.model.r, case.gains
    meas, est, law = layouts.measurements(n), layouts.estimator_outputs(r), layouts.law_outputs(n, r)
    for s in case.states:
        m = s.m
        u = np.concatenate([m.q, m.qdot, pose_to_port(m.R_TE, m.p_TE), m.nu_e])
        y = np.full(est.size, np.nan)
        args = kern.packed_arguments(fast.MODE_ESTIMATE, fm.kernel_args, n, meas, est)
        assert kern.packed_into(*args, u, y)[0] == fast.OK
        np.testing.assert_array_equal(y, np.concatenate(fm.estimate(m)))
        y = np.full(n, np.nan)
        kern.packed_into(*kern.packed_arguments(fast.MODE_PD, fm.kernel_args, n, meas, layouts.pd_outputs(n), K=g.K,
                                                D=g.D), u, y)
        np.testing.assert_array_equal(y, fm.pd_torque(m, g))
        h, v_n = case.rng.normal(scale=50.0, size=6), case.rng.normal(scale=0.2, size=r)
        y = np.full(law.size, np.nan)
        kern.packed_into(*kern.packed_arguments(fast.MODE_DECOUPLING, fm.kernel_args, n, layouts.law_inputs(n, r),
                                                law, K=g.K, D=g.D, Dn=g.D_n), np.concatenate([u, h, v_n]), y)
        out = fm.decoupling_torque(m, h, v_n, g)
        np.testing.assert_array_equal(y, np.concatenate([out.tau, out.f_e, out.f_n, [out.sigma_min]]))
        x = paper_state_to_vector(PaperState(R_WB=s.R, p_WB=s.p, nu_b=s.v[:6], q=s.q, qdot=s.v[6:]))
        y = np.full(layouts.CAMERA.size, np.nan)
        kern.packed_into(*kern.packed_arguments(fast.MODE_EE_STATE, fm.kernel_args, n, layouts.plant_state(n),
                                                layouts.CAMERA, X_WT=RigidTransform()), x, y)
        R_TE, p_TE, nu_e = fm.ee_state(s.R, s.p, s.q, s.v)
        assert_close(y, np.concatenate([pose_to_port(R_TE, p_TE), nu_e]), "camera")


def test_measured_terms_match_the_reference(case):
    """FastModel.measured_terms (X_TB from the EE pose and q, nu_b from (48), in one compiled call) against
    controllers.measured_terms, and against the terms at the true state (exact measurements)."""
    for s in case.states:
        f = case.fm.measured_terms(s.m)
        ref = ctl.measured_terms(case.model, s.m)
        for name in TERMS:
            assert_close(f[name], getattr(ref, name), name)
            assert_close(f[name], getattr(s.terms, name), f"{name} (true state)")


def test_calls_carry_no_state(case):
    """Every call is self-contained: results do not depend on what was computed before (shared work arrays)."""
    fm, a, b = case.fm, case.states[0], case.states[1]
    first = fm.terms(a.R, a.p, a.q, a.v)
    dec = fm.decoupling_torque(a.m, *fm.estimate(a.m)[:2], case.gains)
    fm.terms(b.R, b.p, b.q, b.v)
    fm.decoupling_torque(b.m, *fm.estimate(b.m)[:2], case.gains)
    fm.pd_torque(b.m, case.gains)
    again = fm.terms(a.R, a.p, a.q, a.v)
    for name in TERMS:
        np.testing.assert_array_equal(again[name], first[name])
    np.testing.assert_array_equal(fm.decoupling_torque(a.m, *fm.estimate(a.m)[:2], case.gains).tau, dec.tau)


# ---------------------------------------------------------------------------------------------------------------
# Singular configurations and input errors, on the 7-DoF robot.


@pytest.fixture(scope="module")
def fm7(robot7) -> fast.FastModel:
    return fast.FastModel(robot7.model)


def measure(model, R, p, q, v) -> ctl.Measurements:
    """The exact measurements at the state (X_TB = (R, p), q, v)."""
    kin = model.kinematics(R, p, q, v)
    return ctl.Measurements(q=q, qdot=v[6:], R_TE=kin.R_RE, p_TE=kin.p_RE, nu_e=dy.ee_jacobian(kin) @ v)


def _without_sigma(message: str) -> str:
    """A singular-configuration message with the value of sigma_min masked (the compiled Jacobi and LAPACK's SVD
    give different round-off at a rank-deficient Jhat_m, ~1e-17)."""
    return re.sub(r"sigma_min\(Jhat_m\) = \S+ <=", "sigma_min(Jhat_m) = ... <=", message)


def test_singular_generalized_jacobian_raises_as_reference(robot7, fm7):
    """At the stretched arm both paths raise SingularConfigurationError with the same message (what, q, what to
    do; sigma_min's round-off aside)."""
    model = robot7.model
    q, v = np.zeros(7), np.full(13, 0.05)  # the stretched arm
    R, p = np.eye(3), np.array([0.1, -0.2, 0.3])
    with pytest.raises(dy.SingularConfigurationError) as ref:
        dy.evaluate(model, R, p, q, v)
    with pytest.raises(dy.SingularConfigurationError) as got:
        fm7.terms(R, p, q, v)
    assert "sigma_min(Jhat_m)" in str(ref.value) and "q = [0.0, 0.0" in str(ref.value)
    assert _without_sigma(str(got.value)) == _without_sigma(str(ref.value))
    m = measure(model, R, p, q, v)
    gains = ctl.Gains.diagonal(100.0, 50.0, 40.0, 20.0, 5.0, 1)
    with pytest.raises(dy.SingularConfigurationError) as ref:
        ctl.decoupling_torque(model, m, np.zeros(6), np.zeros(1), gains)
    with pytest.raises(dy.SingularConfigurationError) as got:
        fm7.decoupling_torque(m, np.zeros(6), np.zeros(1), gains)
    assert _without_sigma(str(got.value)) == _without_sigma(str(ref.value))
    assert fm7.sigma_min(q) < 1e-12
    assert_close(fm7.pd_torque(m, gains), ctl.pd_torque(model, m, gains), "tau (PD) at a singularity")


def test_T_s_condition_check_matches_reference(robot7, fm7, T_s_zero):
    """Near a zero of det T_s (along q_6 from q(0)) the fast path raises exactly where evaluate does (cond_2(T_s) >
    1e12), through its Frobenius bound and, above 1e12, its Jacobi cond_2."""
    model = robot7.model
    R, p, v, at, T_s, root = T_s_zero.R, T_s_zero.p, T_s_zero.v, T_s_zero.at, T_s_zero.T_s, T_s_zero.root
    decisions = []
    for d in (0.0, 1e-13, 1e-12, 1e-11, 1e-10, 3e-10, 1e-9, 3e-9, 1e-8, 1e-7, 1e-6):
        for x in (root + d, root - d):
            c = np.linalg.cond(T_s(x))
            if 0.5e12 < c < 2e12:
                continue  # within round-off of the threshold
            try:
                dy.evaluate(model, R, p, at(x), v)
                ref_raises = None
            except dy.SingularConfigurationError as e:
                ref_raises = str(e)
            try:
                fm7.terms(R, p, at(x), v)
                fast_raises = None
            except dy.SingularConfigurationError as e:
                fast_raises = str(e)
            assert fast_raises == ref_raises, (x - root, c)  # the same message (T_s, q, what to do), or none
            assert (ref_raises is not None) == (c > 1e12), (x - root, c)
            decisions.append(ref_raises is not None)
    assert any(decisions) and not all(decisions)


def test_input_shapes_are_checked(robot7, fm7):
    s = np.zeros(3)
    with pytest.raises(ValueError, match="q has shape"):
        fm7.terms(np.eye(3), s, np.zeros(6), np.zeros(13))
    with pytest.raises(ValueError, match="v has shape"):
        fm7.ee_state(np.eye(3), s, np.zeros(7), np.zeros(12))
    m = ctl.Measurements(q=np.zeros(7), qdot=np.zeros(7), R_TE=np.eye(3), p_TE=s, nu_e=np.zeros(5))
    with pytest.raises(ValueError, match="nu_e has shape"):
        fm7.estimate(m)
    # lists and integer arrays are converted
    R, p = fm7.ee_pose_in_base(list(np.deg2rad(Q0_DEG)))
    assert_close(R, robot7.model.ee_pose_in_base(np.deg2rad(Q0_DEG))[0], "R_BE from a list")


def test_one_compiled_kernel_serves_every_model(case):
    """n and r are data: one specialization of the numba entry point for every model and every method."""
    s = case.states[0]
    case.fm.sigma_min(s.q)
    case.fm.terms(s.R, s.p, s.q, s.v)
    assert len(fast.evaluate.signatures) == 1


def test_clear_stale_caches_deletes_every_kernel_modules_cache_on_any_edit(tmp_path):
    """Numba checks a cache entry against its own module file only: an edit of one kernel module must make every
    module that calls it recompile, so their cache files go (those of other modules stay), and a second call with
    nothing edited deletes nothing."""
    files = [tmp_path / f"m{i}.py" for i in range(3)]
    cache = tmp_path / "__pycache__"
    cache.mkdir()
    for f in files:
        f.write_text("x = 1\n")
    digest = cache / "digest"

    def populate():
        for f in files + [tmp_path / "other.py"]:
            (cache / f"{f.stem}.g-1.py311.nbi").write_text("")
            (cache / f"{f.stem}.g-1.py311.1.nbc").write_text("")

    populate()
    assert fast.clear_stale_caches(files, digest)
    assert sorted(p.name for p in cache.iterdir()) == ["digest", "other.g-1.py311.1.nbc", "other.g-1.py311.nbi"]
    populate()
    assert not fast.clear_stale_caches(files, digest)
    assert len(list(cache.iterdir())) == 9
    files[1].write_text("x = 2\n")
    assert fast.clear_stale_caches(files, digest)
    assert len(list(cache.iterdir())) == 3


def test_read_only_inputs_do_not_compile_the_entry_point_again(case):
    """A port's value is a read-only array; numba types it apart, so FastModel copies it (one specialization)."""
    s = case.states[0]
    q, v = s.q.copy(), s.v.copy()
    q.flags.writeable = v.flags.writeable = False
    case.fm.terms(s.R, s.p, q, v)
    case.fm.sigma_min(q)
    assert len(fast.evaluate.signatures) == 1
