"""ffdrake.campaign.capture_campaign and `ffdrake montecarlo --capture`: the cases, their seeds and folders, the
plant's perturbed target, the classification of failures, the case summaries, and one reduced campaign.

The reduced campaign (2 members and the nominal response, one case, 3 s: the grasp closes near 2.3 s) tests the
machinery (records with their capture entry, the files, resume), which does not depend on the length of a run.

Tolerances:
* h_cmd scaling, seeds, folder names: exact (the same arithmetic, the same integers).
* The plant's target inertia against the draws: 1e-12 relative (Drake reads the decimal text perturb_sdf wrote with
  repr, i.e. the same doubles; products of two doubles round at 1e-16).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from pydrake.systems.framework import DiagramBuilder

from ffdrake.campaign import capture_campaign as cc
from ffdrake.campaign import executors, perturbation, records
from ffdrake.cli import main as cli_main
from ffdrake.models import target_path
from ffdrake.plant import add_free_floating_plant
from ffdrake.scenario import build_diagram, load_scenario, with_changes
from ffdrake.simulation import simulate
from ffdrake.target import target_body

SEED = 3


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(cc.DEFAULT_SCENARIO)


def test_cases_scale_the_command_with_the_rate_and_share_the_member_seeds(scenario, tmp_path):
    rates, momenta = (1.0, 2.5, 5.0), (0.0, 0.5)
    camps = cc.capture_campaigns(scenario, tmp_path, rates, momenta, n=3, seed=SEED)
    assert [c.out for c in camps] == [tmp_path / f"rate={r:g}_momentum={k:g}" for r in rates for k in momenta]
    assert camps[0].out.name == "rate=1_momentum=0"
    h0, r0 = np.asarray(scenario.thrusters.h_cmd), scenario.target.rate_deg_s
    for c, (r, k) in zip(camps, [(r, k) for r in rates for k in momenta]):
        s = c.scenario
        assert (s.target.rate_deg_s, s.momentum_scale, c.rate_deg_s, c.momentum_scale) == (r, k, r, k)
        np.testing.assert_array_equal(s.thrusters.h_cmd, (r / r0) * h0)
        # nothing else changed: the same scenario once the three fields are put back
        back = with_changes(s, target={"rate_deg_s": r0}, momentum_scale=scenario.momentum_scale,
                            thrusters={"h_cmd": list(scenario.thrusters.h_cmd)})
        assert back == scenario
        tasks = c.tasks()
        assert [t.seed for t in tasks] == [None] + [perturbation.member_seed(SEED, j) for j in range(3)]
    # the packaged rate gives the packaged command back
    same = cc.case_scenario(scenario, r0, scenario.momentum_scale)
    assert same == scenario
    # a different case is a different campaign for --resume; the same case is the same
    assert camps[0].config() != camps[1].config()
    assert camps[0].config() == cc.capture_campaigns(scenario, tmp_path, rates[:1], momenta[:1], n=9,
                                                     seed=SEED)[0].config()


def test_the_target_seed_is_a_stream_apart_from_the_servicer_model():
    seeds = [perturbation.member_seed(SEED, k) for k in range(4)]
    targets = [cc.target_seed(s) for s in seeds]
    assert len(set(targets + seeds)) == 8
    assert targets == [cc.target_seed(s) for s in seeds]  # a function of the member's seed alone


def _target_inertia(ffp):
    body = ffp.plant.GetBodyByName("body", ffp.target)
    M = body.default_spatial_inertia()
    return M.get_mass(), M.get_com(), M.Shift(M.get_com()).CalcRotationalInertia().CopyToFullMatrix3()


def test_the_plant_target_is_perturbed_and_the_filters_keep_the_nominal_one(scenario, tmp_path):
    c = cc.capture_campaigns(scenario, tmp_path, (2.0,), (1.0,), n=3, seed=SEED)[0]
    nominal_task, *members = c.tasks()
    assert cc.perturbed_target(nominal_task) is None
    nominal = add_free_floating_plant(DiagramBuilder(), scenario.model, target=scenario.target.model)
    m0, com0, I0 = _target_inertia(nominal)
    factors = []
    for task in members:
        pt = cc.perturbed_target(task)
        (f,) = pt.factors.values()
        st = build_diagram(task.scenario, target_model_text=pt.sdf)
        m, com, I = _target_inertia(st.ffp)
        assert m == m0 and np.array_equal(com, com0)
        np.testing.assert_array_equal(I - np.diag(np.diag(I)), 0.0)  # still about the same principal axes
        ratio = np.diag(I) / np.diag(I0)
        assert np.all((ratio >= 0.9) & (ratio <= 1.1))
        np.testing.assert_allclose(ratio, f.moments, rtol=1e-12)
        factors.append(f.moments)
        # the target filter's and the laws' body: the scenario's nominal target
        nominal_body = target_body(target_path(scenario.target.model), scenario.target.grasp_frame)
        assert st.target.mass == nominal_body.mass
        np.testing.assert_array_equal(st.target.I_B, nominal_body.I_B)
        np.testing.assert_array_equal(st.target.I_B, I0)
    assert factors[0] != factors[1]  # each member its own draw


def _record(status="ok", stop="duration reached", captured=True, detumbled=True, peaks=(1.0, 2.0),
            limits=(5.0, 5.0), thrust_saturated=False, capture=True, member=0, estimate_left=(0.5, 0.5),
            turning_stopped=None):
    cap = {"captured": captured, "detumbled": detumbled, "joint_torque_limit_Nm": list(limits),
           "thrust_saturated_at_end": thrust_saturated, "propellant_kg": 0.1 * (member + 1),
           "target_moments": [1.0, 1.0, 1.0]}
    if captured:
        cap["grasp"] = {"t_grasp_s": 2.0 + member, "relative_speed_mm_s": 3.0 + member,
                        "relative_rate_deg_s": 0.5, "peak_force_N": 10.0 * (member + 1)}
        cap["detumble"] = {"peak_joint_torque_Nm": list(peaks), "estimate_left_linear_rel": estimate_left[0],
                           "estimate_left_angular_rel": estimate_left[1]}
        if detumbled:
            cap["detumble"]["time_to_detumble_s"] = 20.0 + member
        stopped = detumbled if turning_stopped is None else turning_stopped
        cap["detumble"]["time_to_rest_angular_s"] = 18.0 + member if stopped else None
    return {"version": records.RECORD_VERSION, "member": member, "seed": None, "status": status, "reason": "",
            "stop_reason": stop, "t_stop": 1.0, "final_error_mm": 1.0, "factors": {}, "t": [0.0],
            "error_norm_m": [1e-3], "warnings": [], "capture": cap if capture else None}


@pytest.mark.parametrize("rec, kind", [
    (_record(), None),
    (_record(peaks=(5.0, 1.0)), None),  # at the torque limit but at rest: a success
    (_record(status="failed", stop="left Q: sigma_min(Jhat_m) = 0.01 < sigma_0 = 0.02 at t = 3.0000 s"), "Q"),
    (_record(status="failed", stop="non-finite: state at t = 1.0000 s", capture=False), "error"),
    (_record(status="failed", stop="", capture=False), "error"),  # an exception: no stop reason
    (_record(status="failed", stop="error: integrator failed at t = 1.0000 s"), "error"),
    (_record(captured=False, detumbled=False), "time"),
    (_record(detumbled=False, peaks=(1.0, 5.0)), "joint torque"),
    (_record(detumbled=False, peaks=(1.0, 5.0), thrust_saturated=True), "joint torque"),
    (_record(detumbled=False, thrust_saturated=True), "thrust"),
    (_record(detumbled=False, peaks=(4.99, 4.99)), "time"),
    (_record(status="failed", stop="grasp load: |f| = 60 N > gripper.max_force_N = 50 N at t = 2.5000 s"),
     "grasp load"),
    (_record(detumbled=False, estimate_left=(0.001, 0.002)), "navigation"),  # the estimate at rest, the truth not
    (_record(detumbled=False, estimate_left=(0.001, 0.02)), "time"),
    (_record(detumbled=False, estimate_left=(0.001, 0.002), thrust_saturated=True), "thrust"),
])
def test_failures_are_classified_by_the_limit_that_ended_them(rec, kind):
    assert cc.failure(rec) == kind


def test_a_case_summary_counts_and_summarises_its_members(scenario, tmp_path):
    c = cc.capture_campaigns(scenario, tmp_path, (2.0,), (1.0,), n=5, seed=SEED)[0]
    tasks = c.tasks()
    made = [_record(member=0), _record(member=1),
            _record(member=2, detumbled=False, thrust_saturated=True, turning_stopped=True),
            _record(member=3, captured=False, detumbled=False)]  # member 4 missing
    (c.out / records.MEMBERS_DIR).mkdir(parents=True)
    for task, rec in zip(tasks, [_record(member=-1)] + made):
        rec.update(member=records.NOMINAL if task.index < 0 else task.index, seed=task.seed)
        c.member_path(task).write_text(json.dumps(rec))
    row = cc.case_summary(c)
    assert (row["done"], row["missing"]) == (4, 1)
    assert row["captured_share"] == 3 / 4 and row["detumbled_share"] == 2 / 4 and row["turning_stopped_share"] == 3 / 4
    assert (row["time_to_rest_angular_median_s"], row["time_to_rest_angular_max_s"]) == (19.0, 20.0)
    assert (row["t_grasp_median_s"], row["t_grasp_max_s"]) == (3.0, 4.0)  # members 0-2: 2, 3, 4 s
    assert (row["time_to_detumble_median_s"], row["time_to_detumble_max_s"]) == (20.5, 21.0)
    assert (row["peak_force_median_N"], row["peak_force_max_N"]) == (20.0, 30.0)
    assert row["propellant_max_kg"] == pytest.approx(0.4)
    assert {k: row[cc.failure_column(k)] for k in cc.FAILURES} == \
        {"Q": 0, "grasp load": 0, "joint torque": 0, "thrust": 1, "navigation": 0, "time": 1, "error": 0}
    assert row["nominal_detumbled"] is True and row["nominal_failure"] is None
    on_disk = json.loads((c.out / cc.CASE_JSON).read_text())
    assert on_disk["failed_members"] == {"2": "thrust", "3": "time"}
    with open(c.out / cc.CASE_CSV) as fh:
        assert [r["failure"] for r in csv.DictReader(fh)] == ["", "", "thrust", "time"]
    png = cc.envelope_plot([row, {**row, "momentum_scale": 0.0, "done": 0, "detumbled_share": None}],
                           tmp_path / "envelope.png")
    assert png.stat().st_size > 0


def test_the_command_refuses_bad_options(tmp_path, capsys):
    base = ["montecarlo", "--capture", "--n", "1", "--workers", "0", "--quiet"]
    assert cli_main(base + ["--out", str(tmp_path / "a"), "--rates", "1,x"]) == 2
    assert "--rates" in capsys.readouterr().err
    assert cli_main(base + ["--out", str(tmp_path / "b"), "--sweep", "gains.D_n=1"]) == 2
    assert "--sweep" in capsys.readouterr().err
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def _refuse(task, controller_model):
    raise AssertionError(f"{task.name} was computed again on resume")


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_a_reduced_capture_campaign_on_a_pool_resumed_and_on_dask(tmp_path):
    s = with_changes(load_scenario(cc.DEFAULT_SCENARIO), duration_s=3.0)
    # The nominal run once in this process first, so that numba's cache holds every kernel the members use: the
    # pool's two processes load them instead of both compiling them at once (about a minute of CPU each).
    simulate(s, progress=False)
    with executors.process_pool(2) as pool:
        summary = cc.run_capture(s, tmp_path, (2.0,), (1.0,), n=2, seed=SEED, executor=pool, progress=False)
    (c,) = cc.capture_campaigns(s, tmp_path, (2.0,), (1.0,), n=2, seed=SEED)
    nominal, members = records.load_records(c)
    assert nominal is not None and len(members) == 2
    for task, rec in zip(c.tasks(), [nominal, *members]):
        assert rec["status"] == "ok" and rec["stop_reason"] == "duration reached"
        cap = rec["capture"]
        assert cap["captured"] == (cap["phases"]["detumble"] is not None)
        assert cap["detumbled"] is False  # 3 s: the thrusters began at 2.5 s and are dumping at their limit
        pt = cc.perturbed_target(task)
        assert cap["target_moments"] == ([1.0, 1.0, 1.0] if pt is None else list(pt.factors["body"].moments))
        assert cc.failure(rec) == "thrust"
        assert len(json.dumps(rec)) < 100_000  # no full traces
    (row,) = summary["cases"]
    assert row["captured_share"] == sum(r["capture"]["captured"] for r in members) / 2
    assert row["detumbled_share"] == 0.0 and row["failed_thrust"] == 2
    for name in (cc.CASES_CSV, cc.SUMMARY_JSON, cc.ENVELOPE_PNG):
        assert (tmp_path / name).stat().st_size > 0
    for name in (*cc.CASE_FILES, *records.OUTPUT_FILES):
        assert (c.out / name).is_file(), name
    before = {p.name: p.read_bytes() for p in (c.out / records.MEMBERS_DIR).glob("*.json")}
    again = cc.run_capture(s, tmp_path, (2.0,), (1.0,), n=2, seed=SEED, executor=executors.SerialExecutor(),
                           resume=True, progress=False, member_fn=_refuse)
    assert again["cases"] == summary["cases"]
    assert {p.name: p.read_bytes() for p in (c.out / records.MEMBERS_DIR).glob("*.json")} == before
    assert json.loads(Path(tmp_path / cc.SUMMARY_JSON).read_text())["cases"] == summary["cases"]
    # the same members on a Dask LocalCluster: the same records (less where and how long they ran) and cases
    pytest.importorskip("distributed")
    on_dask = tmp_path / "dask"
    with executors.dask_executor(local_workers=2) as ex:
        dask_summary = cc.run_capture(s, on_dask, (2.0,), (1.0,), n=2, seed=SEED, executor=ex, progress=False)
    (d,) = cc.capture_campaigns(s, on_dask, (2.0,), (1.0,), n=2, seed=SEED)
    dask_nominal, dask_members = records.load_records(d)
    assert [records.comparable(r) for r in (dask_nominal, *dask_members)] == \
        [records.comparable(r) for r in (nominal, *members)]
    assert dask_summary["cases"] == summary["cases"]
