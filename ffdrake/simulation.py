"""Running a scenario: `simulate(scenario) -> Traces`, stopping cleanly when the arm leaves Q, a value becomes
non-finite, the integrator or a controller fails, or one of the caller's stop conditions (`StopCondition`) holds.

Every stop reason but "duration reached" reads "KIND: WHAT at t = T s" (`stop_reason`); `stop_kind` gives KIND back:
"left Q", "non-finite", "error" (Drake or a controller raised), the kind of a stage's check ("grasp load"), or the
kind of a caller's condition.

Which exceptions raised during a run become a stop (`advance`), the traces up to then kept:
- RuntimeError (Drake: an integrator failure, a NaN actuation input) and SingularConfigurationError (a law at a
  singular configuration): "error: FIRST LINE at t = T s".
- NUMERIC_FAILURES (numpy's LinAlgError: a matrix of the state that is singular, not positive definite or whose
  SVD or eigenvalues do not converge, e.g. on NaN entries; FloatingPointError: an overflow or invalid operation
  where numpy was told to raise, np.seterr) are failures of the numbers the state and the input produce:
  "non-finite: state (TYPE: MESSAGE) at t = T s" when the plant's state is then non-finite, else "error: TYPE:
  MESSAGE at t = T s". A LinAlgError about the arguments' shapes (ARGUMENT_ERRORS: a wrong-sized array) is a bug.
- Anything else (TypeError, IndexError, ZeroDivisionError, ValueError, ...) is a bug in ffdrake and propagates with
  its traceback; so does an FfdrakeError raised mid-run (the checks before the run must refuse bad input)."""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
from pydrake.common.yaml import yaml_dump_typed
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import Context, EventStatus

from ffdrake.console import significant, simulated_time_bar
from ffdrake.dynamics import RobotModel
from ffdrake.errors import SingularConfigurationError
from ffdrake.fast import FastModel
from ffdrake.layouts import plant_state
from ffdrake.scenario import FIXED_STEP_INTEGRATORS, Scenario, Setup, build_diagram
from ffdrake.traces import Traces

STOP_CHECK_PERIOD_S = 1e-3  # s (simulated): how often the stop conditions are checked near the boundary of Q
STOP_CHECK_FAR_PERIOD_S = 1e-2  # s: how often while sigma_min(Jhat_m) > STOP_CHECK_FAR_FACTOR * sigma_0
STOP_CHECK_FAR_FACTOR = 2.0
PROGRESS_PERIOD_S = 0.5  # s (simulated): how often the progress bar moves, at most
DURATION_REACHED = "duration reached"
NUMERIC_FAILURES = (np.linalg.LinAlgError, FloatingPointError)
# numpy's LinAlgError messages about the arguments (not the values): bugs, never stops
ARGUMENT_ERRORS = ("dimensional array given", "must be square", "Incompatible dimensions", "empty arrays",
                   "Incorrect argument")


@dataclass(frozen=True)
class StopCondition:
    """A reason for `simulate` to stop besides its own. Args:
        kind: the first word(s) of the stop reason ("diverged", "wall limit").
        check: check(t, x) -> what happened (e.g. "|qdot|_inf = 12 rad/s > 10 rad/s") or None, with t [s] and x
            the robot's state [q; v] (without a target's) in Drake's order (base quaternion wxyz and position in W,
            joint angles; base angular then linear velocity in W, joint rates).
        period_s: the condition is checked at least this often [s of simulated time] (with the built-in ones).
    """

    kind: str
    check: Callable[[float, np.ndarray], str | None]
    period_s: float = STOP_CHECK_PERIOD_S


def stop_reason(kind: str, what: str, t: float) -> str:
    """The stop reason of a run that stopped at t: "KIND: WHAT at t = T s"."""
    return f"{kind}: {what} at t = {t:.4f} s"


def stop_kind(reason: str) -> str:
    """The kind of a stop reason: "duration" for a run that reached its duration, else KIND of `stop_reason`."""
    return "duration" if reason == DURATION_REACHED else reason.partition(":")[0]


def initialize_held_states(diagram, root_context) -> None:
    """Start every zero-order hold and delay line (in the order they were added) full of its input's value at the
    initial state, as if the signal had been held there forever (instead of Drake's default zeros)."""
    for system in diagram.GetSystems():
        ctx = system.GetMyMutableContextFromRoot(root_context)
        if ctx.num_discrete_state_groups() != 1 or system.num_input_ports() != 1:
            continue
        u = system.get_input_port(0).Eval(ctx)
        size = ctx.get_discrete_state(0).size()
        if size % len(u) == 0:
            ctx.SetDiscreteState(0, np.tile(u, size // len(u)))


def set_integrator(simulator: Simulator, s: Scenario):
    """The scenario's integrator on `simulator`: error-controlled to s.accuracy with steps of at most
    s.max_step_s, or (s.fixed_step, or a scheme of FIXED_STEP_INTEGRATORS) fixed steps of s.max_step_s (shortened
    only to land on events). Returns it."""
    integrator = ResetIntegratorFromFlags(simulator, s.integrator, s.max_step_s)
    if s.integrator in FIXED_STEP_INTEGRATORS:
        return integrator
    if s.fixed_step:
        integrator.set_fixed_step_mode(True)
    else:
        integrator.set_target_accuracy(s.accuracy)
    return integrator


def start_simulator(st: Setup) -> Simulator:
    """A Simulator of the setup's Diagram at its initial state: the plant at st.x0, the holds full of their inputs'
    initial values, the scenario's integrator."""
    simulator = Simulator(st.diagram)
    context = simulator.get_mutable_context()
    plant_context = st.ffp.plant.GetMyMutableContextFromRoot(context)
    st.ffp.set_robot_state(plant_context, st.x0)
    if st.ffp.target is not None:
        st.ffp.plant.SetPositionsAndVelocities(plant_context, st.ffp.target, st.x0_target)
    initialize_held_states(st.diagram, context)
    set_integrator(simulator, st.scenario)
    return simulator


def advance(simulator: Simulator, duration_s: float) -> str | None:
    """Initialize and advance to duration_s (or to a monitor's termination); the stop reason if Drake or a
    controller raised, or a numeric failure (NUMERIC_FAILURES) of the state's numbers did (see the module's
    docstring), else None. Any other exception is a bug and propagates."""
    simulator.Initialize()
    try:
        simulator.AdvanceTo(duration_s)
    except (RuntimeError, SingularConfigurationError) as exc:
        return stop_reason("error", _first_line(exc), simulator.get_context().get_time())
    except NUMERIC_FAILURES as exc:
        if isinstance(exc, np.linalg.LinAlgError) and any(a in str(exc) for a in ARGUMENT_ERRORS):
            raise
        context = simulator.get_context()
        what = f"{type(exc).__name__}: {_first_line(exc)}"
        if non_finite(context.get_continuous_state_vector().CopyToVector()):
            return stop_reason("non-finite", f"state ({what})", context.get_time())
        return stop_reason("error", what, context.get_time())
    return None


def _first_line(exc: BaseException) -> str:
    return str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__


def non_finite(x: np.ndarray) -> bool:
    """Whether x holds a NaN or an infinity (x @ x is finite exactly when every entry is, unless it overflows:
    then the elementwise test decides)."""
    return not math.isfinite(x @ x) and not np.all(np.isfinite(x))


def simulate(scenario: Scenario, *, setup: Setup | None = None, progress: bool | None = None,
             controller_model: RobotModel | None = None, stop_conditions: Sequence[StopCondition] = (),
             on_step: Callable[[Context], None] | None = None, target_model_text: str | None = None,
             name: str = "") -> Traces:
    """Run `scenario` and return its traces.

    The run ends at duration_s, or earlier, recorded in `stop_reason` and `t_stop`, when the state becomes
    non-finite, when one of `stop_conditions` holds (in their order) or one of the stages' (Setup.stop_checks, e.g.
    the gripper's load limits), when sigma_min(Jhat_m) of the plant falls below sigma_0 (the arm leaves the region Q
    of (32)), or when the integrator or a controller fails (the traces up to then are kept). The conditions are
    checked every STOP_CHECK_PERIOD_S of simulated time once sigma_min is within STOP_CHECK_FAR_FACTOR of sigma_0,
    every STOP_CHECK_FAR_PERIOD_S before (a non-finite state meanwhile makes the controller raise, which stops
    too), and at least every period_s of each of `stop_conditions`.
    on_step(plant_context), if given, is called after every integrator step (e.g. to track a peak between samples).
    `controller_model`, `target_model_text`: as build_diagram takes them (ignored with `setup`).
    `progress` (None: whether stderr is a terminal) shows a bar in simulated seconds on stderr
    (console.simulated_time_bar, labelled `name` or the controller, moved every PROGRESS_PERIOD_S of simulated
    time at most), closed with the stop reason."""
    st = setup or build_diagram(scenario, controller_model=controller_model,
                                target_model_text=target_model_text)
    s = st.scenario
    simulator = start_simulator(st)
    plant = st.ffp.plant
    plant_context = plant.GetMyContextFromRoot(simulator.get_context())
    show = sys.stderr.isatty() if progress is None else progress
    plant_fast = FastModel(st.plant_model)
    q_at = plant_state(st.plant_model.n).slices["q"]
    near_period = min([STOP_CHECK_PERIOD_S] + [c.period_s for c in stop_conditions])
    far_period = min([STOP_CHECK_FAR_PERIOD_S] + [c.period_s for c in stop_conditions])
    stop = {"reason": DURATION_REACHED, "next_check": 0.0, "next_print": 0.0}
    bar = simulated_time_bar(s.duration_s, name or s.controller, enabled=show)
    did_nothing = EventStatus.DidNothing

    def terminate(kind: str, what: str, t: float):
        stop["reason"] = stop_reason(kind, what, t)
        return EventStatus.ReachedTermination(st.diagram, stop["reason"])

    def monitor(root_context):
        # Called after every integrator step: the early return is most calls (a few us in all).
        if on_step is not None:
            on_step(plant_context)
        t = root_context.get_time()
        if t + 1e-12 < stop["next_check"]:
            return did_nothing()
        x = st.ffp.robot_state(plant_context)
        if non_finite(x):
            return terminate("non-finite", "state", t)
        for condition in stop_conditions:
            what = condition.check(t, x)
            if what is not None:
                return terminate(condition.kind, what, t)
        for condition in st.stop_checks:
            what = condition.check(root_context)
            if what is not None:
                return terminate(condition.kind, what, t)
        sig = plant_fast.sigma_min(x[q_at])
        far = sig > STOP_CHECK_FAR_FACTOR * s.sigma_0
        stop["next_check"] = t + (far_period if far else near_period)
        if sig < s.sigma_0:
            return terminate("left Q", f"sigma_min(Jhat_m) = {sig:.4g} < sigma_0 = {s.sigma_0:g}", t)
        if show and t >= stop["next_print"]:
            stop["next_print"] = t + PROGRESS_PERIOD_S
            bar.set_postfix_str(f"sigma_min {significant(sig)}", refresh=False)
            bar.update(t - bar.n)
        return did_nothing()

    simulator.set_monitor(monitor)
    try:
        error = advance(simulator, s.duration_s)
        if error:
            stop["reason"] = error
        if show:
            bar.update(simulator.get_context().get_time() - bar.n)
            bar.set_postfix_str(stop["reason"], refresh=False)
    finally:  # a bug's traceback is not printed into an open bar
        bar.close()
    return collect(st, simulator, stop["reason"])


def collect(st: Setup, simulator: Simulator, stop_reason: str) -> Traces:
    """The loggers' contents as Traces (rows cut to the samples every logger has)."""
    context = simulator.get_context()
    logs = {name: lg.FindLog(context) for name, lg in st.loggers.items()}
    k = min(log.num_samples() for log in logs.values())
    t = logs["state"].sample_times()[:k]
    signals = {}
    for name, log in logs.items():
        data = log.data()
        for signal, start, size in st.signals[name]:
            signals[signal] = data[start:start + size, :k].T.copy()
    plant = st.ffp.plant
    return Traces(
        t=t, state=logs["state"].data()[:, :k].T.copy(), state_names=list(plant.GetStateNames()),
        X_WT=st.X_WT.GetAsMatrix4(), model_sdf=st.ffp.model_text, ee_frame=st.ffp.ee_frame,
        controller=st.scenario.controller, stop_reason=stop_reason, t_stop=float(context.get_time()),
        signals=signals, target_sdf=st.ffp.target_text,
        grasp_frame=st.scenario.target.grasp_frame if st.ffp.target is not None else "",
        scenario_yaml=yaml_dump_typed(st.scenario), model_options=st.ffp.options.to_json())
