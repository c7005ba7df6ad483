"""Figures of Section VII (what the paper's Figs. 2-5 show), as PNG files."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ffdrake.traces import Traces


def pyplot():
    """matplotlib.pyplot on the Agg backend (it writes files and needs no display), imported on the first call:
    matplotlib is heavy to import, and a command that draws nothing does not pay for it."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    pyplot().close(fig)
    return path


def _label(ax, xlabel: str, ylabel: str, title: str, **legend) -> None:
    """One panel's axis labels, a light grid, its legend (matplotlib's legend keywords) and its title."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    ax.legend(**legend)
    ax.set_title(title)


def error_norm(runs: dict[str, Traces], path: Path, *, log: bool = True) -> Path:
    """Fig. 2: the EE position error norm [mm] of each run."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    for name, tr in runs.items():
        ax.plot(tr.t, tr["ee_position_error_norm"][:, 0] * 1e3, label=f"{name} (stop {tr.t_stop:.1f} s)")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("|p_E - p_T| [mm]")
    if log:
        ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    ax.set_title("End-effector position error")
    return _save(fig, path)


def joint_angles(tr: Traces, path: Path, names: list[str] | None = None) -> Path:
    """Fig. 3: joint angles [deg]."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    q = np.rad2deg(tr["q"])
    for j in range(q.shape[1]):
        ax.plot(tr.t, q[:, j], label=names[j] if names else f"q{j + 1}")
    _label(ax, "t [s]", "q [deg]", f"Joint angles ({tr.controller})", ncol=4, fontsize=8)
    return _save(fig, path)


def base_attitude(tr: Traces, path: Path) -> Path:
    """Fig. 4: base attitude, roll-pitch-yaw [deg]."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    rpy = np.rad2deg(tr["base_rpy"])
    for j, name in enumerate(("roll", "pitch", "yaw")):
        ax.plot(tr.t, rpy[:, j], label=name)
    _label(ax, "t [s]", "base attitude [deg]", f"Base attitude ({tr.controller})")
    return _save(fig, path)


def nullspace_velocity(runs: dict[str, Traces], path: Path) -> Path:
    """Fig. 5: the null-space velocity v_n [rad/s] (estimated; the true one dashed)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    for name, tr in runs.items():
        if tr["v_n"].shape[1] == 0:
            continue
        line, = ax.plot(tr.t, tr["v_n"][:, 0], label=f"{name}: v_n (estimated)")
        ax.plot(tr.t, tr["v_n_true"][:, 0], "--", color=line.get_color(), alpha=0.6, label=f"{name}: true")
    _label(ax, "t [s]", "v_n [rad/s]", "Null-space velocity", fontsize=8)
    return _save(fig, path)


def thruster_figures(runs: dict[str, Traces], folder: Path, *, sigma_0: float) -> dict[str, Path]:
    """The thrusters' figures of the runs by name (those with thrusters have the signal `thrust`):
    |h| over time (linear and angular, log scale), the thrusts of the first run with thrusters, the EE position
    error and sigma_min(Jhat_m) with sigma_0. Returns name -> file."""
    plt = pyplot()
    out = {}
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    for name, tr in runs.items():
        h = tr["h_true"]
        a1.plot(tr.t, np.linalg.norm(h[:, :3], axis=1), label=name)
        a2.plot(tr.t, np.linalg.norm(h[:, 3:], axis=1), label=name)
    for ax, what in ((a1, "|h_linear| [kg m/s]"), (a2, "|h_angular about To| [kg m^2/s]")):
        ax.set_yscale("log")
        ax.set_xlabel("t [s]")
        ax.set_ylabel(what)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Momentum (true, in T)")
    out["thrusters_momentum"] = _save(fig, folder / "thrusters_momentum.png")
    with_thrust = [(name, tr) for name, tr in runs.items() if "thrust" in tr.signals]
    if with_thrust:
        name, tr = with_thrust[0]
        fig, ax = plt.subplots(figsize=(7, 4))
        f = tr["thrust"]
        for i in range(f.shape[1]):
            ax.step(tr.t, f[:, i], where="post", lw=0.8, label=f"f{i + 1}")
        ax.set_xlim(tr.t[0], min(tr.t[-1], tr.t[np.nonzero(f.max(axis=1) > 1e-3 * f.max())[0][-1]] + 2.0)
                    if f.max() > 0 else tr.t[-1])
        _label(ax, "t [s]", "thrust [N]", f"Thrusts ({name})", ncol=6, fontsize=7)
        out["thrusters_thrusts"] = _save(fig, folder / "thrusters_thrusts.png")
    out["thrusters_error_norm"] = error_norm(runs, folder / "thrusters_error_norm.png")
    fig, ax = plt.subplots(figsize=(7, 4))
    for name, tr in runs.items():
        ax.plot(tr.t, tr["sigma_min"][:, 0], label=f"{name} (stop {tr.t_stop:.1f} s)")
    ax.axhline(sigma_0, color="k", ls="--", lw=0.8, label="sigma_0")
    _label(ax, "t [s]", "sigma_min(Jhat_m)", "Distance to the boundary of Q", fontsize=8)
    out["thrusters_sigma_min"] = _save(fig, folder / "thrusters_sigma_min.png")
    return out


# ---------------------------------------------------------------------------------------------------------------
# A tumbling target.


def relative_errors(runs: dict[str, Traces], path: Path, *, position_mm: float | None = None,
                    angle_deg: float | None = None) -> Path:
    """E's position [mm] and attitude [deg] error relative to the moving G, log scale; dotted: the bounds given."""
    plt = pyplot()
    fig, axes = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True)
    for name, tr in runs.items():
        axes[0].plot(tr.t, tr["ee_position_error_norm"][:, 0] * 1e3, label=f"{name} (stop {tr.t_stop:.1f} s)")
        axes[1].plot(tr.t, np.rad2deg(np.linalg.norm(tr["ee_orientation_error"], axis=1)), label=name)
    for ax, bound, label in ((axes[0], position_mm, "|p_E - p_G| [mm]"), (axes[1], angle_deg, "angle of R_GE [deg]")):
        if bound is not None:
            ax.axhline(bound, color="gray", ls=":", lw=1)
        ax.set_yscale("log")
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[1].set_xlabel("t [s]")
    axes[0].set_title("End effector relative to the tumbling grasp frame G")
    return _save(fig, path)


def sigma_min(runs: dict[str, Traces], path: Path, sigma_0: float) -> Path:
    """sigma_min(Jhat_m) along each run, and sigma_0 (the run leaves Q there)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    for name, tr in runs.items():
        ax.plot(tr.t, tr["sigma_min"][:, 0], label=name)
    ax.axhline(sigma_0, color="red", lw=1, label=f"sigma_0 = {sigma_0:g}")
    _label(ax, "t [s]", "sigma_min(Jhat_m)", "Distance to the singularities of the generalized Jacobian", fontsize=8)
    return _save(fig, path)


def window_against_rate(series: dict[str, list[dict]], path: Path, horizon_s: float) -> Path:
    """The synchronization window [s] against the tumble rate [deg/s], log scale: one line per series of rows
    {rate_deg_s, window_s} (a series of one row: a triangle), simulated points (rows with `window_simulated_s`) as
    crosses; the horizon dashed if a window reached it."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    top = 0.0
    for name, rows in series.items():
        rates = [r["rate_deg_s"] for r in rows]
        line, = ax.plot(rates, [r["window_s"] for r in rows], "o-" if len(rows) > 1 else "^", ms=8,
                        label=f"{name}: predicted")
        top = max([top] + [r["window_s"] for r in rows])
        sim = [(r["rate_deg_s"], r["window_simulated_s"]) for r in rows if r.get("window_simulated_s") is not None]
        if sim:
            ax.plot(*zip(*sim), "x", ms=10, color=line.get_color(), label=f"{name}: simulated")
    if top >= horizon_s:
        ax.axhline(horizon_s, color="gray", lw=0.8, ls="--", label=f"horizon {horizon_s:g} s")
    ax.set_yscale("log")
    ax.set_xlabel("tumble rate [deg/s]")
    ax.set_ylabel("window before leaving Q [s]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("How long the servicer holds the grasp point")
    return _save(fig, path)
