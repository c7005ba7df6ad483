"""Running a scenario: `simulate(scenario) -> Traces`, stopping cleanly when the arm leaves Q or a value becomes
non-finite."""

from __future__ import annotations

import math
import sys
import time

import numpy as np
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import EventStatus

from ffdrake import dynamics as dy
from ffdrake.fast import FastModel
from ffdrake.plant import X_TB_from_world, paper_state_from_vector
from ffdrake.scenario import FIXED_STEP_INTEGRATORS, Scenario, Setup, build_diagram
from ffdrake.traces import Traces

STOP_CHECK_PERIOD_S = 1e-3  # s (simulated): how often the stop conditions are checked near the boundary of Q
STOP_CHECK_FAR_PERIOD_S = 1e-2  # s: how often while sigma_min(Jhat_m) > STOP_CHECK_FAR_FACTOR * sigma_0
STOP_CHECK_FAR_FACTOR = 2.0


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
    st.ffp.plant.SetPositionsAndVelocities(st.ffp.plant.GetMyMutableContextFromRoot(context), st.x0)
    initialize_held_states(st.diagram, context)
    set_integrator(simulator, st.scenario)
    return simulator


def advance(simulator: Simulator, duration_s: float) -> str | None:
    """Initialize and advance to duration_s (or to a monitor's termination); the stop reason if Drake or a system
    raised ("error at t = ...: first line of the message": a controller's SingularConfigurationError, an integrator
    failure, a NaN actuation), else None."""
    simulator.Initialize()
    try:
        simulator.AdvanceTo(duration_s)
    except Exception as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        return f"error at t = {simulator.get_context().get_time():.4f} s: {first}"
    return None


def non_finite(x: np.ndarray) -> bool:
    """Whether x holds a NaN or an infinity (x @ x is finite exactly when every entry is, unless it overflows:
    then the elementwise test decides)."""
    return not math.isfinite(x @ x) and not np.all(np.isfinite(x))


def left_q(sigma_min: float, sigma_0: float, t: float) -> str:
    """The stop reason of a run whose arm left the region Q (32) at t."""
    return f"left Q: sigma_min(Jhat_m) = {sigma_min:.4g} < sigma_0 = {sigma_0:g} at t = {t:.4f} s"


def simulate(scenario: Scenario, *, setup: Setup | None = None, progress: bool | None = None,
             controller_model_text: str | None = None) -> Traces:
    """Run `scenario` and return its traces.

    The run ends at duration_s, or earlier, recorded in `stop_reason` and `t_stop`, when sigma_min(Jhat_m) of
    the plant falls below sigma_0 (the arm leaves the region Q of (32)), when the state becomes non-finite, or
    when the integrator or a controller fails (the traces up to then are kept). The first two are checked every
    STOP_CHECK_PERIOD_S of simulated time once sigma_min is within STOP_CHECK_FAR_FACTOR of sigma_0, every
    STOP_CHECK_FAR_PERIOD_S before (a non-finite state meanwhile makes the controller raise, which stops too)."""
    st = setup or build_diagram(scenario, controller_model_text=controller_model_text)
    s = st.scenario
    simulator = start_simulator(st)
    plant = st.ffp.plant
    plant_context = plant.GetMyContextFromRoot(simulator.get_context())
    show = sys.stderr.isatty() if progress is None else progress
    plant_fast = FastModel(st.plant_model)
    n = st.plant_model.n
    stop = {"reason": "duration reached", "next_check": 0.0, "next_print": 0.0}
    wall0 = time.perf_counter()
    did_nothing = EventStatus.DidNothing

    def monitor(root_context):
        # Called after every integrator step: the early return is most calls (a few us in all).
        t = root_context.get_time()
        if t + 1e-12 < stop["next_check"]:
            return did_nothing()
        x = plant.GetPositionsAndVelocities(plant_context)
        if non_finite(x):
            stop["reason"] = f"non-finite state at t = {t:.4f} s"
            return EventStatus.ReachedTermination(st.diagram, stop["reason"])
        sig = plant_fast.sigma_min(x[7:7 + n])
        far = sig > STOP_CHECK_FAR_FACTOR * s.sigma_0
        stop["next_check"] = t + (STOP_CHECK_FAR_PERIOD_S if far else STOP_CHECK_PERIOD_S)
        if sig < s.sigma_0:
            stop["reason"] = left_q(sig, s.sigma_0, t)
            return EventStatus.ReachedTermination(st.diagram, stop["reason"])
        if show and t >= stop["next_print"]:
            stop["next_print"] = t + 0.5
            print(f"\r  {s.controller}: t = {t:6.2f} / {s.duration_s:g} s  sigma_min = {sig:.3f}  "
                  f"wall {time.perf_counter() - wall0:6.1f} s", end="", file=sys.stderr, flush=True)
        return did_nothing()

    simulator.set_monitor(monitor)
    error = advance(simulator, s.duration_s)
    if error:
        stop["reason"] = error
    if show:
        print(file=sys.stderr)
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
        signals=signals)


def true_momentum(traces: Traces, model: dy.RobotModel) -> np.ndarray:
    """h about To in T recomputed from the logged plant states (one row per sample)."""
    from pydrake.math import RigidTransform
    X_WT = RigidTransform(traces.X_WT)
    out = np.empty((len(traces.t), 6))
    for i, x in enumerate(traces.state):
        s = paper_state_from_vector(x, model.n)
        R_TB, p_TB = X_TB_from_world(X_WT, s.R_WB, s.p_WB)
        out[i] = dy.momentum_matrix_direct(model.kinematics(R_TB, p_TB, s.q, s.v)) @ s.v
    return out
