"""The memo of the estimator's terms (ffdrake.fast.memo): a FastModel's results never depend on the calls before it,
bit for bit, whatever the sequence of modes and inputs; the estimator keeps its behaviour at singular points; the
Drake systems of one robot model give the estimator and the law one workspace."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RotationMatrix

from ffdrake import controllers as ctl
from ffdrake import dynamics as dy
from ffdrake import fast
from ffdrake.benchmark import SCENARIO
from ffdrake.fast.buffers import work_views
from ffdrake.scenario import build_diagram, load_scenario, scenario_gains
from ffdrake.systems import pose_from_port
from test_fast import _chain_model, gains_for, measure, q_paper

STEPS = 160
FIELDS = ("q", "qdot", "R_TE", "p_TE", "nu_e")


def memo_set(fm: fast.FastModel) -> bool:
    """Whether fm's work buffers hold the estimator's terms for the next call (the memo's flag)."""
    return bool(work_views(fm._wf, fm._wi, fm.nb, fm.n)[0].memo[0])


def draw_state(model: dy.RobotModel, rng: np.random.Generator):
    """(R, p, q, v) near the paper's q(0), unconditioned (some are singular: their errors are compared too)."""
    n = model.n
    quat = rng.normal(size=4)
    R = RotationMatrix(Quaternion(quat / np.linalg.norm(quat))).matrix()
    q = q_paper(model) + rng.normal(scale=0.3, size=n)
    v = np.concatenate([rng.normal(scale=0.05, size=6), rng.normal(scale=0.1, size=n)])
    return R, rng.normal(size=3), q, v


def _flat(result) -> list:
    """A method's result as a list of arrays and floats."""
    if isinstance(result, ctl.DecouplingOutput):
        return [result.tau, result.f_e, result.f_n, result.sigma_min]
    if isinstance(result, dict):
        return [result[k] for k in sorted(result)]
    if isinstance(result, tuple):
        return list(result)
    return [result]


def call(fm: fast.FastModel, op: str, state, m: ctl.Measurements, hv, gains: ctl.Gains):
    """The result of one method (flattened), or ("raises", message)."""
    R, p, q, v = state
    try:
        if op == "estimate":
            return _flat(fm.estimate(m))
        if op == "decoupling":
            return _flat(fm.decoupling_torque(m, hv[0], hv[1], gains))
        if op == "measured_terms":
            return _flat(fm.measured_terms(m))
        if op == "pd":
            return _flat(fm.pd_torque(m, gains))
        if op == "sigma":
            return _flat(fm.sigma_min(m.q))
        if op == "terms":
            return _flat(fm.terms(R, p, q, v))
        if op == "ee_state":
            return _flat(fm.ee_state(R, p, q, v))
        if op == "joint_terms":
            return _flat(fm.joint_terms(q))
        return _flat(fm.ee_pose_in_base(q))
    except dy.SingularConfigurationError as e:
        return ["raises", str(e)]


def _nudge(x: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A copy of x with one entry moved to the next float (a change of one bit of the inputs)."""
    y = np.array(x, dtype=float)
    i = np.unravel_index(rng.integers(y.size), y.shape)
    y[i] = np.nextafter(y[i], np.inf)
    return y


def variant(model, m: ctl.Measurements, state, rng: np.random.Generator, pool):
    """The next call's inputs from the last: the same arrays, equal copies, one measurement changed by one bit
    (q, qdot, R_TE, p_TE or nu_e), qdot redrawn at the same q, or another state of the pool."""
    kind = rng.choice(["same", "copy", "q", "qdot", "R_TE", "p_TE", "nu_e", "new_qdot", "other"],
                      p=[0.3, 0.15, 0.05, 0.05, 0.1, 0.1, 0.1, 0.05, 0.1])
    if kind == "same":
        return m, state
    if kind == "other":
        state = pool[rng.integers(len(pool))]
        return measure(model, *state), state
    fields = {"q": m.q.copy(), "qdot": m.qdot.copy(), "R_TE": m.R_TE.copy(), "p_TE": m.p_TE.copy(),
              "nu_e": m.nu_e.copy()}
    if kind == "new_qdot":
        fields["qdot"] = rng.normal(scale=0.1, size=model.n)
    elif kind != "copy":
        fields[kind] = _nudge(fields[kind], rng)
    R, p, q, v = state
    return ctl.Measurements(**fields), (R, p, fields["q"], v)


@pytest.fixture(scope="module", params=("free_floating_7dof", "free_floating_6dof", "chain_12"))
def model(request) -> dy.RobotModel:
    if request.param == "chain_12":
        return _chain_model(12)
    return request.getfixturevalue("robot7" if request.param == "free_floating_7dof" else "robot6").model


def test_results_never_depend_on_the_calls_before(model):
    """Seeded random sequences of calls on one FastModel, alternating the modes (the estimator, the laws, the
    terms, sigma_min, the EE state and pose) and their inputs (the same, equal copies, one bit of one measurement
    changed, another state): each result (or error) equals, bit for bit, a fresh FastModel's at the same inputs.
    The estimator sets the memo (unless it raises), every other call clears it, and the law or the measured
    terms follow an estimate often, at the same measurements (the memo is used) or one bit away."""
    rng = np.random.default_rng(20260611 + model.n)
    gains = gains_for(model.r)
    pool = [draw_state(model, rng) for _ in range(4)]
    if model.n == 7:
        pool.append((np.eye(3), np.array([0.1, -0.2, 0.3]), np.zeros(7), np.full(13, 0.05)))  # the stretched arm
    fm = fast.FastModel(model)
    ops = ["estimate", "decoupling", "measured_terms", "pd", "sigma", "terms", "ee_state", "joint_terms", "ee_pose"]
    weights = np.array([6, 6, 2, 1, 1, 1, 1, 1, 1], dtype=float)
    state = pool[0]
    m = measure(model, *state)
    hv = (np.zeros(6), np.zeros(model.r))
    estimated = None  # the measurements of the previous call if it was an estimate that set the memo
    used = 0
    for _ in range(STEPS):
        m, state = variant(model, m, state, rng, pool)
        op = rng.choice(ops, p=weights / weights.sum())
        if estimated is not None and rng.random() < 0.7:  # a law after the estimator, at inputs equal or one bit off
            op = rng.choice(["decoupling", "measured_terms"], p=[0.75, 0.25])
        got = call(fm, op, state, m, hv, gains)
        want = call(fast.FastModel(model), op, state, m, hv, gains)
        assert len(got) == len(want), (op, got, want)
        for a, b in zip(got, want):
            if isinstance(a, str):
                assert a == b, op
            else:
                np.testing.assert_array_equal(a, b, err_msg=op)
        ok = not isinstance(got[0], str)
        assert memo_set(fm) == (op == "estimate" and ok), op
        if op == "estimate" and ok:
            hv = (got[0], got[1])
        if op in ("decoupling", "measured_terms") and estimated is not None and all(
                np.array_equal(getattr(m, f), getattr(estimated, f)) for f in FIELDS):
            used += 1
        estimated = m if op == "estimate" and ok else None
    assert used >= 10


def test_estimator_at_a_singular_generalized_jacobian(robot7):
    """At the stretched arm (Jhat_m rank deficient, and T_s with it: cond_2 ~ 6e18) the estimator raises nothing,
    h and nu_b agree with the reference (v_n = N v is determined only to ~eps cond_2(T_s) there: finite, and a
    fresh FastModel's bit for bit); the decoupling law after it raises as a fresh FastModel's does (sigma_min's
    error, checked before cond_2(T_s)), and leaves no memo."""
    model = robot7.model
    m = measure(model, np.eye(3), np.array([0.1, -0.2, 0.3]), np.zeros(7), np.full(13, 0.05))
    fm = fast.FastModel(model)
    h, v_n, nu_b = fm.estimate(m)
    h_ref, _, nu_b_ref = ctl.estimate(model, m)
    for got, ref in ((h, h_ref), (nu_b, nu_b_ref)):
        assert np.max(np.abs(got - ref)) <= 1e-10 * np.max(np.abs(ref))
    assert np.all(np.isfinite(v_n))
    for got, fresh in zip((h, v_n, nu_b), fast.FastModel(model).estimate(m)):
        np.testing.assert_array_equal(got, fresh)
    assert memo_set(fm)
    gains = gains_for(1)
    with pytest.raises(dy.SingularConfigurationError) as got:
        fm.decoupling_torque(m, h, v_n, gains)
    with pytest.raises(dy.SingularConfigurationError) as fresh:
        fast.FastModel(model).decoupling_torque(m, h, v_n, gains)
    assert str(got.value) == str(fresh.value) and "sigma_min(Jhat_m)" in str(got.value)
    assert not memo_set(fm)


def test_estimator_at_an_ill_conditioned_T_s(robot7, T_s_zero):
    """Where cond_2(T_s) > 1e12 (on det T_s = 0 along q_6 from q(0)) the estimator raises nothing and gives what a
    fresh FastModel gives, bit for bit; the law after it raises SINGULAR_TS's error as the reference does."""
    model = robot7.model
    R, p, v = T_s_zero.R, T_s_zero.p, T_s_zero.v
    m = measure(model, R, p, T_s_zero.at(T_s_zero.root), v)
    gains = gains_for(1)
    with pytest.raises(dy.SingularConfigurationError) as ref:
        ctl.decoupling_torque(model, m, *ctl.estimate(model, m)[:2], gains)
    assert "T_s" in str(ref.value)
    fm = fast.FastModel(model)
    est = fm.estimate(m)
    for got, fresh in zip(est, fast.FastModel(model).estimate(m)):
        assert np.all(np.isfinite(got))
        np.testing.assert_array_equal(got, fresh)
    with pytest.raises(dy.SingularConfigurationError) as got:
        fm.decoupling_torque(m, est[0], est[1], gains)
    assert str(got.value) == str(ref.value)
    assert not memo_set(fm)


def test_diagram_gives_the_estimator_and_the_law_one_workspace():
    """In the paper's Diagram the estimator and the decoupling law run on one FastModel; the estimator's
    evaluation leaves its terms, the law's uses them, and tau equals a fresh FastModel's bit for bit."""
    scenario = load_scenario(SCENARIO)
    assert scenario.controller == "decoupling"
    st = build_diagram(scenario)
    systems = {s.get_name(): s for s in st.diagram.GetSystems()}
    est, ctrl = systems["estimator"], systems["controller"]
    assert est.workspace is not None and est.workspace is ctrl.workspace
    assert ctrl.workspace.model is st.controller_model
    ctx = st.diagram.CreateDefaultContext()
    ctx.SetContinuousState(st.x0)
    if "state_sampler" in systems:  # the plant state held at the control rate
        systems["state_sampler"].GetMyMutableContextFromRoot(ctx).SetDiscreteState(0, st.x0)
    cc = ctrl.GetMyContextFromRoot(ctx)
    inputs = {name: ctrl.GetInputPort(name).Eval(cc) for name in ("q", "qdot", "ee_pose", "ee_twist", "h", "v_n")}
    assert memo_set(ctrl.workspace)  # the estimator's evaluation (for h, v_n) left its terms
    tau = ctrl.GetOutputPort("tau").Eval(cc)
    assert not memo_set(ctrl.workspace)
    R_TE, p_TE = pose_from_port(inputs["ee_pose"])
    m = ctl.Measurements(q=inputs["q"], qdot=inputs["qdot"], R_TE=np.ascontiguousarray(R_TE), p_TE=p_TE,
                         nu_e=inputs["ee_twist"])
    fm = fast.FastModel(st.controller_model)
    h, v_n, _ = fm.estimate(m)
    np.testing.assert_array_equal(inputs["h"], h)
    np.testing.assert_array_equal(inputs["v_n"], v_n)
    gains = scenario_gains(scenario, st.controller_model.r)
    np.testing.assert_array_equal(tau, fast.FastModel(st.controller_model).decoupling_torque(m, h, v_n, gains).tau)
