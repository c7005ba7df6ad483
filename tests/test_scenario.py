"""Scenario files and runs: bad input refused naming the key, the choice between holding the state and holding the
torque, the fixed-step option, and clean stops on a non-finite state.

Tolerances: the packaged scenarios take fixed RK3 steps of the 0.5 ms control period; against error control to
1e-8 (steps up to 10 ms) that is the same computation as long as the error control never shrinks a step below the
period, which it does not in 5 s of the paper's scenario (measured: identical states; over the whole runs of the
packaged scenarios identical, or within 8e-13 for the 6-DoF one where 3 steps shrink near the singularity): 1e-12.
The fixed-step RK2 on the control period against error-controlled RK3 (whose own error, against RK5 at accuracy
1e-12, is ~1e-12): RK2's global error is O(h^2); measured over 2 s: 3e-10 in the state (rad, m, rad/s, m/s),
7e-11 relative in the momentum. We allow 1e-8 and 1e-9: 30x and 10x the measurement, still far below anything the
analysis reads (convergence at 5e-5 m).
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

from ffdrake import fast
from ffdrake.metrics import momentum_drift_rel
from ffdrake.errors import ScenarioError
from ffdrake.scenario import build_diagram, holds_state, initial_target_state, load_scenario, with_changes
from ffdrake.simulation import simulate, stop_kind
from ffdrake.systems import _kernels


def _write(tmp_path, text: str):
    path = tmp_path / "s.yaml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("text, key", [
    ("controler: pd\n", "controler"),
    ("duration_s: ten\n", "duration_s"),
    ("integrator: rk45\n", "integrator"),
    ("gains: {K_t: -1.0}\n", "gains.K_t"),
    ("max_step_s: 0.0\n", "max_step_s"),
    ("camera: {delay_s: 0.001}\n", "camera.delay_s"),
])
def test_bad_scenario_files_are_refused_naming_the_key(tmp_path, text, key):
    with pytest.raises(ScenarioError, match=key):
        load_scenario(_write(tmp_path, text))


def test_state_is_held_only_where_it_is_the_same_loop():
    s = load_scenario("paper_sec7")
    assert holds_state(s) and holds_state(with_changes(s, controller="pd"))
    assert holds_state(with_changes(s, camera={"bias_position": [1e-3, 0.0, 0.0]}))  # a bias is time-invariant
    for changes in ({"control_rate_hz": 0.0}, {"momentum_source": "truth"}, {"camera": {"position": 1e-4}},
                    {"joint_sensors": {"sample_rate_hz": 1000.0}}):
        assert not holds_state(with_changes(s, **changes)), changes
    with pytest.raises(ScenarioError, match="control_rate_hz"):
        build_diagram(with_changes(s, control_rate_hz=0.0, fixed_step=False), sample_state=True)


@pytest.mark.slow
def test_packaged_fixed_step_rk3_is_the_error_controlled_run():
    s = with_changes(load_scenario("paper_sec7"), duration_s=5.0)
    assert (s.integrator, s.fixed_step, s.max_step_s, s.control_rate_hz) == ("runge_kutta3", True, 5e-4, 2000.0)
    fixed = simulate(s, progress=False)
    controlled = simulate(with_changes(s, fixed_step=False, max_step_s=0.01), progress=False)
    np.testing.assert_allclose(fixed.state, controlled.state, rtol=0, atol=1e-12)


@pytest.mark.slow
def test_fixed_step_rk2_on_the_control_period_tracks_rk3():
    s = with_changes(load_scenario("paper_sec7"), duration_s=2.0, fixed_step=False, max_step_s=0.01)
    rk3 = simulate(s, progress=False)
    rk2 = simulate(with_changes(s, integrator="runge_kutta2", max_step_s=5e-4), progress=False)
    assert rk2.stop_reason == rk3.stop_reason == "duration reached"
    np.testing.assert_allclose(rk2.state, rk3.state, rtol=0, atol=1e-8)
    assert momentum_drift_rel(rk2) < 1e-9


@pytest.mark.parametrize("changes", [{}, {"integrator": "runge_kutta2"}])
def test_fixed_step_with_continuous_control_warns(changes):
    s = with_changes(load_scenario("paper_sec7"), control_rate_hz=0.0, **changes)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        build_diagram(s)
        build_diagram(with_changes(s, fixed_step=False, integrator="runge_kutta3", max_step_s=0.01))
    assert sum("fixed steps" in str(w.message) for w in caught) == 1


@pytest.mark.parametrize("controller", ["decoupling", "pd"])
def test_a_non_finite_torque_stops_the_run_cleanly(monkeypatch, controller):
    """From t = 0.1 s the controller's kernel writes NaN torques: the run stops there (Drake refuses a NaN actuation
    input; the stop monitor and the controller's singularity guard are the next lines of defence), says when and
    why, and keeps the finite traces up to then."""
    inject_at = 0.1
    original = _kernels.packed_into

    class Clock:
        t = 0.0

    def poisoned(*args):
        status = original(*args)
        if args[0] in (fast.MODE_DECOUPLING, fast.MODE_PD) and Clock.t >= inject_at:
            args[-1][:] = np.nan
        return status

    monkeypatch.setattr(_kernels, "packed_into", poisoned)
    s = with_changes(load_scenario("paper_sec7"), controller=controller, duration_s=1.0)
    st = build_diagram(s)
    # the time the kernel runs at, read by a wrapper of the controller's Python block
    leaf = st.diagram.GetSubsystemByName("controller").GetSubsystemByName("law")
    calc = leaf._calc

    def timed(context, u, y):
        Clock.t = context.get_time()
        calc(context, u, y)

    leaf._calc = timed
    tr = simulate(s, setup=st, progress=False)
    assert inject_at <= tr.t_stop < inject_at + 0.02, tr.stop_reason
    assert "non-finite" in tr.stop_reason or "nan" in tr.stop_reason.lower(), tr.stop_reason
    assert f"t = {tr.t_stop:.4f} s" in tr.stop_reason
    assert len(tr.t) >= 10 and tr.t[-1] <= tr.t_stop
    assert np.all(np.isfinite(tr.state[tr.t < inject_at]))


@pytest.fixture(scope="module")
def paper_setup():
    s = with_changes(load_scenario("paper_sec7"), duration_s=0.01)
    return s, build_diagram(s)


@pytest.mark.parametrize("exc, stops", [
    (np.linalg.LinAlgError("SVD did not converge"), True),
    (FloatingPointError("overflow encountered in matmul"), True),
    (np.linalg.LinAlgError("Last 2 dimensions of the array must be square"), False),
    (ZeroDivisionError("float division by zero"), False),
])
def test_numeric_failures_inside_a_system_stop_and_bugs_propagate(paper_setup, exc, stops):
    """From t = 5 ms the controller's block raises `exc`: a numeric failure of the numbers (a LinAlgError on the
    values, a FloatingPointError) stops the run there naming it, with the traces up to then; a LinAlgError about
    shapes or any other exception is a bug and keeps its traceback."""
    s, st = paper_setup
    leaf = st.diagram.GetSubsystemByName("controller").GetSubsystemByName("law")
    calc = leaf._calc

    def failing(context, u, y):
        if context.get_time() >= 5e-3:
            raise exc
        calc(context, u, y)

    leaf._calc = failing
    try:
        if not stops:
            with pytest.raises(type(exc), match=str(exc)):
                simulate(s, setup=st, progress=False)
            return
        tr = simulate(s, setup=st, progress=False)
    finally:
        leaf._calc = calc
    assert tr.stop_reason == f"error: {type(exc).__name__}: {exc} at t = {tr.t_stop:.4f} s", tr.stop_reason
    assert 5e-3 <= tr.t_stop < 5e-3 + 1e-3 and tr.t[-1] <= tr.t_stop and np.all(np.isfinite(tr.state))


@pytest.mark.slow
def test_a_tumble_past_the_bound_ends_in_a_clean_non_finite_stop():
    """A tumble of 2e6 deg/s (17 rad per 0.5 ms step; refused by the checks, built here without them) drives RK3 to
    NaN: a clean stop naming it (the compiled law's NaN torque, caught by Drake at the actuation port, or a numpy
    LinAlgError on the reference path), not a traceback."""
    s = load_scenario("tumbling_target")
    s = dataclasses.replace(s, duration_s=0.05, target=dataclasses.replace(s.target, rate_deg_s=2.0e6))
    with pytest.raises(ScenarioError, match="target.rate_deg_s"):
        with_changes(s)
    st = build_diagram(dataclasses.replace(s, target=dataclasses.replace(s.target, rate_deg_s=2.0)))
    st.x0_target = initial_target_state(s, st.target, st.X_WT)
    tr = simulate(s, setup=st, progress=False)
    assert stop_kind(tr.stop_reason) in ("non-finite", "error"), tr.stop_reason
    assert "NaN" in tr.stop_reason or "LinAlgError" in tr.stop_reason, tr.stop_reason
    assert tr.t_stop < s.duration_s


def test_the_ee_frame_is_named_by_the_scenario(tmp_path):
    """The packaged 7-DoF model with its EE frame renamed `tool0` (as a ROS arm names it): refused by default with a
    line that names the frame and the scenario's `ee_frame`; with `ee_frame: tool0` its first 10 ms are those of the
    packaged model bit for bit (the same frame under another name)."""
    from ffdrake.errors import ModelError
    from ffdrake.models import model_path

    text = model_path("free_floating_7dof").read_text()
    assert text.count('<frame name="ee"') == 1
    path = tmp_path / "tool0.sdf"
    path.write_text(text.replace('<frame name="ee"', '<frame name="tool0"'))
    s = with_changes(load_scenario("paper_sec7"), duration_s=0.01)
    with pytest.raises(ModelError, match="no frame named 'ee'.*ee_frame"):
        build_diagram(with_changes(s, model=str(path)))
    renamed = simulate(with_changes(s, model=str(path), ee_frame="tool0"), progress=False)
    packaged = simulate(s, progress=False)
    assert renamed.ee_frame == "tool0" and len(renamed.t) == len(packaged.t) > 1
    np.testing.assert_array_equal(renamed["ee_position_error_norm"], packaged["ee_position_error_norm"])
    np.testing.assert_array_equal(renamed.state, packaged.state)
    with pytest.raises(ScenarioError, match="'ee_frame'"):
        with_changes(s, ee_frame=" ")
