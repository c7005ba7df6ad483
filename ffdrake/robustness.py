"""Robustness campaigns (Section VII, Fig. 6): the controller and the estimator run on a randomly perturbed model
of the robot while the plant stays nominal.

Uncertain models (`perturb_sdf`). From the nominal SDF text, for every body that has an <inertial> (the base
included), in document order, with u ~ U(-1, 1) drawn independently:

* mass: m' = m (1 + u_m U_mass)                                      (default U_mass = 0.10)
* principal moments: I_k' = I_k (1 + u_k U_inertia), k = 1, 2, 3    (default U_inertia = 0.40), about the
  nominal principal axes (for the diagonal inertias of the generated SDF: Table I's I_x, I_y, I_z as written in
  the SDF's <ixx>, <iyy>, <izz>). A draw of the three factors whose moments break the triangle inequality
  (I_a + I_b >= I_c for every ordering) is drawn again (all three), so every model is physically valid; this
  conditions the distribution of bodies near the limit: the rods of Table I (links 3-5) keep only 27-40 % of
  their draws (their two large factors come out correlated), link 7 (0.02 = 0.01 + 0.01, on the limit) about half.
* CoM ("40 % in the CoM"): the CoM offset is the position of the CoM in the body frame, i.e. from the body's
  inboard joint for a link (for Table I: along the link, at l_i / 2). It is scaled by one factor per body,
  c' = c (1 + u_c U_com) (default U_com = 0.40): each link's CoM moves along the link, between 0.3 l_i and 0.7 l_i.
  A scale factor does nothing for a body whose CoM is at its frame origin: the base (the paper's frame B is
  placed at the satellite's CoM, so the base CoM is the origin by definition) and link 7 (length 0). Those bodies
  get instead an additive offset with components U(-1, 1) * `com_abs_m`; `com_abs_m` = 0 by default (their CoM
  is then nominal, the literal reading of a relative uncertainty of a zero offset), a parameter for studies of
  an uncertain base CoM (`ffdrake montecarlo --com-abs-mm`).

The geometry (joint frames, axes, the EE frame) is not perturbed: only the inertial parameters the controller's
model is built from.

Campaigns (`run_campaign`, `run_campaigns`, `run_sweep`). A campaign runs the nominal response (controller model =
plant model) and N members (controller model = the member's perturbed SDF, plant nominal) of one scenario, each
member seeded by `member_seed(campaign seed, member index)` (numpy SeedSequence), so results do not depend on
where or in which order members run. Members go through any Executor-like object (`submit(fn, *args)` returning a
concurrent.futures.Future): `SerialExecutor`, a ProcessPoolExecutor (`process_pool`), or Dask
(`dask_executor`). Each finished member is written at once, atomically, to DIR/members/member_NNNN.json; a rerun
with `resume=True` computes only the missing ones. See docs/robustness.md for what a campaign writes.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import csv
import dataclasses
import json
import math
import multiprocessing
import os
import socket
import sys
import time
import traceback
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator, Sequence

import numpy as np

from ffdrake.errors import CampaignError

PAPER_WORST_DEVIATION_MM = 3.5  # Section VII, Fig. 6
PAPER_MEMBERS = 20
RECORD_VERSION = 1
# Bodies whose nominal CoM offset is below this are "at the frame origin" (a scale factor does nothing) [m].
ZERO_OFFSET_M = 1e-12
# Keys of a member record that depend on where and when it ran (not compared between executors).
RUN_KEYS = ("wall_s", "host", "pid")
MEMBERS_DIR = "members"
NOMINAL = "nominal"


# ---------------------------------------------------------------------------------------------------------------
# Uncertain models.


@dataclass(frozen=True)
class Uncertainty:
    """Relative uncertainty levels of a campaign (see the module docstring for what each means). Args:
        mass: half-width of the mass factor, m' = m (1 + mass * U(-1, 1)) [-], in [0, 1).
        inertia: half-width of the principal-moment factors [-], in [0, 1).
        com: half-width of the CoM-offset factor [-], in [0, 1].
        com_abs_m: half-width of the additive CoM offset of bodies whose nominal CoM is at their frame origin
            (the base, a zero-length link), per axis [m], >= 0.
        max_redraws: how many draws of a body's moment factors may break the triangle inequality before giving up.
    """

    mass: float = 0.10
    inertia: float = 0.40
    com: float = 0.40
    com_abs_m: float = 0.0
    max_redraws: int = 10_000

    def __post_init__(self) -> None:
        for key, hi, closed in (("mass", 1.0, False), ("inertia", 1.0, False), ("com", 1.0, True)):
            v = getattr(self, key)
            if not (math.isfinite(v) and v >= 0 and (v <= hi if closed else v < hi)):
                raise CampaignError(f"uncertainty '{key}' = {v}: give a fraction in [0, 1{']' if closed else ')'} "
                                    f"(0.4 = 40 %); a factor must stay positive.")
        if not (math.isfinite(self.com_abs_m) and self.com_abs_m >= 0):
            raise CampaignError(f"uncertainty 'com_abs_m' = {self.com_abs_m}: give a length >= 0 [m].")

    @staticmethod
    def zero() -> Uncertainty:
        """A perfect model (every factor exactly 1)."""
        return Uncertainty(0.0, 0.0, 0.0, 0.0)


@dataclass
class BodyFactors:
    """What one body of a perturbed model got. Args:
        mass: m' / m. moments: I_k' / I_k (principal, in the nominal principal order).
        com: c' / c of the CoM offset (1.0 for bodies with the CoM at the frame origin).
        com_shift_m: the additive CoM offset [m] (bodies with the CoM at the frame origin; else zeros).
        redraws: how many moment draws broke the triangle inequality and were drawn again.
    """

    mass: float
    moments: tuple[float, float, float]
    com: float
    com_shift_m: tuple[float, float, float]
    redraws: int = 0


@dataclass
class PerturbedModel:
    """A perturbed SDF and the factors it was made with (by body name, in document order)."""

    sdf: str
    factors: dict[str, BodyFactors]
    seed: int | None


@dataclass
class BodyInertial:
    """The inertial parameters of one body of an SDF, as written (CoM and inertia in the <inertial> frame)."""

    name: str
    mass: float
    com: np.ndarray  # the <inertial><pose> position in the body frame [m]
    inertia: np.ndarray  # 3x3 about the CoM, in the <inertial> frame [kg m^2]

    @property
    def principal_moments(self) -> np.ndarray:
        return principal_moments(self.inertia)


_INERTIA_KEYS = ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")


def _inertial_elements(root: ET.Element) -> Iterator[tuple[str, ET.Element]]:
    for link in root.iter("link"):
        inertial = link.find("inertial")
        if inertial is not None:
            yield link.get("name", "?"), inertial


def _read_inertial(name: str, inertial: ET.Element) -> BodyInertial:
    mass = float(inertial.findtext("mass", "1"))
    pose = inertial.findtext("pose", "0 0 0 0 0 0").split()
    com = np.array([float(x) for x in pose[:3]]) if pose else np.zeros(3)
    el = inertial.find("inertia")
    d = {k: float(el.findtext(k, "1" if k in ("ixx", "iyy", "izz") else "0")) if el is not None else
         (1.0 if k in ("ixx", "iyy", "izz") else 0.0) for k in _INERTIA_KEYS}
    inertia = np.array([[d["ixx"], d["ixy"], d["ixz"]], [d["ixy"], d["iyy"], d["iyz"]], [d["ixz"], d["iyz"], d["izz"]]])
    return BodyInertial(name, mass, com, inertia)


def read_inertials(sdf_text: str) -> list[BodyInertial]:
    """The inertial parameters of every body of an SDF with an <inertial> (document order)."""
    root = ET.fromstring(sdf_text)
    return [_read_inertial(name, el) for name, el in _inertial_elements(root)]


def principal_moments(inertia: np.ndarray) -> np.ndarray:
    """The principal moments of a 3x3 inertia: its diagonal if it is diagonal (in that order), else its
    eigenvalues (ascending)."""
    if not np.any(inertia - np.diag(np.diag(inertia))):
        return np.diag(inertia).copy()
    return np.linalg.eigvalsh(inertia)


def satisfies_triangle(moments: Sequence[float]) -> bool:
    """I_a + I_b >= I_c for every ordering, and all positive (a rigid body's principal moments)."""
    a, b, c = sorted(float(x) for x in moments)
    return a > 0 and a + b >= c


def _scaled_inertia(inertia: np.ndarray, f: np.ndarray) -> np.ndarray:
    if not np.any(inertia - np.diag(np.diag(inertia))):
        return np.diag(np.diag(inertia) * f)
    lam, R = np.linalg.eigh(inertia)
    return R @ np.diag(lam * f) @ R.T


def _f(x: float) -> str:
    return repr(float(x))


def member_seed(campaign_seed: int, index: int) -> int:
    """The seed of member `index` of a campaign: a 64-bit integer from SeedSequence(campaign_seed,
    spawn_key=(index,)) (independent streams, whatever the number of members or the order they run)."""
    if campaign_seed < 0 or index < 0:
        raise CampaignError(f"seeds and member indices must be >= 0 (got seed {campaign_seed}, member {index}).")
    ss = np.random.SeedSequence(int(campaign_seed), spawn_key=(int(index),))
    return int(ss.generate_state(1, dtype=np.uint64)[0])


def perturb_sdf(sdf_text: str, seed: int | np.random.Generator | None,
                uncertainty: Uncertainty = Uncertainty()) -> PerturbedModel:
    """A perturbed copy of an SDF model: every body's mass, principal moments and CoM offset scaled by random
    factors (see the module docstring), drawn from `seed` (an int, or a Generator to draw from). The draws are
    u ~ U(-1, 1) and factor = 1 + level * u, so a zero level gives exactly the nominal values, and two campaigns
    with the same seed and different levels draw the same u (common random numbers)."""
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    root = ET.fromstring(sdf_text)
    U = uncertainty
    factors: dict[str, BodyFactors] = {}
    for name, el in _inertial_elements(root):
        body = _read_inertial(name, el)
        fm = 1.0 + U.mass * rng.uniform(-1.0, 1.0)
        lam = principal_moments(body.inertia)
        for redraws in range(U.max_redraws + 1):
            fI = 1.0 + U.inertia * rng.uniform(-1.0, 1.0, size=3)
            if satisfies_triangle(lam * fI):
                break
        else:
            raise CampaignError(f"body {name}: {U.max_redraws} draws of its moment factors all broke the triangle "
                                f"inequality (moments {lam.tolist()}); lower the inertia uncertainty.")
        fc = 1.0 + U.com * rng.uniform(-1.0, 1.0)
        shift = U.com_abs_m * rng.uniform(-1.0, 1.0, size=3) + 0.0  # + 0.0: no -0.0 at zero level
        at_origin = float(np.linalg.norm(body.com)) < ZERO_OFFSET_M
        com = body.com + shift if at_origin else body.com * fc
        if at_origin:
            fc = 1.0
        else:
            shift = np.zeros(3)
        inertia = _scaled_inertia(body.inertia, fI)
        _write_inertial(el, body.mass * fm, com, inertia)
        factors[name] = BodyFactors(mass=float(fm), moments=tuple(float(x) for x in fI), com=float(fc),
                                    com_shift_m=tuple(float(x) for x in shift), redraws=redraws)
    header = ("<?xml version=\"1.0\"?>\n<!-- Perturbed by ffdrake.robustness.perturb_sdf "
              f"(seed {seed if not isinstance(seed, np.random.Generator) else 'generator'}; uncertainty "
              f"mass {U.mass:g}, inertia {U.inertia:g}, com {U.com:g}, com_abs_m {U.com_abs_m:g}). -->\n")
    text = header + ET.tostring(root, encoding="unicode") + "\n"
    return PerturbedModel(sdf=text, factors=factors, seed=None if isinstance(seed, np.random.Generator) else seed)


def _write_inertial(el: ET.Element, mass: float, com: np.ndarray, inertia: np.ndarray) -> None:
    m = el.find("mass")
    if m is None:
        m = ET.SubElement(el, "mass")
    m.text = _f(mass)
    pose = el.find("pose")
    if pose is None:
        pose = ET.SubElement(el, "pose")
        pose.text = "0 0 0 0 0 0"
    rest = pose.text.split()[3:] or ["0", "0", "0"]
    pose.text = " ".join([_f(x) for x in com] + rest)
    ine = el.find("inertia")
    if ine is None:
        ine = ET.SubElement(el, "inertia")
    vals = dict(ixx=inertia[0, 0], iyy=inertia[1, 1], izz=inertia[2, 2], ixy=inertia[0, 1], ixz=inertia[0, 2],
                iyz=inertia[1, 2])
    for k in _INERTIA_KEYS:
        sub = ine.find(k)
        if sub is None:
            sub = ET.SubElement(ine, k)
        v = vals[k]
        sub.text = "0" if v == 0 and k in ("ixy", "ixz", "iyz") else _f(v)


def nominal_sdf(scenario) -> str:
    """The SDF text the campaign perturbs: the scenario's controller model if it names one, else its plant model."""
    from ffdrake.models import model_path
    path = model_path(scenario.controller_model or scenario.model)
    if path.suffix != ".sdf":
        raise CampaignError(f"model file {path}: the campaign perturbs SDF inertials; give the model as SDF.")
    return path.read_text()


# ---------------------------------------------------------------------------------------------------------------
# One member.


@dataclass
class MemberTask:
    """What a worker needs to run one member (picklable). Args:
        scenario: the scenario (the plant's model and everything else).
        index: the member index (-1 for the nominal response).
        seed: the member's seed (None for the nominal response).
        uncertainty: the levels. nominal_sdf: the SDF text perturbed (so workers need not read it).
        label: the campaign's name (for messages).
    """

    scenario: object
    index: int
    seed: int | None
    uncertainty: Uncertainty
    nominal_sdf: str
    label: str = ""

    @property
    def name(self) -> str:
        return NOMINAL if self.index < 0 else f"member_{self.index:04d}"


def simulate_member(task: MemberTask, model_text: str | None):
    """Simulate one member: the plant on the scenario's model, the controller and estimator on `model_text`
    (None: the nominal response). Returns ffdrake.traces.Traces."""
    from ffdrake.simulation import simulate
    return simulate(task.scenario, progress=False, controller_model_text=model_text)


def execute_member(task: MemberTask, member_fn: Callable = simulate_member) -> dict:
    """Run one member and return its record (a JSON-able dict). Never raises for the member's own failures:
    an exception, a non-finite error or a run stopped before its duration (e.g. it left Q near a singularity)
    gives status "failed" and the reason."""
    wall0 = time.perf_counter()
    rec: dict = {"version": RECORD_VERSION, "member": task.index if task.index >= 0 else NOMINAL,
                 "seed": task.seed, "status": "failed", "reason": "", "stop_reason": "", "t_stop": None,
                 "final_error_mm": None, "factors": {}, "t": [], "error_norm_m": [], "warnings": []}
    try:
        text = None
        if task.index >= 0:
            pm = perturb_sdf(task.nominal_sdf, task.seed, task.uncertainty)
            rec["factors"] = {k: dataclasses.asdict(v) for k, v in pm.factors.items()}
            text = pm.sdf
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            traces = member_fn(task, text)
        rec["warnings"] = sorted({str(w.message) for w in caught})
        e = np.asarray(traces["ee_position_error_norm"], dtype=float).reshape(len(traces.t), -1)[:, 0]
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
        elif traces.stop_reason != "duration reached":
            rec["reason"] = str(traces.stop_reason)
        else:
            rec["status"] = "ok"
    except Exception as exc:  # the member's own failure: record it, never end the campaign
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        rec["reason"] = f"exception {type(exc).__name__}: {first}"
        rec["traceback"] = traceback.format_exc(limit=8)
    rec["wall_s"] = time.perf_counter() - wall0
    rec["host"] = socket.gethostname()
    rec["pid"] = os.getpid()
    return _jsonable(rec)


def _jsonable(x):
    """Non-finite floats as None (strict JSON); everything else as is."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    return x


def comparable(record: dict) -> dict:
    """A record without what depends on where and when it ran (wall time, host, pid): equal for the same member
    whatever the executor."""
    return {k: v for k, v in record.items() if k not in RUN_KEYS}


def deviation_mm(member: dict, nominal: dict) -> float | None:
    """max over the common sample times of |e_member(t) - e_nominal(t)| of the EE position error norms [mm]
    (None without common samples). Samples are matched by time (rounded to 1 ns)."""
    tm, tn = np.round(np.asarray(member["t"], float), 9), np.round(np.asarray(nominal["t"], float), 9)
    em = np.array([np.nan if v is None else v for v in member["error_norm_m"]], float)
    en = np.array([np.nan if v is None else v for v in nominal["error_norm_m"]], float)
    common, im, inn = np.intersect1d(tm, tn, assume_unique=False, return_indices=True)
    if not len(common):
        return None
    d = np.abs(em[im] - en[inn])
    if not np.all(np.isfinite(d)):
        return None
    return float(d.max() * 1e3)


# ---------------------------------------------------------------------------------------------------------------
# Executors.


class SerialExecutor(cf.Executor):
    """Runs each submitted call at once, in this process (for tests and debugging)."""

    def submit(self, fn, /, *args, **kwargs):
        fut: cf.Future = cf.Future()
        fut.set_running_or_notify_cancel()
        try:
            fut.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # noqa: BLE001 - handed to the caller through the future
            fut.set_exception(exc)
        return fut


def process_pool(workers: int | None = None) -> cf.ProcessPoolExecutor:
    """A local process pool (default: one worker per core), started with 'spawn' (no fork of a process that
    holds Drake and threads)."""
    workers = workers or os.cpu_count() or 1
    return cf.ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"))


@contextlib.contextmanager
def dask_executor(*, local_workers: int | None = None, scheduler: str | None = None):
    """An Executor over Dask: a LocalCluster of `local_workers` single-threaded worker processes, or a Client of
    the scheduler at `scheduler` (tcp://HOST:PORT; its workers must have ffdrake installed). Yields the executor
    (Client.get_executor(): concurrent.futures futures); closes the client (and the local cluster) on exit."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise CampaignError("Dask is not installed: pip install 'ffdrake[cluster]' (dask[distributed]).") from None
    if (local_workers is None) == (scheduler is None):
        raise CampaignError("dask_executor: give local_workers or scheduler (one of them).")
    import logging
    cluster = None
    if local_workers is not None:
        if local_workers < 1:
            raise CampaignError(f"--dask-local {local_workers}: give at least 1 worker.")
        cluster = LocalCluster(n_workers=local_workers, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=logging.ERROR)
        client = Client(cluster)
    else:
        try:
            client = Client(scheduler, timeout="30s")
        except Exception as exc:
            raise CampaignError(f"could not connect to the Dask scheduler at {scheduler}: {exc}") from None
    try:
        yield client.get_executor(pure=False)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _wait_some(pending: set, block: bool) -> set:
    """The done futures among `pending` (waiting for at least one if `block`); concurrent.futures futures are
    waited for, foreign ones with .done() polled."""
    if all(isinstance(f, cf.Future) for f in pending):
        done, _ = cf.wait(pending, timeout=None if block else 0, return_when=cf.FIRST_COMPLETED)
        return set(done)
    while True:
        done = {f for f in pending if f.done()}
        if done or not block:
            return done
        time.sleep(0.05)


# ---------------------------------------------------------------------------------------------------------------
# Campaigns.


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
        text = nominal_sdf(self.scenario)
        out = [MemberTask(self.scenario, -1, None, self.uncertainty, text, self.label)]
        out += [MemberTask(self.scenario, k, member_seed(self.seed, k), self.uncertainty, text, self.label)
                for k in range(self.n)]
        return out

    def member_path(self, task_or_name) -> Path:
        name = task_or_name.name if isinstance(task_or_name, MemberTask) else str(task_or_name)
        return self.out / MEMBERS_DIR / f"{name}.json"


def write_json_atomic(path: Path, data) -> None:
    """Write JSON to `path` atomically: a temporary file in the same folder, fsync, os.replace."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w") as fh:
        json.dump(data, fh, allow_nan=False)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def _read_record(path: Path, task: MemberTask) -> dict | None:
    """A finished member's record, or None if missing, unreadable or not this member's."""
    try:
        rec = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    want = task.index if task.index >= 0 else NOMINAL
    if not isinstance(rec, dict) or rec.get("member") != want or rec.get("seed") != task.seed \
            or rec.get("version") != RECORD_VERSION or rec.get("status") not in ("ok", "failed"):
        return None
    return rec


OUTPUT_FILES = ("campaign.json", "scenario.yaml", "members.csv", "summary.json", "envelope.png")


def _prepare(c: Campaign, resume: bool) -> None:
    """Create the campaign folder; check a resumed campaign is the same one; clear stale files otherwise."""
    mdir = c.out / MEMBERS_DIR
    cfg_path = c.out / "campaign.json"
    cfg = c.config()
    if resume and cfg_path.is_file():
        old = json.loads(cfg_path.read_text())
        old_cfg = {k: old.get(k) for k in cfg}
        diff = _differences(json.loads(json.dumps(old_cfg)), json.loads(json.dumps(cfg)))
        if diff:
            raise CampaignError(f"{c.out}: --resume of a different campaign ({'; '.join(diff[:5])}); resume with "
                                "the same scenario, duration, seed and uncertainty, or give another --out.")
    elif not resume:
        for p in list(mdir.glob("*.json")) if mdir.is_dir() else []:
            p.unlink()
        for name in OUTPUT_FILES:
            (c.out / name).unlink(missing_ok=True)
    mdir.mkdir(parents=True, exist_ok=True)
    for p in mdir.glob(".*.tmp"):  # left by a write that was interrupted
        p.unlink(missing_ok=True)
    write_json_atomic(cfg_path, {**cfg, "n": c.n})
    from pydrake.common.yaml import yaml_dump_typed
    (c.out / "scenario.yaml").write_text(yaml_dump_typed(c.scenario))


def _differences(old, new, prefix: str = "") -> list[str]:
    """'key: old -> new' for every leaf that differs between two JSON-like values."""
    if isinstance(old, dict) and isinstance(new, dict):
        out = []
        for k in list(old) + [k for k in new if k not in old]:
            out += _differences(old.get(k), new.get(k), f"{prefix}{k}.")
        return out
    return [] if old == new else [f"{prefix.rstrip('.')}: {old!r} on disk, {new!r} now"]


class Progress:
    """A progress line on stderr: members done, failed, lost, and the time left (from this run's rate)."""

    def __init__(self, total: int, already: int, stream=None, enabled: bool = True):
        self.total, self.already = total, already
        self.done = self.failed = self.lost = 0
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.t0 = time.perf_counter()
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._last = 0.0

    def update(self, status: str) -> None:
        self.done += status != "lost"
        self.failed += status == "failed"
        self.lost += status == "lost"
        now = time.perf_counter()
        if self.enabled and (not self.tty or now - self._last > 0.2 or self.finished):
            self._last = now
            self.stream.write(("\r" if self.tty else "") + self.line() + ("" if self.tty else "\n"))
            self.stream.flush()

    @property
    def finished(self) -> bool:
        return self.already + self.done + self.lost >= self.total

    def line(self) -> str:
        el = time.perf_counter() - self.t0
        todo = self.total - self.already - self.done - self.lost
        left = f"~{_hms(el / self.done * todo)}" if self.done else "?"
        width = 24
        frac = (self.already + self.done) / self.total if self.total else 1.0
        bar = "#" * int(round(width * frac)) + "." * (width - int(round(width * frac)))
        return (f"montecarlo [{bar}] {self.already + self.done}/{self.total} done"
                f"{f' ({self.already} resumed)' if self.already else ''}, {self.failed} failed"
                f"{f', {self.lost} lost' if self.lost else ''} | elapsed {_hms(el)}, left {left}   ")

    def close(self) -> None:
        if self.enabled and self.tty:
            self.stream.write("\n")
            self.stream.flush()


def _hms(s: float) -> str:
    s = int(round(s))
    return f"{s // 3600:d}:{s // 60 % 60:02d}:{s % 60:02d}"


def run_campaigns(campaigns: Sequence[Campaign], *, executor: cf.Executor | None = None, resume: bool = False,
                  progress: bool = True, member_fn: Callable = simulate_member, plot: bool = True,
                  max_in_flight: int = 256) -> list[dict]:
    """Run campaigns through one executor (all their members in one pool) and write each campaign's folder.

    executor: anything with submit(fn, *args) returning a concurrent.futures.Future (default: a process pool
    over all cores, shut down at the end; a given executor is left running). resume: keep the members already
    on disk and compute only the missing ones. member_fn(task, model_text) -> Traces: how a member is simulated
    (tests replace it). max_in_flight: members submitted and not yet collected, at most (a campaign of
    thousands does not flood a scheduler). Returns each campaign's summary (also in its summary.json)."""
    wall0 = time.perf_counter()
    names = [str(c.out.resolve()) for c in campaigns]
    if len(set(names)) != len(names):
        raise CampaignError("two campaigns share an output folder.")
    todo, total, already = pending_tasks([(c, c.tasks()) for c in campaigns], resume)
    lost = execute_pending(todo, execute_member, (member_fn,), executor=executor,
                           bar=Progress(total, already, enabled=progress), max_in_flight=max_in_flight)
    wall = time.perf_counter() - wall0
    return [finish_campaign(c, wall_s=wall, lost=lost.get(str(c.out), []), plot=plot) for c in campaigns]


def pending_tasks(work: Sequence[tuple[Campaign, list[MemberTask]]],
                  resume: bool) -> tuple[list[tuple[Campaign, MemberTask]], int, int]:
    """Prepare each campaign's folder and list what is left to run: (todo [(campaign, task)], number of tasks,
    number already on disk). `work`: each campaign with its tasks; resume: keep the valid records on disk."""
    todo, total, already = [], 0, 0
    for c, tasks in work:
        _prepare(c, resume)
        for task in tasks:
            total += 1
            if resume and _read_record(c.member_path(task), task) is not None:
                already += 1
            else:
                todo.append((c, task))
    return todo, total, already


def execute_pending(todo: list[tuple[Campaign, MemberTask]], fn: Callable, args: tuple, *,
                    executor: cf.Executor | None, bar: Progress, max_in_flight: int = 256,
                    what: str = "montecarlo: interrupted; finished members are kept") -> dict[str, list[str]]:
    """Run fn(task, *args) -> record for every (campaign, task) of `todo` through `executor` (default: a process
    pool over all cores, shut down at the end; a given one is left running), at most max_in_flight submitted and not
    yet collected, writing each record to its campaign's member file as it arrives. Returns the tasks whose worker
    was lost, by campaign folder (str(campaign.out)). Ctrl-C cancels what is queued, prints `what` and re-raises
    (the records written are kept for --resume)."""
    own = executor is None and bool(todo)
    if own:
        executor = process_pool()
    lost: dict[str, list[str]] = {}
    futures: dict = {}

    def collect(block: bool) -> None:
        for fut in _wait_some(set(futures), block):
            c, task = futures.pop(fut)
            try:
                rec = fut.result()
            except (KeyboardInterrupt, SystemExit):
                raise
            except BaseException as exc:  # the worker was lost (pool broken, worker killed, cancelled)
                lost.setdefault(str(c.out), []).append(f"{task.name}: {type(exc).__name__}: {exc}")
                bar.update("lost")
                continue
            write_json_atomic(c.member_path(task), rec)
            bar.update(rec["status"])

    try:
        try:
            for c, task in todo:
                while len(futures) >= max_in_flight:
                    collect(block=True)
                futures[executor.submit(fn, task, *args)] = (c, task)
                collect(block=False)
            while futures:
                collect(block=True)
        except KeyboardInterrupt:
            for f in futures:
                f.cancel()
            bar.close()
            print(f"{what}: rerun with --resume.", file=sys.stderr)
            raise
    finally:
        if own:
            executor.shutdown(wait=True, cancel_futures=True)
    bar.close()
    return lost


def run_campaign(scenario, out, *, n: int = PAPER_MEMBERS, seed: int = 0, uncertainty: Uncertainty = Uncertainty(),
                 executor: cf.Executor | None = None, resume: bool = False, progress: bool = True,
                 member_fn: Callable = simulate_member, plot: bool = True) -> dict:
    """One campaign (see `run_campaigns`); returns its summary."""
    c = Campaign(scenario, Path(out), n=n, seed=seed, uncertainty=uncertainty)
    return run_campaigns([c], executor=executor, resume=resume, progress=progress, member_fn=member_fn,
                         plot=plot)[0]


def load_records(c: Campaign) -> tuple[dict | None, list[dict]]:
    """The nominal record and the members' records found on disk (in member order; missing ones left out)."""
    tasks = c.tasks()
    recs = [(t, _read_record(c.member_path(t), t)) for t in tasks]
    nominal = recs[0][1]
    return nominal, [r for _, r in recs[1:] if r is not None]


def factor_columns(record: dict) -> dict[str, float]:
    """A member's perturbation factors as flat CSV columns: BODY_mass, BODY_I1..I3, BODY_com, and
    BODY_dcom_x/y/z_mm when an additive CoM offset was drawn."""
    out = {}
    for body, f in record.get("factors", {}).items():
        out[f"{body}_mass"] = f["mass"]
        for k, v in enumerate(f["moments"]):
            out[f"{body}_I{k + 1}"] = v
        out[f"{body}_com"] = f["com"]
        if any(f["com_shift_m"]):
            for ax, v in zip("xyz", f["com_shift_m"]):
                out[f"{body}_dcom_{ax}_mm"] = v * 1e3
    return out


def finish_campaign(c: Campaign, *, wall_s: float, lost: Sequence[str] = (), plot: bool = True) -> dict:
    """Write members.csv, summary.json and envelope.png of a campaign from its member files."""
    nominal, members = load_records(c)
    rows = []
    for rec in members:
        dev = deviation_mm(rec, nominal) if nominal is not None else None
        rows.append({"member": rec["member"], "seed": rec["seed"], "deviation_mm": dev,
                     "final_error_mm": rec["final_error_mm"], "stop_reason": rec["stop_reason"],
                     "status": rec["status"], "reason": rec["reason"], "t_stop": rec["t_stop"],
                     "wall_s": rec.get("wall_s"), **factor_columns(rec)})
    _write_csv(c.out / "members.csv", rows)
    ok = [r for r in rows if r["status"] == "ok" and r["deviation_mm"] is not None]
    devs = np.array([r["deviation_mm"] for r in ok])
    devs_all = [r["deviation_mm"] for r in rows if r["deviation_mm"] is not None]
    worst_all = max((r for r in rows if r["deviation_mm"] is not None), key=lambda r: r["deviation_mm"],
                    default=None)
    worst = max(ok, key=lambda r: r["deviation_mm"]) if ok else None
    present = {r["member"] for r in rows}
    missing = [k for k in range(c.n) if k not in present]
    summary = {
        "n": c.n,
        "worst_deviation_mm": worst["deviation_mm"] if worst else None,
        "worst_member": worst["member"] if worst else None,
        "median_deviation_mm": float(np.median(devs)) if len(devs) else None,
        "failed": sum(r["status"] == "failed" for r in rows),
        "wall_s": wall_s,
        "paper_worst_deviation_mm": PAPER_WORST_DEVIATION_MM,
        "mean_deviation_mm": float(devs.mean()) if len(devs) else None,
        # failed members too, over the time they ran (e.g. all members leave Q where the nominal does)
        "worst_deviation_mm_all": worst_all["deviation_mm"] if worst_all else None,
        "worst_member_all": worst_all["member"] if worst_all else None,
        "median_deviation_mm_all": float(np.median(devs_all)) if devs_all else None,
        "members_done": len(rows),
        "missing": missing,
        "lost": list(lost),
        "failed_members": {str(r["member"]): r["reason"] for r in rows if r["status"] == "failed"},
        "member_wall_s_total": float(sum(r["wall_s"] or 0.0 for r in rows)
                                     + ((nominal or {}).get("wall_s") or 0.0)),
        "nominal": None if nominal is None else {
            "status": nominal["status"], "reason": nominal["reason"], "stop_reason": nominal["stop_reason"],
            "final_error_mm": nominal["final_error_mm"], "t_stop": nominal["t_stop"]},
        "label": c.label,
        "seed": c.seed,
        "duration_s": c.scenario.duration_s,
        "uncertainty": dataclasses.asdict(c.uncertainty),
        "files": {"members": "members.csv", "members_dir": MEMBERS_DIR, "envelope": "envelope.png"
                  if plot and nominal is not None else None},
    }
    write_json_atomic(c.out / "summary.json", _jsonable(summary))
    if plot and nominal is not None:
        envelope_plot(nominal, members, c.out / "envelope.png", title=c.label)
    return summary


def _write_csv(path: Path, rows: list[dict]) -> None:
    head = ["member", "seed", "deviation_mm", "final_error_mm", "stop_reason", "status", "reason", "t_stop",
            "wall_s"]
    extra = []
    for r in rows:
        extra += [k for k in r if k not in head and k not in extra]
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=head + extra)
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if v is None else repr(v) if isinstance(v, float) else v) for k, v in r.items()})
    os.replace(tmp, path)


def envelope_plot(nominal: dict, members: Sequence[dict], path: Path, *, title: str = "") -> Path:
    """Fig. 6: the EE position error norm of the nominal response, the min/max band of the members that ran to
    the end, and every member faint (failed ones dashed red); below, e_member - e_nominal."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    tn = np.asarray(nominal["t"], float)
    en = np.array([np.nan if v is None else v for v in nominal["error_norm_m"]], float) * 1e3
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    band = []
    for rec in members:
        t = np.asarray(rec["t"], float)
        e = np.array([np.nan if v is None else v for v in rec["error_norm_m"]], float) * 1e3
        if not len(t):
            continue
        ok = rec["status"] == "ok"
        style = dict(color="C0", alpha=0.25, lw=0.7) if ok else dict(color="C3", alpha=0.5, lw=0.8, ls="--")
        ax.plot(t, e, **style)
        common, im, inn = np.intersect1d(np.round(t, 9), np.round(tn, 9), return_indices=True)
        ax2.plot(common, e[im] - en[inn], **style)
        if ok and len(common) == len(tn):
            band.append(e[im][np.argsort(inn)])
    if band:
        B = np.array(band)
        ax.fill_between(tn, B.min(0), B.max(0), color="C0", alpha=0.2, lw=0, label=f"min/max of {len(band)} members")
        ax2.fill_between(tn, B.min(0) - en, B.max(0) - en, color="C0", alpha=0.2, lw=0)
    ax.plot(tn, en, color="k", lw=1.6, label=f"nominal ({nominal['stop_reason']})")
    n_failed = sum(r["status"] != "ok" for r in members)
    ax.plot([], [], color="C0", alpha=0.5, lw=0.7, label="members")
    if n_failed:
        ax.plot([], [], color="C3", ls="--", label=f"failed members ({n_failed})")
    ax.set_ylabel("|p_E - p_T| [mm]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Step response with uncertain models" + (f" ({title})" if title else ""))
    ax2.axhline(0.0, color="k", lw=1.0)
    ax2.set_xlabel("t [s]")
    ax2.set_ylabel("member - nominal [mm]")
    ax2.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


# ---------------------------------------------------------------------------------------------------------------
# Sweeps.


def parse_sweep(text: str) -> tuple[str, list[str]]:
    """'KEY=v1,v2,...' -> (KEY, [v1, v2, ...])."""
    key, sep, values = text.partition("=")
    vals = [v.strip() for v in values.split(",") if v.strip()]
    if not sep or not key.strip() or not vals:
        raise CampaignError(f"--sweep {text!r}: write KEY=v1,v2,... (e.g. momentum_scale=0,0.5,1,2 or "
                            "gains.D_n=10,40).")
    return key.strip(), vals


def sweep_value(scenario, key: str, text: str):
    """`text` converted to the type of the scenario field `key` (dotted for nested fields: gains.D_n)."""
    parts = key.split(".")
    obj = scenario
    for p in parts:
        if not dataclasses.is_dataclass(obj) or p not in {f.name for f in dataclasses.fields(obj)}:
            names = sorted(f.name for f in dataclasses.fields(obj)) if dataclasses.is_dataclass(obj) else []
            raise CampaignError(f"--sweep: '{key}' is not a scenario field (fields here: {names}).")
        obj = getattr(obj, p)
    current = obj
    if isinstance(current, bool):
        if text.lower() not in ("true", "false", "1", "0"):
            raise CampaignError(f"--sweep {key}: {text!r} is not true/false.")
        return text.lower() in ("true", "1")
    for typ in (int, float):
        if isinstance(current, typ):
            try:
                v = typ(float(text)) if typ is int and float(text).is_integer() else typ(text)
            except ValueError:
                raise CampaignError(f"--sweep {key}: {text!r} is not a number.") from None
            return v
    if isinstance(current, str):
        return text
    raise CampaignError(f"--sweep: '{key}' holds a {type(current).__name__}; only numbers and strings sweep.")


def swept(scenario, key: str, value):
    """A copy of `scenario` with field `key` (dotted for nested: gains.D_n) set to `value` (validated)."""
    from ffdrake.scenario import with_changes
    parts = key.split(".")
    if len(parts) == 1:
        return with_changes(scenario, **{key: value})
    if len(parts) == 2:
        return with_changes(scenario, **{parts[0]: {parts[1]: value}})
    raise CampaignError(f"--sweep: '{key}' is nested too deep (KEY or GROUP.KEY).")


def sweep_campaigns(scenario, out: Path, key: str, values: Sequence[str], **kw) -> list[Campaign]:
    """One campaign per value, in out/KEY=VALUE/ (the same member seeds in each: common random numbers)."""
    out = Path(out)
    camps = []
    for text in values:
        v = sweep_value(scenario, key, text)
        label = f"{key}={text}"
        camps.append(Campaign(swept(scenario, key, v), out / label.replace("/", "_"), label=label, **kw))
    return camps


def run_sweep(scenario, out, key: str, values: Sequence[str], *, n: int = PAPER_MEMBERS, seed: int = 0,
              uncertainty: Uncertainty = Uncertainty(), executor: cf.Executor | None = None, resume: bool = False,
              progress: bool = True, member_fn: Callable = simulate_member) -> dict:
    """A campaign per value of one scenario field, all members through one executor; writes out/sweep.csv,
    out/sweep.json (one row per value) and out/sweep.png. Returns the sweep summary."""
    out = Path(out)
    camps = sweep_campaigns(scenario, out, key, values, n=n, seed=seed, uncertainty=uncertainty)
    wall0 = time.perf_counter()
    sums = run_campaigns(camps, executor=executor, resume=resume, progress=progress, member_fn=member_fn)
    return write_sweep(out, key, values, camps, sums, wall_s=time.perf_counter() - wall0)


def write_sweep(out: Path, key: str, values: Sequence[str], camps: Sequence[Campaign], sums: Sequence[dict], *,
                wall_s: float) -> dict:
    """out/sweep.csv, out/sweep.json and out/sweep.png from the campaigns of a sweep and their summaries."""
    out = Path(out)
    rows = []
    for c, s, text in zip(camps, sums, values):
        nom = s["nominal"] or {}
        rows.append({"key": key, "value": text, "folder": c.out.name, "n": s["n"],
                     "worst_deviation_mm": s["worst_deviation_mm"], "worst_member": s["worst_member"],
                     "median_deviation_mm": s["median_deviation_mm"], "failed": s["failed"],
                     "missing": len(s["missing"]), "nominal_status": nom.get("status"),
                     "nominal_final_error_mm": nom.get("final_error_mm"),
                     "nominal_stop_reason": nom.get("stop_reason")})
    _write_csv_plain(out / "sweep.csv", rows)
    summary = {"key": key, "values": list(values), "points": rows, "wall_s": wall_s}
    write_json_atomic(out / "sweep.json", _jsonable(summary))
    _sweep_plot(rows, key, out / "sweep.png")
    return summary


def _write_csv_plain(path: Path, rows: list[dict]) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]) if rows else ["key"])
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if v is None else v) for k, v in r.items()})


def _sweep_plot(rows: list[dict], key: str, path: Path) -> Path | None:
    try:
        x = [float(r["value"]) for r in rows]
    except ValueError:
        x = list(range(len(rows)))
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 3.5))
    nan = float("nan")
    for col, lab in (("worst_deviation_mm", "worst"), ("median_deviation_mm", "median")):
        ax.plot(x, [nan if r[col] is None else r[col] for r in rows], "o-", label=f"{lab} deviation")
    ax.plot(x, [nan if r["nominal_final_error_mm"] is None else r["nominal_final_error_mm"] for r in rows], "s--",
            label="nominal final error")
    for xi, r in zip(x, rows):
        if r["failed"] or r["nominal_status"] != "ok":
            ax.annotate(f"{r['failed']} failed" + ("" if r["nominal_status"] == "ok" else ", nominal failed"),
                        (xi, 0), fontsize=7, color="C3", rotation=90, va="bottom")
    ax.set_xticks(x, [r["value"] for r in rows])
    ax.set_xlabel(key)
    ax.set_ylabel("[mm]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
