"""The controller comparison (issue 8): the momentum decoupling control, the generalized-Jacobian PD (49) and exact
feedback linearization (`fl`), on the same plant, with the nominal model, uncertain models and imperfect sensors.

A comparison is a grid of *cases*: controller x sensor level. Each case is a robustness campaign
(`ffdrake.campaign.records.Campaign`): its nominal response (controller model = plant model) and `members` runs whose
controller and estimator use the perturbed model of member k (`perturb_sdf` with `member_seed(seed, k)`: member k
is the same uncertain model in every case, common random numbers). The sensor noise of member k is seeded by
`noise_seed(seed, k)` (the nominal response by its own seed), independent of the model's draw and of the other
members, and the same in every case (so two controllers at a level see the same noise realization). The
estimator and the controllers see the measured signals; every metric is computed from the true ones.

Sensor levels (`default_levels`; names are folder names):

* `ideal`: continuous, exact measurements (the paper's Sec. VII), with all the uncertain models.
* `sampled`: camera and joint sensors sampled at 2 kHz (zero-order holds) with no transport delay. A sensor
  hold and the 2 kHz torque hold update at the same instants, so the torque held over [t_k, t_k+1) is computed
  from the measurement of t_k-1: one sample (0.5 ms) of loop delay.
* `delay_0.5ms`, `delay_1ms`, `delay_2ms`: the same plus a transport delay.
* `noise_1e-05m`, `noise_1e-04m`, `noise_1e-03m`: continuous, undelayed sensors with white noise drawn at 2 kHz
  (held 0.5 ms), the levels of `noise_config`; this separates the noise from the sampling delay.
* `sampled_noise_1e-05m`, `sampled_noise_1e-04m`: noise on sensors sampled at 2 kHz (what a real loop has).
* `detuned_*`: the rotational gains K_r and D_r divided by 10 (K_r / D_r, the slow rotational time constant of
  ~1 s, unchanged), ideal, sampled and with transport delays up to 5 ms (see "The roll mode" below).

The roll mode. With the paper's D_r = 20 N m s/rad on the last link's roll inertia (0.01 kg m^2) the fastest
closed-loop pole is at -D_r / I = -2000 1/s: the 2 kHz torque hold gives dt * lambda = 1.0 (deadbeat, stable,
`scenario.sampling_stability_ratio`). With d samples of loop delay, the roll rate follows w_k+1 = w_k - a w_k-d
(a = dt * lambda): stable for d = 0, marginal for d = 1 (|z| = sqrt(a) = 1) and unstable for d >= 2 (the largest
root of z^3 - z^2 + 1 has |z| = 1.15). So sensors sampled at the control rate already put the roll on the edge
and any transport delay makes every controller diverge within ~15 ms. The detuned levels move that pole to
-200 1/s (continuous-time delay margin pi / (2 * 200 1/s) = 7.9 ms).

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
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from ffdrake import metrics
from ffdrake.atomic import jsonable, write_csv, write_json
from ffdrake.campaign import records, runner
from ffdrake.campaign.perturbation import Uncertainty
from ffdrake.campaign.summary import finish_campaign
from ffdrake.errors import CampaignError
from ffdrake.metrics import EE_STILL_MM, LATE_T_S

CONTROLLERS = ("decoupling", "pd", "fl")
DEFAULT_SCENARIO = "paper_sec7"
DEFAULT_DURATION_S = 12.0  # s: the step response (the decoupling control is below 0.05 mm from 5.7 s)
QUICK_DURATION_S = 2.0  # s
SENSOR_RATE_HZ = 2000.0  # Hz: the sensors' sample rate (the paper's control rate)
DIVERGED_QDOT_RAD_S = 10.0  # rad/s: a joint rate 100 times the step response's largest (~0.1 rad/s)
NOMINAL_NOISE_KEY = 2 ** 31  # the spawn key of the nominal response's noise seed
ADVANTAGE_FACTOR = 2.0  # the decoupling control "has an advantage" while its final error is < PD's / this
DETUNE = 0.1  # the detuned levels' factor on K_r and D_r

# Noise of a level, relative to its camera position noise sigma_p [m] (see `noise_config`).
ANGLE_PER_M = 10.0  # rad/m: angle noise = sigma_p / 0.1 m (target features 0.1 m apart)
RATE_PER_S = 30.0  # 1/s: velocity noise = 30 * position noise (a ~30 Hz second-order filtered derivative at 2 kHz)
JOINT_RAD_PER_M = 1.0  # rad/m: encoder noise = sigma_p / 1 m (the same EE error over a 1 m arm)


# ---------------------------------------------------------------------------------------------------------------
# Levels.


@dataclass(frozen=True)
class SensorLevel:
    """One sensor condition of the comparison. Args:
        name: folder name. family: the axis it belongs to (for the table and the findings), in order within it.
        camera, joint_sensors: overrides of the scenario's CameraConfig / JointSensorConfig fields.
        gains: overrides of GainsConfig fields ({} = the scenario's). members: uncertain models run at this level
            (None = all of the comparison's n; else at most this many). reference: the level whose nominal
            response this level's nominal is compared with (its "deviation from ideal").
        noise_m: the camera position noise [m]. delay_s: the transport delay [s]. sample_rate_hz: 0 = continuous.
    """

    name: str
    family: str
    camera: dict = field(default_factory=dict)
    joint_sensors: dict = field(default_factory=dict)
    gains: dict = field(default_factory=dict)
    members: int | None = None
    reference: str = "ideal"
    noise_m: float = 0.0
    delay_s: float = 0.0
    sample_rate_hz: float = 0.0

    def describe(self) -> str:
        parts = ["continuous sensors" if not self.sample_rate_hz else f"sensors at {self.sample_rate_hz:g} Hz"]
        if self.delay_s:
            parts.append(f"delay {self.delay_s * 1e3:g} ms")
        if self.noise_m:
            parts.append(f"noise {self.noise_m:g} m")
        if self.gains:
            parts.append(", ".join(f"{k} = {v:g}" for k, v in self.gains.items()))
        return ", ".join(parts)


def noise_config(sigma_p: float, *, rate_hz: float = 0.0, period_s: float = 1.0 / SENSOR_RATE_HZ,
                 delay_s: float = 0.0) -> tuple[dict, dict]:
    """(camera, joint_sensors) overrides for camera position noise sigma_p [m]: angle sigma_p * ANGLE_PER_M [rad],
    linear velocity sigma_p * RATE_PER_S [m/s], angular velocity (angle noise) * RATE_PER_S [rad/s]; encoders
    sigma_p * JOINT_RAD_PER_M [rad], joint rates that * RATE_PER_S [rad/s]. Sampled at rate_hz (0: continuous, the
    noise drawn every period_s), with a transport delay delay_s."""
    ang = sigma_p * ANGLE_PER_M
    q = sigma_p * JOINT_RAD_PER_M
    timing = {"sample_rate_hz": rate_hz, "delay_s": delay_s, "period": period_s}
    camera = {"position": sigma_p, "angle": ang, "linear_velocity": sigma_p * RATE_PER_S,
              "angular_velocity": ang * RATE_PER_S, **timing}
    joints = {"q": q, "qdot": q * RATE_PER_S, **timing}
    return camera, joints


def level(name: str, family: str, *, noise_m: float = 0.0, rate_hz: float = 0.0, delay_s: float = 0.0,
          gains: dict | None = None, members: int | None = None, reference: str = "ideal") -> SensorLevel:
    cam, js = noise_config(noise_m, rate_hz=rate_hz, delay_s=delay_s)
    return SensorLevel(name, family, cam, js, dict(gains or {}), members, reference, noise_m, delay_s, rate_hz)


def default_levels(*, noise_members: int = 2, sampled_members: int = 4, delay_members: int = 2,
                   gains=None) -> list[SensorLevel]:
    """The levels of the full comparison (see the module docstring). `gains` (a GainsConfig, default the
    paper's) sets the detuned levels' K_r, D_r (DETUNE times its own)."""
    from ffdrake.scenario import GainsConfig
    g = gains or GainsConfig()
    detuned = {"K_r": g.K_r * DETUNE, "D_r": g.D_r * DETUNE}
    r = SENSOR_RATE_HZ
    out = [level("ideal", "uncertainty", members=None),
           level("sampled", "sampling and delay", rate_hz=r, members=sampled_members)]
    out += [level(f"delay_{d * 1e3:g}ms", "sampling and delay", rate_hz=r, delay_s=d, members=delay_members)
            for d in (0.5e-3, 1e-3, 2e-3)]
    out += [level(f"noise_{s:.0e}m", "noise", noise_m=s, members=noise_members) for s in (1e-5, 1e-4, 1e-3)]
    out += [level(f"sampled_noise_{s:.0e}m", "noise, sampled", noise_m=s, rate_hz=r, members=0)
            for s in (1e-5, 1e-4)]
    out += [level("detuned_ideal", "detuned: sampling and delay", gains=detuned, members=0,
                  reference="detuned_ideal"),
            level("detuned_sampled", "detuned: sampling and delay", rate_hz=r, gains=detuned, members=0,
                  reference="detuned_ideal")]
    out += [level(f"detuned_delay_{d * 1e3:g}ms", "detuned: sampling and delay", rate_hz=r, delay_s=d,
                  gains=detuned, members=0, reference="detuned_ideal") for d in (0.5e-3, 1e-3, 2e-3, 5e-3)]
    return out


def quick_levels() -> list[SensorLevel]:
    """A reduced set (`ffdrake compare --quick`, tests): ideal, sampled, one delay, one noise level."""
    r = SENSOR_RATE_HZ
    return [level("ideal", "uncertainty"), level("sampled", "sampling and delay", rate_hz=r),
            level("delay_1ms", "sampling and delay", rate_hz=r, delay_s=1e-3),
            level("noise_1e-04m", "noise", noise_m=1e-4)]


def select_levels(levels: Sequence[SensorLevel], names: Sequence[str] | None) -> list[SensorLevel]:
    """The levels named (all if None), refusing unknown names; a reference level is added when missing."""
    if not names:
        return list(levels)
    by = {lv.name: lv for lv in levels}
    bad = [x for x in names if x not in by]
    if bad:
        raise CampaignError(f"unknown level(s) {bad}; choose from {list(by)}.")
    keep = set(names) | {by[x].reference for x in names if by[x].reference in by}
    return [lv for lv in levels if lv.name in keep]


# ---------------------------------------------------------------------------------------------------------------
# Seeds, cases, tasks.


def noise_seed(campaign_seed: int, index: int) -> int:
    """The sensor-noise seed of member `index` (-1: the nominal response): 31 bits of
    SeedSequence(campaign_seed, spawn_key=(index, 1)), independent of member_seed's stream (spawn key (index,))."""
    if campaign_seed < 0:
        raise CampaignError(f"seed {campaign_seed}: give a seed >= 0.")
    key = int(index) if index >= 0 else NOMINAL_NOISE_KEY
    ss = np.random.SeedSequence(int(campaign_seed), spawn_key=(key, 1))
    return int(ss.generate_state(1, dtype=np.uint32)[0] >> 1)


@dataclass
class Case:
    """One controller at one level: a campaign in OUT/cases/LEVEL/CONTROLLER."""

    controller: str
    level: SensorLevel
    campaign: records.Campaign

    @property
    def key(self) -> tuple[str, str]:
        return self.level.name, self.controller

    def tasks(self) -> list[records.MemberTask]:
        """The campaign's tasks, each with its own noise seed in its scenario."""
        c = self.campaign
        return [dataclasses.replace(t, scenario=dataclasses.replace(t.scenario, seed=noise_seed(c.seed, t.index)))
                for t in c.tasks()]


def case_scenario(base, controller: str, lv: SensorLevel):
    """The scenario of a case: `base` with the controller, the level's sensors and gains."""
    from ffdrake.scenario import with_changes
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


def simulate_case(scenario, *, controller_model_text: str | None = None, qdot_limit: float = DIVERGED_QDOT_RAD_S,
                  max_wall_s: float | None = None):
    """One run of a case: `ffdrake.simulation.simulate` with two more stop conditions, |qdot|_inf > qdot_limit
    [rad/s] ("diverged: ...") and, if given, a wall-clock limit ("wall limit: ..."), and the torque's peak tracked at
    every integrator step. Returns (Traces, metrics.TorquePeak)."""
    from ffdrake.scenario import build_diagram
    from ffdrake.simulation import StopCondition, simulate

    st = build_diagram(scenario, controller_model_text=controller_model_text)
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


def roll_loop_radius(a: float, d: int) -> float:
    """The spectral radius of w_k+1 = w_k - a w_k-d: a first-order mode of the loop (the EE roll, a = dt * D_r / I)
    behind a torque hold of period dt with d samples of loop delay. < 1: stable; 1: marginal; > 1: diverges."""
    if d < 0 or not a >= 0:
        raise ValueError(f"roll_loop_radius: give a >= 0 and d >= 0 (got a = {a}, d = {d}).")
    c = np.zeros(d + 2)
    c[0], c[1] = 1.0, -1.0
    c[-1] += a
    return float(np.abs(np.roots(c)).max()) if len(c) > 1 else 0.0


def loop_delay_samples(lv: SensorLevel, control_rate_hz: float) -> int | None:
    """The loop delay of a level in torque-hold samples: 0 for continuous sensors; 1 + delay * rate for sensors
    sampled at the control rate (their hold and the torque hold update at the same instants, so the torque reads
    the previous sample); None otherwise (no such simple model)."""
    if not control_rate_hz:
        return None
    if not lv.sample_rate_hz:
        return 0 if not lv.delay_s else None
    if abs(lv.sample_rate_hz - control_rate_hz) > 1e-9 * control_rate_hz:
        return None
    return 1 + int(round(lv.delay_s * control_rate_hz))


def roll_prediction(scenario, lv: SensorLevel) -> dict:
    """{a, loop_delay_samples, radius}: a = dt * lambda_max(M_e^-1 D) of the scenario's gains at q(0) (the EE roll,
    scenario.sampling_stability_ratio) and `roll_loop_radius` for the level's loop delay (None if unknown)."""
    from ffdrake.scenario import initial_state, sampling_stability_ratio, scenario_gains
    model = plant_model(scenario)
    a = sampling_stability_ratio(model, initial_state(scenario, model).q, scenario_gains(scenario, model.r),
                                 scenario.control_rate_hz)
    d = loop_delay_samples(lv, scenario.control_rate_hz)
    return {"a": a, "loop_delay_samples": d, "radius": None if d is None else roll_loop_radius(a, d)}


_MODELS: dict = {}


def plant_model(scenario):
    """The plant's RobotModel of a scenario (cached per process)."""
    key = (scenario.model, tuple(scenario.redundant_joints))
    if key not in _MODELS:
        from pydrake.systems.framework import DiagramBuilder

        from ffdrake.plant import add_free_floating_plant, robot_model
        redundant = tuple(j - 1 for j in scenario.redundant_joints) or None
        _MODELS[key] = robot_model(add_free_floating_plant(DiagramBuilder(), scenario.model), redundant=redundant)
    return _MODELS[key]


class _Capture:
    """A member_fn for records.execute_member that keeps what it simulated (the traces and the torque peak)."""

    def __init__(self, max_wall_s: float | None):
        self.max_wall_s, self.traces, self.peak = max_wall_s, None, None

    def __call__(self, task, model_text):
        self.traces, self.peak = simulate_case(task.scenario, controller_model_text=model_text,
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
        rec["compare"] = metrics.run_metrics(cap.traces, plant_model(task.scenario), task.scenario.sigma_0, cap.peak)
    return jsonable(rec)


# ---------------------------------------------------------------------------------------------------------------
# The comparison.


COST_ORDER = {"fl": 0, "decoupling": 1, "pd": 2}  # submit the slowest controller's runs first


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
    from ffdrake.scenario import load_scenario, with_changes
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


# ---------------------------------------------------------------------------------------------------------------
# Tables.

CASE_COLUMNS = (
    "level", "controller", "family", "sensors", "sample_rate_hz", "delay_ms", "noise_m", "K_r", "D_r", "members",
    "runs_done", "failed", "diverged", "nominal_status", "nominal_stop_reason", "nominal_t_stop_s",
    "nominal_final_error_mm", "nominal_final_angle_error_deg", "nominal_max_error_last_mm",
    "nominal_deviation_from_reference_mm", "nominal_peak_tau_Nm", "nominal_peak_tau_late_Nm",
    "nominal_t_leave_Q_s", "nominal_t_leave_Q_source", "members_final_error_median_mm",
    "members_final_error_max_mm", "worst_deviation_mm", "median_deviation_mm", "worst_member",
    "worst_deviation_mm_all", "members_peak_tau_max_Nm", "members_peak_tau_late_max_Nm", "members_t_leave_Q_min_s",
    "members_t_leave_Q_max_s", "roll_a", "roll_loop_delay_samples", "roll_radius_predicted", "stop_reasons",
    "wall_s_runs")

RUN_COLUMNS = (
    "level", "controller", "member", "seed", "noise_seed", "status", "stop_kind", "stop_reason", "t_stop",
    "final_error_mm", "final_angle_error_deg", "max_error_last_mm", "error_change_last_mm", "deviation_mm",
    "peak_tau_Nm",
    "peak_tau_late_Nm", "t_leave_Q_s", "t_leave_Q_source", "sigma_min_end", "wall_s")


OK_ONLY = ("final_error_mm", "final_angle_error_deg", "max_error_last_mm", "error_change_last_mm")


def _m(rec: dict | None, key: str):
    """A metric of a run's record (None for a missing run; the error metrics None for a run that did not reach its
    duration: they would be the error where it stopped). t_leave_Q_s of a prediction is kept only if the EE was at
    rest (error_change_last_mm from the record's response, also for records written before that rule)."""
    if rec is None:
        return None
    c = rec.get("compare") or {}
    if key in OK_ONLY and rec["status"] != "ok":
        return None
    if key == "error_change_last_mm":
        return metrics.change_mm(*records.response(rec))
    if key in ("t_leave_Q_s", "t_leave_Q_source") and c.get("t_leave_Q_source") == "predicted":
        ch = metrics.change_mm(*records.response(rec))
        if ch is None or ch > EE_STILL_MM:
            return None if key == "t_leave_Q_s" else "not predicted"
    return c.get(key)


def _stats(values) -> tuple:
    v = [x for x in values if x is not None]
    return (float(np.median(v)), float(max(v))) if v else (None, None)


def run_rows(cases: Sequence[Case]) -> tuple[list[dict], dict]:
    """One row per run (RUN_COLUMNS) and the records by case key: {key: (nominal, members)}."""
    rows, recs = [], {}
    for case in cases:
        nominal, members = records.load_records(case.campaign)
        recs[case.key] = (nominal, members)
        for rec in ([nominal] if nominal else []) + members:
            dev = None if rec is nominal or nominal is None else records.deviation_mm(rec, nominal)
            rows.append({
                "level": case.level.name, "controller": case.controller, "member": rec["member"],
                "seed": rec["seed"], "noise_seed": rec.get("noise_seed"), "status": rec["status"],
                "stop_kind": _m(rec, "stop_kind"), "stop_reason": rec["stop_reason"] or rec["reason"],
                "t_stop": rec["t_stop"], "final_error_mm": _m(rec, "final_error_mm"),
                "final_angle_error_deg": _m(rec, "final_angle_error_deg"),
                "max_error_last_mm": _m(rec, "max_error_last_mm"),
                "error_change_last_mm": _m(rec, "error_change_last_mm"), "deviation_mm": dev,
                "peak_tau_Nm": _m(rec, "peak_tau_Nm"), "peak_tau_late_Nm": _m(rec, "peak_tau_late_Nm"),
                "t_leave_Q_s": _m(rec, "t_leave_Q_s"), "t_leave_Q_source": _m(rec, "t_leave_Q_source"),
                "sigma_min_end": _m(rec, "sigma_min_end"), "wall_s": rec.get("wall_s")})
    return rows, recs


def case_rows(cases: Sequence[Case], recs: dict, sums: dict) -> list[dict]:
    """One row per case (CASE_COLUMNS), from the records and the campaign summaries by case key."""
    rows = []
    for case in cases:
        lv, s, cs = case.level, case.campaign.scenario, sums[case.key]
        nominal, members = recs[case.key]
        ref = recs.get((lv.reference, case.controller), (None, []))[0]
        runs = ([nominal] if nominal else []) + members
        kinds = {}
        for r in runs:
            k = _m(r, "stop_kind") or ("exception" if r["status"] == "failed" else "?")
            kinds[k] = kinds.get(k, 0) + 1
        tq = [_m(m, "t_leave_Q_s") for m in members]
        tq = [x for x in tq if x is not None]
        med_fe, max_fe = _stats(_m(m, "final_error_mm") for m in members)
        peaks = [x for x in (_m(m, "peak_tau_Nm") for m in members) if x is not None]
        peaks_late = [x for x in (_m(m, "peak_tau_late_Nm") for m in members) if x is not None]
        roll = roll_prediction(s, lv)
        rows.append({
            "level": lv.name, "controller": case.controller, "family": lv.family, "sensors": lv.describe(),
            "sample_rate_hz": lv.sample_rate_hz, "delay_ms": lv.delay_s * 1e3, "noise_m": lv.noise_m,
            "K_r": s.gains.K_r, "D_r": s.gains.D_r, "members": case.campaign.n, "runs_done": len(runs),
            "failed": sum(r["status"] == "failed" for r in runs), "diverged": kinds.get("diverged", 0),
            "nominal_status": nominal["status"] if nominal else None,
            "nominal_stop_reason": (nominal["stop_reason"] or nominal["reason"]) if nominal else None,
            "nominal_t_stop_s": nominal["t_stop"] if nominal else None,
            "nominal_final_error_mm": _m(nominal, "final_error_mm"),
            "nominal_final_angle_error_deg": _m(nominal, "final_angle_error_deg"),
            "nominal_max_error_last_mm": _m(nominal, "max_error_last_mm"),
            # over the whole run only (a run that stopped early has no comparable deviation)
            "nominal_deviation_from_reference_mm": (
                None if not nominal or nominal["status"] != "ok" else 0.0 if lv.reference == lv.name else
                records.deviation_mm(nominal, ref) if ref else None),
            "nominal_peak_tau_Nm": _m(nominal, "peak_tau_Nm"),
            "nominal_peak_tau_late_Nm": _m(nominal, "peak_tau_late_Nm"),
            "nominal_t_leave_Q_s": _m(nominal, "t_leave_Q_s"),
            "nominal_t_leave_Q_source": _m(nominal, "t_leave_Q_source"),
            "members_final_error_median_mm": med_fe, "members_final_error_max_mm": max_fe,
            "worst_deviation_mm": cs["worst_deviation_mm"], "median_deviation_mm": cs["median_deviation_mm"],
            "worst_member": cs["worst_member"], "worst_deviation_mm_all": cs["worst_deviation_mm_all"],
            "members_peak_tau_max_Nm": max(peaks, default=None),
            "members_peak_tau_late_max_Nm": max(peaks_late, default=None),
            "members_t_leave_Q_min_s": min(tq, default=None), "members_t_leave_Q_max_s": max(tq, default=None),
            "roll_a": roll["a"], "roll_loop_delay_samples": roll["loop_delay_samples"],
            "roll_radius_predicted": roll["radius"],
            "stop_reasons": "; ".join(f"{k}: {v}" for k, v in sorted(kinds.items())),
            "wall_s_runs": float(sum(r.get("wall_s") or 0.0 for r in runs))})
    return rows


def _final_errors(recs_case) -> list[float | None]:
    """Final errors of every run of a case (None for a run that did not reach its duration)."""
    nominal, members = recs_case
    return [_m(r, "final_error_mm") if r["status"] == "ok" else None
            for r in ([nominal] if nominal else []) + members]


def advantage(dec, pd) -> dict:
    """The decoupling control against PD at one level, from the final errors of their runs (None = the run did
    not reach its duration): "holds" if every decoupling run finished and its median final error is below PD's
    median / ADVANTAGE_FACTOR (PD runs that failed count as worse)."""
    d_ok, p_ok = [x for x in dec if x is not None], [x for x in pd if x is not None]
    res = {"decoupling_median_mm": float(np.median(d_ok)) if d_ok else None,
           "pd_median_mm": float(np.median(p_ok)) if p_ok else None,
           "decoupling_failed": len(dec) - len(d_ok), "pd_failed": len(pd) - len(p_ok)}
    if not dec or not pd:
        res["verdict"] = "missing"
    elif not d_ok and not p_ok:
        res["verdict"] = "lost: both diverge or stop"
    elif len(d_ok) < len(dec):
        res["verdict"] = "lost: decoupling runs fail"
    elif not p_ok:
        res["verdict"] = "holds: PD runs fail"
    else:
        ratio = res["pd_median_mm"] / res["decoupling_median_mm"] if res["decoupling_median_mm"] else math.inf
        res["ratio_pd_over_decoupling"] = ratio
        res["verdict"] = "holds" if ratio > ADVANTAGE_FACTOR else "lost"
    return res


def findings(cases: Sequence[Case], recs: dict, rows: Sequence[dict]) -> dict:
    """What the numbers say, computed: the three controllers at the ideal level (nominal and uncertain), and per
    level the decoupling control's advantage over PD, with the first level of each family where it is lost."""
    by = {(r["level"], r["controller"]): r for r in rows}
    levels = list(dict.fromkeys(c.level.name for c in cases))
    fam = {c.level.name: c.level.family for c in cases}
    out: dict = {"ideal": {}, "advantage": {}, "advantage_lost_at": {}}
    for ctl in CONTROLLERS:
        r = by.get(("ideal", ctl))
        if r:
            out["ideal"][ctl] = {k: r[k] for k in ("nominal_final_error_mm", "nominal_final_angle_error_deg",
                                                   "members_final_error_median_mm", "members_final_error_max_mm",
                                                   "worst_deviation_mm", "median_deviation_mm", "failed",
                                                   "nominal_peak_tau_Nm", "nominal_t_leave_Q_s")}
    for lv in levels:
        if (lv, "decoupling") in recs and (lv, "pd") in recs:
            a = advantage(_final_errors(recs[(lv, "decoupling")]), _final_errors(recs[(lv, "pd")]))
            out["advantage"][lv] = a
            f = fam[lv]
            if not a["verdict"].startswith("holds") and f not in out["advantage_lost_at"]:
                out["advantage_lost_at"][f] = lv
    for f in dict.fromkeys(fam.values()):
        out["advantage_lost_at"].setdefault(f, None)
    fl, dec = out["ideal"].get("fl"), out["ideal"].get("decoupling")
    if fl and dec:
        out["fl_vs_decoupling_ideal"] = {
            "nominal_final_error_ratio": _ratio(fl["nominal_final_error_mm"], dec["nominal_final_error_mm"]),
            "worst_deviation_ratio": _ratio(fl["worst_deviation_mm"], dec["worst_deviation_mm"]),
            "members_final_error_median_ratio": _ratio(fl["members_final_error_median_mm"],
                                                       dec["members_final_error_median_mm"])}
    return out


def _ratio(a, b):
    return None if a is None or b is None or b == 0 else float(a / b)


def write_comparison(out: Path, cases: Sequence[Case], sums: dict, *, base, n: int, seed: int,
                     uncertainty: Uncertainty, wall_s: float, lost: int = 0, plot: bool = True) -> dict:
    """compare.csv, compare_runs.csv, compare.json and the plots from the cases' records on disk and their campaign
    summaries (`sums`, by case key)."""
    out = Path(out)
    runs, recs = run_rows(cases)
    rows = case_rows(cases, recs, sums)
    write_csv(out / "compare.csv", rows, CASE_COLUMNS)
    write_csv(out / "compare_runs.csv", runs, RUN_COLUMNS)
    levels = list({c.level.name: c.level for c in cases}.values())
    summary = {
        "n": n, "seed": seed, "duration_s": base.duration_s, "scenario": dataclasses.asdict(base),
        "uncertainty": dataclasses.asdict(uncertainty), "controllers": list(dict.fromkeys(c.controller for c in cases)),
        "levels": [{**dataclasses.asdict(lv), "sensors": lv.describe()} for lv in levels],
        "noise_model": {"angle_per_m": ANGLE_PER_M, "rate_per_s": RATE_PER_S, "joint_rad_per_m": JOINT_RAD_PER_M},
        "diverged_qdot_rad_s": DIVERGED_QDOT_RAD_S, "advantage_factor": ADVANTAGE_FACTOR,
        "wall_s": wall_s, "run_wall_s_total": float(sum(r["wall_s"] or 0.0 for r in runs)), "runs": len(runs),
        "lost": lost,
        "cases": rows, "findings": findings(cases, recs, rows),
        "files": {"cases": "compare.csv", "runs": "compare_runs.csv", "case_folders": "cases/LEVEL/CONTROLLER",
                  "plots": ["compare_metrics.png", "compare_responses.png", "compare_uncertainty.png"] if plot
                  else []},
    }
    write_json(out / "compare.json", summary)
    if plot:
        metrics_plot(runs, [lv.name for lv in levels], out / "compare_metrics.png")
        responses_plot(cases, recs, out / "compare_responses.png")
        uncertainty_plot(cases, recs, out / "compare_uncertainty.png")
    return summary


# ---------------------------------------------------------------------------------------------------------------
# Plots.

COLORS = {"decoupling": "C0", "pd": "C1", "fl": "C2"}


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def metrics_plot(runs: Sequence[dict], levels: Sequence[str], path: Path) -> Path:
    """Four panels against the level: final error, deviation from the case's nominal, late peak torque and the time
    to leave Q. Per controller: the nominal run (filled marker), the members (small dots); runs that did not reach
    their duration are drawn as x at the top of the first panel."""
    plt = _plt()
    panels = (("final_error_mm", "final |p_E - p_T| [mm]", True),
              ("deviation_mm", "deviation from own nominal [mm]", True),
              ("peak_tau_late_Nm", f"peak |tau|_inf after {LATE_T_S:g} s [N m]", True),
              ("t_leave_Q_s", "time to leave Q [s]", False))
    fig, axes = plt.subplots(len(panels), 1, figsize=(max(8, 0.75 * len(levels) + 3), 11), sharex=True)
    x0 = {lv: i for i, lv in enumerate(levels)}
    ctls = [c for c in CONTROLLERS if any(r["controller"] == c for r in runs)]
    off = {c: (k - (len(ctls) - 1) / 2) * 0.22 for k, c in enumerate(ctls)}
    for ax, (key, label, log) in zip(axes, panels):
        top = []
        for r in runs:
            if r["level"] not in x0:
                continue
            x = x0[r["level"]] + off[r["controller"]]
            v = r[key]
            nominal = r["member"] == records.NOMINAL
            if r["status"] != "ok":  # its metrics cover the time it ran only
                if key == "final_error_mm":
                    top.append((x, r["controller"]))
                continue
            if v is None or (log and v <= 0):
                continue
            ax.plot(x, v, "o" if nominal else ".", color=COLORS[r["controller"]], ms=7 if nominal else 4,
                    alpha=1.0 if nominal else 0.5, mec="k" if nominal else "none", mew=0.5)
        if log:
            ax.set_yscale("log")
        if top:
            lo, hi = ax.get_ylim()
            for x, c in top:
                ax.plot(x, hi, "x", color=COLORS[c], ms=8, mew=2, clip_on=False)
        ax.set_ylabel(label, fontsize=8)
        ax.grid(True, which="both", alpha=0.3)
    for c in ctls:
        axes[0].plot([], [], "o", color=COLORS[c], mec="k", mew=0.5, label=f"{c} (nominal model)")
    axes[0].plot([], [], ".", color="gray", label="uncertain models")
    axes[0].plot([], [], "x", color="gray", mew=2, label="stopped early (diverged / left Q)")
    axes[0].legend(fontsize=7, ncol=2)
    axes[0].set_title("Controller comparison: decoupling, PD (49), feedback linearization")
    axes[-1].set_xticks(range(len(levels)), levels, rotation=35, ha="right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _response_mm(rec) -> tuple[np.ndarray, np.ndarray]:
    t, e = records.response(rec)
    return t, e * 1e3


def responses_plot(cases: Sequence[Case], recs: dict, path: Path) -> Path:
    """The nominal model's EE position error norm against time, one panel per controller, one line per level."""
    plt = _plt()
    ctls = list(dict.fromkeys(c.controller for c in cases))
    levels = list(dict.fromkeys(c.level.name for c in cases))
    fig, axes = plt.subplots(1, len(ctls), figsize=(5 * len(ctls), 4.2), sharey=True, squeeze=False)
    cmap = plt.get_cmap("tab20")
    for ax, ctl in zip(axes[0], ctls):
        for k, lv in enumerate(levels):
            nominal = recs.get((lv, ctl), (None, []))[0]
            if not nominal or not nominal["t"]:
                continue
            t, e = _response_mm(nominal)
            ls = "-" if nominal["status"] == "ok" else ":"
            ax.plot(t, np.maximum(e, 1e-7), ls, color=cmap(k % 20), lw=1.0, label=lv)
        ax.set_yscale("log")
        ax.set_title(ctl)
        ax.set_xlabel("t [s]")
        ax.grid(True, which="both", alpha=0.3)
    axes[0][0].set_ylabel("|p_E - p_T| [mm] (nominal model)")
    axes[0][-1].legend(fontsize=6, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def uncertainty_plot(cases: Sequence[Case], recs: dict, path: Path, level_name: str = "ideal") -> Path | None:
    """Fig. 6 for each controller at `level_name`: the nominal error norm (black), every member (faint), and below
    member - nominal."""
    plt = _plt()
    ctls = [c.controller for c in cases if c.level.name == level_name]
    if not ctls:
        return None
    fig, axes = plt.subplots(2, len(ctls), figsize=(5 * len(ctls), 6), sharex=True, squeeze=False,
                             gridspec_kw={"height_ratios": [2, 1]})
    for k, ctl in enumerate(ctls):
        nominal, members = recs[(level_name, ctl)]
        ax, ax2 = axes[0][k], axes[1][k]
        if nominal and nominal["t"]:
            tn, en = _response_mm(nominal)
            for m in members:
                t, e = _response_mm(m)
                st = dict(color=COLORS[ctl], alpha=0.35, lw=0.7) if m["status"] == "ok" else \
                    dict(color="C3", alpha=0.6, lw=0.8, ls="--")
                ax.plot(t, np.maximum(e, 1e-7), **st)
                common, im, inn = np.intersect1d(np.round(t, 9), np.round(tn, 9), return_indices=True)
                ax2.plot(common, e[im] - en[inn], **st)
            ax.plot(tn, np.maximum(en, 1e-7), color="k", lw=1.5, label="nominal model")
            ax.plot([], [], color=COLORS[ctl], alpha=0.5, label=f"{len(members)} uncertain models")
        ax.set_yscale("log")
        ax.set_title(f"{ctl} ({level_name})")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
        ax2.axhline(0.0, color="k", lw=0.8)
        ax2.set_xlabel("t [s]")
        ax2.grid(True, alpha=0.3)
    axes[0][0].set_ylabel("|p_E - p_T| [mm]")
    axes[1][0].set_ylabel("member - nominal [mm]")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def print_summary(summary: dict, stream=None) -> None:
    """A short text table of the cases (what `ffdrake compare` prints)."""
    stream = stream or sys.stdout

    def f(x, fmt="{:.3g}"):
        return "-" if x is None else fmt.format(x)
    print(f"{'level':24s} {'controller':10s} {'final [mm]':>11s} {'members med/max':>17s} {'worst dev':>9s} "
          f"{'peak tau':>8s} {'late tau':>8s} {'leave Q':>8s}  stop", file=stream)
    for r in summary["cases"]:
        print(f"{r['level']:24s} {r['controller']:10s} {f(r['nominal_final_error_mm']):>11s} "
              f"{f(r['members_final_error_median_mm']) + '/' + f(r['members_final_error_max_mm']):>17s} "
              f"{f(r['worst_deviation_mm']):>9s} {f(r['nominal_peak_tau_Nm']):>8s} "
              f"{f(r['nominal_peak_tau_late_Nm']):>8s} {f(r['nominal_t_leave_Q_s'], '{:.2f}'):>8s}  "
              f"{r['stop_reasons']}", file=stream)
    fnd = summary["findings"]
    for lv, a in fnd["advantage"].items():
        print(f"decoupling vs PD at {lv}: {a['verdict']}"
              + (f" (PD / decoupling final error = {a['ratio_pd_over_decoupling']:.3g})"
                 if a.get("ratio_pd_over_decoupling") is not None else ""), file=stream)
    print("advantage lost first at: " + json.dumps(fnd["advantage_lost_at"]), file=stream)
