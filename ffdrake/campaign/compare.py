"""The controller comparison: the momentum decoupling control, the generalized-Jacobian PD (49) and exact
feedback linearization (`fl`), on the same plant, with the nominal model, uncertain models and imperfect sensors.

A comparison is a grid of *cases*: controller x sensor level (`ffdrake.campaign.sensor_levels`). Each case is a
robustness campaign (`ffdrake.campaign.records.Campaign`): its nominal response (controller model = plant model) and
`members` runs whose controller and estimator use the perturbed model of member k (`perturbed_robot_model` with
`member_seed(seed, k)`: member k is the same uncertain model in every case, common random numbers). The sensor noise
of member k is seeded by `noise_seed(seed, k)` (the nominal response by its own seed), independent of the model's
draw and of the other members, and the same in every case (so two controllers at a level see the same noise
realization). The estimator and the controllers see the measured signals; every metric is computed from the true
ones. The tables and findings are in `compare_tables`, the plots in `compare_plots`, the loop-delay model of the
roll mode that explains the delay levels in `roll_mode`.

Runs are simulated by `simulate_case`: `ffdrake.simulation.simulate` with two more stop conditions, a joint rate
above `DIVERGED_QDOT_RAD_S` (a diverging loop otherwise drives the integrator to tiny steps for hours) and an
optional wall-clock limit, and the torque's infinity norm tracked at every integrator step (`metrics.TorquePeak`:
the peak of a 2 kHz hold is not missed between logged samples); their metrics are `metrics.run_metrics`.

Files (`run_comparison`): OUT/cases/LEVEL/CONTROLLER/ (a campaign folder each: members/*.json, members.csv,
summary.json, envelope.png), OUT/compare.csv and compare.json (one row per case), OUT/compare_runs.csv (one row
per run), OUT/compare_metrics.png, compare_responses.png, compare_uncertainty.png. See docs/compare.md.
"""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import time
from pathlib import Path
from typing import Sequence

import numpy as np

from ffdrake import metrics
from ffdrake.atomic import jsonable, write_csv, write_json
from ffdrake.campaign import compare_plots, compare_tables, records, runner
from ffdrake.campaign.perturbation import Uncertainty
from ffdrake.campaign.sensor_levels import (ANGLE_PER_M, JOINT_RAD_PER_M, RATE_PER_S, Case, SensorLevel,
                                            default_levels)
from ffdrake.campaign.summary import finish_campaign
from ffdrake.dynamics import RobotModel
from ffdrake.errors import CampaignError
from ffdrake.metrics import LATE_T_S
from ffdrake.scenario import CONTROLLERS, build_diagram, load_scenario, scenario_robot_model, with_changes
from ffdrake.simulation import StopCondition, simulate

DEFAULT_SCENARIO = "paper_sec7"
DEFAULT_DURATION_S = 12.0  # s: the step response (the decoupling control is below 0.05 mm from 5.7 s)
QUICK_DURATION_S = 2.0  # s
DIVERGED_QDOT_RAD_S = 10.0  # rad/s: a joint rate 100 times the step response's largest (~0.1 rad/s)
COST_ORDER = {"fl": 0, "decoupling": 1, "pd": 2}  # submit the slowest controller's runs first


# ---------------------------------------------------------------------------------------------------------------
# Cases.


def case_scenario(base, controller: str, lv: SensorLevel):
    """The scenario of a case: `base` with the controller, the level's sensors and gains."""
    changes = {"controller": controller, "camera": dict(lv.camera), "joint_sensors": dict(lv.joint_sensors)}
    if lv.gains:
        changes["gains"] = dict(lv.gains)
    return with_changes(base, **changes)


def make_cases(base, out: Path, *, n: int, seed: int, levels: Sequence[SensorLevel],
               controllers: Sequence[str] = CONTROLLERS, uncertainty: Uncertainty = Uncertainty()
               ) -> list[Case]:
    out = Path(out)
    cases = []
    for lv in levels:
        k = n if lv.members is None else min(lv.members, n)
        for ctl in controllers:
            if ctl not in CONTROLLERS:
                raise CampaignError(f"controller {ctl!r}: choose from {CONTROLLERS}.")
            c = records.Campaign(case_scenario(base, ctl, lv), out / "cases" / lv.name / ctl, n=k, seed=seed,
                            uncertainty=uncertainty, label=f"{lv.name}/{ctl}")
            cases.append(Case(ctl, lv, c))
    return cases


# ---------------------------------------------------------------------------------------------------------------
# One run.


def simulate_case(scenario, *, controller_model: RobotModel | None = None, qdot_limit: float = DIVERGED_QDOT_RAD_S,
                  max_wall_s: float | None = None):
    """One run of a case: `ffdrake.simulation.simulate` with two more stop conditions, |qdot|_inf > qdot_limit
    [rad/s] ("diverged: ...") and, if given, a wall-clock limit ("wall limit: ..."), and the torque's peak tracked at
    every integrator step. `controller_model`: as build_diagram takes it. Returns (Traces, metrics.TorquePeak)."""

    st = build_diagram(scenario, controller_model=controller_model)
    n = st.plant_model.n

    def diverged(t: float, x: np.ndarray) -> str | None:
        qd = float(np.abs(x[-n:]).max())
        return f"|qdot|_inf = {qd:.3g} rad/s > {qdot_limit:g} rad/s" if qd > qdot_limit else None

    conditions = [StopCondition("diverged", diverged)]
    if max_wall_s is not None:
        wall0 = time.perf_counter()
        conditions.append(StopCondition("wall limit", lambda t, x: f"{max_wall_s:g} s of wall-clock time"
                                        if time.perf_counter() - wall0 > max_wall_s else None))
    peak = metrics.TorquePeak(st.ffp.plant, LATE_T_S)
    traces = simulate(scenario, setup=st, progress=False, stop_conditions=conditions, on_step=peak)
    return traces, peak


class _Capture:
    """A member_fn for records.execute_member that keeps what it simulated (the traces and the torque peak)."""

    def __init__(self, max_wall_s: float | None):
        self.max_wall_s, self.traces, self.peak = max_wall_s, None, None

    def __call__(self, task, controller_model):
        self.traces, self.peak = simulate_case(task.scenario, controller_model=controller_model,
                                               max_wall_s=self.max_wall_s)
        return self.traces


def execute_compare_member(task: records.MemberTask, max_wall_s: float | None = None) -> dict:
    """One run of a case: records.execute_member's record (status, reason, the response, the factors, ...) with
    `noise_seed` and the `compare` metrics of `metrics.run_metrics`. Never raises for the run's own failures."""
    cap = _Capture(max_wall_s)
    rec = records.execute_member(task, cap)
    rec["noise_seed"] = int(task.scenario.seed)
    rec["compare"] = {}
    if cap.traces is not None:
        model = scenario_robot_model(task.scenario)
        rec["compare"] = metrics.run_metrics(cap.traces, model, task.scenario.sigma_0, cap.peak)
    return jsonable(rec)


# ---------------------------------------------------------------------------------------------------------------
# The comparison.


def run_comparison(out, *, scenario=None, n: int = records.PAPER_MEMBERS, duration_s: float = DEFAULT_DURATION_S,
                   seed: int = 0, levels: Sequence[SensorLevel] | None = None,
                   controllers: Sequence[str] = CONTROLLERS, uncertainty: Uncertainty = Uncertainty(),
                   executor: cf.Executor | None = None, resume: bool = False, progress: bool = True,
                   plot: bool = True, max_wall_s: float | None = None) -> dict:
    """Run every case of the comparison through one executor and write OUT (see the module docstring).

    scenario: the base scenario (default paper_sec7); duration_s replaces its duration (0 keeps it). n: the
    uncertain models of the `ideal` level (other levels run at most their own `members`). executor: anything
    with submit(fn, *args) -> Future (default: a process pool over all cores). resume: keep the runs on disk.
    max_wall_s: a wall-clock limit per run. Returns the summary (also OUT/compare.json)."""
    out = Path(out)
    base = scenario if scenario is not None else load_scenario(DEFAULT_SCENARIO)
    if duration_s:
        base = with_changes(base, duration_s=duration_s)
    levels = list(levels) if levels is not None else default_levels(gains=base.gains)
    names = [lv.name for lv in levels]
    if len(set(names)) != len(names):
        raise CampaignError(f"two levels share a name: {names}.")
    cases = make_cases(base, out, n=n, seed=seed, levels=levels, controllers=controllers, uncertainty=uncertainty)
    wall0 = time.perf_counter()
    todo, total, already = runner.pending_tasks([(case.campaign, case.tasks()) for case in cases], resume)
    todo.sort(key=lambda ct: COST_ORDER.get(ct[1].scenario.controller, 9))
    lost = runner.execute_pending(todo, execute_compare_member, (max_wall_s,), executor=executor,
                                  bar=runner.Progress("compare", total, already, enabled=progress),
                                  what="compare: interrupted; finished runs are kept")
    wall = time.perf_counter() - wall0
    sums = {case.key: finish_campaign(case.campaign, wall_s=wall, lost=lost.get(str(case.campaign.out), []),
                                      plot=plot) for case in cases}
    return write_comparison(out, cases, sums, base=base, n=n, seed=seed, uncertainty=uncertainty, wall_s=wall,
                            lost=sum(len(v) for v in lost.values()), plot=plot)


def write_comparison(out: Path, cases: Sequence[Case], sums: dict, *, base, n: int, seed: int,
                     uncertainty: Uncertainty, wall_s: float, lost: int = 0, plot: bool = True) -> dict:
    """compare.csv, compare_runs.csv, compare.json and the plots from the cases' records on disk and their campaign
    summaries (`sums`, by case key)."""
    out = Path(out)
    runs, recs = compare_tables.run_rows(cases)
    rows = compare_tables.case_rows(cases, recs, sums)
    write_csv(out / "compare.csv", rows, compare_tables.CASE_COLUMNS)
    write_csv(out / "compare_runs.csv", runs, compare_tables.RUN_COLUMNS)
    levels = list({c.level.name: c.level for c in cases}.values())
    summary = {
        "n": n, "seed": seed, "duration_s": base.duration_s, "scenario": dataclasses.asdict(base),
        "uncertainty": dataclasses.asdict(uncertainty), "controllers": list(dict.fromkeys(c.controller for c in cases)),
        "levels": [{**dataclasses.asdict(lv), "sensors": lv.describe()} for lv in levels],
        "noise_model": {"angle_per_m": ANGLE_PER_M, "rate_per_s": RATE_PER_S, "joint_rad_per_m": JOINT_RAD_PER_M},
        "diverged_qdot_rad_s": DIVERGED_QDOT_RAD_S, "advantage_factor": compare_tables.ADVANTAGE_FACTOR,
        "wall_s": wall_s, "run_wall_s_total": float(sum(r["wall_s"] or 0.0 for r in runs)), "runs": len(runs),
        "lost": lost,
        "cases": rows, "findings": compare_tables.findings(cases, recs, rows),
        "files": {"cases": "compare.csv", "runs": "compare_runs.csv", "case_folders": "cases/LEVEL/CONTROLLER",
                  "plots": ["compare_metrics.png", "compare_responses.png", "compare_uncertainty.png"] if plot
                  else []},
    }
    write_json(out / "compare.json", summary)
    if plot:
        compare_plots.metrics_plot(runs, [lv.name for lv in levels], out / "compare_metrics.png")
        compare_plots.responses_plot(cases, recs, out / "compare_responses.png")
        compare_plots.uncertainty_plot(cases, recs, out / "compare_uncertainty.png")
    return summary
