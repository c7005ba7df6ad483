"""Sweeps: a campaign per value of one scenario field (`--sweep KEY=v1,v2,...`), in OUT/KEY=VALUE/, all members
through one executor and with the same member seeds at every value (common random numbers); OUT/sweep.csv,
sweep.json (one row per value) and sweep.png."""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import time
from pathlib import Path
from typing import Callable, Sequence

from ffdrake.atomic import write_csv, write_json
from ffdrake.campaign.perturbation import Uncertainty
from ffdrake.campaign.records import PAPER_MEMBERS, Campaign, simulate_member
from ffdrake.campaign.runner import run_campaigns
from ffdrake.errors import CampaignError

SWEEP_COLUMNS = ("key", "value", "folder", "n", "worst_deviation_mm", "worst_member", "median_deviation_mm", "failed",
                 "missing", "nominal_status", "nominal_final_error_mm", "nominal_stop_reason")
SWEEP_CSV, SWEEP_JSON, SWEEP_PNG = "sweep.csv", "sweep.json", "sweep.png"  # in the sweep's folder
SWEEP_FILES = (SWEEP_CSV, SWEEP_JSON, SWEEP_PNG)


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
    if isinstance(current, (int, float)):
        try:
            x = float(text)
        except ValueError:  # float() refuses text that is not a number
            raise CampaignError(f"--sweep {key}: {text!r} is not a number.") from None
        if isinstance(current, float):
            return x
        if not x.is_integer():
            raise CampaignError(f"--sweep {key}: {text!r} is not an integer.")
        return int(x)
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
    """A campaign per value of one scenario field (sweep_campaigns), all members through one executor (run_campaigns:
    resume keeps the members on disk); writes out/sweep.csv, out/sweep.json (one row per value) and out/sweep.png.
    Returns the sweep summary (what sweep.json holds) with, under "campaigns", each value's campaign summary."""
    out = Path(out)
    camps = sweep_campaigns(scenario, out, key, values, n=n, seed=seed, uncertainty=uncertainty)
    wall0 = time.perf_counter()
    sums = run_campaigns(camps, executor=executor, resume=resume, progress=progress, member_fn=member_fn)
    summary = write_sweep(out, key, values, camps, sums, wall_s=time.perf_counter() - wall0)
    return {**summary, "campaigns": sums}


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
    write_csv(out / SWEEP_CSV, rows, SWEEP_COLUMNS)
    summary = {"key": key, "values": list(values), "points": rows, "wall_s": wall_s}
    write_json(out / SWEEP_JSON, summary)
    _sweep_plot(rows, key, out / SWEEP_PNG)
    return summary


def _sweep_plot(rows: list[dict], key: str, path: Path) -> Path | None:
    try:
        x = [float(r["value"]) for r in rows]
    except ValueError:  # a value that is not a number (a string field): evenly spaced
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
