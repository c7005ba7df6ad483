"""Metrics of a run, numpy in, numpy out (from Traces): the reproduce summary (`run_summary`), a campaign member's
deviation from the nominal response (`deviation_mm`), the comparison's metrics (`run_metrics`) and the peak torque
tracked while a run is simulated (`TorquePeak`)."""

from __future__ import annotations

import numpy as np

from ffdrake.analysis import DEFAULT_HORIZON_S, predict_drift, sigma_min_at, state_in_target
from ffdrake.dynamics import world_to_frame
from ffdrake.simulation import stop_kind
from ffdrake.thrusters import propellant_mass
from ffdrake.traces import Traces

REPORT_TIMES_S = (1.0, 2.0, 5.0, 10.0, 15.0)
LATE_T_S = 2.0  # s: "after the transient" for the late peak torque
LAST_WINDOW_S = 2.0  # s: the window of max_error_last_mm and error_change_last_mm
EE_STILL_MM = 0.05  # mm: the EE counts as at rest (the drift prediction applies) if its error changes less over it


def error_norm(traces: Traces) -> np.ndarray:
    """The EE position error norm |p_E - p_T| per sample [m]."""
    return np.asarray(traces["ee_position_error_norm"], float).reshape(len(traces.t), -1)[:, 0]


def error_mm_at(traces: Traces, times=REPORT_TIMES_S) -> dict[str, float | None]:
    """EE position error norm [mm] at each time (the last sample not after it); None after the run stopped."""
    out = {}
    e = error_norm(traces) * 1e3
    for t in times:
        k = int(np.searchsorted(traces.t, t + 1e-9, side="right")) - 1
        ok = k >= 0 and abs(traces.t[k] - t) < 1e-6
        out[f"{t:g}"] = float(e[k]) if ok else None
    return out


def max_error_mm_after(traces: Traces, t0: float) -> float | None:
    """Largest EE position error norm [mm] from t0 to the end of the run (None if the run ended before t0)."""
    sel = traces.t >= t0
    if not sel.any():
        return None
    return float(error_norm(traces)[sel].max() * 1e3)


def momentum_drift_rel(traces: Traces, signal: str | None = None) -> float:
    """max_t |h(t) - h(0)| / |h(0)| of the true momentum (absolute if h(0) = 0): `signal`, by default h_true, or the
    robot's momentum in W with a tumbling target (whose h_true is about the moving G)."""
    if signal is None:
        signal = "robot_momentum_W" if "robot_momentum_W" in traces.signals else "h_true"
    h = traces[signal]
    scale = np.linalg.norm(h[0]) or 1.0
    return float(np.linalg.norm(h - h[0], axis=1).max() / scale)


def estimator_error_rel(traces: Traces) -> float:
    """max_t |h_est - h_true| / max(|h_true|, 1e-12 norm floor of 1): how well (46)-(48) track the truth."""
    h, he = traces["h_true"], traces["h_est"]
    scale = max(float(np.linalg.norm(h, axis=1).max()), 1.0)
    return float(np.linalg.norm(he - h, axis=1).max() / scale)


def first_index_below(x: np.ndarray, level: float) -> int | None:
    """The first sample from which x stays below `level` until the end (None if it never does)."""
    above = np.nonzero(np.asarray(x) >= level)[0]
    k = 0 if len(above) == 0 else int(above[-1]) + 1
    return k if k < len(x) else None


def first_time_below(t: np.ndarray, x: np.ndarray, level: float) -> float | None:
    """First time from which x stays below `level` until the end (None if it never does)."""
    k = first_index_below(x, level)
    return None if k is None else float(t[k])


def run_summary(traces: Traces, traces_file: str) -> dict:
    """The summary entry of one run (docs/getting-started.md, "What ffdrake reproduce writes")."""
    return {
        "controller": traces.controller,
        "traces": traces_file,
        "error_mm_at": error_mm_at(traces),
        "max_error_mm_after_5s": max_error_mm_after(traces, 5.0),
        "t_stop": traces.t_stop,
        "stop_reason": traces.stop_reason,
        "momentum_drift_rel": momentum_drift_rel(traces),
        "estimator_error_rel": estimator_error_rel(traces),
        "t_converged_0p05mm": first_time_below(traces.t, error_norm(traces), 0.05e-3),
    }


def deviation_mm(t: np.ndarray, e: np.ndarray, t_ref: np.ndarray, e_ref: np.ndarray) -> float | None:
    """max over the common sample times of |e(t) - e_ref(t)| [mm] of two EE position error norms [m] (Fig. 6: a
    member against the nominal response). Samples are matched by time (rounded to 1 ns); None without common
    samples or if a difference is not finite."""
    common, i, i_ref = np.intersect1d(np.round(t, 9), np.round(t_ref, 9), return_indices=True)
    if not len(common):
        return None
    d = np.abs(e[i] - e_ref[i_ref])
    if not np.all(np.isfinite(d)):
        return None
    return float(d.max() * 1e3)


def change_mm(t: np.ndarray, e: np.ndarray, window_s: float = LAST_WINDOW_S) -> float | None:
    """max - min of an EE position error norm e [m] over the last window_s of its samples [mm] (None without samples
    or with a non-finite one there)."""
    if not len(t):
        return None
    last = e[t >= t[-1] - window_s - 1e-9]
    return float(np.ptp(last) * 1e3) if np.all(np.isfinite(last)) else None


class TorquePeak:
    """The peak |tau|_inf of a plant's actuation input over a run and from late_t_s on [N m], tracked at every
    integrator step (`simulate`'s on_step), so that the peak of a torque hold is not missed between logged samples.
    `peak_late` is None until late_t_s."""

    def __init__(self, plant, late_t_s: float = LATE_T_S):
        self.port, self.late_t_s = plant.get_actuation_input_port(), late_t_s
        self.peak, self.peak_late = 0.0, None

    def __call__(self, plant_context) -> None:
        a = float(np.abs(self.port.Eval(plant_context)).max())
        if a > self.peak:
            self.peak = a
        if plant_context.get_time() >= self.late_t_s and (self.peak_late is None or a > self.peak_late):
            self.peak_late = a


def run_metrics(traces: Traces, model, sigma_0: float, peak: TorquePeak | None = None) -> dict:
    """The comparison's metrics of one run, from the true signals: stop_kind (`simulation.stop_kind`),
    final_error_mm, final_angle_error_deg, max_error_last_mm and error_change_last_mm (over the last LAST_WINDOW_S),
    peak_tau_Nm and peak_tau_late_Nm (|tau|_inf over the run and from LATE_T_S, from `peak`; None without it),
    sigma_min_end, and t_leave_Q_s with t_leave_Q_source: "simulated" (the run stopped there), "predicted" (a run
    that reached its duration: the stop time plus analysis.predict_drift from the final state with the true
    momentum there, the EE held at its final pose; None if not within its horizon), or None for a run that stopped
    otherwise. The prediction assumes the EE at rest, so it is made only if the error norm changed by less than
    EE_STILL_MM over the last LAST_WINDOW_S (PD, whose EE keeps drifting, gets none: source "not predicted").
    `model`: the plant's RobotModel."""
    kind = stop_kind(str(traces.stop_reason))
    t = np.asarray(traces.t, float)
    out = {"stop_kind": kind, "peak_tau_Nm": peak.peak if peak else None,
           "peak_tau_late_Nm": peak.peak_late if peak else None,
           "final_error_mm": None, "final_angle_error_deg": None, "max_error_last_mm": None,
           "error_change_last_mm": None, "sigma_min_end": None,
           "t_leave_Q_s": None, "t_leave_Q_source": None, "t_leave_Q_note": ""}
    if not len(t):
        return out
    e = error_norm(traces)
    ang = np.linalg.norm(np.asarray(traces["ee_orientation_error"], float), axis=1)
    last = t >= t[-1] - LAST_WINDOW_S - 1e-9
    out.update(final_error_mm=float(e[-1] * 1e3), final_angle_error_deg=float(np.rad2deg(ang[-1])),
               max_error_last_mm=float(e[last].max() * 1e3), error_change_last_mm=change_mm(t, e),
               sigma_min_end=float(np.asarray(traces["sigma_min"])[-1, 0]))
    if kind == "left Q":
        out.update(t_leave_Q_s=float(traces.t_stop), t_leave_Q_source="simulated")
    elif kind == "duration" and out["error_change_last_mm"] is None:
        out["t_leave_Q_note"] = f"no prediction: the error is not finite in the last {LAST_WINDOW_S:g} s"
    elif kind == "duration" and out["error_change_last_mm"] > EE_STILL_MM:
        out["t_leave_Q_source"] = "not predicted"
        out["t_leave_Q_note"] = (f"the EE is not at rest: its error changed by {out['error_change_last_mm']:.3g} mm "
                                 f"in the last {LAST_WINDOW_S:g} s")
    elif kind == "duration":
        q, R_TB, p_TB, _ = state_in_target(traces.state[-1], traces.X_WT, model.n)
        if not sigma_min_at(model, q) > sigma_0:
            out["t_leave_Q_note"] = "no prediction: the run ends outside Q"
            return out
        try:
            pr = predict_drift(model, q, R_TB, p_TB, np.asarray(traces["h_true"])[-1], sigma_0)
        except RuntimeError as exc:  # the prediction's integrator gave up
            out["t_leave_Q_note"] = f"no prediction: {exc}"
        else:
            out["t_leave_Q_source"] = "predicted"
            if pr.t_leave_Q is not None:
                out["t_leave_Q_s"] = float(t[-1] + pr.t_leave_Q)
            else:
                out["t_leave_Q_note"] = (f"the predicted drift stays in Q for {DEFAULT_HORIZON_S:g} s"
                                         f" ({pr.stop_reason})")
    else:
        out["t_leave_Q_note"] = f"the run stopped: {traces.stop_reason}"
    return out


MOMENTUM_DUMPED_REL = 0.01  # the momentum counts as dumped below this fraction of its initial norm


def momentum_in_target(traces: Traces) -> np.ndarray:
    """The robot's momentum about To in T, the fixed target frame, over the run [p; L] (N x 6): `h_true`, or with a
    tumbling target (whose `h_true` is about G's current origin, in G) `robot_momentum_W` moved from Wo in W to T."""
    if "robot_momentum_W" not in traces.signals:
        return np.asarray(traces["h_true"], float)
    R_WT, p_WT = traces.X_WT[:3, :3], traces.X_WT[:3, 3]
    return np.asarray(traces["robot_momentum_W"], float) @ world_to_frame(R_WT, p_WT).T


def thruster_summary(traces: Traces, isp_s: float, start_s: float) -> dict:
    """The thrusters' entry of a run's summary: the total impulse sum_i integral f_i dt [N s] (the
    integrators of the thrusts) and the propellant at isp_s (thrusters.propellant_mass); the momentum left at the
    end, linear and angular, relative to their initial norms, and when each fell below MOMENTUM_DUMPED_REL for good;
    the momentum balance max_t |h(t) - h(0) - integral of the thrusters' wrench about To| / |h(0)| (zero up to the
    integrator: the arm's torques are internal; h about To in T, momentum_in_target); the smallest sigma_min(Jhat_m);
    the EE error's largest value from its convergence (0.05 mm, as t_converged_0p05mm) to the end and from the
    dumping's start `start_s` on [mm]; the peak thrust [N]."""
    t = np.asarray(traces.t, float)
    h = momentum_in_target(traces)
    rel = {}
    for part, sl in (("linear", slice(0, 3)), ("angular", slice(3, 6))):
        norm = np.linalg.norm(h[:, sl], axis=1)
        scale = norm[0] or 1.0
        rel[part] = (norm / scale, first_time_below(t, norm / scale, MOMENTUM_DUMPED_REL))
    impulse = float(np.asarray(traces["thruster_impulse"], float)[-1].sum())
    balance = np.linalg.norm(h - h[0] - np.asarray(traces["thrust_momentum"], float), axis=1)
    e = error_norm(traces)
    k = first_index_below(e, 0.05e-3)
    return {
        "total_impulse_Ns": impulse,
        "propellant_kg": propellant_mass(impulse, isp_s),
        "isp_s": isp_s,
        "t_dump_start_s": float(start_s),
        "momentum_left_linear_rel": float(rel["linear"][0][-1]),
        "momentum_left_angular_rel": float(rel["angular"][0][-1]),
        "t_linear_dumped_s": rel["linear"][1],
        "t_angular_dumped_s": rel["angular"][1],
        "momentum_balance_rel": float(balance.max() / (np.linalg.norm(h[0]) or 1.0)),
        "sigma_min_min": float(np.asarray(traces["sigma_min"], float)[:, 0].min()),
        "max_error_mm_after_converged": None if k is None else float(e[k:].max() * 1e3),
        "max_error_mm_after_start": max_error_mm_after(traces, start_s),
        "peak_thrust_N": float(np.asarray(traces["thrust"], float).max()),
    }
