"""`ffdrake singularity --scenario FILE --out DIR`: the region Q (32), the drift (45a)-(45b) and its prediction
(for a scenario with a tumbling target: the synchronization window, `run_tumbling`).

Writes into DIR (see docs/region-q.md):
  summary.json          sigma_min_initial, sigma_0, t_leave_Q_predicted, t_leave_Q_simulated, t_joint_limit_predicted,
                        the pre-flight prediction, the joint-rate check and the momentum sweep
  sigma_min_slice.png   sigma_min over two joints (the others at the prediction's start) with the trajectories
  sigma_min_slice.json  its numbers
  sigma_min_time.png    sigma_min along the simulated run and along the predictions
  leave_Q_sweep.png     predicted time to leave Q (and to reach a joint limit) against the momentum's scale and kind
  leave_Q_sweep.json    its numbers
  drift_prediction.json the predicted drift paths (t, q, sigma_min)
  traces.npz            the simulated run (unless --traces or --no-simulation)
  dumping.json          with --dumping: per thrust level f_max, the latest start of the thrusters' dump that keeps
                        the arm in Q (analysis.latest_dump_start) and sigma_min along the drift dumped from then
  dumping.png           its figure: latest start against f_max; sigma_min(t) for those starts
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from ffdrake.errors import UsageError

DEFAULT_SCALES = (0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0)
DEFAULT_RATES = (0.5, 1.0, 2.0, 4.0)  # deg/s: the tumble rates of the window against the rate
DUMP_TOL_S = 0.01  # s: the bisection's bracket on the latest start of the dump


def register(sub) -> None:
    p = sub.add_parser("singularity", help="predict when the drift forced by momentum leaves Q or hits a joint limit; "
                                           "maps of sigma_min and of the time to leave Q")
    p.add_argument("--scenario", required=True, help="scenario YAML file (or a packaged name, e.g. paper_sec7)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--overwrite", action="store_true", help="write into an existing non-empty folder")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--traces", default=None, help="use this simulated run of the scenario (.npz from `ffdrake run`) "
                                                    "instead of simulating")
    src.add_argument("--no-simulation", action="store_true",
                     help="do not simulate: only the pre-flight prediction (t_leave_Q_simulated is null)")
    p.add_argument("--joints", type=int, nargs=2, default=None, metavar=("I", "J"),
                   help="the two joints of the sigma_min slice, 1-based (default: the two that move most along the "
                        "predicted drift)")
    p.add_argument("--grid", type=int, default=61, help="points per joint of the slice (default 61)")
    p.add_argument("--scales", type=float, nargs="+", default=list(DEFAULT_SCALES),
                   help="momentum scales of the sweep: values of the scenario's momentum_scale (1 = the "
                        "scenario's base twist or base_momentum as written; default 0 to 2 by 0.25)")
    p.add_argument("--horizon", type=float, default=None, help="prediction horizon [s] (default 300)")
    tumbling = p.add_argument_group("a scenario with a tumbling target (the synchronization window)")
    tumbling.add_argument("--rates", type=float, nargs="+", default=list(DEFAULT_RATES),
                          help="tumble rates [deg/s] of the window against the rate (default 0.5 1 2 4)")
    tumbling.add_argument("--simulate-rates", action="store_true", help="simulate each rate too")
    tumbling.add_argument("--best-momentum", action="store_true",
                          help="search the initial momentum (within the scenario's base twist magnitudes) with the "
                               "longest window, and simulate it and zero momentum")
    tumbling.add_argument("--best-horizon", type=float, default=120.0,
                          help="the search's horizon [s] (default 120): it stops at a window this long")
    p.add_argument("--dumping", default=None, metavar="F1,F2,...",
                   help="thrust levels f_max [N] of base thrusters dumping the momentum (the scenario's thrusters: "
                        "layout, gains and h_cmd, f_max_N replaced): the latest start of the dump that keeps the "
                        "arm in Q, from the prediction's start (dumping.json, dumping.png); see docs/thrusters.md")
    p.set_defaults(func=run)


def _say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _checked(option: str, check, value):
    """check(value) (a validator of ffdrake.analysis), its ValueError as a UsageError naming the option."""
    try:
        return check(value)
    except ValueError as exc:
        raise UsageError(f"{option}: {exc}") from None


def _check_run_of(traces, path: str, model, q0: np.ndarray) -> None:
    """--traces must be a run of the scenario: states of its robot, starting at its q0 [rad]."""
    from ffdrake import analysis as an
    width = traces.state.shape[1] if traces.state.ndim == 2 else 0
    if len(traces.state) == 0 or width != 2 * model.n + 13:
        raise UsageError(f"--traces {path} holds {len(traces.state)} states of {width} entries, not a run of the "
                         f"scenario's robot ({model.n} joints: {2 * model.n + 13} entries); give a run of this "
                         "scenario.")
    q_first = an.q_from_states(traces.state[:1], model.n)[0]
    if not np.allclose(q_first, q0, atol=1e-6):
        raise UsageError(f"--traces {path} starts at q = {np.rad2deg(q_first).round(3).tolist()} deg, not at the "
                         f"scenario's q0 = {np.rad2deg(q0).round(3).tolist()} deg; give a run of this scenario.")


def run(args) -> int:
    from ffdrake import analysis as an
    from ffdrake.commands import output_dir, traces_file
    from ffdrake.scenario import load_scenario, scenario_robot_model

    scenario = load_scenario(args.scenario)
    if scenario.target.model:
        return run_tumbling(args, scenario)
    traces = traces_file(args.traces) if args.traces else None
    horizon = an.DEFAULT_HORIZON_S if args.horizon is None else _checked("--horizon", an.check_horizon, args.horizon)
    _checked("--scales", an.check_scales, args.scales)
    levels = _thrust_levels(args.dumping) if args.dumping is not None else None
    if args.grid < 2:
        raise UsageError(f"--grid {args.grid}: give at least 2 points per joint.")
    model = scenario_robot_model(scenario)
    joints = None
    if args.joints is not None:
        if not all(1 <= j <= model.n for j in args.joints):
            raise UsageError(f"--joints {args.joints[0]} {args.joints[1]}: joints are counted from 1 to {model.n}.")
        joints = tuple(j - 1 for j in args.joints)
        if joints[0] == joints[1]:
            raise UsageError(f"--joints {args.joints[0]} {args.joints[1]}: give two different joints.")
    q0, R_TB0, p_TB0, momenta = an.scenario_start(scenario, model, args.scales)
    if traces is not None:
        _check_run_of(traces, args.traces, model, q0)
    out = output_dir(args.out, args.overwrite)
    sigma_0 = scenario.sigma_0
    wall0 = time.perf_counter()

    # Pre-flight: the drift from the initial configuration, the EE held at its initial pose.
    h0 = an.scenario_start(scenario, model, [scenario.momentum_scale])[3][0][1]  # the scenario's own momentum
    sigma_init = an.sigma_min_at(model, q0)
    lim_d, lim_j = an.joint_limit_margin(model, q0)
    summary = {
        "scenario": str(args.scenario), "model": scenario.model, "sigma_0": sigma_0,
        "sigma_min_initial": sigma_init, "initial_in_Q": bool(sigma_init > sigma_0),
        "joint_limit_margin_initial_deg": float(np.rad2deg(lim_d)), "joint_nearest_limit_initial": lim_j + 1,
        "h_initial": h0.tolist(), "horizon_s": horizon,
    }
    preflight = None
    if sigma_init > sigma_0:
        _say("pre-flight prediction from the initial configuration ...")
        preflight = an.predict_drift(model, q0, R_TB0, p_TB0, h0, sigma_0, horizon_s=horizon)
        summary["preflight"] = {"start": "initial configuration, EE held at its initial pose (t = 0)",
                                **preflight.summary()}
    else:
        summary["preflight"] = {"start": "initial configuration", "note": "starts outside Q: nothing to predict"}

    # The simulated run and the prediction from its converged state.
    if traces is None and not args.no_simulation:
        from ffdrake.simulation import simulate
        _say(f"simulating {args.scenario} ({scenario.duration_s:g} s) ...")
        traces = simulate(scenario)
        traces.save(out / "traces.npz")
    check = None
    from_convergence = None
    if traces is not None:
        _say("prediction from the converged state of the run ...")
        check, pr_c = an.leave_Q_check(traces, model, sigma_0, horizon_s=horizon)
        if pr_c is not None:
            from_convergence = (check["t_converged"], pr_c)
            check["joint_rate_agreement"] = an.joint_rate_agreement(traces, model, an.converged_index(traces))
        summary.update({
            "t_leave_Q_predicted": check["t_leave_Q_predicted"],
            "t_leave_Q_simulated": check["t_leave_Q_simulated"],
            "t_joint_limit_predicted": check["t_joint_limit_predicted"],
            "joint_at_limit": check["joint_at_limit"],
            "t_joint_limit_simulated": check.get("t_joint_limit_simulated"),
            "prediction_start": (f"the simulated state at convergence (t = {check['t_converged']:g} s, EE error "
                                 f"below {an.CONVERGED_ERROR_M * 1e3:g} mm from then on) with the run's h_true"
                                 if check["t_converged"] is not None else "none: the EE never converged"),
            "simulation": {"traces": str(args.traces or "traces.npz"), "t_stop": traces.t_stop,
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

    # The sweep over the momentum's scale and kind.
    _say(f"momentum sweep: {len(momenta)} scales x {len(an.MOMENTUM_KINDS)} kinds ...")
    if sigma_init > sigma_0:
        sweep = an.momentum_sweep(model, q0, R_TB0, p_TB0, momenta, sigma_0, horizon_s=horizon)
    else:
        sweep = []
    parts = an.split_momentum(model, q0, R_TB0, p_TB0, h0)
    summary["momentum_split"] = {
        "about": "the system's centre of mass at t = 0, in the target frame T: linear = [p; c x p] (translation "
                 "without rotation), angular = [0; L_To - c x p] (no linear momentum)",
        "com_T": an.system_com(model, q0, R_TB0, p_TB0).tolist(),
        **{k: v.tolist() for k, v in parts.items()},
    }
    summary["sweep"] = [{k: r[k] for k in ("scale", "kind", "t_leave_Q_predicted", "t_joint_limit_predicted",
                                             "joint_at_limit")} for r in sweep]
    (out / "leave_Q_sweep.json").write_text(json.dumps({"sigma_0": sigma_0, "horizon_s": horizon,
                                                         "start": "initial configuration, EE held at its initial pose",
                                                         "points": sweep}, indent=1))
    files = {"leave_Q_sweep_json": "leave_Q_sweep.json"}
    if sweep:
        files["leave_Q_sweep_png"] = _plot_sweep(sweep, horizon, out / "leave_Q_sweep.png").name

    # The sigma_min slice with the trajectories.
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
    _say(f"sigma_min slice over joints {joints[0] + 1} and {joints[1] + 1} ({args.grid} x {args.grid}) ...")
    vi, vj = (_grid_covering(model, j, args.grid, [p[1][:, j] for p in paths.values()]) for j in joints)
    S = an.sigma_min_slice(model, q_ref, joints, vi, vj)
    slice_json = {
        "joints": [j + 1 for j in joints], "joint_names": [model.joint_names[j] for j in joints],
        "q_ref_deg": np.rad2deg(q_ref).tolist(), "q_ref": ref, "sigma_0": sigma_0,
        "values_i_deg": np.rad2deg(vi).tolist(), "values_j_deg": np.rad2deg(vj).tolist(),
        "sigma_min": S.tolist(), "layout": "sigma_min[a][b] at q_i = values_i[a], q_j = values_j[b]",
        "trajectories_deg": {name: np.rad2deg(q[:: max(1, len(q) // 400)][:, list(joints)]).tolist()
                             for name, (_, q) in paths.items()},
    }
    (out / "sigma_min_slice.json").write_text(json.dumps(slice_json))
    files["sigma_min_slice_json"] = "sigma_min_slice.json"
    files["sigma_min_slice_png"] = _plot_slice(model, joints, vi, vj, S, sigma_0, paths, ref,
                                               out / "sigma_min_slice.png").name
    sig_paths = {}
    if traces is not None:
        sig_paths["simulated"] = (np.asarray(traces.t), np.asarray(traces["sigma_min"])[:, 0])
    if from_convergence is not None:
        sig_paths["predicted from convergence"] = (from_convergence[0] + from_convergence[1].t,
                                                   from_convergence[1].sigma_min)
    if preflight is not None:
        sig_paths["pre-flight prediction"] = (preflight.t, preflight.sigma_min)
    if sig_paths:
        files["sigma_min_time_png"] = _plot_sigma_time(sig_paths, sigma_0, traces, out / "sigma_min_time.png").name
    drift_json = {}
    for name, pr, t_off in (("preflight", preflight, 0.0),
                            ("from_convergence", from_convergence[1] if from_convergence else None,
                             from_convergence[0] if from_convergence else 0.0)):
        if pr is not None:
            drift_json[name] = {"t": (t_off + pr.t).tolist(), "q_deg": np.rad2deg(pr.q).tolist(),
                                "sigma_min": pr.sigma_min.tolist(), **pr.summary()}
    (out / "drift_prediction.json").write_text(json.dumps(drift_json))
    files["drift_prediction_json"] = "drift_prediction.json"
    if levels is not None:
        if from_convergence is not None:
            t_c, pr = from_convergence
            start = (t_c, pr.q[0], pr.R_TB[0], pr.p_TB[0], pr.h, summary["prediction_start"])
        elif preflight is not None:
            start = (0.0, q0, R_TB0, p_TB0, h0, "initial configuration, EE held at its initial pose (t = 0)")
        else:
            start = None
        dumping = _dumping(scenario, model, start, levels, horizon)
        (out / "dumping.json").write_text(json.dumps(dumping, indent=1))
        files["dumping_json"] = "dumping.json"
        files["dumping_png"] = _plot_dumping(dumping, out / "dumping.png").name
        summary["dumping"] = {"latest_start_s": {f"{r['f_max_N']:g}": r["latest_start_s"]
                                                 for r in dumping["levels"]}}
    if traces is not None and not args.traces:
        files["traces"] = "traces.npz"
    summary["files"] = files
    summary["wall_time_s"] = time.perf_counter() - wall0
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    if sigma_init > sigma_0:
        print(f"sigma_min(q0) = {sigma_init:.4f} (sigma_0 = {sigma_0:g}); leave Q: predicted "
              f"{_fmt(summary['t_leave_Q_predicted'])}, simulated {_fmt_sim(summary, traces)}; joint limit: "
              f"predicted {_fmt(summary['t_joint_limit_predicted'])}; results in {out}")
    else:
        print(f"sigma_min(q0) = {sigma_init:.4g} <= sigma_0 = {sigma_0:g}: the scenario starts outside Q, there is "
              f"no drift to predict (the maps are written); results in {out}")
    return 0


def _simulated(s, model, body, horizon: float) -> tuple[dict, object]:
    from ffdrake.simulation import simulate
    from ffdrake.synchronization import tumbling_summary
    tr = simulate(s, progress=False)
    return tumbling_summary(tr, model, body, s.sigma_0, horizon_s=horizon), tr


def run_tumbling(args, scenario) -> int:
    """A scenario with a tumbling target (issue 15): the synchronization window, predicted (pre-flight; from the
    run's converged state) and simulated; against the tumble rate for the scenario's and zero momentum (predicted;
    simulated with --simulate-rates); the best initial momentum (--best-momentum). Writes summary.json,
    window_against_rate.png, sigma_min_time.png, tumbling_errors.png and traces.npz."""
    from ffdrake import plots
    from ffdrake import synchronization as sy
    from ffdrake.commands import output_dir, traces_file
    from ffdrake.scenario import scenario_robot_model, with_changes
    from ffdrake.synchronization import tumbling_summary

    model = scenario_robot_model(scenario)
    body = sy.scenario_target(scenario)
    horizon = sy.DEFAULT_HORIZON_S if args.horizon is None else float(args.horizon)
    rates = list(args.rates)
    traces = traces_file(args.traces) if args.traces else None
    out = output_dir(args.out, args.overwrite)
    wall0 = time.perf_counter()
    s = scenario
    _say("pre-flight prediction from the initial configuration ...")
    pre = sy.predict_from(sy.scenario_window_start(s, model, body), model, body, s.sigma_0, horizon_s=horizon)
    summary = {"scenario": str(args.scenario), "sigma_0": s.sigma_0, "horizon_s": horizon,
               "rate_deg_s": s.target.rate_deg_s, "axis": list(s.target.axis),
               "preflight": {"start": "initial configuration, E held at its initial offset from G (t = 0)",
                             **pre.summary()}}
    runs = {}
    if traces is None and not args.no_simulation:
        _say(f"simulating {args.scenario} ({s.duration_s:g} s) ...")
        summary["run"], traces = _simulated(s, model, body, horizon)
        traces.save(out / "traces.npz")
    elif traces is not None:
        summary["run"] = tumbling_summary(traces, model, body, s.sigma_0, horizon_s=horizon)
    if traces is not None:
        runs[f"{s.target.rate_deg_s:g} deg/s"] = traces
        summary["t_leave_Q_predicted"] = summary["run"]["window_predicted_s"]
        summary["t_leave_Q_simulated"] = summary["run"]["window_simulated_s"]
    else:
        summary["t_leave_Q_predicted"], summary["t_leave_Q_simulated"] = pre.t_leave_Q, None

    _say(f"window against the rate {rates} deg/s (predicted; the scenario's and zero momentum) ...")
    zero = with_changes(s, base_momentum=[], momentum_scale=0.0)
    series = {"scenario's momentum": sy.window_against_rate(s, model, rates, horizon_s=horizon),
              "zero momentum": sy.window_against_rate(zero, model, rates, horizon_s=horizon)}
    if args.simulate_rates and not args.no_simulation:
        for row in series["scenario's momentum"]:
            _say(f"  simulating {row['rate_deg_s']:g} deg/s ...")
            sr = with_changes(s, target={"rate_deg_s": row["rate_deg_s"]})
            res, tr = _simulated(sr, model, body, horizon)
            row.update(window_simulated_s=res["window_simulated_s"],
                       window_predicted_from_convergence_s=res["window_predicted_s"],
                       window_rel_error=res["window_rel_error"])
            runs.setdefault(f"{row['rate_deg_s']:g} deg/s", tr)
    summary["against_rate"] = series
    if args.best_momentum:
        _say(f"the initial momentum with the longest window at {s.target.rate_deg_s:g} deg/s (up to "
             f"{args.best_horizon:g} s) ...")
        best = sy.best_initial_momentum(s, model, horizon_s=args.best_horizon)
        summary["best_momentum"] = best.summary()
        if not args.no_simulation:
            sb = with_changes(s, base_momentum=[], momentum_scale=1.0,
                              base_linear_velocity_mm_s=(1e3 * best.nu_b[:3]).tolist(),
                              base_angular_velocity_deg_s=np.rad2deg(best.nu_b[3:]).tolist())
            _say(f"  simulating it ({s.duration_s:g} s) ...")
            res, tr = _simulated(sb, model, body, horizon)
            summary["best_momentum"]["run"] = res
            _say("  simulating zero momentum ...")
            summary["best_momentum"]["zero_momentum_run"], tr0 = _simulated(zero, model, body, horizon)
            runs["best momentum"], runs["zero momentum"] = tr, tr0
        shown = {**series, "best momentum found": [{"rate_deg_s": s.target.rate_deg_s, "window_s": best.window_s,
                                                    "window_simulated_s": summary["best_momentum"].get("run", {}).get(
                                                        "window_simulated_s")}]}
    else:
        shown = series
    files = {"window_against_rate_png": plots.window_against_rate(
        shown, out / "window_against_rate.png", args.best_horizon if args.best_momentum else horizon).name}
    if runs:
        files["sigma_min_time_png"] = plots.sigma_min(runs, out / "sigma_min_time.png", s.sigma_0).name
        files["errors_png"] = plots.relative_errors(runs, out / "tumbling_errors.png",
                                                    position_mm=sy.POSITION_BOUND_M * 1e3,
                                                    angle_deg=sy.ANGLE_BOUND_DEG).name
    if traces is not None and not args.traces:
        files["traces"] = "traces.npz"
    summary["files"] = files
    summary["wall_time_s"] = time.perf_counter() - wall0
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    simulated = ("(not simulated)" if traces is None else _fmt(summary["t_leave_Q_simulated"])
                 if summary["t_leave_Q_simulated"] is not None else f"did not leave Q ({traces.stop_reason})")
    print(f"window at {s.target.rate_deg_s:g} deg/s: predicted {_fmt(summary['t_leave_Q_predicted'])}, simulated "
          f"{simulated}; results in {Path(out)}")
    return 0


def _thrust_levels(text: str) -> list[float]:
    """--dumping F1,F2,...: positive thrusts [N]."""
    try:
        levels = [float(x) for x in text.split(",")]
    except ValueError:
        levels = []
    if not levels or not all(np.isfinite(f) and f > 0 for f in levels):
        raise UsageError(f"--dumping {text}: give thrust levels f_max [N] > 0, comma-separated (e.g. 2,5,10,20).")
    return levels


def _dumping(scenario, model, start, levels: list[float], horizon: float) -> dict:
    """dumping.json: per thrust level, the latest start of the dump (analysis.latest_dump_start, times from the
    run's start [s]) and sigma_min along the drift dumped from it (analysis.predict_with_dumping). `start`: (t0 [s],
    q, R_TB, p_TB, h, description) of the prediction's start, None when there is none (outside Q)."""
    from ffdrake import analysis as an
    from ffdrake.momentum_management import MomentumGains, momentum_rate
    from ffdrake.scenario import scenario_layout, with_changes

    th = scenario.thrusters
    out = {"sigma_0": scenario.sigma_0, "horizon_s": horizon, "tol_s": DUMP_TOL_S, "layout": th.layout,
           "k_linear": th.k_linear, "k_angular": th.k_angular, "levels": [],
           "about": "the dump is continuous in the prediction (the simulation samples it at thrusters.rate_hz); "
                    "times from the run's start"}
    if start is None:
        out["note"] = "the scenario starts outside Q: nothing to predict"
        return out
    t0, q, R_TB, p_TB, h, what = start
    out.update({"start": what, "t_start_s": t0})
    gains = MomentumGains(k_linear=th.k_linear, k_angular=th.k_angular)
    free = an.predict_drift(model, q, R_TB, p_TB, h, scenario.sigma_0, horizon_s=horizon)
    out["t_leave_Q_without_s"] = None if free.t_leave_Q is None else t0 + free.t_leave_Q
    out["without"] = {"t": (t0 + free.t).tolist(), "sigma_min": free.sigma_min.tolist()}
    for f_max in levels:
        _say(f"dumping at f_max = {f_max:g} N: the latest start that keeps the arm in Q ...")
        layout = scenario_layout(with_changes(scenario, thrusters={"f_max_N": f_max}))
        rate = momentum_rate(layout, gains, th.h_cmd or (0.0,) * 6)
        plan = an.latest_dump_start(model, q, R_TB, p_TB, h, scenario.sigma_0, rate, horizon_s=horizon,
                                    tol_s=DUMP_TOL_S)
        row = {"f_max_N": f_max, "latest_start_s": None, "note": plan["note"]}
        if plan["latest_start_s"] is not None:
            dump = an.predict_with_dumping(model, q, R_TB, p_TB, h, scenario.sigma_0, plan["latest_start_s"], rate,
                                           horizon_s=horizon)
            row.update({"latest_start_s": t0 + plan["latest_start_s"], "sigma_min_min": dump.sigma_min_min,
                        "stop_reason": dump.stop_reason, "t": (t0 + dump.t).tolist(),
                        "sigma_min": dump.sigma_min.tolist()})
        out["levels"].append(row)
    return out


def _plot_dumping(dumping: dict, path: Path) -> Path:
    plt = _plt()
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    rows = [r for r in dumping["levels"] if r["latest_start_s"] is not None]
    t_free = dumping.get("t_leave_Q_without_s")
    ax.plot([r["f_max_N"] for r in rows], [r["latest_start_s"] for r in rows], "o-",
            label="latest start that keeps the arm in Q")
    if t_free is not None:
        ax.axhline(t_free, color="red", lw=1, ls="--", label=f"leaves Q without thrusters ({t_free:.2f} s)")
    if "t_start_s" in dumping:
        ax.axhline(dumping["t_start_s"], color="gray", lw=1, ls=":", label="prediction's start")
    ax.set_xlabel("f_max per thruster [N]")
    ax.set_ylabel("t [s]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Latest start of the dump", fontsize=9)
    if "without" in dumping:
        ax2.plot(dumping["without"]["t"], dumping["without"]["sigma_min"], color="k", label="no thrusters")
    for r in rows:
        ax2.plot(r["t"], r["sigma_min"], label=f"{r['f_max_N']:g} N from {r['latest_start_s']:.2f} s")
    ax2.axhline(dumping["sigma_0"], color="k", lw=1, ls=":", label=f"sigma_0 = {dumping['sigma_0']:g}")
    ax2.set_xlabel("t [s]")
    ax2.set_ylabel("sigma_min(Jhat_m)")
    ax2.grid(True, alpha=0.3)
    ax2.legend(fontsize=8)
    ax2.set_title("sigma_min along the drift, the dump from its latest start", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _fmt(t) -> str:
    return "not within the horizon" if t is None else f"{t:.3f} s"


def _fmt_sim(summary: dict, traces) -> str:
    if traces is None:
        return "(not simulated)"
    t = summary["t_leave_Q_simulated"]
    return f"{t:.3f} s" if t is not None else f"did not leave Q ({traces.stop_reason})"


def _grid_covering(model, j: int, points: int, paths) -> np.ndarray:
    """A grid over joint j's limits, widened to cover the trajectories drawn (a drift may pass a limit)."""
    lo, hi = float(model.q_lower[j]), float(model.q_upper[j])
    if not (np.isfinite(lo) and np.isfinite(hi)):
        lo, hi = -np.pi, np.pi
    for x in paths:
        if len(x):
            lo, hi = min(lo, float(np.min(x))), max(hi, float(np.max(x)))
    pad = 0.03 * (hi - lo)
    return np.linspace(lo - pad, hi + pad, points)


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _plot_slice(model, joints, vi, vj, S, sigma_0, paths, ref, path: Path) -> Path:
    plt = _plt()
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
    styles = {"simulated": dict(color="white", lw=1.6), "predicted from convergence": dict(color="orange", ls="--",
                                                                                              lw=1.6),
              "pre-flight prediction": dict(color="magenta", ls="-.", lw=1.2)}
    for name, (_, q) in paths.items():
        ax.plot(np.rad2deg(q[:, j]), np.rad2deg(q[:, i]), label=name, **styles.get(name, {}))
        ax.plot(np.rad2deg(q[-1, j]), np.rad2deg(q[-1, i]), "x", color=styles.get(name, {}).get("color", "k"), ms=8)
    ax.set_xlabel(f"q{j + 1} ({model.joint_names[j]}) [deg]")
    ax.set_ylabel(f"q{i + 1} ({model.joint_names[i]}) [deg]")
    ax.set_title(f"sigma_min over q{i + 1}, q{j + 1}; other joints at {ref}\n"
                 f"red: sigma_0 = {sigma_0:g} in this slice; dotted: joint limits; x: end (leaving Q)", fontsize=9)
    if paths:
        ax.legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _plot_sigma_time(sig_paths, sigma_0, traces, path: Path) -> Path:
    from ffdrake.simulation import stop_kind
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4))
    for name, (t, s) in sig_paths.items():
        ax.plot(t, s, ls="-" if name == "simulated" else "--", label=name)
    ax.axhline(sigma_0, color="red", lw=1, label=f"sigma_0 = {sigma_0:g}")
    if traces is not None and stop_kind(str(traces.stop_reason)) == "left Q":
        ax.axvline(traces.t_stop, color="gray", ls=":", label=f"simulation left Q at {traces.t_stop:.3f} s")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("sigma_min(Jhat_m)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("The drift forced by the momentum: sigma_min along the run")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _plot_sweep(sweep, horizon, path: Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4.2))
    colors = {"linear": "C0", "angular": "C1", "both": "C2"}
    for kind in dict.fromkeys(r["kind"] for r in sweep):
        pts = [r for r in sweep if r["kind"] == kind]
        s = np.array([r["scale"] for r in pts])
        tq = np.array([np.nan if r["t_leave_Q_predicted"] is None else r["t_leave_Q_predicted"] for r in pts])
        tj = np.array([np.nan if r["t_joint_limit_predicted"] is None else r["t_joint_limit_predicted"] for r in pts])
        c = colors.get(kind)
        ax.plot(s, tq, "o-", color=c, label=f"{kind}: leaves Q")
        ax.plot(s, tj, "s:", color=c, mfc="none", label=f"{kind}: joint limit")
        never = s[np.isnan(tq)]
        ax.plot(never, np.full(never.shape, horizon), "^", color=c, ms=9, mfc="none")
    ax.axhline(horizon, color="gray", lw=0.8, ls="--")
    ax.text(0.01, horizon, " horizon (triangles: not within it)", va="bottom", fontsize=8, color="gray",
            transform=ax.get_yaxis_transform())
    ax.set_yscale("log")
    ax.set_xlabel("momentum scale (x the scenario's)")
    ax.set_ylabel("predicted time [s]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, ncol=2)
    ax.set_title("Time until the drift leaves Q / reaches a joint limit (EE held at its initial pose)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
