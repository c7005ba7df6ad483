"""`ffdrake singularity --scenario FILE --out DIR`: the region Q (32), the drift (45a)-(45b) and its prediction
(for a scenario with a tumbling target: the synchronization window). The study and the files it writes:
ffdrake.singularity_study (see docs/region-q.md)."""

from __future__ import annotations

import sys

import numpy as np

from ffdrake import layouts
from ffdrake.atomic import jsonable
from ffdrake.commands import add_output_arguments, print_result
from ffdrake.console import quantity, significant, stop, table
from ffdrake.errors import UsageError

DEFAULT_SCALES = (0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0)  # momentum scales of the sweep
DEFAULT_RATES = (0.5, 1.0, 2.0, 4.0)  # deg/s: the tumble rates of the window against the rate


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
    add_output_arguments(p)
    p.set_defaults(func=run)


def _say(args):
    """Where the study's stages are reported: stderr, or nowhere with --quiet."""
    return (lambda msg: None) if args.quiet else (lambda msg: print(msg, file=sys.stderr, flush=True))


def _check_run_of(traces, path: str, model, q0: np.ndarray) -> None:
    """--traces must be a run of the scenario: states of its robot, starting at its q0 [rad]."""
    from ffdrake import analysis as an
    width = traces.state.shape[1] if traces.state.ndim == 2 else 0
    size = layouts.plant_state(model.n).size
    if len(traces.state) == 0 or width != size:
        raise UsageError(f"--traces {path} holds {len(traces.state)} states of {width} entries, not a run of the "
                         f"scenario's robot ({model.n} joints: {size} entries); give a run of this "
                         "scenario.")
    q_first = an.q_from_states(traces.state[:1], model.n)[0]
    if not np.allclose(q_first, q0, atol=1e-6):
        raise UsageError(f"--traces {path} starts at q = {np.rad2deg(q_first).round(3).tolist()} deg, not at the "
                         f"scenario's q0 = {np.rad2deg(q0).round(3).tolist()} deg; give a run of this scenario.")


def _thrust_levels(text: str) -> list[float]:
    """--dumping F1,F2,...: positive thrusts [N]."""
    try:
        levels = [float(x) for x in text.split(",")]
    except ValueError:
        levels = []
    if not levels or not all(np.isfinite(f) and f > 0 for f in levels):
        raise UsageError(f"--dumping {text}: give thrust levels f_max [N] > 0, comma-separated (e.g. 2,5,10,20).")
    return levels


def run(args) -> int:
    from ffdrake import analysis as an
    from ffdrake import drift_study
    from ffdrake import singularity_study as study
    from ffdrake.commands import checked_option, output_dir, traces_file
    from ffdrake.scenario import load_scenario, scenario_robot_model

    scenario = load_scenario(args.scenario)
    if scenario.target.model:
        return run_tumbling(args, scenario)
    traces = traces_file(args.traces) if args.traces else None
    horizon = (an.DEFAULT_HORIZON_S if args.horizon is None
               else checked_option("--horizon", an.check_horizon, args.horizon))
    checked_option("--scales", an.check_scales, args.scales)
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
    if traces is not None:
        _check_run_of(traces, args.traces, model, drift_study.start_in_target(scenario, model)[0])
    out = output_dir(args.out, args.overwrite)
    s, traces = study.drift_study(scenario, model, out, name=str(args.scenario), scales=args.scales, horizon_s=horizon,
                          traces=traces, traces_file=args.traces, simulate_run=not args.no_simulation,
                          joints=joints, grid=args.grid, levels=levels, say=_say(args))
    rows = [["sigma_min(q0)", significant(s["sigma_min_initial"])], ["sigma_0", significant(s["sigma_0"])]]
    if s["initial_in_Q"]:
        rows += [["leave Q, predicted", _predicted(s["t_leave_Q_predicted"], horizon)],
                 ["leave Q, simulated", _simulated(s, traces)],
                 ["joint limit, predicted", _predicted(s["t_joint_limit_predicted"], horizon)
                  + (f" (joint {s['joint_at_limit']})" if s["joint_at_limit"] is not None else "")],
                 ["joint limit, simulated", "not simulated" if traces is None
                  else quantity(s.get("t_joint_limit_simulated"), "s")]]
        note = ""
    else:
        note = "\nthe scenario starts outside Q: there is no drift to predict (the maps are written)"
    keys = ("sigma_min_initial", "sigma_0", "initial_in_Q", "t_leave_Q_predicted", "t_leave_Q_simulated",
            "t_joint_limit_predicted", "joint_at_limit", "t_joint_limit_simulated", "horizon_s")
    print_result(args, table(["quantity", "value"], rows) + note + f"\nwritten to {out} (summary.json)",
                 jsonable({"out": str(out), **{k: s.get(k) for k in keys}}))
    return 0


def run_tumbling(args, scenario) -> int:
    """A scenario with a tumbling target: singularity_study.tumbling_study."""
    from ffdrake import singularity_study as study
    from ffdrake.commands import output_dir, traces_file

    traces = traces_file(args.traces) if args.traces else None
    out = output_dir(args.out, args.overwrite)
    s, traces = study.tumbling_study(scenario, out, name=str(args.scenario), horizon_s=args.horizon, rates=args.rates,
                             traces=traces, traces_file=args.traces, simulate_run=not args.no_simulation,
                             simulate_rates=args.simulate_rates, best_momentum=args.best_momentum,
                             best_horizon_s=args.best_horizon, say=_say(args))
    rows = [["tumble rate", quantity(s["rate_deg_s"], "deg/s")],
            ["window, predicted", _predicted(s["t_leave_Q_predicted"], s["horizon_s"])],
            ["window, simulated", _simulated(s, traces)]]
    keys = ("rate_deg_s", "sigma_0", "t_leave_Q_predicted", "t_leave_Q_simulated", "horizon_s")
    print_result(args, table(["quantity", "value"], rows) + f"\nwritten to {out} (summary.json)",
                 jsonable({"out": str(out), **{k: s.get(k) for k in keys}}))
    return 0


def _predicted(t, horizon_s) -> str:
    return f"beyond the horizon ({quantity(horizon_s, 's')})" if t is None else quantity(t, "s")


def _simulated(summary: dict, traces) -> str:
    if traces is None:
        return "not simulated"
    t = summary["t_leave_Q_simulated"]
    return quantity(t, "s") if t is not None else f"did not leave Q ({stop(traces.stop_reason, traces.t_stop)})"
