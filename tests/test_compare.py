"""The controller comparison (ffdrake.campaign.compare, `ffdrake compare`): feedback linearization imposes its linear
closed loop; the loop-delay model of the roll mode; seeds; the comparison campaign in reduced size.

Tolerances:
* Feedback linearization, perfect model, exact continuous measurements, continuous control: the pose error
  x~ = [p_TE; 2 eps] of the simulated run against the solution of Lambda_x x~'' + D_x x~' + K x~ = 0 (matrix
  exponential of the first-order system, from the run's own x~(0) and x~'(0) = J_x~nu nu_e(0)), and v_n against
  exp(-M_n0^-1 D_n t) v_n(0). The integrator is error-controlled (runge_kutta3) with target accuracy 1e-10; over
  3 s of a motion of ~5 cm the global error stays near 1e-10..1e-9, and we allow 1e-8 (m for p_TE, - for 2 eps,
  rad/s for v_n) (measured: ~1e-11). The same check on the decoupling control fails by more than 1e-5: the test
  is not vacuous (that law does not impose this ODE).
* The roll mode's spectral radii: exact polynomial roots, 1e-12 (and 1e-4 for the quoted 1.151). The loop delay
  of sensors sampled at the control rate: a held clock value, exact to the rounding of k * 0.5 ms (1e-12 s).
* The campaign in reduced size: what is checked is exact (columns, row counts, seeds, stop kinds).
"""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ZeroOrderHold
from scipy.linalg import expm

from ffdrake import sampled_loop
from ffdrake.analysis import state_in_target
from ffdrake.campaign import compare as cmp
from ffdrake.campaign import compare_tables, perturbation, records, roll_mode, sensor_levels
from ffdrake.cli import main as cli_main
from ffdrake.conventions import pose_error, representation_jacobian
from ffdrake.scenario import (build_diagram, initial_state, linear_target, load_scenario, scenario_gains,
                              target_pose, with_changes)
from ffdrake.simulation import simulate
from ffdrake.systems import add_sampling_and_delay

FL_DURATION_S = 3.0  # s: through the fastest part of the step (the arm moves fastest near t = 0.6 s)
FL_ACCURACY = 1e-10
FL_TOL = 1e-8  # m (p_TE), - (2 eps), rad/s (v_n)
NOT_LINEAR = 1e-5  # the decoupling control's departure from the ODE is larger than this


def _linear_check(controller: str):
    """(max |x~ - x~_lin| per component, max |v_n - v_n,lin|, scale of x~) for a continuous run of `controller` on
    paper_sec7_nullspace (joints moving at t = 0, so that both x~' and v_n start nonzero)."""
    s = with_changes(load_scenario("paper_sec7_nullspace"), controller=controller, control_rate_hz=0.0,
                     fixed_step=False, max_step_s=0.01, accuracy=FL_ACCURACY, duration_s=FL_DURATION_S,
                     publish_period_s=0.02)
    st = build_diagram(s)
    tr = simulate(s, setup=st, progress=False)
    assert tr.stop_reason == "duration reached"
    model = st.controller_model
    x0 = initial_state(s, model)
    gains = scenario_gains(s, model.r)
    target = linear_target(model, x0, target_pose(s, model, x0), gains)
    xs, R0 = [], None
    for x in tr.state:  # x~ from the logged plant states (the true EE pose in T)
        q, R_TB, p_TB, _ = state_in_target(x, tr.X_WT, model.n)
        R_BE, p_BE = model.ee_pose_in_base(q)
        R_TE, p_TE = R_TB @ R_BE, p_TB + R_TB @ p_BE
        R0 = R_TE if R0 is None else R0
        xs.append(pose_error(R_TE, p_TE))
    X = np.array(xs)
    xd0 = representation_jacobian(R0) @ tr["nu_e_true"][0]
    A = np.zeros((12, 12))
    A[:6, 6:] = np.eye(6)
    A[6:, :6] = -np.linalg.solve(target.Lambda_x, gains.K)
    A[6:, 6:] = -np.linalg.solve(target.Lambda_x, target.D_x)
    z0 = np.concatenate([X[0], xd0])
    X_lin = np.array([expm(A * t) @ z0 for t in tr.t])[:, :6]
    vn = tr["v_n_true"]
    An = -np.linalg.solve(target.M_n0, gains.D_n)
    vn_lin = np.array([expm(An * t) @ vn[0] for t in tr.t])
    return np.abs(X - X_lin).max(axis=0), float(np.abs(vn - vn_lin).max()), np.abs(X - X[-1]).max(axis=0), vn


@pytest.mark.slow
def test_feedback_linearization_gives_the_linear_closed_loop_it_imposes():
    err, err_vn, motion, vn = _linear_check("fl")
    assert motion[:3].max() > 0.03 and motion[3:].max() > 0.05  # the EE really moves (cm, tens of mrad)
    assert np.abs(vn[0]).max() > 1e-3  # and v_n starts nonzero
    assert err.max() < FL_TOL, err
    assert err_vn < FL_TOL


@pytest.mark.slow
def test_the_decoupling_control_does_not_follow_that_ode():
    err, _, _, _ = _linear_check("decoupling")
    assert err.max() > NOT_LINEAR


def test_roll_loop_radius_and_the_paper_gains_at_2khz():
    assert sampled_loop.roll_loop_radius(1.0, 0) == pytest.approx(0.0, abs=1e-12)  # deadbeat
    assert sampled_loop.roll_loop_radius(1.0, 1) == pytest.approx(1.0, abs=1e-12)  # |z|^2 = a
    assert sampled_loop.roll_loop_radius(1.0, 2) == pytest.approx(1.1509, abs=1e-4)  # z^3 - z^2 + 1
    assert sampled_loop.roll_loop_radius(0.25, 1) == pytest.approx(0.5, abs=1e-12)
    s = load_scenario("paper_sec7")
    lv = {x.name: x for x in sensor_levels.default_levels()}
    assert roll_mode.loop_delay_samples(lv["ideal"], 2000.0) == 0
    assert roll_mode.loop_delay_samples(lv["sampled"], 2000.0) == 1
    assert roll_mode.loop_delay_samples(lv["delay_1ms"], 2000.0) == 3
    roll = roll_mode.roll_prediction(s, lv["delay_0.5ms"])
    assert roll["a"] == pytest.approx(1.0, abs=1e-3) and roll["radius"] > 1.1
    detuned = roll_mode.roll_prediction(cmp.case_scenario(s, "pd", lv["detuned_delay_2ms"]), lv["detuned_delay_2ms"])
    assert detuned["a"] == pytest.approx(0.1, abs=1e-3) and detuned["radius"] < 1.0


class _Clock(LeafSystem):
    def __init__(self):
        super().__init__()
        self.DeclareVectorOutputPort("t", 1, lambda c, o: o.SetAtIndex(0, c.get_time()))


@pytest.mark.parametrize("name", ["ideal", "sampled", "delay_0.5ms", "delay_1ms"])
def test_loop_delay_of_sensors_sampled_at_the_control_rate(name):
    # the measurement chain of build_diagram (add_sampling_and_delay) in front of the 2 kHz torque hold, on a
    # clock signal: the value held over [t_k, t_k+1) is the clock at t_k - d dt (exact to rounding, 1e-12 s)
    lv = {x.name: x for x in sensor_levels.default_levels()}[name]
    b = DiagramBuilder()
    clock = b.AddSystem(_Clock())
    meas = add_sampling_and_delay(b, clock.get_output_port(), "s", rate_hz=lv.sample_rate_hz, delay_s=lv.delay_s)
    hold = b.AddSystem(ZeroOrderHold(1.0 / 2000.0, 1))
    b.Connect(meas, hold.get_input_port())
    sim = Simulator(b.Build())
    sim.AdvanceTo(0.01 + 0.25e-3)
    held = hold.get_output_port().Eval(hold.GetMyContextFromRoot(sim.get_context()))[0]
    assert held == pytest.approx(0.01 - roll_mode.loop_delay_samples(lv, 2000.0) / 2000.0, abs=1e-12)


def test_noise_seeds_are_independent_of_model_seeds_and_of_each_other():
    seeds = [sensor_levels.noise_seed(3, k) for k in range(-1, 50)]
    assert len(set(seeds)) == len(seeds)
    assert all(0 <= x < 2 ** 31 for x in seeds)
    seed = sensor_levels.noise_seed
    assert seed(3, 5) == seed(3, 5) and seed(3, 5) != seed(4, 5)
    assert sensor_levels.noise_seed(3, 5) != perturbation.member_seed(3, 5) >> 33


@pytest.mark.slow
def test_reduced_comparison_writes_its_table(tmp_path):
    out = tmp_path / "cmp"
    rc = cli_main(["compare", "--out", str(out), "--n", "1", "--duration", "0.3", "--workers", "0", "--quiet",
                   "--levels", "ideal,delay_1ms,noise_1e-04m", "--seed", "0"])
    assert rc == 0
    with open(out / "compare.csv") as fh:
        reader = csv.DictReader(fh)
        rows = list(reader)
        assert tuple(reader.fieldnames) == compare_tables.CASE_COLUMNS
    levels = ["ideal", "delay_1ms", "noise_1e-04m"]
    assert [(r["level"], r["controller"]) for r in rows] == [(lv, c) for lv in levels for c in cmp.CONTROLLERS]
    by = {(r["level"], r["controller"]): r for r in rows}
    for c in cmp.CONTROLLERS:
        ok = by[("ideal", c)]
        assert ok["nominal_status"] == "ok" and ok["failed"] == "0" and ok["runs_done"] == "2"
        assert float(ok["nominal_final_error_mm"]) > 0 and float(ok["nominal_peak_tau_Nm"]) > 1.0
        assert float(ok["worst_deviation_mm"]) > 0
        # 0.3 s into the step the EE still moves: the drift prediction (EE at rest) is not made
        assert ok["nominal_t_leave_Q_source"] == "not predicted" and ok["nominal_t_leave_Q_s"] == ""
        bad = by[("delay_1ms", c)]  # 3 samples of loop delay on the stiff roll mode: diverges within ~15 ms
        assert bad["diverged"] == "2" and bad["nominal_status"] == "failed"
        assert float(bad["roll_radius_predicted"]) > 1.0
        assert by[("noise_1e-04m", c)]["failed"] == "0"
    with open(out / "compare_runs.csv") as fh:
        runs = list(csv.DictReader(fh))
        assert len(runs) == 9 * 2
    # member 0 has the same model and noise seeds in every case; the nominal its own noise seed
    m0 = {(r["seed"], r["noise_seed"]) for r in runs if r["member"] == "0"}
    assert m0 == {(str(perturbation.member_seed(0, 0)), str(sensor_levels.noise_seed(0, 0)))}
    assert {r["noise_seed"] for r in runs if r["member"] == records.NOMINAL} == {str(sensor_levels.noise_seed(0, -1))}
    summary = json.loads((out / "compare.json").read_text())
    assert summary["runs"] == 18 and len(summary["cases"]) == 9
    assert set(summary["findings"]["advantage"]) == set(levels)
    assert summary["findings"]["advantage"]["delay_1ms"]["verdict"].startswith("lost: both")
    for name in ("compare_metrics.png", "compare_responses.png", "compare_uncertainty.png"):
        assert (out / name).stat().st_size > 10_000
    assert (out / "cases" / "ideal" / "fl" / "members.csv").is_file()
