"""A campaign's members and their records: what a worker runs (`MemberTask`), the record it returns
(`execute_member`), where records live (`Campaign`: DIR/members/NAME.json) and how they are read back.

A record is a JSON-able dict: version, member (index or "nominal"), seed, status ("ok" or "failed"), reason,
stop_reason, t_stop, final_error_mm, factors (the member's `BodyFactors` by body), t and error_norm_m (the EE
position error norm per logged sample [m]), warnings, and RUN_KEYS (where and how long it ran); with a `summarize`
hook (execute_member), also capture: what the hook made of the traces (None for a run without finite samples)."""

from __future__ import annotations

import dataclasses
import json
import os
import socket
import time
import traceback
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from ffdrake import metrics
from ffdrake.atomic import jsonable
from ffdrake.campaign.perturbation import Uncertainty, member_seed, perturbed_robot_model
from ffdrake.dynamics import RobotModel
from ffdrake.errors import CampaignError, FfdrakeError
from ffdrake.simulation import DURATION_REACHED, simulate
from ffdrake.traces import Traces

PAPER_MEMBERS = 20
RECORD_VERSION = 1
# Keys of a member record that depend on where and when it ran (not compared between executors).
RUN_KEYS = ("wall_s", "host", "pid")
NOMINAL = "nominal"
# A campaign folder: the member records in MEMBERS_DIR, and the files written around them.
MEMBERS_DIR = "members"
OUTPUT_FILES = ("campaign.json", "scenario.yaml", "members.csv", "summary.json", "envelope.png")


@dataclass
class MemberTask:
    """What a worker needs to run one member (picklable). Args:
        scenario: the scenario (the plant's model and everything else).
        index: the member index (-1 for the nominal response).
        seed: the member's seed (None for the nominal response).
        uncertainty: the levels.
        label: the campaign's name (for messages).
    """

    scenario: object
    index: int
    seed: int | None
    uncertainty: Uncertainty
    label: str = ""

    @property
    def name(self) -> str:
        return NOMINAL if self.index < 0 else f"member_{self.index:04d}"


@dataclass
class Campaign:
    """One campaign: the nominal response and members 0..n-1 of `scenario`, written into `out`. Args:
        scenario: ffdrake.scenario.Scenario. out: its folder. n: members. seed: the campaign seed (>= 0).
        uncertainty: the levels. label: a name for messages (sweeps: "KEY=VALUE").
    """

    scenario: object
    out: Path
    n: int = PAPER_MEMBERS
    seed: int = 0
    uncertainty: Uncertainty = field(default_factory=Uncertainty)
    label: str = ""

    def __post_init__(self) -> None:
        self.out = Path(self.out)
        if self.n < 0:
            raise CampaignError(f"n = {self.n}: give the number of members (>= 0).")
        if self.seed < 0:
            raise CampaignError(f"seed = {self.seed}: give a seed >= 0.")

    def config(self) -> dict:
        """What identifies the campaign's members (n excepted: members are seeded by index, so n may grow)."""
        return {"scenario": dataclasses.asdict(self.scenario), "seed": self.seed,
                "uncertainty": dataclasses.asdict(self.uncertainty), "record_version": RECORD_VERSION}

    def tasks(self) -> list[MemberTask]:
        out = [MemberTask(self.scenario, -1, None, self.uncertainty, self.label)]
        out += [MemberTask(self.scenario, k, member_seed(self.seed, k), self.uncertainty, self.label)
                for k in range(self.n)]
        return out

    def member_path(self, task_or_name) -> Path:
        name = task_or_name.name if isinstance(task_or_name, MemberTask) else str(task_or_name)
        return self.out / MEMBERS_DIR / f"{name}.json"


def simulate_member(task: MemberTask, controller_model: RobotModel | None) -> Traces:
    """Simulate one member: the plant on the scenario's model, the controller and estimator on `controller_model`
    (None: the nominal response). Returns ffdrake.traces.Traces."""
    return simulate(task.scenario, progress=False, controller_model=controller_model)


def execute_member(task: MemberTask, member_fn: Callable = simulate_member,
                   summarize: Callable[[Traces, MemberTask], dict] | None = None) -> dict:
    """Run one member and return its record (a JSON-able dict): member_fn(task, controller_model) -> Traces, with
    the member's perturbed model (perturbation.perturbed_robot_model; None for the nominal response). The member's
    own failures do not raise: an FfdrakeError (a scenario refused, a singular configuration, a model that cannot be
    drawn), a non-finite error or a run stopped before its duration (e.g. it left Q near a singularity) gives status
    "failed" and the reason.
    Any other exception is a bug and propagates. `summarize(traces, task)`, if given, is stored as rec["capture"]
    (None when the run logged no samples or a non-finite error; an FfdrakeError it raises fails the member)."""
    wall0 = time.perf_counter()
    rec: dict = {"version": RECORD_VERSION, "member": task.index if task.index >= 0 else NOMINAL,
                 "seed": task.seed, "status": "failed", "reason": "", "stop_reason": "", "t_stop": None,
                 "final_error_mm": None, "factors": {}, "t": [], "error_norm_m": [], "warnings": []}
    if summarize is not None:
        rec["capture"] = None
    try:
        model = None
        if task.index >= 0:
            pm = perturbed_robot_model(task.scenario, task.seed, task.uncertainty)
            rec["factors"] = {k: dataclasses.asdict(v) for k, v in pm.factors.items()}
            model = pm.model
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            traces = member_fn(task, model)
        rec["warnings"] = sorted({str(w.message) for w in caught})
        e = metrics.error_norm(traces)
        rec["t"] = [float(x) for x in traces.t]
        rec["error_norm_m"] = [float(x) for x in e]
        rec["stop_reason"] = str(traces.stop_reason)
        rec["t_stop"] = float(traces.t_stop)
        if len(e):
            rec["final_error_mm"] = float(e[-1] * 1e3)
        if not len(e):
            rec["reason"] = f"no samples logged ({traces.stop_reason})"
        elif not np.all(np.isfinite(e)):
            k = int(np.argmin(np.isfinite(e)))
            rec["reason"] = f"non-finite error norm at t = {traces.t[k]:.4f} s ({traces.stop_reason})"
        elif traces.stop_reason != DURATION_REACHED:
            rec["reason"] = str(traces.stop_reason)
        else:
            rec["status"] = "ok"
        if summarize is not None and len(e) and np.all(np.isfinite(e)):
            rec["capture"] = summarize(traces, task)
    except FfdrakeError as exc:  # what was asked cannot be done for this member: record it, go on
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        rec["status"] = "failed"
        rec["reason"] = f"exception {type(exc).__name__}: {first}"
        rec["traceback"] = traceback.format_exc(limit=8)
    rec["wall_s"] = time.perf_counter() - wall0
    rec["host"] = socket.gethostname()
    rec["pid"] = os.getpid()
    return jsonable(rec)


def comparable(record: dict) -> dict:
    """A record without what depends on where and when it ran (wall time, host, pid): equal for the same member
    whatever the executor."""
    return {k: v for k, v in record.items() if k not in RUN_KEYS}


def read_record(path: Path, task: MemberTask) -> dict | None:
    """A finished member's record, or None if missing, unreadable or not this member's."""
    try:
        rec = json.loads(path.read_text())
    except (OSError, ValueError):  # missing, or a torn write (not valid JSON)
        return None
    want = task.index if task.index >= 0 else NOMINAL
    if not isinstance(rec, dict) or rec.get("member") != want or rec.get("seed") != task.seed \
            or rec.get("version") != RECORD_VERSION or rec.get("status") not in ("ok", "failed"):
        return None
    return rec


def load_records(c: Campaign) -> tuple[dict | None, list[dict]]:
    """The nominal record and the members' records found on disk (in member order; missing ones left out)."""
    recs = [read_record(c.member_path(t), t) for t in c.tasks()]
    return recs[0], [r for r in recs[1:] if r is not None]


def response(record: dict) -> tuple[np.ndarray, np.ndarray]:
    """(t [s], EE position error norm [m]) of a record, a non-finite value (null in JSON) as NaN."""
    e = np.array([np.nan if v is None else v for v in record["error_norm_m"]], float)
    return np.asarray(record["t"], float), e


def deviation_mm(member: dict, nominal: dict) -> float | None:
    """`metrics.deviation_mm` of a member's record against the nominal one [mm]."""
    return metrics.deviation_mm(*response(member), *response(nominal))
