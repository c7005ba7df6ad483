"""What a campaign writes from its member records: members.csv (one row per member: its deviation from the
nominal response, status, factors), summary.json (worst, median and mean deviation, failures, what is missing)
and envelope.png (Fig. 6). See docs/campaigns.md."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Sequence

import numpy as np

from ffdrake.atomic import write_csv, write_json
from ffdrake.campaign.records import MEMBERS_DIR, Campaign, deviation_mm, load_records, response
from ffdrake.plots import pyplot

PAPER_WORST_DEVIATION_MM = 3.5  # Section VII, Fig. 6
# members.csv: these columns, then factor_columns' (by body, in document order).
MEMBER_COLUMNS = ("member", "seed", "deviation_mm", "final_error_mm", "stop_reason", "status", "reason", "t_stop",
                  "wall_s")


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
    columns = list(MEMBER_COLUMNS)
    for r in rows:
        columns += [k for k in r if k not in columns]
    write_csv(c.out / "members.csv", rows, columns)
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
    write_json(c.out / "summary.json", summary)
    if plot and nominal is not None:
        envelope_plot(nominal, members, c.out / "envelope.png", title=c.label)
    return summary


def envelope_plot(nominal: dict, members: Sequence[dict], path: Path, *, title: str = "") -> Path:
    """Fig. 6: the EE position error norm of the nominal response, the min/max band of the members that ran to
    the end, and every member faint (failed ones dashed red); below, e_member - e_nominal."""
    plt = pyplot()
    tn, en = response(nominal)
    en = en * 1e3
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    band = []
    for rec in members:
        t, e = response(rec)
        e = e * 1e3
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
