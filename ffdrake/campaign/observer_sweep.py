"""The observer's sweep: camera rate x latency x noise, the decoupling control and PD, each with the
uncertain models of Sec. VII, on the comparison's machinery (`compare.run_comparison`: one campaign per case, the
same member models and noise seeds in every case, resumable). Writes the comparison's files and
OUT/observer_sweep.csv and .json (one row per case: rate, latency, noise, controller, final errors) and
OUT/final_error_vs_latency.png.

The base scenario must enable the observer (default `paper_sec7_camera30hz`); a level overrides the camera's rate,
latency and noise and the encoders' noise: the scenario's noise times the level's factor.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

from ffdrake.atomic import write_csv, write_json
from ffdrake.campaign.sensor_levels import SensorLevel
from ffdrake.errors import CampaignError
from ffdrake.plots import pyplot

DEFAULT_SCENARIO = "paper_sec7_camera30hz"
RATES_HZ = (10.0, 30.0, 100.0)
LATENCIES_MS = (0.0, 20.0, 50.0, 100.0)
NOISE_FACTORS = (1.0, 3.0)
COLUMNS = ("level", "controller", "camera_hz", "latency_ms", "noise_factor", "nominal_status",
           "nominal_final_error_mm", "nominal_max_error_last_mm", "members_final_error_median_mm",
           "members_final_error_max_mm", "members", "failed", "advantage_over_pd")


def observer_levels(base, *, rates_hz: Sequence[float] = RATES_HZ, latencies_ms: Sequence[float] = LATENCIES_MS,
                    noise_factors: Sequence[float] = NOISE_FACTORS, members: int | None = None) -> list[SensorLevel]:
    """One SensorLevel per (camera rate, latency, noise factor): the camera at that rate and latency with `base`'s
    camera noise (pose and twist) and encoder noise times the factor. `members`: uncertain models per level (None =
    the comparison's n). The reference of each level is the first of its noise factor (its deviation column)."""
    if not base.observer.enabled:
        raise CampaignError("the observer sweep needs a base scenario with observer.enabled (e.g. "
                            f"{DEFAULT_SCENARIO}).")
    c, js = base.camera, base.joint_sensors
    out = []
    for x in noise_factors:
        family = f"observer, noise x{x:g}"
        ref = None
        for f in rates_hz:
            for ms in latencies_ms:
                name = f"cam{f:g}hz_lat{ms:g}ms_noise{x:g}x"
                ref = ref or name
                cam = {"sample_rate_hz": f, "delay_s": ms * 1e-3, "position": c.position * x, "angle": c.angle * x,
                       "linear_velocity": c.linear_velocity * x, "angular_velocity": c.angular_velocity * x}
                joints = {"q": js.q * x, "qdot": js.qdot * x}
                out.append(SensorLevel(name, family, cam, joints, {}, members, ref, c.position * x, ms * 1e-3, f))
    return out


def sweep_rows(summary: dict, levels: Sequence[SensorLevel]) -> list[dict]:
    """The rows of observer_sweep.csv from a comparison's summary (its `cases`)."""
    by = {lv.name: lv for lv in levels}
    adv = summary["findings"]["advantage"]
    rows = []
    for case in summary["cases"]:
        lv = by[case["level"]]
        rows.append({"level": lv.name, "controller": case["controller"], "camera_hz": lv.sample_rate_hz,
                     "latency_ms": lv.delay_s * 1e3, "noise_factor": float(lv.family.rpartition("x")[2]),
                     **{k: case[k] for k in COLUMNS[5:-1]},
                     "advantage_over_pd": adv.get(lv.name, {}).get("verdict") if case["controller"] == "decoupling"
                     else None})
    return rows


def write_sweep(out: Path, summary: dict, levels: Sequence[SensorLevel]) -> list[dict]:
    """OUT/observer_sweep.csv, observer_sweep.json (the rows, the members and duration) and
    OUT/final_error_vs_latency.png; returns the rows."""
    rows = sweep_rows(summary, levels)
    write_csv(Path(out) / "observer_sweep.csv", rows, COLUMNS)
    write_json(Path(out) / "observer_sweep.json", {"n": summary["n"], "duration_s": summary["duration_s"],
                                                   "seed": summary["seed"], "rows": rows})
    latency_plot(rows, Path(out) / "final_error_vs_latency.png")
    return rows


def latency_plot(rows: list[dict], path: Path) -> Path:
    """The final EE error (nominal: line; members' median: dots) against the camera latency, one line per camera
    rate and controller, one panel per noise factor; runs that failed are drawn at the top as x."""
    plt = pyplot()
    factors = sorted({r["noise_factor"] for r in rows})
    fig, axes = plt.subplots(1, len(factors), figsize=(5.5 * len(factors), 4), squeeze=False, sharey=True)
    styles = {"decoupling": "-", "pd": "--", "fl": ":"}
    rates = sorted({r["camera_hz"] for r in rows})
    for ax, x in zip(axes[0], factors):
        for ci, f in enumerate(rates):
            for ctl, ls in styles.items():
                sel = sorted((r for r in rows if r["camera_hz"] == f and r["controller"] == ctl
                              and r["noise_factor"] == x), key=lambda r: r["latency_ms"])
                if not sel:
                    continue
                lat = [r["latency_ms"] for r in sel]
                nom = [r["nominal_final_error_mm"] if r["nominal_status"] == "ok" else float("nan") for r in sel]
                ax.plot(lat, nom, ls, color=f"C{ci}", marker="o", label=f"{ctl}, camera {f:g} Hz")
                med = [r["members_final_error_median_mm"] for r in sel]
                ax.plot(lat, [float("nan") if m is None else m for m in med], ".", color=f"C{ci}")
                bad = [r["latency_ms"] for r in sel if r["nominal_status"] != "ok"]
                if bad:
                    ax.plot(bad, [1e3] * len(bad), "x", color=f"C{ci}")
        ax.set_yscale("log")
        ax.set_xlabel("camera latency [ms]")
        ax.set_title(f"noise x{x:g}")
        ax.grid(True, which="both", alpha=0.3)
    axes[0][0].set_ylabel("final EE position error [mm]")
    axes[0][-1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
