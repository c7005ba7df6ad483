"""Running campaigns: prepare each campaign's folder (or check the one resumed), submit the members still missing
to one executor, write each record as it arrives (DIR/members/NAME.json, atomically, so an interrupted campaign
resumes with `resume=True`), show the progress (tqdm), and write each campaign's summary (`summary.finish_campaign`).

A campaign runs the nominal response (controller model = plant model) and N members (controller model = the
member's perturbed SDF, plant nominal) of one scenario, each member seeded by `member_seed(campaign seed, member
index)`, so results do not depend on where or in which order members run. See docs/campaigns.md."""

from __future__ import annotations

import concurrent.futures as cf
import json
import sys
import time
from pathlib import Path
from typing import Callable, Sequence

from tqdm import tqdm

from ffdrake.atomic import write_json
from ffdrake.campaign.executors import lost_worker_errors, process_pool, wait_some
from ffdrake.campaign.perturbation import Uncertainty
from ffdrake.campaign.records import (MEMBERS_DIR, OUTPUT_FILES, PAPER_MEMBERS, Campaign, MemberTask,
                                      execute_member, read_record, simulate_member)
from ffdrake.campaign.summary import finish_campaign
from ffdrake.errors import CampaignError


def prepare(c: Campaign, resume: bool) -> None:
    """Create the campaign folder; check a resumed campaign is the same one; clear stale files otherwise."""
    mdir = c.out / MEMBERS_DIR
    cfg_path = c.out / "campaign.json"
    cfg = c.config()
    if resume and cfg_path.is_file():
        try:
            old = json.loads(cfg_path.read_text())
        except json.JSONDecodeError:
            raise CampaignError(f"--resume: {cfg_path} is not a campaign file written by ffdrake (damaged?); give "
                                "--overwrite to start afresh or another --out.") from None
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
    write_json(cfg_path, {**cfg, "n": c.n})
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
    """The progress bar of a campaign on stderr (tqdm): runs done of all (those resumed from disk included), the
    failed and lost ones, the elapsed and remaining time (from this run's rate)."""

    def __init__(self, what: str, total: int, already: int, enabled: bool = True):
        self.already, self.failed, self.lost = already, 0, 0
        self.bar = tqdm(total=total, initial=already, desc=what, unit="run", smoothing=0, disable=not enabled,
                        file=sys.stderr)

    def update(self, status: str) -> None:
        """One run collected: status "ok", "failed" or "lost"."""
        self.failed += status == "failed"
        self.lost += status == "lost"
        resumed = f"{self.already} resumed, " if self.already else ""
        self.bar.set_postfix_str(f"{resumed}{self.failed} failed" + (f", {self.lost} lost" if self.lost else ""),
                                 refresh=False)
        self.bar.update(1)

    def close(self) -> None:
        self.bar.close()


def run_campaigns(campaigns: Sequence[Campaign], *, executor: cf.Executor | None = None, resume: bool = False,
                  progress: bool = True, member_fn: Callable = simulate_member, plot: bool = True,
                  max_in_flight: int = 256) -> list[dict]:
    """Run campaigns through one executor (all their members in one pool) and write each campaign's folder.

    executor: anything with submit(fn, *args) returning a concurrent.futures.Future (default: a process pool
    over all cores, shut down at the end; a given executor is left running). resume: keep the members already
    on disk and compute only the missing ones. member_fn(task, controller_model) -> Traces: how a member is simulated
    (tests replace it). max_in_flight: members submitted and not yet collected, at most (a campaign of
    thousands does not flood a scheduler). Returns each campaign's summary (also in its summary.json)."""
    wall0 = time.perf_counter()
    names = [str(c.out.resolve()) for c in campaigns]
    if len(set(names)) != len(names):
        raise CampaignError("two campaigns share an output folder.")
    todo, total, already = pending_tasks([(c, c.tasks()) for c in campaigns], resume)
    lost = execute_pending(todo, execute_member, (member_fn,), executor=executor,
                           bar=Progress("montecarlo", total, already, enabled=progress), max_in_flight=max_in_flight)
    wall = time.perf_counter() - wall0
    return [finish_campaign(c, wall_s=wall, lost=lost.get(str(c.out), []), plot=plot) for c in campaigns]


def pending_tasks(work: Sequence[tuple[Campaign, list[MemberTask]]],
                  resume: bool) -> tuple[list[tuple[Campaign, MemberTask]], int, int]:
    """Prepare each campaign's folder and list what is left to run: (todo [(campaign, task)], number of tasks,
    number already on disk). `work`: each campaign with its tasks; resume: keep the valid records on disk."""
    todo, total, already = [], 0, 0
    for c, tasks in work:
        prepare(c, resume)
        for task in tasks:
            total += 1
            if resume and read_record(c.member_path(task), task) is not None:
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
    (the records written are kept for --resume); so does an exception of fn other than a lost worker (a bug)."""
    own = executor is None and bool(todo)
    if own:
        executor = process_pool()
    lost: dict[str, list[str]] = {}
    futures: dict = {}
    lost_errors = lost_worker_errors()

    def collect(block: bool) -> None:
        for fut in wait_some(set(futures), block):
            c, task = futures.pop(fut)
            try:
                rec = fut.result()
            except lost_errors as exc:  # the worker was lost (pool broken, worker killed, cancelled)
                lost.setdefault(str(c.out), []).append(f"{task.name}: {type(exc).__name__}: {exc}")
                bar.update("lost")
                continue
            write_json(c.member_path(task), rec)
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
        except BaseException as exc:  # Ctrl-C, or a bug in a run: cancel what is queued, keep what is written
            for f in futures:
                f.cancel()
            bar.close()
            if isinstance(exc, KeyboardInterrupt):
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
