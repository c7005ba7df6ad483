"""Section VII reproduced: the paper's scenario with both controllers, the 6-DoF case and the null-space decay, and
beyond it: base thrusters that dump the momentum, with the compensated and the naive law, and the
paper's robot synchronizing with a tumbling target, and the whole capture (approach, synchronize, grasp, detumble)."""

from __future__ import annotations

import sys
from pathlib import Path

from ffdrake import plots
from ffdrake.atomic import write_json
from ffdrake.capture_plots import capture_figures
from ffdrake.capture_summary import capture_summary, joined_momentum
from ffdrake.drift_study import leave_Q_summary
from ffdrake.metrics import run_summary, thruster_summary
from ffdrake.observer_report import H_T_S, h_error_after_h_t
from ffdrake.scenario import Scenario, build_diagram, load_scenario, with_changes
from ffdrake.simulation import simulate
from ffdrake.traces import Traces
from ffdrake.window_study import ANGLE_BOUND_DEG, POSITION_BOUND_M, tumbling_summary

# run name -> (packaged scenario, changes)
RUNS = {
    "decoupling": ("paper_sec7", {}),
    "pd": ("paper_sec7_pd", {}),
    "decoupling_6dof": ("paper_sec7_6dof", {}),
    "decoupling_nullspace": ("paper_sec7_nullspace", {}),
    "thrusters": ("paper_sec7_thrusters", {}),
    "thrusters_naive": ("paper_sec7_thrusters", {"thrusters": {"compensate": False}}),
    "tumbling_target": ("tumbling_target", {}),
    "capture_tumbling": ("capture_tumbling", {}),
}


def run_all(out: Path, *, runs: dict[str, Scenario], progress: bool | None = None) -> dict:
    """Simulate each scenario, write its traces (NAME.npz), the figures and summary.json into `out`: {"runs": each
    run's entry, "figures": {figure: file}, "figure_runs": {figure: the runs it shows, the one it belongs to
    first}}."""
    traces: dict[str, Traces] = {}
    summary, figures = {}, {}
    shows: dict[str, list[str]] = {}  # figure -> the runs it shows, the one it belongs to first
    captures: set[str] = set()
    for name, scenario in runs.items():
        if progress is not False:
            print(f"[{len(traces) + 1}/{len(runs)}] {name}", file=sys.stderr)
        setup = build_diagram(scenario)
        tr = simulate(scenario, setup=setup, progress=progress, name=name)
        tr.save(out / f"{name}.npz")
        traces[name] = tr
        summary[name] = run_summary(tr, f"{name}.npz")
        if setup.target is not None:  # a tumbling target: the window, predicted from convergence and simulated
            window = tumbling_summary(tr, setup.plant_model, setup.target, scenario.sigma_0)
            # the window's prediction is the drift without thrust: with thrusters it predicts nothing
            predicted = None if scenario.thrusters.enabled else window["window_predicted_s"]
            summary[name].update(t_leave_Q_predicted=predicted,
                                 t_leave_Q_simulated=window["window_simulated_s"], tumbling=window)
        else:
            region_q = leave_Q_summary(tr, setup.plant_model, scenario.sigma_0)
            summary[name].update(t_leave_Q_predicted=region_q["t_leave_Q_predicted"],
                                 t_leave_Q_simulated=region_q["t_leave_Q_simulated"], region_Q=region_q)
        if scenario.thrusters.enabled:
            summary[name]["thrusters"] = thruster_summary(tr, scenario.thrusters.isp_s, scenario.thrusters.start_s)
        if scenario.gripper.enabled:
            momentum = joined_momentum(tr)
            c = summary[name]["capture"] = capture_summary(tr, scenario.gripper, isp_s=scenario.thrusters.isp_s,
                                                           momentum=momentum)
            made = capture_figures(tr, c["phases"], scenario.sigma_0, out, momentum=momentum,
                                   prefix="" if len(runs) == 1 else f"{name}_")
            figures.update(made)
            shows.update({k: [name] for k in made})
            captures.add(name)
        if scenario.observer.enabled and not tr.target_sdf:
            summary[name]["observer"] = observer_summary(tr)
    tumbling = {k: traces[k] for k in traces if traces[k].target_sdf}
    fixed = {k: v for k, v in traces.items() if k not in tumbling} or traces
    main = {k: traces[k] for k in ("pd", "decoupling") if k in traces} or fixed
    figures["fig2_error_norm"] = plots.error_norm(main, out / "fig2_error_norm.png")
    shows["fig2_error_norm"] = sorted(main, key=lambda k: k != "decoupling")  # decoupling's figure first
    first = "decoupling" if "decoupling" in traces else next(iter(fixed))
    figures["fig3_joint_angles"] = plots.joint_angles(traces[first], out / "fig3_joint_angles.png")
    figures["fig4_base_attitude"] = plots.base_attitude(traces[first], out / "fig4_base_attitude.png")
    shows["fig3_joint_angles"] = shows["fig4_base_attitude"] = [first]
    # Fig. 5: the decay of v_n with the decoupling control, without thrust (a thrust moves v_n on purpose)
    ns = {k: traces[k] for k in ("decoupling_nullspace", "decoupling") if k in traces} or {
        k: v for k, v in fixed.items() if v["v_n"].shape[1] and v.controller == "decoupling"
        and "thrust" not in v.signals}
    if ns:
        figures["fig5_nullspace_velocity"] = plots.nullspace_velocity(ns, out / "fig5_nullspace_velocity.png")
        shows["fig5_nullspace_velocity"] = list(ns)
    thrust_runs = {k: v for k, v in fixed.items() if "thrust" in v.signals}
    if thrust_runs:
        compared = {**thrust_runs, **({"no thrusters": traces["decoupling"]} if "decoupling" in traces else {})}
        sigma_0 = next(runs[k].sigma_0 for k in thrust_runs)
        made = plots.thruster_figures(compared, out, sigma_0=sigma_0)
        figures.update(made)
        shows.update({k: [*thrust_runs, *(["decoupling"] if "decoupling" in traces else [])] for k in made})
        shows["thrusters_thrusts"] = list(thrust_runs)[:1]
    tumbling = {k: v for k, v in tumbling.items() if k not in captures}
    if tumbling:
        figures["tumbling_errors"] = plots.relative_errors(tumbling, out / "tumbling_errors.png",
                                                           position_mm=POSITION_BOUND_M * 1e3,
                                                           angle_deg=ANGLE_BOUND_DEG)
        figures["tumbling_sigma_min"] = plots.sigma_min(tumbling, out / "tumbling_sigma_min.png",
                                                        runs[next(iter(tumbling))].sigma_0)
        shows["tumbling_errors"] = shows["tumbling_sigma_min"] = list(tumbling)
    summary_all = {"runs": summary, "figures": {k: p.name for k, p in figures.items()},
                   "figure_runs": {k: shows[k] for k in figures}}
    write_json(out / "summary.json", summary_all, indent=2)
    return summary_all


def observer_summary(traces: Traces) -> dict:
    """The observer's entry of a run's summary: its momentum estimate's largest error relative to the truth
    max |h_est - h| / |h| from h_t_s = observer_report.H_T_S on (None if the run ended before), as the observer's
    report computes it."""
    return {"h_t_s": H_T_S, "h_error_rel_after_h_t": h_error_after_h_t(traces)}


def paper_runs(*, duration_s: float | None = None) -> dict[str, Scenario]:
    """The runs of `ffdrake reproduce`, optionally shortened to `duration_s`. A capture shortened below its own
    duration is its approach and grasp only (detumble off: the detumbling of a shorter run is refused, as the
    thrusters cannot bring the joined momentum to zero within it)."""
    out = {}
    for name, (scenario, changes) in RUNS.items():
        s = load_scenario(scenario)
        if duration_s is not None:
            changes = {**changes, "duration_s": duration_s}
            if s.detumble.enabled and duration_s < s.duration_s:
                changes["detumble"] = {"enabled": False}
        out[name] = with_changes(s, **changes)
    return out
