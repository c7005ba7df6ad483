"""The singularity study of one scenario (`ffdrake singularity`, docs/region-q.md): how long the drift forced by
nonzero momentum, (45a)-(45b) with the EE held at its pose, keeps the arm in the region Q (32) and off its joint
limits, predicted without the dynamic simulation (ffdrake.analysis) and checked against a simulated run; maps of
sigma_min and of the time to leave Q against the momentum; the latest start of a thruster dump that keeps the arm
in Q. For a scenario with a tumbling target, the synchronization window instead (ffdrake.synchronization).

Velocity conventions are those of ffdrake.analysis and ffdrake.synchronization (h: the paper's momentum, linear
first); this module handles joint angles q [rad], times [s] and, for the best initial momentum, the base twist
nu_b = [v_b; w_b] (paper: linear first, in B).

Files written into the output folder `out`:
  summary.json          sigma_min_initial, sigma_0, t_leave_Q_predicted, t_leave_Q_simulated, t_joint_limit_predicted,
                        the pre-flight prediction, the joint-rate check and the momentum sweep
  sigma_min_slice.png   sigma_min over two joints (the others at the prediction's start) with the trajectories
  sigma_min_slice.json  its numbers
  sigma_min_time.png    sigma_min along the simulated run and along the predictions
  leave_Q_sweep.png     predicted time to leave Q (and to reach a joint limit) against the momentum's scale and kind
  leave_Q_sweep.json    its numbers
  drift_prediction.json the predicted drift paths (t, q, sigma_min)
  traces.npz            the simulated run (when simulated here)
  dumping.json          given thrust levels f_max: per level, the latest start of the thrusters' dump that keeps
                        the arm in Q (analysis.latest_dump_start) and sigma_min along the drift dumped from then
  dumping.png           its figure: latest start against f_max; sigma_min(t) for those starts
A tumbling target: summary.json, window_against_rate.png, sigma_min_time.png, tumbling_errors.png, traces.npz.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from ffdrake import analysis as an
from ffdrake import drift_study as ds
from ffdrake import plots
from ffdrake import singularity_plots
from ffdrake import synchronization as sy
from ffdrake import window_study as ws
from ffdrake.atomic import write_json
from ffdrake.dynamics import RobotModel
from ffdrake.momentum_management import MomentumGains, momentum_rate
from ffdrake.scenario import scenario_layout, scenario_robot_model, with_changes
from ffdrake.simulation import simulate
from ffdrake.traces import Traces

DUMP_TOL_S = 0.01  # s: the bisection's bracket on the latest start of the dump
SLICE_TRAJECTORY_POINTS = 400  # samples of each trajectory kept in sigma_min_slice.json (about)
PREFLIGHT_START = "initial configuration, EE held at its initial pose (t = 0)"

Say = Callable[[str], None]


def _silent(msg: str) -> None:
    """A `say` that says nothing."""


def grid_covering(model: RobotModel, j: int, points: int, paths: Sequence[np.ndarray]) -> np.ndarray:
    """`points` angles [rad] over joint j's limits (+-pi if unlimited), widened to cover the joint angles [rad] of
    `paths` (a drift may pass a limit), with a 3 % margin each side."""
    lo, hi = float(model.q_lower[j]), float(model.q_upper[j])
    if not (np.isfinite(lo) and np.isfinite(hi)):
        lo, hi = -np.pi, np.pi
    for x in paths:
        if len(x):
            lo, hi = min(lo, float(np.min(x))), max(hi, float(np.max(x)))
    pad = 0.03 * (hi - lo)
    return np.linspace(lo - pad, hi + pad, points)


def drift_study(scenario, model: RobotModel, out: Path, *, name: str, scales: Sequence[float], horizon_s: float,
                traces: Traces | None = None, traces_file: str | None = None, simulate_run: bool = True,
                joints: tuple[int, int] | None = None, grid: int = 61, levels: Sequence[float] | None = None,
                say: Say = _silent) -> tuple[dict, Traces | None]:
    """The study of a scenario without a target into the folder `out`: the pre-flight prediction of the drift from
    the initial configuration; a simulated run (`traces`, read from `traces_file`; else simulated here when
    `simulate_run`) and the prediction from its converged state; the momentum sweep over `scales` and the kinds
    of analysis.MOMENTUM_KINDS; the sigma_min slice over `joints` (0-based; default analysis.slice_joints) on
    `grid` points per joint; with `levels` (f_max [N]) the thrusters' dump (dumping_study). `name` is the
    scenario as given. Returns summary.json's content and the run (None if there is none)."""
    sigma_0 = scenario.sigma_0
    wall0 = time.perf_counter()
    q0, R_TB0, p_TB0, momenta = ds.start_in_target(scenario, model, scales)
    h0 = ds.start_in_target(scenario, model, [scenario.momentum_scale])[3][0][1]  # the scenario's own momentum
    sigma_init = an.sigma_min_at(model, q0)
    lim_d, lim_j = an.joint_limit_margin(model, q0)
    summary = {
        "scenario": name, "model": scenario.model, "sigma_0": sigma_0,
        "sigma_min_initial": sigma_init, "initial_in_Q": bool(sigma_init > sigma_0),
        "joint_limit_margin_initial_deg": float(np.rad2deg(lim_d)), "joint_nearest_limit_initial": lim_j + 1,
        "h_initial": h0.tolist(), "horizon_s": horizon_s,
    }
    preflight = None
    if sigma_init > sigma_0:
        say("pre-flight prediction from the initial configuration ...")
        preflight = an.predict_drift(model, q0, R_TB0, p_TB0, h0, sigma_0, horizon_s=horizon_s)
        summary["preflight"] = {"start": PREFLIGHT_START, **preflight.summary()}
    else:
        summary["preflight"] = {"start": "initial configuration", "note": "starts outside Q: nothing to predict"}

    if traces is None and simulate_run:
        say(f"simulating {name} ({scenario.duration_s:g} s) ...")
        traces = simulate(scenario)
        traces.save(out / "traces.npz")
    from_convergence = None
    if traces is not None:
        say("prediction from the converged state of the run ...")
        check, pr_c = ds.leave_Q_check(traces, model, sigma_0, horizon_s=horizon_s)
        if pr_c is not None:
            from_convergence = (check["t_converged"], pr_c)
            check["joint_rate_agreement"] = an.joint_rate_agreement(traces, model, ds.converged_index(traces))
        summary.update({
            "t_leave_Q_predicted": check["t_leave_Q_predicted"],
            "t_leave_Q_simulated": check["t_leave_Q_simulated"],
            "t_joint_limit_predicted": check["t_joint_limit_predicted"],
            "joint_at_limit": check["joint_at_limit"],
            "t_joint_limit_simulated": check.get("t_joint_limit_simulated"),
            "prediction_start": (f"the simulated state at convergence (t = {check['t_converged']:g} s, EE error "
                                 f"below {an.CONVERGED_ERROR_M * 1e3:g} mm from then on) with the run's h_true"
                                 if check["t_converged"] is not None else "none: the EE never converged"),
            "simulation": {"traces": traces_file or "traces.npz", "t_stop": traces.t_stop,
                           "stop_reason": traces.stop_reason},
            "check": check,
        })
    else:
        pf = summary["preflight"]
        summary.update({
            "t_leave_Q_predicted": pf.get("t_leave_Q"), "t_leave_Q_simulated": None,
            "t_joint_limit_predicted": pf.get("t_joint_limit"), "joint_at_limit": pf.get("joint_at_limit"),
            "prediction_start": "initial configuration, EE held at its initial pose (no simulation)",
        })

    say(f"momentum sweep: {len(momenta)} scales x {len(an.MOMENTUM_KINDS)} kinds ...")
    sweep = an.momentum_sweep(model, q0, R_TB0, p_TB0, momenta, sigma_0, horizon_s=horizon_s) \
        if sigma_init > sigma_0 else []
    parts = an.split_momentum(model, q0, R_TB0, p_TB0, h0)
    summary["momentum_split"] = {
        "about": "the system's centre of mass at t = 0, in the target frame T: linear = [p; c x p] (translation "
                 "without rotation), angular = [0; L_To - c x p] (no linear momentum)",
        "com_T": an.system_com(model, q0, R_TB0, p_TB0).tolist(),
        **{k: v.tolist() for k, v in parts.items()},
    }
    summary["sweep"] = [{k: r[k] for k in ("scale", "kind", "t_leave_Q_predicted", "t_joint_limit_predicted",
                                             "joint_at_limit")} for r in sweep]
    write_json(out / "leave_Q_sweep.json", {"sigma_0": sigma_0, "horizon_s": horizon_s,
                                            "start": "initial configuration, EE held at its initial pose",
                                            "points": sweep}, indent=1)
    files = {"leave_Q_sweep_json": "leave_Q_sweep.json"}
    if sweep:
        files["leave_Q_sweep_png"] = singularity_plots.leave_Q_sweep(sweep, horizon_s, out / "leave_Q_sweep.png").name

    files.update(_slice(model, out, traces, preflight, from_convergence, q0, joints, grid, sigma_0, say))
    sig_paths = {}
    if traces is not None:
        sig_paths["simulated"] = (np.asarray(traces.t), np.asarray(traces["sigma_min"])[:, 0])
    if from_convergence is not None:
        sig_paths["predicted from convergence"] = (from_convergence[0] + from_convergence[1].t,
                                                   from_convergence[1].sigma_min)
    if preflight is not None:
        sig_paths["pre-flight prediction"] = (preflight.t, preflight.sigma_min)
    if sig_paths:
        files["sigma_min_time_png"] = singularity_plots.sigma_min_time(sig_paths, sigma_0, traces,
                                                                       out / "sigma_min_time.png").name
    drift_json = {}
    for key, pr, t_off in (("preflight", preflight, 0.0),
                           ("from_convergence", from_convergence[1] if from_convergence else None,
                            from_convergence[0] if from_convergence else 0.0)):
        if pr is not None:
            drift_json[key] = {"t": (t_off + pr.t).tolist(), "q_deg": np.rad2deg(pr.q).tolist(),
                               "sigma_min": pr.sigma_min.tolist(), **pr.summary()}
    write_json(out / "drift_prediction.json", drift_json)
    files["drift_prediction_json"] = "drift_prediction.json"
    if levels is not None:
        if from_convergence is not None:
            t_c, pr = from_convergence
            start = (t_c, pr.q[0], pr.R_TB[0], pr.p_TB[0], pr.h, summary["prediction_start"])
        elif preflight is not None:
            start = (0.0, q0, R_TB0, p_TB0, h0, PREFLIGHT_START)
        else:
            start = None
        dump = dumping_study(scenario, model, start, levels, horizon_s, say=say)
        write_json(out / "dumping.json", dump, indent=1)
        files["dumping_json"] = "dumping.json"
        files["dumping_png"] = singularity_plots.dumping(dump, out / "dumping.png").name
        summary["dumping"] = {"latest_start_s": {f"{r['f_max_N']:g}": r["latest_start_s"] for r in dump["levels"]}}
    return _finished(out, summary, files, traces, traces_file, wall0)


def _finished(out: Path, summary: dict, files: dict, traces: Traces | None, traces_file: str | None,
              wall0: float) -> tuple[dict, Traces | None]:
    """summary.json: `summary` with the files written (traces.npz when simulated here) and the wall time since
    `wall0` [s]."""
    if traces is not None and not traces_file:
        files["traces"] = "traces.npz"
    summary["files"] = files
    summary["wall_time_s"] = time.perf_counter() - wall0
    write_json(out / "summary.json", summary, indent=2)
    return summary, traces


def _slice(model: RobotModel, out: Path, traces, preflight, from_convergence, q0: np.ndarray, joints, grid: int,
           sigma_0: float, say: Say) -> dict[str, str]:
    """sigma_min_slice.json and .png: the slice through the prediction's start (the converged state, else q0 [rad])
    with the simulated and predicted joint paths."""
    paths = {}
    if traces is not None:
        paths["simulated"] = (np.asarray(traces.t), an.q_from_states(traces.state, model.n))
    if from_convergence is not None:
        t_c, pr = from_convergence
        paths["predicted from convergence"] = (t_c + pr.t, pr.q)
    if preflight is not None:
        paths["pre-flight prediction"] = (preflight.t, preflight.q)
    if from_convergence is not None:
        q_ref = from_convergence[1].q[0]
        ref = f"the converged state (t = {from_convergence[0]:g} s)"
    else:
        q_ref, ref = q0, "the initial configuration"
    if joints is None:
        drift = from_convergence[1] if from_convergence is not None else preflight
        joints = an.slice_joints(model, drift) if drift is not None else (0, 1)
    say(f"sigma_min slice over joints {joints[0] + 1} and {joints[1] + 1} ({grid} x {grid}) ...")
    vi, vj = (grid_covering(model, j, grid, [p[1][:, j] for p in paths.values()]) for j in joints)
    S = an.sigma_min_slice(model, q_ref, joints, vi, vj)
    write_json(out / "sigma_min_slice.json", {
        "joints": [j + 1 for j in joints], "joint_names": [model.joint_names[j] for j in joints],
        "q_ref_deg": np.rad2deg(q_ref).tolist(), "q_ref": ref, "sigma_0": sigma_0,
        "values_i_deg": np.rad2deg(vi).tolist(), "values_j_deg": np.rad2deg(vj).tolist(),
        "sigma_min": S.tolist(), "layout": "sigma_min[a][b] at q_i = values_i[a], q_j = values_j[b]",
        "trajectories_deg": {k: np.rad2deg(q[:: max(1, len(q) // SLICE_TRAJECTORY_POINTS)][:, list(joints)]).tolist()
                             for k, (_, q) in paths.items()},
    })
    png = singularity_plots.sigma_min_slice(model, joints, vi, vj, S, sigma_0, paths, ref, out / "sigma_min_slice.png")
    return {"sigma_min_slice_json": "sigma_min_slice.json", "sigma_min_slice_png": png.name}


def dumping_study(scenario, model: RobotModel, start, levels: Sequence[float], horizon_s: float, *,
                  say: Say = _silent) -> dict:
    """dumping.json: per thrust level f_max [N] of the scenario's thrusters (layout, gains and h_cmd; f_max_N
    replaced), the latest start of the dump (analysis.latest_dump_start, times from the run's start [s]) and
    sigma_min along the drift dumped from it (analysis.predict_with_dumping). `start`: (t0 [s], q [rad], R_TB, p_TB,
    h (paper: linear first, about To in T), description) of the prediction's start, None when there is none
    (outside Q)."""
    th = scenario.thrusters
    out = {"sigma_0": scenario.sigma_0, "horizon_s": horizon_s, "tol_s": DUMP_TOL_S, "layout": th.layout,
           "k_linear": th.k_linear, "k_angular": th.k_angular, "levels": [],
           "about": "the dump is continuous in the prediction (the simulation samples it at thrusters.rate_hz); "
                    "times from the run's start"}
    if start is None:
        out["note"] = "the scenario starts outside Q: nothing to predict"
        return out
    t0, q, R_TB, p_TB, h, what = start
    out.update({"start": what, "t_start_s": t0})
    gains = MomentumGains(k_linear=th.k_linear, k_angular=th.k_angular)
    free = an.predict_drift(model, q, R_TB, p_TB, h, scenario.sigma_0, horizon_s=horizon_s)
    out["t_leave_Q_without_s"] = None if free.t_leave_Q is None else t0 + free.t_leave_Q
    out["without"] = {"t": (t0 + free.t).tolist(), "sigma_min": free.sigma_min.tolist()}
    for f_max in levels:
        say(f"dumping at f_max = {f_max:g} N: the latest start that keeps the arm in Q ...")
        layout = scenario_layout(with_changes(scenario, thrusters={"f_max_N": f_max}))
        rate = momentum_rate(layout, gains, th.h_cmd or (0.0,) * 6)
        plan = an.latest_dump_start(model, q, R_TB, p_TB, h, scenario.sigma_0, rate, horizon_s=horizon_s,
                                    tol_s=DUMP_TOL_S)
        row = {"f_max_N": f_max, "latest_start_s": None, "note": plan["note"]}
        if plan["latest_start_s"] is not None:
            dump = an.predict_with_dumping(model, q, R_TB, p_TB, h, scenario.sigma_0, plan["latest_start_s"], rate,
                                           horizon_s=horizon_s)
            row.update({"latest_start_s": t0 + plan["latest_start_s"], "sigma_min_min": dump.sigma_min_min,
                        "stop_reason": dump.stop_reason, "t": (t0 + dump.t).tolist(),
                        "sigma_min": dump.sigma_min.tolist()})
        out["levels"].append(row)
    return out


def _simulated(s, model: RobotModel, body, horizon_s: float) -> tuple[dict, Traces]:
    """A run of `s` with a target and its synchronization.tumbling_summary."""
    tr = simulate(s, progress=False)
    return ws.tumbling_summary(tr, model, body, s.sigma_0, horizon_s=horizon_s), tr


def tumbling_study(scenario, out: Path, *, name: str, rates: Sequence[float], horizon_s: float | None = None,
                   traces: Traces | None = None, traces_file: str | None = None, simulate_run: bool = True,
                   simulate_rates: bool = False, best_momentum: bool = False, best_horizon_s: float = 120.0,
                   say: Say = _silent) -> tuple[dict, Traces | None]:
    """The study of a scenario with a tumbling target into `out`: the synchronization window, predicted
    (pre-flight; from the run's converged state) and simulated (`traces`, read from `traces_file`; else simulated
    here when `simulate_run`); against the tumble rate [deg/s] for the scenario's and zero momentum (predicted;
    simulated too with `simulate_rates`); with `best_momentum`, the initial base twist with the longest window up
    to `best_horizon_s` (synchronization.best_initial_momentum), simulated with zero momentum beside it; `horizon_s`
    None: synchronization.DEFAULT_HORIZON_S. Returns summary.json's content and the run (None if there is none)."""
    s = scenario
    model = scenario_robot_model(s)
    body = ws.scenario_target(s)
    horizon = sy.DEFAULT_HORIZON_S if horizon_s is None else float(horizon_s)
    rates = list(rates)
    wall0 = time.perf_counter()
    say("pre-flight prediction from the initial configuration ...")
    pre = sy.predict_from(ws.scenario_window_start(s, model, body), model, body, s.sigma_0, horizon_s=horizon)
    summary = {"scenario": name, "sigma_0": s.sigma_0, "horizon_s": horizon,
               "rate_deg_s": s.target.rate_deg_s, "axis": list(s.target.axis),
               "preflight": {"start": "initial configuration, E held at its initial offset from G (t = 0)",
                             **pre.summary()}}
    runs = {}
    if traces is None and simulate_run:
        say(f"simulating {name} ({s.duration_s:g} s) ...")
        summary["run"], traces = _simulated(s, model, body, horizon)
        traces.save(out / "traces.npz")
    elif traces is not None:
        summary["run"] = ws.tumbling_summary(traces, model, body, s.sigma_0, horizon_s=horizon)
    if traces is not None:
        runs[f"{s.target.rate_deg_s:g} deg/s"] = traces
        summary["t_leave_Q_predicted"] = summary["run"]["window_predicted_s"]
        summary["t_leave_Q_simulated"] = summary["run"]["window_simulated_s"]
    else:
        summary["t_leave_Q_predicted"], summary["t_leave_Q_simulated"] = pre.t_leave_Q, None

    say(f"window against the rate {rates} deg/s (predicted; the scenario's and zero momentum) ...")
    zero = with_changes(s, base_momentum=[], momentum_scale=0.0)
    series = {"scenario's momentum": ws.window_against_rate(s, model, rates, horizon_s=horizon),
              "zero momentum": ws.window_against_rate(zero, model, rates, horizon_s=horizon)}
    if simulate_rates and simulate_run:
        for row in series["scenario's momentum"]:
            say(f"  simulating {row['rate_deg_s']:g} deg/s ...")
            sr = with_changes(s, target={"rate_deg_s": row["rate_deg_s"]})
            res, tr = _simulated(sr, model, body, horizon)
            row.update(window_simulated_s=res["window_simulated_s"],
                       window_predicted_from_convergence_s=res["window_predicted_s"],
                       window_rel_error=res["window_rel_error"])
            runs.setdefault(f"{row['rate_deg_s']:g} deg/s", tr)
    summary["against_rate"] = series
    shown = series
    if best_momentum:
        say(f"the initial momentum with the longest window at {s.target.rate_deg_s:g} deg/s (up to "
            f"{best_horizon_s:g} s) ...")
        best = ws.best_initial_momentum(s, model, horizon_s=best_horizon_s)
        summary["best_momentum"] = best.summary()
        if simulate_run:
            sb = with_changes(s, base_momentum=[], momentum_scale=1.0,
                              base_linear_velocity_mm_s=(1e3 * best.nu_b[:3]).tolist(),
                              base_angular_velocity_deg_s=np.rad2deg(best.nu_b[3:]).tolist())
            say(f"  simulating it ({s.duration_s:g} s) ...")
            res, tr = _simulated(sb, model, body, horizon)
            summary["best_momentum"]["run"] = res
            say("  simulating zero momentum ...")
            summary["best_momentum"]["zero_momentum_run"], tr0 = _simulated(zero, model, body, horizon)
            runs["best momentum"], runs["zero momentum"] = tr, tr0
        shown = {**series, "best momentum found": [{"rate_deg_s": s.target.rate_deg_s, "window_s": best.window_s,
                                                    "window_simulated_s": summary["best_momentum"].get("run", {}).get(
                                                        "window_simulated_s")}]}
    files = {"window_against_rate_png": plots.window_against_rate(
        shown, out / "window_against_rate.png", best_horizon_s if best_momentum else horizon).name}
    if runs:
        files["sigma_min_time_png"] = plots.sigma_min(runs, out / "sigma_min_time.png", s.sigma_0).name
        files["errors_png"] = plots.relative_errors(runs, out / "tumbling_errors.png",
                                                    position_mm=ws.POSITION_BOUND_M * 1e3,
                                                    angle_deg=ws.ANGLE_BOUND_DEG).name
    return _finished(out, summary, files, traces, traces_file, wall0)
