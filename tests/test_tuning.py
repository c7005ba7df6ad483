"""ffdrake.tuning and `ffdrake tune`: the gain rule on hand cases and against the closed-loop poles, the sampling
bound at the control rate, the suggested sigma_0, the refusals, the written scenario; and (slow) a light-wristed
7-joint arm that the paper's gains cannot drive at 2 kHz, driven to the target with the tuned gains."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest
from pydrake.common.yaml import yaml_dump_typed

from ffdrake import tuning
from ffdrake.cli import main
from ffdrake.errors import ScenarioError
from ffdrake.metrics import error_norm
from ffdrake.models import model_path
from ffdrake.sampled_loop import roll_loop_radius, sampling_stability_ratio
from ffdrake.scenario import (WARN_SAMPLING_RATIO, build_diagram, initial_state, load_scenario, scenario_robot_model,
                              with_changes)
from ffdrake.simulation import DURATION_REACHED, simulate


@pytest.fixture(scope="module")
def paper():
    """The packaged 7-joint arm of paper_sec7 and its start q0."""
    s = load_scenario("paper_sec7")
    model = scenario_robot_model(s)
    return s, model, initial_state(s, model).q


def _rotation(seed: int) -> np.ndarray:
    Q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    return Q * np.sign(np.linalg.det(Q))


def test_diagonal_hand_case_is_the_formula():
    # a diagonal M_e: every principal inertia is a diagonal entry, the heaviest of each group sets K = w^2 m and
    # D = 2 zeta w m exactly (up to one rounding of the eigenvalue solver), D_n = w m_n
    M_e, M_n = np.diag([10.0, 30.0, 20.0, 0.3, 0.1, 0.2]), np.array([[5.0]])
    g = tuning.gains_for_bandwidth(tuning.EffectiveInertia.of(M_e, M_n), 3.0, 0.7)
    expected = dict(K_t=9.0 * 30.0, K_r=9.0 * 0.3, D_t=2 * 0.7 * 3.0 * 30.0, D_r=2 * 0.7 * 3.0 * 0.3, D_n=3.0 * 5.0)
    assert vars(g) == pytest.approx(expected, rel=1e-14)


@pytest.mark.parametrize("zeta", [0.5, 1.0, 2.0])
def test_every_pole_at_least_as_fast_and_damped_as_asked(zeta):
    # block-diagonal M_e with rotated blocks (principal directions off the axes): the poles of
    # M_e x'' + D x' + K x = 0, from the 12x12 state matrix, have natural frequency |s| >= w (in pairs: the product
    # of a pair is K / m) and real part <= -w min(zeta, 1 / (2 zeta)) (the docstring's bound); 1e-9 relative slack
    # for the eigenvalue solver
    w = 2.5
    M_e = np.zeros((6, 6))
    M_e[:3, :3] = _rotation(1) @ np.diag([8.0, 40.0, 90.0]) @ _rotation(1).T
    M_e[3:, 3:] = _rotation(2) @ np.diag([0.005, 0.2, 0.6]) @ _rotation(2).T
    inertia = tuning.EffectiveInertia.of(M_e, np.eye(1))
    assert np.allclose(inertia.translational, [8.0, 40.0, 90.0], rtol=1e-12)  # the blocks' principal inertias
    assert np.allclose(inertia.rotational, [0.005, 0.2, 0.6], rtol=1e-12)
    g = tuning.gains_for_bandwidth(inertia, w, zeta).gains(1)
    A = np.block([[np.zeros((6, 6)), np.eye(6)], [-np.linalg.solve(M_e, g.K), -np.linalg.solve(M_e, g.D)]])
    s = np.linalg.eigvals(A)
    assert s.real.max() <= -w * min(zeta, 1 / (2 * zeta)) * (1 - 1e-9)
    # a direction of inertia m has poles with product K / m >= w^2: the geometric mean of each conjugate pair, or
    # of the two real poles of an overdamped direction, is the natural frequency
    for group, (lo, hi) in (("t", (8.0, 90.0)), ("r", (0.005, 0.6))):
        K, D = (g.K[0, 0], g.D[0, 0]) if group == "t" else (g.K[3, 3], g.D[3, 3])
        for m in (lo, hi):
            assert np.sqrt(K / m) >= w * (1 - 1e-12) and D / (2 * np.sqrt(K * m)) >= zeta * (1 - 1e-12)


def test_default_bandwidth_is_the_papers_translational_pace(paper):
    # sqrt(K_t / m) of the paper's K_t over the translational block's principal inertias spans the default
    s, model, q0 = paper
    p = tuning.propose_gains(model, q0)
    lam = p.inertia.translational
    assert np.sqrt(s.gains.K_t / lam.max()) <= tuning.DEFAULT_BANDWIDTH_RAD_S <= np.sqrt(s.gains.K_t / lam.min())


def test_sampling_target_below_the_checks_warning_and_stable_with_two_samples_of_delay():
    assert tuning.SAMPLING_RATIO_TARGET < WARN_SAMPLING_RATIO
    assert roll_loop_radius(tuning.SAMPLING_RATIO_TARGET, 2) < 1.0


def test_proposed_gains_hold_the_sampling_bound(paper):
    _, model, q0 = paper
    # at 2 kHz the default bandwidth needs no lowering and stays below the target
    p = tuning.propose_gains(model, q0, rate_hz=2000.0)
    assert not p.lowered and p.sampling_ratio < tuning.SAMPLING_RATIO_TARGET < WARN_SAMPLING_RATIO
    assert p.sampling_ratio == pytest.approx(sampling_stability_ratio(model, q0, p.gains.gains(model.r), 2000.0))
    # at 500 Hz a high bandwidth is lowered: the ratio is proportional to w (D is), so it lands on the target
    high = tuning.propose_gains(model, q0, 50.0, rate_hz=500.0)
    assert high.lowered and high.requested_sampling_ratio > tuning.SAMPLING_RATIO_TARGET
    assert high.sampling_ratio == pytest.approx(tuning.SAMPLING_RATIO_TARGET, rel=1e-9)
    assert high.sampling_ratio < WARN_SAMPLING_RATIO
    assert high.bandwidth_rad_s / 50.0 == pytest.approx(high.sampling_ratio / high.requested_sampling_ratio, rel=1e-9)
    # continuous control has no bound
    cont = tuning.propose_gains(model, q0, 50.0, rate_hz=0.0)
    assert not cont.lowered and cont.sampling_ratio == 0.0


def test_non_redundant_arm_has_no_null_space_and_holds_the_bound():
    s = load_scenario("paper_sec7_6dof")
    model = scenario_robot_model(s)
    p = tuning.propose_gains(model, initial_state(s, model).q, 50.0, rate_hz=s.control_rate_hz)
    assert model.r == 0 and p.inertia.nullspace.size == 0
    assert p.sampling_ratio <= tuning.SAMPLING_RATIO_TARGET * (1 + 1e-9)


def test_sigma_0_inside_the_start_and_most_of_its_neighbourhood(paper):
    # sigma_0 is a tenth of the smaller of sigma_min(q0) and the neighbourhood's 5th percentile: q0 has ten times
    # sigma_0, and on an independent draw (another seed) most configurations do too (95 % expected; 80 % is many
    # binomial standard deviations below it at 64 draws)
    _, model, q0 = paper
    sig = tuning.propose_sigma_0(model, q0, samples=64)
    assert sig.sigma_0 == pytest.approx(tuning.SIGMA_0_FRACTION * min(sig.sigma_min_q0, sig.sigma_min_percentile))
    assert sig.sigma_min_q0 >= sig.sigma_0 / tuning.SIGMA_0_FRACTION
    other = tuning.propose_sigma_0(model, q0, samples=64, percentile=20.0, seed=1)
    assert other.sigma_min_percentile >= sig.sigma_0 / tuning.SIGMA_0_FRACTION
    assert tuning.propose_sigma_0(model, q0, samples=64) == sig  # seeded


@pytest.mark.parametrize("check, value", [(tuning.check_bandwidth, -1.0), (tuning.check_bandwidth, 0.0),
                                          (tuning.check_bandwidth, float("nan")), (tuning.check_damping_ratio, 0.0),
                                          (tuning.check_damping_ratio, -0.5), (tuning.check_rate, -1.0)])
def test_bad_request_refused(check, value):
    with pytest.raises(ValueError, match="give a positive|give 0"):
        check(value)


def _refused(argv: list[str], capsys) -> str:
    capsys.readouterr()
    assert main(argv) == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("ffdrake tune: error: ")
    return lines[0]


def test_cli_refuses_bad_input_with_one_line(tmp_path, capsys):
    out = str(tmp_path / "t.yaml")
    assert "--bandwidth" in _refused(["tune", "paper_sec7", "--out", out, "--bandwidth", "-2"], capsys)
    assert "--damping-ratio" in _refused(["tune", "paper_sec7", "--out", out, "--damping-ratio", "0"], capsys)
    (tmp_path / "t.yaml").write_text("x")
    assert "--overwrite" in _refused(["tune", "paper_sec7", "--out", out], capsys)
    # a bad scenario is refused before the output's folder is made
    line = _refused(["tune", str(tmp_path / "missing.yaml"), "--out", str(tmp_path / "new" / "t.yaml")], capsys)
    assert "does not exist" in line and not (tmp_path / "new").exists()


def test_written_scenario_loads_and_carries_the_proposal(paper, tmp_path, capsys):
    s, model, q0 = paper
    out = tmp_path / "tuned.yaml"
    assert main(["tune", "paper_sec7", "--out", str(out), "--bandwidth", "3"]) == 0
    assert "sigma_0" in capsys.readouterr().out
    tuned = load_scenario(out)
    p = tuning.propose_gains(model, q0, 3.0, rate_hz=s.control_rate_hz)
    assert vars(tuned.gains) == pytest.approx(vars(p.gains), rel=1e-12)
    assert tuned.sigma_0 == pytest.approx(tuning.propose_sigma_0(model, q0, seed=s.seed).sigma_0, rel=1e-12)
    # every other field as in the input
    assert yaml_dump_typed(with_changes(tuned, gains=s.gains, sigma_0=s.sigma_0)) == yaml_dump_typed(s)


def light_wrist_sdf(path, factor: float):
    """The packaged 7-joint arm with links 6 and 7's masses and principal moments times `factor`, written to path."""
    root = ET.fromstring(model_path("free_floating_7dof").read_text())
    for link in root.iter("link"):
        if link.get("name") in ("link6", "link7"):
            inertial = link.find("inertial")
            for el in [inertial.find("mass")] + [inertial.find("inertia").find(k) for k in ("ixx", "iyy", "izz")]:
                el.text = repr(float(el.text) * factor)
    path.write_text(ET.tostring(root, encoding="unicode"))
    return path


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_tuned_gains_drive_a_light_wrist_the_papers_cannot(tmp_path, capsys):
    # a quarter of the wrist's inertia: the roll carried by link 7 alone is 4x lighter, so the paper's D_r gives
    # 4x the paper arm's dt * lambda_max(M^-1 D) at 2 kHz (sampled_loop) and the scenario is refused
    sdf = light_wrist_sdf(tmp_path / "light_wrist.sdf", 0.25)
    # at a tenth of the paper's momentum: at the full momentum the drift (45a)-(45b), which no gains change, takes
    # this arm out of Q before 20 s
    s = with_changes(load_scenario("paper_sec7"), model=str(sdf), momentum_scale=0.1)
    with pytest.raises(ScenarioError, match="cannot be stable"):
        build_diagram(s)
    given = tmp_path / "light.yaml"
    given.write_text(yaml_dump_typed(s))
    assert main(["tune", str(given), "--out", str(tmp_path / "tuned.yaml")]) == 0
    print(capsys.readouterr().out)
    tuned = with_changes(load_scenario(tmp_path / "tuned.yaml"), duration_s=20.0)
    model = scenario_robot_model(tuned)
    ratio = sampling_stability_ratio(model, initial_state(tuned, model).q,
                                     tuning.GroupGains(**vars(tuned.gains)).gains(model.r), tuned.control_rate_hz)
    assert ratio < WARN_SAMPLING_RATIO
    traces = simulate(tuned, progress=False)
    assert traces.stop_reason == DURATION_REACHED
    # the EE position error falls below 0.05 mm (analysis.CONVERGED_ERROR_M) and stays there over the last second
    e = error_norm(traces)
    assert e[traces.t >= 19.0].max() < 0.05e-3, e[traces.t >= 19.0].max()
