"""Metrics of a run, numpy in, numpy out (from Traces)."""

from __future__ import annotations

import numpy as np

from ffdrake.traces import Traces

REPORT_TIMES_S = (1.0, 2.0, 5.0, 10.0, 15.0)


def error_mm_at(traces: Traces, times=REPORT_TIMES_S) -> dict[str, float | None]:
    """EE position error norm [mm] at each time (the last sample not after it); None after the run stopped."""
    out = {}
    e = traces["ee_position_error_norm"][:, 0] * 1e3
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
    return float(traces["ee_position_error_norm"][sel, 0].max() * 1e3)


def momentum_drift_rel(traces: Traces) -> float:
    """max_t |h(t) - h(0)| / |h(0)| of the true momentum (absolute if h(0) = 0)."""
    h = traces["h_true"]
    scale = np.linalg.norm(h[0]) or 1.0
    return float(np.linalg.norm(h - h[0], axis=1).max() / scale)


def estimator_error_rel(traces: Traces) -> float:
    """max_t |h_est - h_true| / max(|h_true|, 1e-12 norm floor of 1): how well (46)-(48) track the truth."""
    h, he = traces["h_true"], traces["h_est"]
    scale = max(float(np.linalg.norm(h, axis=1).max()), 1.0)
    return float(np.linalg.norm(he - h, axis=1).max() / scale)


def first_time_below(t: np.ndarray, x: np.ndarray, level: float) -> float | None:
    """First time from which x stays below `level` until the end (None if it never does)."""
    above = np.nonzero(x >= level)[0]
    if len(above) == 0:
        return float(t[0])
    k = above[-1] + 1
    return float(t[k]) if k < len(t) else None


def run_summary(traces: Traces, traces_file: str) -> dict:
    """The summary entry of one run (see README, "What reproduce writes")."""
    return {
        "controller": traces.controller,
        "traces": traces_file,
        "error_mm_at": error_mm_at(traces),
        "max_error_mm_after_5s": max_error_mm_after(traces, 5.0),
        "t_stop": traces.t_stop,
        "stop_reason": traces.stop_reason,
        "momentum_drift_rel": momentum_drift_rel(traces),
        "estimator_error_rel": estimator_error_rel(traces),
        "t_converged_0p05mm": first_time_below(traces.t, traces["ee_position_error_norm"][:, 0], 0.05e-3),
    }
