"""The figures of a capture run (ffdrake.capture_summary), each with the phases shaded: the EE's error relative to G,
E's twist relative to G, the grasp's force and torque, the momentum of each body and of both, the thrusts,
sigma_min, and the target filter's errors against the truth."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ffdrake.capture_summary import PHASES, filter_errors, joined_momentum
from ffdrake.plots import _label, _save, pyplot
from ffdrake.traces import Traces

_SHADES = {"approach": "#dddddd", "synchronize": "#d6e6f5", "grasp": "#f5e6c8", "detumble": "#d9f0d3",
           "at rest": "#ffffff"}


def _phases(ax, tr: Traces, phases: dict) -> None:
    """Shade each phase's interval and name it at the top of the panel."""
    starts = [(name, phases[name]) for name in PHASES if phases.get(name) is not None]
    for (name, t0), nxt in zip(starts, starts[1:] + [(None, float(tr.t[-1]))]):
        ax.axvspan(t0, nxt[1], color=_SHADES[name], alpha=0.5, lw=0)
        ax.text(t0, 1.0, f" {name}", transform=ax.get_xaxis_transform(), va="top", fontsize=7, color="0.3")


def _figure(tr: Traces, phases: dict, rows: int = 1):
    plt = pyplot()
    fig, axes = plt.subplots(rows, 1, figsize=(7, 2.6 * rows + 0.8), sharex=True, squeeze=False)
    for ax in axes[:, 0]:
        _phases(ax, tr, phases)
    return fig, axes[:, 0]


def capture_figures(tr: Traces, phases: dict, sigma_0: float, folder: Path, *, prefix: str = "",
                    momentum: dict | None = None) -> dict[str, Path]:
    """Write the figures of one capture run into `folder` (file names prefixed by `prefix`); {name: path}.
    `momentum`: capture_summary.joined_momentum(tr) (computed if None)."""
    folder = Path(folder)
    t = tr.t
    out = {}

    def save(fig, name: str) -> None:
        out[f"{prefix}{name}"] = _save(fig, folder / f"{prefix}{name}.png")

    fig, (a, b) = _figure(tr, phases, 2)
    a.semilogy(t, tr["ee_position_error_norm"][:, 0] * 1e3, label="|p_GE| (truth)")
    _label(a, "", "[mm]", "E relative to G: position error")
    b.semilogy(t, np.degrees(np.linalg.norm(tr["ee_orientation_error"], axis=1)), label="|rotation of R_GE|")
    _label(b, "t [s]", "[deg]", "attitude error")
    save(fig, "capture_ee_error")
    fig, (a, b) = _figure(tr, phases, 2)
    nu = tr["nu_e_true"]
    a.semilogy(t, np.linalg.norm(nu[:, :3], axis=1) * 1e3, label="|v_r|")
    _label(a, "", "[mm/s]", "E's twist relative to G")
    b.semilogy(t, np.degrees(np.linalg.norm(nu[:, 3:], axis=1)), label="|w_r|")
    _label(b, "t [s]", "[deg/s]", "")
    save(fig, "capture_relative_twist")
    fig, (a, b) = _figure(tr, phases, 2)
    wrench = tr["grasp_wrench"]  # [t; f] on G in W
    a.plot(t, np.linalg.norm(wrench[:, 3:], axis=1), label="|f| on G")
    _label(a, "", "[N]", "The grasp's load")
    b.plot(t, np.linalg.norm(wrench[:, :3], axis=1), label="|t| on G")
    _label(b, "t [s]", "[N m]", "")
    save(fig, "capture_grasp_load")
    save(momentum_figure(tr, phases, momentum or joined_momentum(tr)), "capture_momentum")
    if "thrust" in tr.signals:
        save(thrust_and_sigma_figure(tr, phases, sigma_0), "capture_thrust_sigma")
    if "target_w_B_est" in tr.signals:
        save(filter_figure(tr, phases, filter_errors(tr)), "capture_filter")
    return out


def momentum_figure(tr: Traces, phases: dict, momentum: dict):
    """The figure of the linear momentum and the angular momentum about Wo of the servicer, the target and both (the
    last from Drake on the logged states: capture_summary.joined_momentum)."""
    fig, (a, b) = _figure(tr, phases, 2)
    robot, target = tr["robot_momentum_W"], tr["target_momentum_W"]
    for name, h in (("servicer", robot), ("target", target)):
        a.plot(tr.t, np.linalg.norm(h[:, :3], axis=1), label=name)
        b.plot(tr.t, np.linalg.norm(h[:, 3:], axis=1), label=name)
    a.plot(tr.t, np.linalg.norm(momentum["P"], axis=1), "k", label="both")
    b.plot(tr.t, np.linalg.norm(momentum["L_Wo"], axis=1), "k", label="both (about Wo)")
    b.plot(tr.t, np.linalg.norm(momentum["L_cm"], axis=1), "k--", label="both (about the joined CoM)")
    _label(a, "", "|P| [kg m/s]", "Momentum", fontsize=8)
    _label(b, "t [s]", "|L| [kg m^2/s]", "", fontsize=8)
    return fig


def thrust_and_sigma_figure(tr: Traces, phases: dict, sigma_0: float):
    """The figure of the thrusts of each thruster and sigma_min(Jhat_m) against sigma_0."""
    fig, (a, b) = _figure(tr, phases, 2)
    a.plot(tr.t, tr["thrust"], lw=0.8)
    a.set_ylabel("[N]")
    a.set_title("Thrusts (each thruster)")
    a.grid(True, alpha=0.3)
    b.plot(tr.t, tr["sigma_min"][:, 0], label="sigma_min(Jhat_m)")
    b.axhline(sigma_0, color="r", ls="--", label="sigma_0")
    _label(b, "t [s]", "", "The region Q")
    return fig


def filter_figure(tr: Traces, phases: dict, errors: dict):
    """The figure of the target filter's errors against the truth until the grasp (from then on the target moves
    with E, its model no longer holds and nothing reads its estimate): the angular velocity [deg/s] and G's
    predicted pose [mm, deg] (capture_summary.filter_errors)."""
    fig, (a, b) = _figure(tr, phases, 2)
    k = len(tr.t) if phases.get("detumble") is None else int(np.searchsorted(tr.t, phases["detumble"]))
    t = tr.t[:k]
    a.semilogy(t, np.degrees(errors["w"][:k]), label="|w_B est - w_B|")
    _label(a, "", "[deg/s]", "Target filter: angular velocity error (until the grasp)")
    b.semilogy(t, errors["position"][:k] * 1e3, label="G position [mm]")
    b.semilogy(t, np.degrees(errors["angle"][:k]), label="G attitude [deg]")
    _label(b, "t [s]", "", "G's predicted pose error")
    return fig
