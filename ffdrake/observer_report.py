"""The observer's report: the packaged scenario `paper_sec7_camera30hz` with the decoupling control and
PD through the observer, and the decoupling control fed the camera directly (no observer); summary.json and the
figures h_estimate.png, ee_error.png, innovations.png (`ffdrake observer --out DIR`, docs/observer.md)."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from ffdrake import metrics
from ffdrake.atomic import write_json
from ffdrake.campaign.compare import simulate_case
from ffdrake.plots import pyplot
from ffdrake.scenario import with_changes

DEFAULT_SCENARIO = "paper_sec7_camera30hz"
SETTLED_T_S = 10.0  # s: the RMS error is taken from here to the end of the run
H_T_S = 5.0  # s: the momentum estimate's error is checked from here on
H_TOLERANCE = 0.01  # relative


def runs(scenario) -> dict:
    """{name: Traces}: `with_observer` (the scenario's controller), `pd_with_observer`, and `without_observer` (the
    decoupling control on the camera read directly: its latency rounded to whole frames, at least one, as the
    sensor model requires; a warning says it cannot be stable). Simulated by compare.simulate_case (a diverging run
    stops at |qdot| > 10 rad/s)."""
    c = scenario.camera
    frames = max(1, round(c.delay_s * c.sample_rate_hz))
    raw = with_changes(scenario, controller="decoupling", observer={"enabled": False},
                       camera={"delay_s": frames / c.sample_rate_hz},
                       joint_sensors={"sample_rate_hz": scenario.control_rate_hz})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # check_camera_loop: the point of this run
        out = {"with_observer": simulate_case(scenario)[0],
               "pd_with_observer": simulate_case(with_changes(scenario, controller="pd"))[0],
               "without_observer": simulate_case(raw)[0]}
    return out


def rms_after_mm(traces, t0: float = SETTLED_T_S) -> float | None:
    sel = traces.t >= t0
    return float(np.sqrt(np.mean(metrics.error_norm(traces)[sel] ** 2)) * 1e3) if sel.any() else None


def h_relative_error(traces) -> np.ndarray:
    h, ht = traces["h_est"], traces["h_true"]
    return np.linalg.norm(h - ht, axis=1) / np.linalg.norm(ht, axis=1)


def h_error_after_h_t(traces, rel: np.ndarray | None = None) -> float | None:
    """max |h_est - h| / |h| from H_T_S on (`rel`: h_relative_error(traces), if computed), None if the run ended
    before."""
    rel = h_relative_error(traces) if rel is None else rel
    late = np.asarray(traces.t) >= H_T_S
    return float(rel[late].max()) if late.any() else None


def summary(rs: dict, scenario) -> dict:
    """The report's numbers, from the runs' true signals."""
    out = {"scenario": scenario.camera.__dict__ | {"observer": scenario.observer.__dict__},
           "settled_t_s": SETTLED_T_S, "h_t_s": H_T_S, "runs": {}}
    for name, tr in rs.items():
        r = {"stop_reason": tr.stop_reason, "t_stop_s": float(tr.t_stop), "rms_error_after_settled_mm":
             rms_after_mm(tr), "final_error_mm": float(metrics.error_norm(tr)[-1] * 1e3)}
        if "observer_ready" in tr.signals:
            rel = h_relative_error(tr)
            ready = tr["observer_ready"][:, 0] > 0
            r["h_error_rel_after_h_t"] = h_error_after_h_t(tr, rel)
            r["t_h_error_below_1pc_s"] = metrics.first_time_below(tr.t[ready], rel[ready], H_TOLERANCE)
            nu = tr["innovation"][ready] / np.where(tr["innovation_std"][ready] > 0, tr["innovation_std"][ready],
                                                      np.nan)
            r["innovation_normalised_rms"] = np.sqrt(np.nanmean(nu ** 2, axis=0)).tolist()
        out["runs"][name] = r
    dec, pd = out["runs"]["with_observer"], out["runs"]["pd_with_observer"]
    out["pd_over_decoupling_rms"] = (pd["rms_error_after_settled_mm"] / dec["rms_error_after_settled_mm"]
                                     if dec["rms_error_after_settled_mm"] and pd["rms_error_after_settled_mm"]
                                     else None)
    return out


def plot_h(tr, path: Path) -> Path:
    """Estimated vs true h (components) and the relative error of the estimate."""
    plt = pyplot()
    fig, (a, b) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    ready = tr["observer_ready"][:, 0] > 0
    labels = ["h_x", "h_y", "h_z", "h_ax", "h_ay", "h_az"]
    for i in range(6):
        a.plot(tr.t, tr["h_true"][:, i], color=f"C{i}", lw=2, alpha=0.4)
        a.plot(tr.t[ready], tr["h_est"][ready, i], "--", color=f"C{i}", lw=1, label=labels[i])
    a.set_ylabel("h (true: wide, estimate: dashed)\n[kg m/s; kg m^2/s]")
    a.legend(fontsize=7, ncol=3)
    b.semilogy(tr.t[ready], h_relative_error(tr)[ready])
    b.axhline(H_TOLERANCE, color="k", ls=":", lw=1)
    b.axvline(H_T_S, color="k", ls=":", lw=1)
    b.set_ylabel("|h_est - h| / |h|")
    b.set_xlabel("t [s]")
    for ax in (a, b):
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_error(rs: dict, path: Path) -> Path:
    """The EE position error norm of the runs (log scale)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    names = {"with_observer": "decoupling + observer", "pd_with_observer": "PD + observer",
             "without_observer": "decoupling on the raw camera"}
    for name, tr in rs.items():
        ax.semilogy(tr.t, metrics.error_norm(tr) * 1e3, label=f"{names[name]} ({tr.stop_reason.split(':')[0]})")
    ax.axhline(0.1, color="k", ls=":", lw=1)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("|p_E - p_T| [mm]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_innovations(tr, path: Path) -> Path:
    """The camera frames' innovations (position in T, rotation vector in E) with their predicted 2 sigma."""
    plt = pyplot()
    fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    ready = tr["observer_ready"][:, 0] > 0
    t, y, s = tr.t[ready], tr["innovation"][ready], tr["innovation_std"][ready]
    for ax, sl, scale, unit in ((axes[0], slice(0, 3), 1e3, "mm"), (axes[1], slice(3, 6), np.rad2deg(1.0), "deg")):
        for i, k in enumerate(range(sl.start, sl.stop)):
            ax.plot(t, y[:, k] * scale, ".", ms=2, color=f"C{i}", label="xyz"[i])
            ax.plot(t, 2 * s[:, k] * scale, "-", color=f"C{i}", lw=0.8)
            ax.plot(t, -2 * s[:, k] * scale, "-", color=f"C{i}", lw=0.8)
        ax.set_ylabel(f"innovation [{unit}]\n(lines: +-2 sigma)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, ncol=3)
    axes[1].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def write_report(out: Path, scenario) -> dict:
    """Simulate the runs and write OUT/summary.json, h_estimate.png, ee_error.png, innovations.png."""
    out = Path(out)
    rs = runs(scenario)
    s = summary(rs, scenario)
    write_json(out / "summary.json", s)
    plot_h(rs["with_observer"], out / "h_estimate.png")
    plot_error(rs, out / "ee_error.png")
    plot_innovations(rs["with_observer"], out / "innovations.png")
    return s
