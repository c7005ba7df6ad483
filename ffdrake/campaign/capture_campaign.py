"""The capture campaign: the whole capture of a tumbling target (approach, synchronize, grasp, detumble; the
packaged capture_tumbling) over a grid of cases (tumble rate R, servicer momentum K), each case a campaign of N
members with uncertain models, all through one executor, in OUT/rate=R_momentum=K/.

A case's scenario (`case_scenario`): the target tumbling at R deg/s, the servicer's initial momentum times K
(momentum_scale), and the commanded momentum before the grasp scaled with the rate, h_cmd(R) = (R / R_0) h_cmd(R_0)
(R_0 the scenario's rate). h_cmd is the best window's momentum at R_0; torque-free motion at c w is the same path
traversed c times faster, and the servicer's drift with momentum c h is too, so the momentum that keeps the arm on
the same window of G's motion scales with the rate.

Each member (`simulate_capture_member`): the controller's and estimator's model of the servicer perturbed as in
Fig. 6 (records.MemberTask, perturbation.perturbed_robot_model), and the plant's target inertia perturbed
(`perturbed_target`, perturbation.perturb_sdf of the target's SDF: its principal moments by U(1 - 0.1, 1 + 0.1),
mass and CoM unchanged, TARGET_UNCERTAINTY) from `target_seed` of the member's seed; the target filter and the
laws keep the nominal target. The member's record holds, under "capture", capture_summary.capture_summary of its
traces and the limits it ran into (`summarize_capture`); `failure` says by which limit an unsuccessful member (not
at rest at the end) was stopped: FAILURES.

What the campaign writes (`run_capture`): each case's campaign folder (runner, summary: members/*.json, members.csv,
summary.json, envelope.png) with CASE_JSON and CASE_CSV (`case_summary`), and in OUT: CASES_CSV, SUMMARY_JSON and
ENVELOPE_PNG (the share of members at rest against rate and momentum). See docs/campaigns.md."""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from ffdrake.atomic import write_csv, write_json
from ffdrake.campaign.perturbation import PerturbedSdf, Uncertainty, perturb_sdf
from ffdrake.campaign.records import PAPER_MEMBERS, Campaign, MemberTask, execute_member, load_records
from ffdrake.campaign.runner import Progress, execute_pending, pending_tasks
from ffdrake.campaign.summary import finish_campaign
from ffdrake.capture_summary import DETUMBLED_REL, capture_summary
from ffdrake.dynamics import RobotModel
from ffdrake.errors import CampaignError
from ffdrake.models import target_path
from ffdrake.plots import pyplot
from ffdrake.scenario import Scenario, with_changes
from ffdrake.scenario.start import detumble_torque_limits, scenario_plant
from ffdrake.simulation import simulate
from ffdrake.systems.detumble import joint_torque_limits
from ffdrake.traces import Traces

DEFAULT_SCENARIO = "capture_tumbling"
DEFAULT_RATES_DEG_S = (1.0, 2.0, 3.0, 5.0)
DEFAULT_MOMENTA = (0.0, 0.5, 1.0)
# The plant's target: its principal moments U(0.9, 1.1), mass and CoM as modelled.
TARGET_UNCERTAINTY = Uncertainty(mass=0.0, inertia=0.1, com=0.0)
TARGET_STREAM = 1  # the spawn key of the target's draws under a member's seed (the servicer's use the seed itself)
AT_LIMIT_REL = 1e-6  # a torque or thrust within this fraction of its limit is at it (the laws clip exactly)
# Why an unsuccessful member ended (see `failure`).
FAILURES = ("Q", "grasp load", "joint torque", "thrust", "navigation", "time", "error")
CASE_JSON, CASE_CSV = "capture.json", "capture_members.csv"  # in each case's folder
CASES_CSV, SUMMARY_JSON, ENVELOPE_PNG = "capture_cases.csv", "capture_summary.json", "capture_envelope.png"
CAPTURE_FILES = (CASES_CSV, SUMMARY_JSON, ENVELOPE_PNG)
CASE_FILES = (CASE_JSON, CASE_CSV)
# The per-member quantities summarised per case (median and max): name -> (path in rec["capture"], unit).
QUANTITIES = {
    "t_grasp": (("grasp", "t_grasp_s"), "s"),
    "relative_speed": (("grasp", "relative_speed_mm_s"), "mm_s"),
    "relative_rate": (("grasp", "relative_rate_deg_s"), "deg_s"),
    "peak_force": (("grasp", "peak_force_N"), "N"),
    "time_to_detumble": (("detumble", "time_to_detumble_s"), "s"),
    "time_to_rest_angular": (("detumble", "time_to_rest_angular_s"), "s"),
    "propellant": (("propellant_kg",), "kg"),
}
MEMBER_COLUMNS = ("member", "seed", "status", "captured", "detumbled", "failure", "stop_reason",
                  *(f"{k}_{u}" for k, (_, u) in QUANTITIES.items()), "target_I1", "target_I2", "target_I3")


def case_folder(rate_deg_s: float, momentum_scale: float) -> str:
    """The folder name of a case: rate=R_momentum=K."""
    return f"rate={rate_deg_s:g}_momentum={momentum_scale:g}"


def case_scenario(s: Scenario, rate_deg_s: float, momentum_scale: float) -> Scenario:
    """`s` with the target tumbling at rate_deg_s [deg/s], momentum_scale K, and the pre-grasp momentum command
    h_cmd scaled by rate_deg_s / s.target.rate_deg_s (see the module docstring)."""
    if not s.target.model or not s.target.rate_deg_s:
        raise CampaignError("capture campaign: the scenario needs a target tumbling at a nonzero target.rate_deg_s "
                            "(the momentum command is scaled from it); use capture_tumbling.")
    scale = rate_deg_s / s.target.rate_deg_s
    return with_changes(s, target={"rate_deg_s": float(rate_deg_s)}, momentum_scale=float(momentum_scale),
                        thrusters={"h_cmd": [scale * h for h in s.thrusters.h_cmd]})


@dataclass
class CaptureCampaign(Campaign):
    """One case of the capture campaign (a Campaign whose members also perturb the plant's target). Args, beyond
    Campaign's: rate_deg_s, momentum_scale: the case. target_uncertainty: the plant target's levels."""

    rate_deg_s: float = 0.0
    momentum_scale: float = 1.0
    target_uncertainty: Uncertainty = TARGET_UNCERTAINTY

    def config(self) -> dict:
        return {**super().config(), "capture": {"rate_deg_s": self.rate_deg_s, "momentum_scale": self.momentum_scale,
                                                "target_uncertainty": dataclasses.asdict(self.target_uncertainty)}}


def capture_campaigns(scenario: Scenario, out: Path, rates_deg_s: Sequence[float] = DEFAULT_RATES_DEG_S,
                      momenta: Sequence[float] = DEFAULT_MOMENTA, *, n: int = PAPER_MEMBERS, seed: int = 0,
                      uncertainty: Uncertainty = Uncertainty()) -> list[CaptureCampaign]:
    """One CaptureCampaign per case (rate, momentum), rates outer, in out/rate=R_momentum=K/, all with the same
    campaign seed (member k draws the same numbers in every case: common random numbers)."""
    if not rates_deg_s or not momenta:
        raise CampaignError("capture campaign: give at least one rate (--rates) and one momentum (--momenta).")
    out = Path(out)
    camps = []
    for r in rates_deg_s:
        for k in momenta:
            label = case_folder(r, k)
            camps.append(CaptureCampaign(case_scenario(scenario, r, k), out / label, n=n, seed=seed,
                                         uncertainty=uncertainty, label=label, rate_deg_s=float(r),
                                         momentum_scale=float(k)))
    return camps


def target_seed(member_seed: int) -> int:
    """The seed of a member's target draws: a 64-bit integer from SeedSequence(member_seed, spawn_key=
    (TARGET_STREAM,)), a stream apart from the servicer model's."""
    ss = np.random.SeedSequence(int(member_seed), spawn_key=(TARGET_STREAM,))
    return int(ss.generate_state(1, dtype=np.uint64)[0])


def perturbed_target(task: MemberTask) -> PerturbedSdf | None:
    """The plant's target of a member: the scenario's target SDF with its inertia perturbed by TARGET_UNCERTAINTY
    from target_seed(task.seed); None for the nominal response."""
    if task.seed is None:
        return None
    text = target_path(task.scenario.target.model).read_text()
    return perturb_sdf(text, target_seed(task.seed), TARGET_UNCERTAINTY)


def simulate_capture_member(task: MemberTask, controller_model: RobotModel | None) -> Traces:
    """Simulate one member: the controller and estimator on `controller_model` (None: nominal), the plant's target
    perturbed (perturbed_target). Returns ffdrake.traces.Traces."""
    target = perturbed_target(task)
    return simulate(task.scenario, progress=False, controller_model=controller_model,
                    target_model_text=None if target is None else target.sdf)


def summarize_capture(traces: Traces, task: MemberTask) -> dict:
    """rec["capture"] of a member: capture_summary of its traces, with the limits `failure` reads:
    joint_torque_limit_Nm (the post-capture law's, n), thrust_saturated_at_end (a thruster at f_max at the last
    sample), and target_moments (the plant target's principal-moment factors; ones for the nominal response)."""
    s = task.scenario
    out = capture_summary(traces, s.gripper, isp_s=s.thrusters.isp_s)
    limits = joint_torque_limits(scenario_plant(s))  # the plant the traces ran on, built once per process
    out["joint_torque_limit_Nm"] = [float(x) for x in detumble_torque_limits(s, limits)]
    thrust = np.asarray(traces["thrust"], float) if "thrust" in traces.signals else np.zeros((1, 0))
    out["thrust_saturated_at_end"] = bool(len(thrust) and thrust.shape[1]
                                          and thrust[-1].max() >= (1 - AT_LIMIT_REL) * s.thrusters.f_max_N)
    target = perturbed_target(task)
    out["target_moments"] = [1.0, 1.0, 1.0] if target is None else list(next(iter(target.factors.values())).moments)
    return out


def failure(rec: dict) -> str | None:
    """By which limit a capture member failed (one of FAILURES), None if it succeeded (the joined system at rest):
    "error" (an exception, a non-finite value, a failure of the integrator or a law), "Q" (it left Q), "grasp load"
    (stopped by the gripper's load limits, gripper.max_force_N / max_torque_Nm), "joint
    torque" (not at rest, the post-capture law's torque at a limit), "thrust" (not at rest, a thruster at its
    largest thrust at the end), "navigation" (not at rest while the joined momentum the thrusters drove to zero,
    the estimate, is: the servicer's knowledge of its own momentum, not its thrust, ended it), "time" (not captured,
    or not at rest, by the end)."""
    stop = rec.get("stop_reason") or ""
    if stop.startswith("left Q"):
        return "Q"
    if stop.startswith("grasp load"):
        return "grasp load"
    cap = rec.get("capture")
    if rec["status"] != "ok" or cap is None:
        return "error"
    if cap["detumbled"]:
        return None
    if not cap["captured"]:
        return "time"
    peaks, limits = cap["detumble"]["peak_joint_torque_Nm"], cap["joint_torque_limit_Nm"]
    if any(p >= (1 - AT_LIMIT_REL) * lim for p, lim in zip(peaks, limits)):
        return "joint torque"
    if cap["thrust_saturated_at_end"]:
        return "thrust"
    left = [cap["detumble"].get(f"estimate_left_{part}_rel") for part in ("linear", "angular")]
    if all(x is not None and x <= DETUMBLED_REL for x in left):
        return "navigation"
    return "time"


def failure_column(kind: str) -> str:
    """The column of a case's summary counting the failures of one kind of FAILURES: failed_KIND."""
    return "failed_" + kind.replace(" ", "_")


def _value(cap: dict | None, path: Sequence[str]) -> float | None:
    for key in path:
        if not isinstance(cap, dict) or cap.get(key) is None:
            return None
        cap = cap[key]
    return float(cap)


def member_row(rec: dict) -> dict:
    """A member's row of CASE_CSV."""
    cap = rec.get("capture") or {}
    moments = cap.get("target_moments") or [None] * 3
    return {"member": rec["member"], "seed": rec["seed"], "status": rec["status"],
            "captured": cap.get("captured"), "detumbled": cap.get("detumbled"), "failure": failure(rec),
            "stop_reason": rec["stop_reason"],
            **{f"{k}_{u}": _value(cap, path) for k, (path, u) in QUANTITIES.items()},
            "target_I1": moments[0], "target_I2": moments[1], "target_I3": moments[2]}


def case_summary(c: CaptureCampaign) -> dict:
    """A case's summary from its member files (written to CASE_JSON, its members to CASE_CSV): the shares of the
    members done that were captured, that came to rest, and whose turning stopped (the angular momentum about the
    joined CoM at rest, whatever the linear), the median and max of each of QUANTITIES over the
    members that have it, the failures by limit (FAILURES), the nominal response's outcome and what is missing."""
    nominal, members = load_records(c)
    rows = [member_row(r) for r in members]
    write_csv(c.out / CASE_CSV, rows, MEMBER_COLUMNS)
    done = len(rows)
    out: dict = {"folder": c.out.name, "rate_deg_s": c.rate_deg_s, "momentum_scale": c.momentum_scale, "n": c.n,
                 "done": done, "missing": c.n - done,
                 "captured_share": sum(bool(r["captured"]) for r in rows) / done if done else None,
                 "detumbled_share": sum(bool(r["detumbled"]) for r in rows) / done if done else None,
                 "turning_stopped_share": sum(r["time_to_rest_angular_s"] is not None for r in rows) / done
                 if done else None}
    for k, (_, u) in QUANTITIES.items():
        vals = [r[f"{k}_{u}"] for r in rows if r[f"{k}_{u}"] is not None]
        out[f"{k}_median_{u}"] = float(np.median(vals)) if vals else None
        out[f"{k}_max_{u}"] = float(np.max(vals)) if vals else None
    kinds = [r["failure"] for r in rows]
    for kind in FAILURES:
        out[failure_column(kind)] = kinds.count(kind)
    out["nominal_detumbled"] = None if nominal is None else bool((nominal.get("capture") or {}).get("detumbled"))
    out["nominal_failure"] = None if nominal is None else failure(nominal)
    write_json(c.out / CASE_JSON, {**out, "failed_members": {str(r["member"]): r["failure"] for r in rows
                                                             if r["failure"] is not None}})
    return out


def run_capture(scenario: Scenario, out: Path, rates_deg_s: Sequence[float] = DEFAULT_RATES_DEG_S,
                momenta: Sequence[float] = DEFAULT_MOMENTA, *, n: int = PAPER_MEMBERS, seed: int = 0,
                uncertainty: Uncertainty = Uncertainty(), executor: cf.Executor | None = None, resume: bool = False,
                progress: bool = True, member_fn: Callable = simulate_capture_member, plot: bool = True) -> dict:
    """The capture campaign (module docstring): every case's members through one executor (default: a process pool
    over all cores), resume keeping the members on disk; then each case's files and out/CASES_CSV, SUMMARY_JSON,
    ENVELOPE_PNG. member_fn(task, controller_model) -> Traces (tests replace it). Returns what SUMMARY_JSON holds."""
    out = Path(out)
    camps = capture_campaigns(scenario, out, rates_deg_s, momenta, n=n, seed=seed, uncertainty=uncertainty)
    wall0 = time.perf_counter()
    todo, total, already = pending_tasks([(c, c.tasks()) for c in camps], resume)
    lost = execute_pending(todo, execute_member, (member_fn, summarize_capture), executor=executor,
                           bar=Progress("capture", total, already, enabled=progress),
                           what="montecarlo --capture: interrupted; finished members are kept")
    wall = time.perf_counter() - wall0
    for c in camps:
        finish_campaign(c, wall_s=wall, lost=lost.get(str(c.out), []), plot=plot)
    rows = [case_summary(c) for c in camps]
    write_csv(out / CASES_CSV, rows, list(rows[0]))
    summary = {"rates_deg_s": [float(r) for r in rates_deg_s], "momenta": [float(k) for k in momenta], "n": n,
               "seed": seed, "duration_s": scenario.duration_s, "uncertainty": dataclasses.asdict(uncertainty),
               "target_uncertainty": dataclasses.asdict(TARGET_UNCERTAINTY), "cases": rows, "wall_s": wall,
               "lost": dict(lost),
               "files": {"cases": CASES_CSV, "envelope": ENVELOPE_PNG if plot else None}}
    write_json(out / SUMMARY_JSON, summary)
    if plot:
        envelope_plot(rows, out / ENVELOPE_PNG)
    return summary


def envelope_plot(rows: Sequence[dict], path: Path) -> Path:
    """The capture envelope: the share of members at rest at the end per case, a heat map over the tumble rate
    (x) and the servicer's momentum scale (y), each cell with its share and count written in."""
    plt = pyplot()
    rates = sorted({r["rate_deg_s"] for r in rows})
    momenta = sorted({r["momentum_scale"] for r in rows})
    share = np.full((len(momenta), len(rates)), np.nan)
    fig, ax = plt.subplots(figsize=(1.4 * len(rates) + 2.5, 1.0 * len(momenta) + 1.8))
    for r in rows:
        i, j = momenta.index(r["momentum_scale"]), rates.index(r["rate_deg_s"])
        if r["detumbled_share"] is not None:
            share[i, j] = r["detumbled_share"]
        done, sh = r["done"], r["detumbled_share"]
        text = "none done" if not done else f"{sh:.2f}\n({round(sh * done)}/{done})"
        ax.text(j, i, text, ha="center", va="center", fontsize=8, bbox=dict(facecolor="white", alpha=0.7, lw=0))
    im = ax.imshow(share, cmap="RdYlGn", vmin=0.0, vmax=1.0, origin="lower", aspect="auto")
    fig.colorbar(im, ax=ax, label="share at rest")
    ax.set_xticks(range(len(rates)), [f"{x:g}" for x in rates])
    ax.set_yticks(range(len(momenta)), [f"{x:g}" for x in momenta])
    ax.set_xlabel("target tumble rate [deg/s]")
    ax.set_ylabel("servicer momentum scale [-]")
    ax.set_title("Capture envelope: members at rest")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
