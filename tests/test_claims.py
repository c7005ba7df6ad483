"""ffdrake.claims: each claim holds on a summary built to satisfy it and fails when only its own input is moved past
its bound; a summary without a claim's runs gives "not run", a run without the value fails; the committed
`ffdrake reproduce` summary satisfies every claim it has runs for. The summaries here are built from the bounds
(a factor of 2 to 10 inside or outside), not copied from a run."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest

import ffdrake
from ffdrake import claims as cl

COMMITTED = Path(ffdrake.__file__).parents[1] / "docs" / "measurements" / "reproduce" / "summary.json"
BOUND = {c.id: c.bound for c in cl.CLAIMS}


def _run(controller: str = "decoupling", **extra) -> dict:
    """A run's entry that satisfies every claim reading it."""
    return {"controller": controller, "t_stop": 20.0, "stop_reason": "left Q: sigma_min ...",
            "error_mm_at": {"10": 0.1 * BOUND["converges"]}, "momentum_drift_rel": 0.01 * BOUND["momentum_conserved"],
            **extra}


def _region_q(predicted: float = 18.0, simulated: float = 18.0) -> dict:
    return {"t_leave_Q_predicted": predicted, "t_leave_Q_simulated": simulated,
            "region_Q": {"t_leave_Q_predicted": predicted, "t_leave_Q_simulated": simulated}}


def good_summary() -> dict:
    """Every run of reproduce (and an observer run, and a campaign), each value inside its claim's bound."""
    ratio = BOUND["pd_deviates"]
    dec = _run(**_region_q())
    # PD's error 10 times the ratio over decoupling's bound: the ratio holds while decoupling's error is within it
    pd = _run("pd", error_mm_at={"10": 10 * ratio * BOUND["converges"]}, t_leave_Q_predicted=None,
              t_leave_Q_simulated=22.8, region_Q={"t_leave_Q_predicted": None, "t_leave_Q_simulated": 22.8})
    thrusters = _run(stop_reason="duration reached", momentum_drift_rel=1.0,
                     thrusters={"sigma_min_min": 5 * BOUND["thrusters_in_Q"]}, **_region_q(18.0, None))
    tumbling = _run(tumbling={"window_predicted_s": 18.9, "window_simulated_s": 18.9 * (1 + 0.002)})
    capture = _run(momentum_drift_rel=1.0, thrusters={"sigma_min_min": 0.3}, tumbling={},
                   capture={"captured": True, "detumbled": True})
    observed = _run(observer={"h_error_rel_after_h_t": 0.2 * BOUND["observer_error"]}, **_region_q(18.1, 18.0))
    return {"runs": {"decoupling": dec, "pd": pd, "decoupling_6dof": _run(**_region_q(17.9, 17.95)),
                     "decoupling_nullspace": _run(**_region_q(18.7, 18.72)),
                     "thrusters": thrusters, "thrusters_naive": copy.deepcopy(thrusters),
                     "tumbling_target": tumbling, "capture_tumbling": capture, "observed": observed},
            "campaign": {"worst_deviation_mm_all": 0.2 * BOUND["uncertain_models"]}}


def _set(summary: dict, run: str, keys: str, value) -> None:
    x = summary["runs"][run] if run != "campaign" else summary["campaign"]
    *head, last = keys.split(".")
    for k in head:
        x = x[k]
    x[last] = value


# Each claim's input moved past its bound, nothing else: the run, the key path and the value.
BREAK = {
    "converges": ("decoupling", "error_mm_at.10", 2 * BOUND["converges"]),
    "pd_deviates": ("pd", "error_mm_at.10", 0.5 * BOUND["pd_deviates"] * 0.1 * BOUND["converges"]),
    "momentum_conserved": ("decoupling_6dof", "momentum_drift_rel", 100 * BOUND["momentum_conserved"]),
    "leave_Q_predicted": ("decoupling_6dof", "t_leave_Q_predicted", 17.95 * (1 + 2e-2 * BOUND["leave_Q_predicted"])),
    "uncertain_models": ("campaign", "worst_deviation_mm_all", 2 * BOUND["uncertain_models"]),
    "thrusters_in_Q": ("thrusters_naive", "thrusters.sigma_min_min", 0.5 * BOUND["thrusters_in_Q"]),
    "tumbling_window": ("tumbling_target", "tumbling.window_predicted_s", 18.9 * (1 - 2e-2 * BOUND["tumbling_window"])),
    "observer_error": ("observed", "observer.h_error_rel_after_h_t", 3 * BOUND["observer_error"]),
    "captured": ("capture_tumbling", "capture.captured", False),
    "at_rest": ("capture_tumbling", "capture.detumbled", False),
}


def _outcomes(summary: dict) -> dict[str, bool | None]:
    return {r.claim.id: r.holds for r in cl.evaluate(summary)}


def test_every_claim_has_a_breaking_case_and_a_unique_id():
    ids = [c.id for c in cl.CLAIMS]
    assert len(set(ids)) == len(ids) and set(ids) == set(BREAK)
    assert {c.group for c in cl.CLAIMS} == {cl.PAPER, cl.BEYOND}


def test_every_claim_holds_on_the_good_summary():
    results = cl.evaluate(good_summary())
    assert all(r.holds is True for r in results), [r.message for r in results if not r.holds]
    assert cl.failure_line(results) == ""


@pytest.mark.parametrize("claim_id", sorted(BREAK))
def test_each_claim_flips_alone_when_its_input_crosses_the_bound(claim_id):
    summary = good_summary()
    _set(summary, *BREAK[claim_id])
    outcomes = _outcomes(summary)
    assert outcomes[claim_id] is False
    assert all(v is True for k, v in outcomes.items() if k != claim_id), outcomes
    line = cl.failure_line(cl.evaluate(summary))
    assert line.startswith("1 claim(s) fail: ") and claim_id in line and "\n" not in line


def test_the_bound_itself_holds_and_just_past_it_fails():
    """At most / at least include the bound; within is |value| <= bound."""
    c = {c.id: c for c in cl.CLAIMS}
    assert c["converges"].satisfied_by(0.05) and not c["converges"].satisfied_by(0.05 * (1 + 1e-12))
    assert c["pd_deviates"].satisfied_by(20.0) and not c["pd_deviates"].satisfied_by(20.0 * (1 - 1e-12))
    assert c["leave_Q_predicted"].satisfied_by(-5.0) and not c["leave_Q_predicted"].satisfied_by(-5.0001)
    assert c["captured"].satisfied_by(True) and not c["captured"].satisfied_by(False)


def test_the_worst_run_decides_and_is_named():
    summary = good_summary()
    _set(summary, "decoupling_6dof", "momentum_drift_rel", 0.5 * BOUND["momentum_conserved"])
    r = cl.evaluate_claim(next(c for c in cl.CLAIMS if c.id == "momentum_conserved"), summary)
    assert r.holds is True and r.value == 0.5 * BOUND["momentum_conserved"] and "(decoupling_6dof)" in r.message
    # the runs with thrust or a grasp are not read: their momentum changes on purpose
    assert "thrusters" not in r.runs and "capture_tumbling" not in r.runs and "decoupling" in r.runs


def test_missing_runs_give_not_run():
    results = cl.evaluate({"runs": {}})
    assert all(r.holds is None and r.mark == "–" and r.message.startswith("not run") for r in results)
    assert cl.failure_line(results) == ""
    # the ratio needs both runs
    summary = good_summary()
    del summary["runs"]["decoupling"]
    outcomes = _outcomes(summary)
    assert outcomes["converges"] is None and outcomes["pd_deviates"] is None
    del summary["campaign"]
    assert _outcomes(summary)["uncertain_models"] is None


def test_a_run_without_the_value_fails_and_says_when_it_ended():
    """A run shorter than the metric needs (a short `reproduce --duration`): the claim fails, it is not hidden."""
    summary = good_summary()
    _set(summary, "decoupling", "error_mm_at.10", None)
    _set(summary, "decoupling", "t_stop", 3.0)
    _set(summary, "decoupling", "stop_reason", "duration reached")
    r = {r.claim.id: r for r in cl.evaluate(summary)}
    assert r["converges"].holds is False and r["converges"].value is None
    assert r["converges"].message == "no value: decoupling ended at 3.00 s (duration reached)"
    assert r["pd_deviates"].holds is False  # its denominator is gone too


def test_a_single_run_is_read_by_the_claims_that_apply_to_it():
    """`ffdrake run`: a run of another name is read by the claims whose metric means the same for it."""
    entry = _run(**_region_q(18.1, 18.0))
    outcomes = _outcomes({"runs": {"paper_sec7": entry}})
    assert outcomes == {"converges": None, "pd_deviates": None, "momentum_conserved": True, "leave_Q_predicted": True,
                        "uncertain_models": None, "thrusters_in_Q": None, "tumbling_window": None,
                        "observer_error": None, "captured": None, "at_rest": None}
    pd = copy.deepcopy(entry)
    pd["controller"] = "pd"  # PD's time of leaving Q is not predicted: the claim is not about it
    assert _outcomes({"runs": {"paper_sec7": pd}})["leave_Q_predicted"] is None
    # a run that did not leave Q (no momentum, or too short) has no time to compare: not run, not failed
    entry["region_Q"]["t_leave_Q_simulated"] = entry["t_leave_Q_simulated"] = None
    assert _outcomes({"runs": {"paper_sec7": entry}})["leave_Q_predicted"] is None


def test_reproduces_named_runs_are_read_even_without_a_value():
    """In reproduce's summary the runs that must leave Q are named: one cut short fails the claim."""
    summary = good_summary()
    for keys in ("t_leave_Q_simulated", "region_Q.t_leave_Q_simulated"):
        _set(summary, "decoupling_6dof", keys, None)
    _set(summary, "tumbling_target", "tumbling.window_simulated_s", None)
    r = {r.claim.id: r for r in cl.evaluate(summary)}
    assert r["leave_Q_predicted"].holds is False and "decoupling_6dof ended at" in r["leave_Q_predicted"].message
    assert r["tumbling_window"].holds is False and r["tumbling_window"].runs == ("tumbling_target",)
    assert r["leave_Q_predicted"].runs == ("decoupling", "decoupling_6dof", "decoupling_nullspace")


def test_the_committed_reproduce_summary_satisfies_every_claim_it_has_runs_for():
    results = cl.evaluate(json.loads(COMMITTED.read_text()))
    assert [r.claim.id for r in results if r.holds is not True] == ["uncertain_models", "observer_error"], \
        [r.message for r in results]
    assert all(r.holds is None for r in results if r.claim.id in ("uncertain_models", "observer_error"))


def test_bounds_and_values_read_with_units_and_three_figures():
    c = {c.id: c for c in cl.CLAIMS}
    assert c["converges"].bound_text() == "≤ 0.05 mm"
    assert c["pd_deviates"].bound_text() == "≥ 20"
    assert c["momentum_conserved"].bound_text() == "≤ 1e-8"
    assert c["leave_Q_predicted"].bound_text() == "± 5 %"
    assert c["captured"].bound_text() == "yes"
    summary = good_summary()
    _set(summary, "decoupling", "error_mm_at.10", 0.0002762504599351275)
    r = cl.evaluate_claim(c["converges"], summary)
    assert r.value_text() == "2.76e-4 mm" and r.mark == "✓"
    assert cl.evaluate_claim(c["captured"], summary).value_text() == "yes"


def test_a_runs_short_table_has_its_metrics_in_order_and_only_those():
    entry = good_summary()["runs"]["thrusters"]
    rows = dict(cl.run_rows(entry))
    labels = [m.label for m in cl.RUN_METRICS]
    assert len(set(labels)) == len(labels)
    assert list(rows) == [m.label for m in cl.RUN_METRICS if m.label in rows]  # RUN_METRICS' order
    assert rows["ran until"] == "20.0 s" and rows["stopped by"] == "duration reached"
    assert rows["thrusters: smallest sigma_min(Jhat_m)"] == "0.100"
    assert not any(k.startswith(("capture", "tumbling", "observer")) for k in rows)
    assert rows["leaves Q, simulated"] == "–"  # present, not defined: the run did not leave Q
    assert cl.marks_of_run("pd", cl.evaluate(good_summary())) == "pd_deviates ✓ momentum_conserved ✓"


def test_a_ratio_without_its_denominator_names_the_run_that_has_no_value():
    summary = good_summary()
    _set(summary, "decoupling", "error_mm_at.10", None)
    r = cl.evaluate_claim(next(c for c in cl.CLAIMS if c.id == "pd_deviates"), summary)
    assert r.holds is False and r.message == "no value: decoupling ended at 20.0 s (left Q)"


def test_the_bounds_are_the_constants_they_come_from():
    """Each bound justified by a constant of the project is that constant (a change of one shows here)."""
    from ffdrake.analysis import CONVERGED_ERROR_M
    from ffdrake.campaign.summary import PAPER_WORST_DEVIATION_MM
    from ffdrake.observer_report import H_T_S, H_TOLERANCE
    from ffdrake.scenario import load_scenario
    assert BOUND["converges"] == pytest.approx(CONVERGED_ERROR_M * 1e3, rel=1e-12)
    assert BOUND["uncertain_models"] == PAPER_WORST_DEVIATION_MM
    assert BOUND["observer_error"] == H_TOLERANCE and H_T_S == 5.0  # the claim's text says "from 5 s on"
    for name, scenario in (("momentum_conserved", "paper_sec7"), ("thrusters_in_Q", "paper_sec7_thrusters")):
        s = load_scenario(scenario)
        assert BOUND[name] == (s.accuracy if name == "momentum_conserved" else s.sigma_0), name
