"""The Pinocchio peer of the decoupling law (ffdrake.pinocchio_peer) against ffdrake's numpy reference.

Tolerance: max|peer - ref| <= RTOL max|ref| with RTOL = 1e-10. Pinocchio's recursive algorithms and ffdrake's
body-wise sums compute the same matrices in double precision in different orders; the law then solves with the
same conditioning on both sides (T_s, T_N, Z H Z^T; the random states have sigma_min(Jhat_m) > 0.05 and cond(T_s) <=
1e6, tests/conftest.py). Measured differences are ~1e-15 for the terms and <~ 1e-14 for the torque, so 1e-10 leaves
a wide margin, while a wrong frame, sign or missing term shows as a difference of order one.

Skipped where Pinocchio is not installed (the optional extra ffdrake[pinocchio]).
"""

from __future__ import annotations

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio", reason="Pinocchio is not installed (pip install 'ffdrake[pinocchio]')")

from ffdrake import controllers as ctl  # noqa: E402
from ffdrake import dynamics as dy  # noqa: E402
from ffdrake import pinocchio_peer as pp  # noqa: E402
from ffdrake.benchmark import time_call  # noqa: E402
from ffdrake.errors import UsageError  # noqa: E402
from ffdrake.fast import FastModel  # noqa: E402
from ffdrake.plant import X_TB_from_world  # noqa: E402
from ffdrake.scenario import load_scenario, scenario_start  # noqa: E402

RTOL = 1e-10
N_STATES = 3
GAINS = dict(K_t=165.0, K_r=20.0, D_t=175.0, D_r=20.0, D_n=40.0)  # the paper's (paper_sec7.yaml)


def assert_close(a, b, what: str, rtol: float = RTOL) -> None:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert a.shape == b.shape, (what, a.shape, b.shape)
    if b.size:
        e = float(np.max(np.abs(a - b)) / np.max(np.abs(b)))
        assert e <= rtol, f"{what}: relative difference {e:.2e} > {rtol:g}"


@pytest.fixture(scope="module")
def peers(robot7, robot6) -> dict:
    """One PinocchioPeer per packaged robot (by name)."""
    return {r.name: pp.PinocchioPeer(r.model) for r in (robot7, robot6)}


def measured(model: dy.RobotModel, R_TB, p_TB, q, v) -> tuple[dy.Terms, ctl.Measurements]:
    """ffdrake's terms at the state and the measurements a robot would have there."""
    t = dy.evaluate(model, R_TB, p_TB, q, v)
    return t, ctl.Measurements(q=q, qdot=v[6:], R_TE=t.kin.R_RE, p_TE=t.kin.p_RE, nu_e=t.J @ v)


def states(draw, model: dy.RobotModel):
    """N_STATES random states: (ffdrake's terms, the measurements, h, v_n) with h, v_n the true L v, N v."""
    for _ in range(N_STATES):
        R, p, q, v = draw.state(model)
        t, m = measured(model, R, p, q, v)
        yield t, m, t.L @ v, t.N @ v


@pytest.fixture(scope="module")
def paper():
    """The paper's initial state (paper_sec7): its peer, measurements, the estimator's h and v_n, its gains."""
    s = load_scenario("paper_sec7")
    st = scenario_start(s)
    model, x0 = st.controller_model, st.x0
    R_TB, p_TB = X_TB_from_world(st.X_WT, x0.R_WB, x0.p_WB)
    _, m = measured(model, R_TB, p_TB, x0.q, x0.v)
    h, v_n, _ = ctl.estimate(model, m)
    return pp.PinocchioPeer(model), m, h, v_n, st.gains


def test_terms_equal_ffdrake(robot, peers, draw):
    """(a) H (2), J and J_dot (3), L and L_dot (7), the momentum h = L v, the EE pose and both Coriolis
    factorizations from Pinocchio equal ffdrake's (dynamics.evaluate) at random states and base poses."""
    peer = peers[robot.name]
    for _ in range(N_STATES):
        R, p, q, v = draw.state(robot.model)
        ref = dy.evaluate(robot.model, R, p, q, v)
        for coriolis in pp.CORIOLIS:
            t = peer.terms(R, p, q, v, coriolis=coriolis)
            for name in ("H", "S", "J", "J_dot", "L", "L_dot"):
                assert_close(getattr(t, name), getattr(ref, name), f"{robot.name} {coriolis} {name}")
            assert_close(t.L @ v, ref.L @ v, f"{robot.name} h = L v")
            assert_close(t.H[:6] @ v, dy.base_momentum(ref.H, v), f"{robot.name} h_b (4)")
            assert_close(np.hstack([t.R_TE, t.p_TE[:, None]]), np.hstack([ref.kin.R_RE, ref.kin.p_RE[:, None]]),
                         f"{robot.name} X_TE")


def test_law_equals_reference(robot, peers, draw):
    """(b) With ffdrake's factorization the peer's law (26), (29), (30) equals controllers.decoupling_torque."""
    gains = ctl.Gains.diagonal(**GAINS, r=robot.model.r)
    for t, m, h, v_n in states(draw, robot.model):
        ref = ctl.decoupling_torque(robot.model, m, h, v_n, gains)
        out = peers[robot.name].decoupling_torque(m, h, v_n, gains, coriolis="ffdrake")
        for name in ("tau", "f_e", "f_n"):
            assert_close(getattr(out, name), getattr(ref, name), f"{robot.name} {name}")
        assert out.sigma_min == pytest.approx(ref.sigma_min, rel=RTOL)


def expected_difference(t: dy.Terms, dS: np.ndarray, m: ctl.Measurements, h, v_n) -> np.ndarray:
    """What S -> S + dS changes in the law, from (24b), (26) and (29) (H_dot = S + S^T and so N_dot unchanged):
    dC_N = T_N^{-T} dS T_N^{-1}, dtau = Jhat_m^T (dC_eh h + dC_en v_n) + Nhat^T (dC_nh h + dC_ne nu_e)."""
    b = dy.named_blocks(t.T_N_inv.T @ dS @ t.T_N_inv, t.r, "C")
    d_tau = t.Jhat_m.T @ (b["C_eh"] @ h)
    if t.r:
        d_tau += t.Jhat_m.T @ (b["C_en"] @ v_n) + t.N[:, 6:].T @ (b["C_nh"] @ h + b["C_ne"] @ m.nu_e)
    return d_tau


def test_law_follows_the_factorization(robot, peers, draw):
    """The law depends on S itself: S + K with K skew-symmetric and K v = 0 (the same S v and H_dot = S + S^T)
    changes the torque by exactly the expected difference, which is far from zero."""
    peer = peers[robot.name]
    gains = ctl.Gains.diagonal(**GAINS, r=robot.model.r)
    for t, m, h, v_n in states(draw, robot.model):
        v = t.kin.v
        a, b = (w - (w @ v) / (v @ v) * v for w in draw.rng.normal(size=(2, v.size)))  # both orthogonal to v
        K = 0.1 * np.linalg.norm(t.S) / (np.linalg.norm(a) * np.linalg.norm(b)) * (np.outer(a, b) - np.outer(b, a))
        pt = peer.terms(t.kin.R[0], t.kin.p[0], m.q, v, coriolis="ffdrake")
        tau = pp.decoupling_from_terms(pp.transformed(pt, pt.S, robot.model.redundant, m.q), m, h, v_n, gains).tau
        tau_K = pp.decoupling_from_terms(pp.transformed(pt, pt.S + K, robot.model.redundant, m.q), m, h, v_n,
                                         gains).tau
        expected = expected_difference(t, K, m, h, v_n)
        assert np.linalg.norm(expected) > 1e-3 * np.linalg.norm(tau)
        assert_close(tau_K - tau, expected, f"{robot.name} the torque of S + K")


def test_pinocchio_factorization(robot, peers, draw, paper):
    """(c) Pinocchio's C is ffdrake's S (to round-off: 1e-12 relative, as docs/robot-model.md asserts), and the
    torque with C differs from the torque with S by the expected difference for C - S (to RTOL of the torque), at
    random states of both robots and, for the 7-DoF robot, at the paper's initial state (its estimator's h, v_n)."""
    gains = ctl.Gains.diagonal(**GAINS, r=robot.model.r)
    cases = [(peers[robot.name], m, h, v_n, gains) for _, m, h, v_n in states(draw, robot.model)]
    if robot.name == "free_floating_7dof":
        cases.append(paper)
    for peer, m, h, v_n, g in cases:
        t = ctl.measured_terms(peer.model, m)
        C = peer.measured_terms(m, coriolis="pinocchio").S
        assert np.linalg.norm(C - t.S) <= 1e-12 * np.linalg.norm(t.S)
        tau_S = peer.decoupling_torque(m, h, v_n, g, coriolis="ffdrake").tau
        tau_C = peer.decoupling_torque(m, h, v_n, g, coriolis="pinocchio").tau
        residual = tau_C - tau_S - expected_difference(t, C - t.S, m, h, v_n)
        assert np.max(np.abs(residual)) <= RTOL * np.max(np.abs(tau_S))
        d = pp.coriolis_difference(peer, m, h, v_n, g)
        assert d["C_rel"] <= 1e-12 and d["tau_rel"] <= RTOL and d["residual_rel"] <= RTOL


def test_coriolis_is_checked(robot7, peers):
    with pytest.raises(ValueError, match="coriolis='drake'"):
        peers[robot7.name].terms(np.eye(3), np.zeros(3), np.zeros(robot7.n), np.zeros(6 + robot7.n),
                                 coriolis="drake")


def test_time_peer(paper):
    """time_peer times every variant at one state in one call, and each variant's torque is the compiled law's."""
    peer, m, h, v_n, gains = paper
    out = pp.time_peer(peer, FastModel(peer.model), m, h, v_n, gains, timer=time_call, repeats=1, number=1)
    assert {"peer_ffdrake", "peer_pinocchio", "ffdrake_fast", "ffdrake_reference", "pin_crba"} <= set(out["us"])
    assert all(d["median"] > 0 for d in out["us"].values())
    assert max(out["tau_rel_to_fast"].values()) <= RTOL


def test_without_pinocchio_the_peer_says_what_to_install(robot7, monkeypatch):
    """Without Pinocchio the module still imports (every module does, for the CLI); the peer refuses by name."""
    monkeypatch.setattr(pp, "pin", None)
    with pytest.raises(UsageError, match=r"pip install 'ffdrake\[pinocchio\]'"):
        pp.PinocchioPeer(robot7.model)


def test_the_bench_peer_section_is_the_papers_law(capsys):
    """`ffdrake bench --peer pinocchio`'s figures (benchmark.peer_figures): at the paper's state the peer's torques
    are the compiled law's (1e-10) and C_pinocchio is S to round-off; the table prints them."""
    from ffdrake import benchmark
    out = benchmark.peer_figures(quick=True)
    assert max(out["tau_rel_to_fast"].values()) <= RTOL and out["coriolis_difference"]["C_rel"] < 1e-12
    text = benchmark.table({"machine": {"cpus": 2, "load_average_before": [0.0], "load_average_after": [0.0]},
                            "peer": {"name": "pinocchio", **out}})
    assert "pinocchio peer against ffdrake's compiled law" in text and "peer_pinocchio" in text
