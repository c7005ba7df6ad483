"""ffdrake.singularity_study called directly (the command line's checks: test_cli.py; its files: test_analysis.py):
the drift study's predictions end where the region Q (32) does, the drift (45a)-(45b) is linear in the momentum,
the momentum split adds up, the slice covers the paths drawn on it; the tumbling study's window at the scenario's
own rate is its pre-flight window."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ffdrake import singularity_study as study
from ffdrake.scenario import load_scenario, scenario_robot_model

EVENT_TOL = 1e-6  # sigma_min where a prediction stops: solve_ivp's event location is far finer than this
SCALE_RTOL = 1e-4  # time to leave Q at two scales: integrated to rtol 1e-8, events located to ~1e-10 s


@pytest.fixture(scope="module")
def paper():
    s = load_scenario("paper_sec7")
    return s, scenario_robot_model(s)


@pytest.fixture(scope="module")
def drift(paper, tmp_path_factory):
    s, model = paper
    out = tmp_path_factory.mktemp("drift")
    summary, traces = study.drift_study(s, model, out, name="paper_sec7", scales=[0.0, 1.0, 2.0], horizon_s=60.0,
                                        simulate_run=False, grid=5)
    assert traces is None
    return summary, out


def test_grid_covering_spans_the_limits_and_the_paths(paper):
    _, model = paper
    lo, hi = float(model.q_lower[1]), float(model.q_upper[1])
    g = study.grid_covering(model, 1, 7, [])
    assert len(g) == 7 and g[0] < lo and g[-1] > hi
    beyond = np.array([hi + 0.5])  # a drift past the limit widens the grid to show it
    assert study.grid_covering(model, 1, 7, [beyond])[-1] > hi + 0.5


@pytest.mark.slow  # the study's predictions: seconds each
def test_the_preflight_drift_starts_at_q0_and_ends_on_the_boundary_of_Q(drift):
    s, out = drift
    pf = json.loads((out / "drift_prediction.json").read_text())["preflight"]
    assert pf["sigma_min"][0] == pytest.approx(s["sigma_min_initial"], rel=1e-12)
    assert pf["sigma_min"][-1] == pytest.approx(s["sigma_0"], abs=EVENT_TOL)
    assert min(pf["sigma_min"]) >= s["sigma_0"] - EVENT_TOL  # in Q all along
    assert pf["t"][-1] == pytest.approx(s["t_leave_Q_predicted"], rel=1e-12)
    assert s["t_leave_Q_simulated"] is None and "traces" not in s["files"]


@pytest.mark.slow  # the study's predictions: seconds each
def test_the_drift_is_linear_in_the_momentum(drift):
    """(45a)-(45b) with the EE held: qdot is linear in h, so twice the momentum leaves Q in half the time, and zero
    momentum never does."""
    s, _ = drift
    t = {(r["scale"], r["kind"]): r["t_leave_Q_predicted"] for r in s["sweep"]}
    for kind in ("linear", "angular", "both"):
        assert t[(0.0, kind)] is None
        if t[(1.0, kind)] is not None:
            assert t[(2.0, kind)] == pytest.approx(t[(1.0, kind)] / 2, rel=SCALE_RTOL), kind
    assert t[(1.0, "both")] is not None


@pytest.mark.slow  # the study's predictions: seconds each
def test_the_momentum_split_adds_up_to_the_momentum(drift):
    s, _ = drift
    split = s["momentum_split"]
    h = np.array(s["h_initial"])
    assert np.allclose(np.array(split["linear"]) + np.array(split["angular"]), h, rtol=0, atol=1e-12 * np.abs(h).max())


@pytest.mark.slow  # the study's predictions: seconds each
def test_the_slice_covers_the_paths_drawn_on_it(drift):
    _, out = drift
    sl = json.loads((out / "sigma_min_slice.json").read_text())
    vi, vj = np.array(sl["values_i_deg"]), np.array(sl["values_j_deg"])
    for name, q in sl["trajectories_deg"].items():
        q = np.array(q)
        assert vi[0] <= q[:, 0].min() and q[:, 0].max() <= vi[-1], name
        assert vj[0] <= q[:, 1].min() and q[:, 1].max() <= vj[-1], name
    assert np.array(sl["sigma_min"]).shape == (5, 5)


def test_dumping_with_no_start_predicts_nothing(paper):
    s, model = paper
    d = study.dumping_study(s, model, None, [5.0], 10.0)
    assert d["levels"] == [] and "outside Q" in d["note"]


@pytest.mark.slow  # the study's predictions: seconds each
def test_the_window_at_the_scenarios_own_rate_is_its_preflight_window(tmp_path):
    """Two routes to one prediction: the pre-flight window of the scenario, and the window against the rate at the
    scenario's own rate (a copy of the scenario with that rate, through synchronization.window_against_rate)."""
    s = load_scenario("tumbling_target")
    summary, traces = study.tumbling_study(s, tmp_path, name="tumbling_target", rates=[s.target.rate_deg_s],
                                           simulate_run=False)
    assert traces is None and "run" not in summary
    (row,) = summary["against_rate"]["scenario's momentum"]
    assert summary["preflight"]["t_leave_Q"] is not None
    assert row["t_leave_Q_predicted"] == pytest.approx(summary["preflight"]["t_leave_Q"], rel=1e-12)
    assert summary["t_leave_Q_predicted"] == summary["preflight"]["t_leave_Q"]
    assert (tmp_path / "window_against_rate.png").stat().st_size > 0
