"""The plots of the controller comparison: compare_metrics.png (the metrics against the level),
compare_responses.png (the nominal responses) and compare_uncertainty.png (Fig. 6 per controller)."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from ffdrake.campaign import records
from ffdrake.campaign.sensor_levels import Case
from ffdrake.metrics import LATE_T_S
from ffdrake.plots import pyplot

COLORS = {"decoupling": "C0", "pd": "C1", "fl": "C2"}


def metrics_plot(runs: Sequence[dict], levels: Sequence[str], path: Path) -> Path:
    """Four panels against the level: final error, deviation from the case's nominal, late peak torque and the time
    to leave Q. Per controller: the nominal run (filled marker), the members (small dots); runs that did not reach
    their duration are drawn as x at the top of the first panel."""
    plt = pyplot()
    panels = (("final_error_mm", "final |p_E - p_T| [mm]", True),
              ("deviation_mm", "deviation from own nominal [mm]", True),
              ("peak_tau_late_Nm", f"peak |tau|_inf after {LATE_T_S:g} s [N m]", True),
              ("t_leave_Q_s", "time to leave Q [s]", False))
    fig, axes = plt.subplots(len(panels), 1, figsize=(max(8, 0.75 * len(levels) + 3), 11), sharex=True)
    x0 = {lv: i for i, lv in enumerate(levels)}
    ctls = list(dict.fromkeys(r["controller"] for r in runs))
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
    plt = pyplot()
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
    plt = pyplot()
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
