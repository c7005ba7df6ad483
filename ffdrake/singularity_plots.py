"""Figures of the singularity study (ffdrake.singularity_study, `ffdrake singularity`), as PNG files: sigma_min of
Jhat_m (33) over two joints with the drift's trajectories, sigma_min along the run and its predictions, the
predicted time to leave the region Q (32) against the momentum, and the latest start of a thruster dump. Angles
are drawn in degrees (given in radians), times in seconds."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ffdrake.simulation import stop_kind  # noqa: E402

PATH_STYLES = {"simulated": dict(color="white", lw=1.6),
               "predicted from convergence": dict(color="orange", ls="--", lw=1.6),
               "pre-flight prediction": dict(color="magenta", ls="-.", lw=1.2)}
KIND_COLORS = {"linear": "C0", "angular": "C1", "both": "C2"}


def _label(ax, xlabel: str, ylabel: str, title: str, *, title_size: float | None = None, which: str = "major",
           ncol: int = 1) -> None:
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, which=which, alpha=0.3)
    ax.legend(fontsize=8, ncol=ncol)
    ax.set_title(title, **({} if title_size is None else {"fontsize": title_size}))


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def sigma_min_slice(model, joints: tuple[int, int], vi: np.ndarray, vj: np.ndarray, S: np.ndarray, sigma_0: float,
                    paths: dict, ref: str, path: Path) -> Path:
    """sigma_min S[a][b] at q_i = vi[a], q_j = vj[b] [rad] (joints (i, j), 0-based), the contour sigma_0, the joint
    limits and the joint paths {name: (t [s], q [rad] N x n)} over it; `ref` names where the other joints are."""
    i, j = joints
    fig, ax = plt.subplots(figsize=(7, 5.6))
    X, Y = np.rad2deg(vj), np.rad2deg(vi)
    mesh = ax.pcolormesh(X, Y, S, shading="auto", cmap="viridis")
    fig.colorbar(mesh, ax=ax, label="sigma_min(Jhat_m)")
    if S.min() < sigma_0 < S.max():
        ax.contour(X, Y, S, levels=[sigma_0], colors="red", linewidths=1.2)
    for k, axis in ((j, ax.axvline), (i, ax.axhline)):
        for lim in (model.q_lower[k], model.q_upper[k]):
            if np.isfinite(lim):
                axis(np.rad2deg(lim), color="white", ls=":", lw=1)
    for name, (_, q) in paths.items():
        ax.plot(np.rad2deg(q[:, j]), np.rad2deg(q[:, i]), label=name, **PATH_STYLES.get(name, {}))
        ax.plot(np.rad2deg(q[-1, j]), np.rad2deg(q[-1, i]), "x", color=PATH_STYLES.get(name, {}).get("color", "k"),
                ms=8)
    ax.set_xlabel(f"q{j + 1} ({model.joint_names[j]}) [deg]")
    ax.set_ylabel(f"q{i + 1} ({model.joint_names[i]}) [deg]")
    ax.set_title(f"sigma_min over q{i + 1}, q{j + 1}; other joints at {ref}\n"
                 f"red: sigma_0 = {sigma_0:g} in this slice; dotted: joint limits; x: end (leaving Q)", fontsize=9)
    if paths:
        ax.legend(fontsize=8, loc="lower left")
    return _save(fig, path)


def sigma_min_time(sig_paths: dict, sigma_0: float, traces, path: Path) -> Path:
    """sigma_min along each path {name: (t [s], sigma_min)}; the time the simulated run `traces` (or None) left Q."""
    fig, ax = plt.subplots(figsize=(7, 4))
    for name, (t, s) in sig_paths.items():
        ax.plot(t, s, ls="-" if name == "simulated" else "--", label=name)
    ax.axhline(sigma_0, color="red", lw=1, label=f"sigma_0 = {sigma_0:g}")
    if traces is not None and stop_kind(str(traces.stop_reason)) == "left Q":
        ax.axvline(traces.t_stop, color="gray", ls=":", label=f"simulation left Q at {traces.t_stop:.3f} s")
    _label(ax, "t [s]", "sigma_min(Jhat_m)", "The drift forced by the momentum: sigma_min along the run")
    return _save(fig, path)


def leave_Q_sweep(sweep: list[dict], horizon_s: float, path: Path) -> Path:
    """The predicted times [s] to leave Q and to reach a joint limit against the momentum's scale, per kind (rows of
    analysis.momentum_sweep); a point not within the horizon is a triangle at it."""
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for kind in dict.fromkeys(r["kind"] for r in sweep):
        pts = [r for r in sweep if r["kind"] == kind]
        s = np.array([r["scale"] for r in pts])
        tq = np.array([np.nan if r["t_leave_Q_predicted"] is None else r["t_leave_Q_predicted"] for r in pts])
        tj = np.array([np.nan if r["t_joint_limit_predicted"] is None else r["t_joint_limit_predicted"] for r in pts])
        c = KIND_COLORS.get(kind)
        ax.plot(s, tq, "o-", color=c, label=f"{kind}: leaves Q")
        ax.plot(s, tj, "s:", color=c, mfc="none", label=f"{kind}: joint limit")
        never = s[np.isnan(tq)]
        ax.plot(never, np.full(never.shape, horizon_s), "^", color=c, ms=9, mfc="none")
    ax.axhline(horizon_s, color="gray", lw=0.8, ls="--")
    ax.text(0.01, horizon_s, " horizon (triangles: not within it)", va="bottom", fontsize=8, color="gray",
            transform=ax.get_yaxis_transform())
    ax.set_yscale("log")
    _label(ax, "momentum scale (x the scenario's)", "predicted time [s]",
           "Time until the drift leaves Q / reaches a joint limit (EE held at its initial pose)", title_size=9,
           which="both", ncol=2)
    return _save(fig, path)


def dumping(dump: dict, path: Path) -> Path:
    """The latest start [s] of the dump against f_max [N], and sigma_min along the drift dumped from it (the dict of
    singularity_study.dumping_study)."""
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    rows = [r for r in dump["levels"] if r["latest_start_s"] is not None]
    t_free = dump.get("t_leave_Q_without_s")
    ax.plot([r["f_max_N"] for r in rows], [r["latest_start_s"] for r in rows], "o-",
            label="latest start that keeps the arm in Q")
    if t_free is not None:
        ax.axhline(t_free, color="red", lw=1, ls="--", label=f"leaves Q without thrusters ({t_free:.2f} s)")
    if "t_start_s" in dump:
        ax.axhline(dump["t_start_s"], color="gray", lw=1, ls=":", label="prediction's start")
    _label(ax, "f_max per thruster [N]", "t [s]", "Latest start of the dump", title_size=9)
    if "without" in dump:
        ax2.plot(dump["without"]["t"], dump["without"]["sigma_min"], color="k", label="no thrusters")
    for r in rows:
        ax2.plot(r["t"], r["sigma_min"], label=f"{r['f_max_N']:g} N from {r['latest_start_s']:.2f} s")
    ax2.axhline(dump["sigma_0"], color="k", lw=1, ls=":", label=f"sigma_0 = {dump['sigma_0']:g}")
    _label(ax2, "t [s]", "sigma_min(Jhat_m)", "sigma_min along the drift, the dump from its latest start",
           title_size=9)
    return _save(fig, path)
