"""Build the Drake Diagram of a scenario, then render it or simulate it. Copy this file to start your own.

    python diagrams/build_diagram.py paper_sec7              # paper_sec7.dot and .svg in the current folder
    python diagrams/build_diagram.py my.yaml --out figs      # your scenario file (see ffdrake/scenarios/*.yaml)
    python diagrams/build_diagram.py paper_sec7 --simulate 0.5   # simulate 0.5 s, print the end-effector error
    python diagrams/build_diagram.py --all                   # rewrite diagrams/NAME.dot, .svg of every packaged one
    python diagrams/build_diagram.py --check                 # exit 1 if diagrams/ is stale (tests/test_visualize.py)

`ffdrake.scenario.build_diagram(scenario)` fills a pydrake DiagramBuilder; this is its wiring, by named ports:

    plant          add_free_floating_plant(builder, model): MultibodyPlant + SceneGraph, zero gravity
    state_sampler  ZeroOrderHold at control_rate_hz of plant.state  (when holds_state(scenario); else torque_hold)
    joint_sensors  JointSensors: plant_state -> q, qdot              (noise, bias; *_sensor holds: sampling, delay)
    camera         EndEffectorCamera(model, X_WT): plant_state -> ee_pose, ee_twist (the EE in the target frame T)
    estimator      MomentumEstimator: q, qdot, ee_pose, ee_twist -> h, v_n                (46)-(48)
    truth          TruthMonitor: plant.state -> h_true, ee_position_error_norm, ...  (what the analysis sees)
    controller     MomentumDecouplingController: q, qdot, ee_pose, ee_twist, h, v_n -> tau (26), (29), (30)
                   (or FeedbackLinearizationController; GeneralizedJacobianPD (49) has no h, v_n inputs)
    torque_hold    ZeroOrderHold at control_rate_hz of controller.tau -> plant.actuation
    log_*          LogVectorOutput of plant.state, truth.all, estimator.h, estimator.v_n and the torque

This script calls build_diagram rather than repeating it: a copy that handles every scenario file (three
controllers, estimated or true momentum, held state or torque, sensor sampling, delay and noise, a mismatched
controller model, the logger layout ffdrake.simulation.simulate reads) would be build_diagram line for line. To wire your own
Diagram, start from the tutorial "The Diagram by hand" (docs/tutorials/diagram-by-hand.md: the same systems and ports,
executed when the docs build) or from the stages of build_diagram in ffdrake/scenario/stages.py.

The .dot files are normalised (ffdrake.visualize.normalise_dot), so they change only when a Diagram does; the .svg
files depend on the Graphviz version and are only required to exist.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ffdrake.scenario import build_diagram, load_scenario, packaged_scenarios, with_changes
from ffdrake.simulation import simulate
from ffdrake.visualize import DiagramFiles, diagram_dot, render_diagram

HERE = Path(__file__).resolve().parent  # where --all and --check put and look for the rendered diagrams


def render(scenario_name: str, out: Path) -> DiagramFiles:
    """Write STEM.dot and STEM.svg of a scenario (packaged name or YAML path) into out."""
    setup = build_diagram(load_scenario(scenario_name))  # setup.diagram, .ffp.plant, .loggers, .X_WT, .x0
    return render_diagram(setup.diagram, out, Path(scenario_name).stem, formats=("svg",))


def run(scenario_name: str, seconds: float) -> str:
    """Simulate a scenario for `seconds`; one line with the final end-effector position error."""
    scenario = with_changes(load_scenario(scenario_name), duration_s=seconds)
    traces = simulate(scenario)
    error_mm = traces["ee_position_error_norm"][-1, 0] * 1e3
    return f"{scenario_name}: t = {traces.t[-1]:.3f} s, |p_E - p_T| = {error_mm:.6f} mm ({traces.stop_reason})"


def problems(folder: Path) -> list[str]:
    """What is missing, stale or left over among the rendered diagrams of the packaged scenarios in `folder`."""
    names = packaged_scenarios()
    out = []
    for name in names:
        dot, svg = folder / f"{name}.dot", folder / f"{name}.svg"
        if not dot.is_file():
            out.append(f"{dot.name} is missing")
        elif dot.read_text(encoding="utf-8") != diagram_dot(build_diagram(load_scenario(name)).diagram):
            out.append(f"{dot.name} differs from the Diagram the code builds now")
        if not svg.is_file():
            out.append(f"{svg.name} is missing")
    out += [f"{p.name} belongs to no packaged scenario" for p in leftovers(folder)]
    return out


def leftovers(folder: Path) -> list[Path]:
    """The .dot and .svg files in folder that belong to no packaged scenario."""
    names = packaged_scenarios()
    return sorted(p for ext in ("dot", "svg") for p in folder.glob(f"*.{ext}") if p.stem not in names)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("scenario", nargs="?", help="a packaged scenario name (ffdrake/scenarios/NAME.yaml) or a YAML file")
    p.add_argument("--simulate", type=float, metavar="SECONDS", help="simulate this long instead of rendering")
    p.add_argument("--out", type=Path, help="folder for the rendered diagram (default: the current folder; with "
                                            "--all, the folder of this script)")
    p.add_argument("--all", action="store_true", help="render every packaged scenario (into diagrams/ by default, "
                                                      "removing the .dot and .svg of scenarios no longer packaged)")
    p.add_argument("--check", action="store_true", help="report stale, missing or left-over rendered diagrams of "
                                                        "the packaged scenarios; exit 1 if any")
    args = p.parse_args(argv)
    if sum((args.scenario is not None, args.all, args.check)) != 1:
        p.error("give one scenario, or --all, or --check")
    if args.simulate is not None and args.scenario is None:
        p.error("--simulate needs a scenario")
    if args.check:
        found = problems(args.out or HERE)
        if found:
            print("\n".join(found + ["Regenerate with: python diagrams/build_diagram.py --all"]))
        return 1 if found else 0
    if args.simulate is not None:
        print(run(args.scenario, args.simulate))
        return 0
    if args.all:
        out = args.out or HERE
        if out.resolve() == HERE:  # never delete files in a folder of the user's
            for path in leftovers(out):
                path.unlink()
                print(f"removed {path}")
        rendered = [render(name, out) for name in packaged_scenarios()]
    else:
        rendered = [render(args.scenario, args.out or Path.cwd())]
    for files in rendered:
        print("\n".join(str(f) for f in (files.dot, files.svg) if f))
    messages = {files.message for files in rendered if files.message}  # Graphviz missing or failed
    if messages:
        print("\n".join(messages), file=sys.stderr)
    return 1 if messages else 0


if __name__ == "__main__":
    sys.exit(main())
