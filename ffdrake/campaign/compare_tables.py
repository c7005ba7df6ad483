"""The tables of the controller comparison: one row per run (compare_runs.csv, RUN_COLUMNS), one row per case
(compare.csv, CASE_COLUMNS) and the findings (the decoupling control's advantage over PD per level)."""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from ffdrake import metrics
from ffdrake.campaign import records
from ffdrake.campaign.roll_mode import roll_prediction
from ffdrake.campaign.sensor_levels import Case
from ffdrake.metrics import EE_STILL_MM

ADVANTAGE_FACTOR = 2.0  # the decoupling control "has an advantage" while its final error is < PD's / this

CASE_COLUMNS = (
    "level", "controller", "family", "sensors", "sample_rate_hz", "delay_ms", "noise_m", "K_r", "D_r", "members",
    "runs_done", "failed", "diverged", "nominal_status", "nominal_stop_reason", "nominal_t_stop_s",
    "nominal_final_error_mm", "nominal_final_angle_error_deg", "nominal_max_error_last_mm",
    "nominal_deviation_from_reference_mm", "nominal_peak_tau_Nm", "nominal_peak_tau_late_Nm",
    "nominal_t_leave_Q_s", "nominal_t_leave_Q_source", "members_final_error_median_mm",
    "members_final_error_max_mm", "worst_deviation_mm", "median_deviation_mm", "worst_member",
    "worst_deviation_mm_all", "members_peak_tau_max_Nm", "members_peak_tau_late_max_Nm", "members_t_leave_Q_min_s",
    "members_t_leave_Q_max_s", "roll_a", "roll_loop_delay_samples", "roll_radius_predicted", "stop_reasons",
    "wall_s_runs")

RUN_COLUMNS = (
    "level", "controller", "member", "seed", "noise_seed", "status", "stop_kind", "stop_reason", "t_stop",
    "final_error_mm", "final_angle_error_deg", "max_error_last_mm", "error_change_last_mm", "deviation_mm",
    "peak_tau_Nm",
    "peak_tau_late_Nm", "t_leave_Q_s", "t_leave_Q_source", "sigma_min_end", "wall_s")


OK_ONLY = ("final_error_mm", "final_angle_error_deg", "max_error_last_mm", "error_change_last_mm")


def _m(rec: dict | None, key: str):
    """A metric of a run's record (None for a missing run; the error metrics None for a run that did not reach its
    duration: they would be the error where it stopped). t_leave_Q_s of a prediction is kept only if the EE was at
    rest (error_change_last_mm from the record's response, also for records written before that rule)."""
    if rec is None:
        return None
    c = rec.get("compare") or {}
    if key in OK_ONLY and rec["status"] != "ok":
        return None
    if key == "error_change_last_mm":
        return metrics.change_mm(*records.response(rec))
    if key in ("t_leave_Q_s", "t_leave_Q_source") and c.get("t_leave_Q_source") == "predicted":
        ch = metrics.change_mm(*records.response(rec))
        if ch is None or ch > EE_STILL_MM:
            return None if key == "t_leave_Q_s" else "not predicted"
    return c.get(key)


def _stats(values) -> tuple:
    v = [x for x in values if x is not None]
    return (float(np.median(v)), float(max(v))) if v else (None, None)


def run_rows(cases: Sequence[Case]) -> tuple[list[dict], dict]:
    """One row per run (RUN_COLUMNS) and the records by case key: {key: (nominal, members)}."""
    rows, recs = [], {}
    for case in cases:
        nominal, members = records.load_records(case.campaign)
        recs[case.key] = (nominal, members)
        for rec in ([nominal] if nominal else []) + members:
            dev = None if rec is nominal or nominal is None else records.deviation_mm(rec, nominal)
            rows.append({
                "level": case.level.name, "controller": case.controller, "member": rec["member"],
                "seed": rec["seed"], "noise_seed": rec.get("noise_seed"), "status": rec["status"],
                "stop_kind": _m(rec, "stop_kind"), "stop_reason": rec["stop_reason"] or rec["reason"],
                "t_stop": rec["t_stop"], "final_error_mm": _m(rec, "final_error_mm"),
                "final_angle_error_deg": _m(rec, "final_angle_error_deg"),
                "max_error_last_mm": _m(rec, "max_error_last_mm"),
                "error_change_last_mm": _m(rec, "error_change_last_mm"), "deviation_mm": dev,
                "peak_tau_Nm": _m(rec, "peak_tau_Nm"), "peak_tau_late_Nm": _m(rec, "peak_tau_late_Nm"),
                "t_leave_Q_s": _m(rec, "t_leave_Q_s"), "t_leave_Q_source": _m(rec, "t_leave_Q_source"),
                "sigma_min_end": _m(rec, "sigma_min_end"), "wall_s": rec.get("wall_s")})
    return rows, recs


def case_rows(cases: Sequence[Case], recs: dict, sums: dict) -> list[dict]:
    """One row per case (CASE_COLUMNS), from the records and the campaign summaries by case key."""
    rows = []
    for case in cases:
        lv, s, cs = case.level, case.campaign.scenario, sums[case.key]
        nominal, members = recs[case.key]
        ref = recs.get((lv.reference, case.controller), (None, []))[0]
        runs = ([nominal] if nominal else []) + members
        kinds = {}
        for r in runs:
            k = _m(r, "stop_kind") or ("exception" if r["status"] == "failed" else "?")
            kinds[k] = kinds.get(k, 0) + 1
        tq = [_m(m, "t_leave_Q_s") for m in members]
        tq = [x for x in tq if x is not None]
        med_fe, max_fe = _stats(_m(m, "final_error_mm") for m in members)
        peaks = [x for x in (_m(m, "peak_tau_Nm") for m in members) if x is not None]
        peaks_late = [x for x in (_m(m, "peak_tau_late_Nm") for m in members) if x is not None]
        roll = roll_prediction(s, lv)
        rows.append({
            "level": lv.name, "controller": case.controller, "family": lv.family, "sensors": lv.describe(),
            "sample_rate_hz": lv.sample_rate_hz, "delay_ms": lv.delay_s * 1e3, "noise_m": lv.noise_m,
            "K_r": s.gains.K_r, "D_r": s.gains.D_r, "members": case.campaign.n, "runs_done": len(runs),
            "failed": sum(r["status"] == "failed" for r in runs), "diverged": kinds.get("diverged", 0),
            "nominal_status": nominal["status"] if nominal else None,
            "nominal_stop_reason": (nominal["stop_reason"] or nominal["reason"]) if nominal else None,
            "nominal_t_stop_s": nominal["t_stop"] if nominal else None,
            "nominal_final_error_mm": _m(nominal, "final_error_mm"),
            "nominal_final_angle_error_deg": _m(nominal, "final_angle_error_deg"),
            "nominal_max_error_last_mm": _m(nominal, "max_error_last_mm"),
            # over the whole run only (a run that stopped early has no comparable deviation)
            "nominal_deviation_from_reference_mm": (
                None if not nominal or nominal["status"] != "ok" else 0.0 if lv.reference == lv.name else
                records.deviation_mm(nominal, ref) if ref else None),
            "nominal_peak_tau_Nm": _m(nominal, "peak_tau_Nm"),
            "nominal_peak_tau_late_Nm": _m(nominal, "peak_tau_late_Nm"),
            "nominal_t_leave_Q_s": _m(nominal, "t_leave_Q_s"),
            "nominal_t_leave_Q_source": _m(nominal, "t_leave_Q_source"),
            "members_final_error_median_mm": med_fe, "members_final_error_max_mm": max_fe,
            "worst_deviation_mm": cs["worst_deviation_mm"], "median_deviation_mm": cs["median_deviation_mm"],
            "worst_member": cs["worst_member"], "worst_deviation_mm_all": cs["worst_deviation_mm_all"],
            "members_peak_tau_max_Nm": max(peaks, default=None),
            "members_peak_tau_late_max_Nm": max(peaks_late, default=None),
            "members_t_leave_Q_min_s": min(tq, default=None), "members_t_leave_Q_max_s": max(tq, default=None),
            "roll_a": roll["a"], "roll_loop_delay_samples": roll["loop_delay_samples"],
            "roll_radius_predicted": roll["radius"],
            "stop_reasons": "; ".join(f"{k}: {v}" for k, v in sorted(kinds.items())),
            "wall_s_runs": float(sum(r.get("wall_s") or 0.0 for r in runs))})
    return rows


def _final_errors(recs_case) -> list[float | None]:
    """Final errors of every run of a case (None for a run that did not reach its duration)."""
    nominal, members = recs_case
    return [_m(r, "final_error_mm") if r["status"] == "ok" else None
            for r in ([nominal] if nominal else []) + members]


def advantage(dec, pd) -> dict:
    """The decoupling control against PD at one level, from the final errors of their runs (None = the run did
    not reach its duration): "holds" if every decoupling run finished and its median final error is below PD's
    median / ADVANTAGE_FACTOR (PD runs that failed count as worse)."""
    d_ok, p_ok = [x for x in dec if x is not None], [x for x in pd if x is not None]
    res = {"decoupling_median_mm": float(np.median(d_ok)) if d_ok else None,
           "pd_median_mm": float(np.median(p_ok)) if p_ok else None,
           "decoupling_failed": len(dec) - len(d_ok), "pd_failed": len(pd) - len(p_ok)}
    if not dec or not pd:
        res["verdict"] = "missing"
    elif not d_ok and not p_ok:
        res["verdict"] = "lost: both diverge or stop"
    elif len(d_ok) < len(dec):
        res["verdict"] = "lost: decoupling runs fail"
    elif not p_ok:
        res["verdict"] = "holds: PD runs fail"
    else:
        ratio = res["pd_median_mm"] / res["decoupling_median_mm"] if res["decoupling_median_mm"] else math.inf
        res["ratio_pd_over_decoupling"] = ratio
        res["verdict"] = "holds" if ratio > ADVANTAGE_FACTOR else "lost"
    return res


def findings(cases: Sequence[Case], recs: dict, rows: Sequence[dict]) -> dict:
    """What the numbers say, computed: the three controllers at the ideal level (nominal and uncertain), and per
    level the decoupling control's advantage over PD, with the first level of each family where it is lost."""
    by = {(r["level"], r["controller"]): r for r in rows}
    levels = list(dict.fromkeys(c.level.name for c in cases))
    fam = {c.level.name: c.level.family for c in cases}
    out: dict = {"ideal": {}, "advantage": {}, "advantage_lost_at": {}}
    for ctl in dict.fromkeys(c.controller for c in cases):
        r = by.get(("ideal", ctl))
        if r:
            out["ideal"][ctl] = {k: r[k] for k in ("nominal_final_error_mm", "nominal_final_angle_error_deg",
                                                   "members_final_error_median_mm", "members_final_error_max_mm",
                                                   "worst_deviation_mm", "median_deviation_mm", "failed",
                                                   "nominal_peak_tau_Nm", "nominal_t_leave_Q_s")}
    for lv in levels:
        if (lv, "decoupling") in recs and (lv, "pd") in recs:
            a = advantage(_final_errors(recs[(lv, "decoupling")]), _final_errors(recs[(lv, "pd")]))
            out["advantage"][lv] = a
            f = fam[lv]
            if not a["verdict"].startswith("holds") and f not in out["advantage_lost_at"]:
                out["advantage_lost_at"][f] = lv
    for f in dict.fromkeys(fam.values()):
        out["advantage_lost_at"].setdefault(f, None)
    fl, dec = out["ideal"].get("fl"), out["ideal"].get("decoupling")
    if fl and dec:
        out["fl_vs_decoupling_ideal"] = {
            "nominal_final_error_ratio": _ratio(fl["nominal_final_error_mm"], dec["nominal_final_error_mm"]),
            "worst_deviation_ratio": _ratio(fl["worst_deviation_mm"], dec["worst_deviation_mm"]),
            "members_final_error_median_ratio": _ratio(fl["members_final_error_median_mm"],
                                                       dec["members_final_error_median_mm"])}
    return out


def _ratio(a, b):
    return None if a is None or b is None or b == 0 else float(a / b)
