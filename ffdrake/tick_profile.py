"""Where the time of one control tick goes: a scenario's run split into the plant's integration, each system's
calcs (by the name of the Diagram's system that holds it), the holds, the loggers, the stop monitor and the rest,
in microseconds per control tick (`breakdown`).

Method, all in one process, the runs alternating (`repeats` of each, medians):
- total: the real run (`simulate`, unchanged), the wall time of its Simulator.AdvanceTo per control tick.
- systems and monitor: the same run again with every Python callback a LeafSystem declares (output port and cache
  entry calcs, periodic, per-step and forced events) and the stop monitor wrapped by a timer (`Timer`) that keeps
  each one's exclusive time (its own window less its timed callees'). A Python system's time includes the C++
  outputs it pulls that nothing timed computed first (the Selectors in front of it, the plant's kinematics
  outputs). The timer's own cost is calibrated (`harness_cost`) and taken out of each part; the instrumented
  total less the real one, against the calibrated harness cost, is the method's error (`harness_error_us`).
- plant: the same plant (robot and target) alone at zero torque, integrated the same way (the scenario's
  integrator and step): Drake's floor.
- holds: the plant alone with copies of the scenario's ZeroOrderHolds (same periods and sizes) fed by constant
  sources, less the plant alone: their events and copies (and Drake's scheduling of a discrete update at each
  tick, which a scenario without holds has in its rest), not the calcs of what they read (those are the systems').
- loggers: the same with copies of its VectorLogSinks (same sizes, the scenario's publish period) beside a hold of
  one entry at the control period, less that plant and hold alone: the loggers' own events and copies.
- rest: total less the parts (Drake's stepping and event dispatch, its caching, the C++ systems nothing times,
  the Python crossings): parts + rest = total by construction. A part below zero (noise) or a rest below zero
  (parts over the total) is flagged.
- crossing_us (beside the parts, to read the rest by): one Python system's and one Selector's cost per tick, from
  the plant alone driven through chains of CHAINS' blocks (`_copy_chain`: a Python system that only copies its
  input to its output, or a Selector), less the same with no block, per block.
- merged_us (beside the parts, where the scenario's tick is MERGED's chain, as the paper's is): the plant alone
  driven by `MergedBlocks`, one Python system that evaluates the camera's, the estimator's and the law's blocks
  in one call per tick (the same loop: a test holds its states to the real run's), with the scenario's hold and
  nothing else: no logger, no truth monitor, no stop monitor. It is what the tick would cost if these systems were
  one Python system, a bound below any composition of them in Python.
- logging_us (beside the parts, overlapping them): the real run less the same run logging one sample
  (publish_period_s = the scenario's duration): the loggers and the calcs only they read (e.g. the truth monitor).

The parts are medians of separate runs, so their sum matches the total only to the runs' spread: the rest holds
that noise too. The harness error (the instrumented run's extra time less the calibrated cost of the timer's calls)
is what the correction of the systems' parts misses, per tick; every breakdown reports it.
"""

from __future__ import annotations

import dataclasses
import statistics
import sys
import time
from contextlib import ExitStack, contextmanager
from typing import Callable
from unittest import mock

import numpy as np
from pydrake.geometry import SceneGraph
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem, ValueProducer
from pydrake.systems.primitives import ConstantVectorSource, VectorLogSink, ZeroOrderHold

from ffdrake import layouts, simulation
from ffdrake.plant import add_free_floating_plant
from ffdrake.scenario import Scenario, Setup, build_diagram, holds_state, with_changes
from ffdrake.scenario.start import model_options

MONITOR = "stop monitor"
# The chains of `_copy_chain` (kind, blocks) whose cost less that of no block, per block, is one block's cost per
# tick beside the plant (`crossing_us` of a breakdown).
CHAINS = (("python", 4), ("selector", 8))
# The systems of the paper's tick, in the order they feed each other (`MergedBlocks`, merged_us of a breakdown).
MERGED = ("camera", "estimator", "controller")
_VALUE_PRODUCER = ValueProducer  # Drake's, which `instrumented` wraps in ffdrake's modules
WARM_UP_S = 0.02  # s (simulated): the run before the timed ones
# LeafSystem's declarations that take a Python callback: method name -> (position, keyword) of the callback.
CALLBACKS = {
    "DeclareVectorOutputPort": (2, "calc"), "DeclareAbstractOutputPort": (2, "calc"),
    "DeclarePeriodicDiscreteUpdateEvent": (2, "update"), "DeclarePeriodicPublishEvent": (2, "publish"),
    "DeclarePeriodicUnrestrictedUpdateEvent": (2, "update"), "DeclarePerStepPublishEvent": (0, "publish"),
    "DeclarePerStepDiscreteUpdateEvent": (0, "update"), "DeclarePerStepUnrestrictedUpdateEvent": (0, "update"),
    "DeclareForcedPublishEvent": (0, "publish"), "DeclareForcedDiscreteUpdateEvent": (0, "update"),
    "DeclareForcedUnrestrictedUpdateEvent": (0, "update"),
}


class Timer:
    """Exclusive wall time [s] and call counts per key of the callbacks it wraps: a callback's time is its own
    window less the windows of the wrapped callbacks it calls (`child_calls` counts those)."""

    def __init__(self):
        self.seconds: dict = {}
        self.calls: dict = {}
        self.child_calls: dict = {}
        self.owners: dict = {}  # key -> the LeafSystem it stands for, kept alive (so that its id stays its own)
        self._stack: list[list] = []

    def reset(self) -> None:
        for key in self.seconds:
            self.seconds[key], self.calls[key], self.child_calls[key] = 0.0, 0, 0

    def wrap(self, key, fn: Callable) -> Callable:
        """fn, timed under `key`."""
        for d, zero in ((self.seconds, 0.0), (self.calls, 0), (self.child_calls, 0)):
            d.setdefault(key, zero)
        stack, seconds, calls, child_calls, clock = (self._stack, self.seconds, self.calls, self.child_calls,
                                                     time.perf_counter)

        def timed(*args, **kwargs):
            if stack:
                child_calls[stack[-1][0]] += 1
            frame = [key, 0.0]  # key, the windows of the timed callees
            stack.append(frame)
            t0 = clock()
            try:
                return fn(*args, **kwargs)
            finally:
                dt = clock() - t0
                stack.pop()
                seconds[key] += dt - frame[1]
                calls[key] += 1
                if stack:
                    stack[-1][1] += dt

        return timed


def harness_cost(number: int = 20000) -> tuple[float, float]:
    """(inside, outside) [s]: a Timer's own cost per wrapped call inside the window it charges to the callback, and
    the rest of it, which the caller's window absorbs (medians of 5 timings of `number` calls of a wrapped no-op from
    a wrapped caller, against the same calls unwrapped)."""
    probe = Timer()

    def noop(*args):
        return None

    inner = probe.wrap("inner", noop)

    def loop(fn):
        for _ in range(number):
            fn(None, None)

    outer = probe.wrap("outer", loop)
    inside, outside = [], []
    for _ in range(5):
        t0 = time.perf_counter()
        loop(noop)
        bare = time.perf_counter() - t0
        probe.reset()
        outer(inner)
        inside.append(probe.seconds["inner"] / number)
        outside.append((probe.seconds["outer"] - bare) / number)
    return statistics.median(inside), max(statistics.median(outside), 0.0)


def _callback_owner(fn: Callable):
    """The LeafSystem a callback is a bound method of (directly or through functools.partial), or None."""
    for candidate in (fn, getattr(fn, "func", None)):
        owner = getattr(candidate, "__self__", None)
        if isinstance(owner, LeafSystem):
            return owner
    return None


@contextmanager
def instrumented(timer: Timer):
    """While open, every LeafSystem built wraps its Python callbacks (CALLBACKS, and the cache entries' calcs that
    are bound methods, through ValueProducer in ffdrake's modules) in `timer`, keyed by the id of the system. What
    is not wrapped is charged to whatever timed callback calls it, or to the rest."""

    def declaring(name: str, position: int, keyword: str):
        original = getattr(LeafSystem, name)

        def declare(self, *args, **kwargs):
            timer.owners[id(self)] = self
            if keyword in kwargs:
                kwargs[keyword] = timer.wrap(id(self), kwargs[keyword])
            elif len(args) > position and callable(args[position]):
                args = args[:position] + (timer.wrap(id(self), args[position]),) + args[position + 1:]
            return original(self, *args, **kwargs)

        return declare

    def producer(*args, **kwargs):
        calc = kwargs.get("calc")
        owner = _callback_owner(calc) if calc is not None else None
        if owner is not None:
            timer.owners[id(owner)] = owner
            kwargs["calc"] = timer.wrap(id(owner), calc)
        return _VALUE_PRODUCER(*args, **kwargs)

    with ExitStack() as stack:
        for name, (position, keyword) in CALLBACKS.items():
            if hasattr(LeafSystem, name):
                stack.enter_context(mock.patch.object(LeafSystem, name, declaring(name, position, keyword)))
        for module in [m for n, m in sys.modules.items() if n.startswith("ffdrake") and m is not None]:
            if getattr(module, "ValueProducer", None) is _VALUE_PRODUCER and module is not sys.modules[__name__]:
                stack.enter_context(mock.patch.object(module, "ValueProducer", producer))
        yield timer


class _TimedSimulator:
    """A Simulator that times its AdvanceTo [s] (`advance_s`) and, with a timer, wraps the monitor in it (MONITOR)
    and resets it when the run starts (what Initialize did is not part of the run)."""

    def __init__(self, simulator, timer: Timer | None):
        self._simulator, self._timer, self.advance_s = simulator, timer, 0.0

    def __getattr__(self, name):
        return getattr(self._simulator, name)

    def set_monitor(self, monitor):
        self._simulator.set_monitor(monitor if self._timer is None else self._timer.wrap(MONITOR, monitor))

    def AdvanceTo(self, t: float):  # noqa: N802 (Drake's name)
        if self._timer is not None:
            self._timer.reset()
        t0 = time.perf_counter()
        try:
            return self._simulator.AdvanceTo(t)
        finally:
            self.advance_s = time.perf_counter() - t0


simulation_start = simulation.start_simulator  # the original, which timed_run wraps


def timed_run(st: Setup, timer: Timer | None = None) -> tuple[float, float]:
    """(wall time of AdvanceTo [s], simulated time [s]) of `simulate` of the setup (st.scenario's duration), the
    monitor timed by `timer`."""
    made = []

    def start(setup):
        made.append(_TimedSimulator(simulation_start(setup), timer))
        return made[-1]

    with mock.patch.object(simulation, "start_simulator", start):
        tr = simulation.simulate(st.scenario, setup=st, progress=False)
    return made[0].advance_s, tr.t_stop


def leaf_owners(diagram: Diagram) -> dict[int, object]:
    """id of every leaf system (at any depth) -> the Diagram's own system that holds it (itself at the top)."""
    out = {}
    for top in diagram.GetSystems():
        todo = [top]
        while todo:
            system = todo.pop()
            out[id(system)] = top
            if isinstance(system, Diagram):
                todo.extend(system.GetSystems())
    return out


def leaves(diagram: Diagram, kind: type) -> list:
    """The leaf systems of type `kind` at any depth of `diagram`."""
    out, todo = [], list(diagram.GetSystems())
    while todo:
        system = todo.pop()
        if isinstance(system, Diagram):
            todo.extend(system.GetSystems())
        elif isinstance(system, kind):
            out.append(system)
    return out


def untimed_systems(diagram: Diagram) -> dict[str, int]:
    """Drake's own (C++) leaf systems that no part times, other than the plant, its SceneGraph, the holds and the
    loggers: class name -> how many (their cost is in the rest)."""
    timed = (ZeroOrderHold, VectorLogSink, MultibodyPlant, SceneGraph)
    out: dict[str, int] = {}
    for system in leaves(diagram, LeafSystem):
        if type(system).__module__.startswith("pydrake") and not isinstance(system, timed):
            out[type(system).__name__] = out.get(type(system).__name__, 0) + 1
    return dict(sorted(out.items()))


class CopyBlock(LeafSystem):
    """The least a Python system of a tick does: evaluate its vector input `u` and write it to its output `y`."""

    def __init__(self, size: int):
        super().__init__()
        self._u = self.DeclareVectorInputPort("u", size)
        self.DeclareVectorOutputPort("y", size, self._calc_y, prerequisites_of_calc={self.all_input_ports_ticket()})

    def _calc_y(self, context, output):
        output.get_mutable_value()[:] = self._u.Eval(context)


class MergedBlocks(LeafSystem):
    """The Python blocks of packed systems (systems.common.build_packed's `packed`) evaluated in order in one call:
    input `plant_state` (the robot's, layouts.plant_state), output `tau` (the last block's field of that name). A
    block's input fields are taken by name from the state's fields (the whole state as `plant_state`) or from the
    outputs of the blocks before it, through index arrays built once; the values live in one buffer."""

    def __init__(self, n: int, systems: list):
        super().__init__()
        state = layouts.plant_state(n)
        at = {"plant_state": np.arange(state.size), **{name: np.arange(k, k + size) for name, k, size in state}}
        end, blocks = state.size, []
        for system in systems:
            p = system.packed
            missing = [name for name in p.inputs.names if name not in at]
            if missing:
                raise ValueError(f"MergedBlocks: no field {missing} before {system.get_name()!r}")
            blocks.append((p.leaf, np.concatenate([at[name] for name in p.inputs.names]), end, p))
            at.update({name: np.arange(end + k, end + k + size) for name, k, size in p.outputs})
            end += p.outputs.size
        values = np.zeros(end)
        # each block's input buffer and output view of `values`, made once (no allocation in the calc)
        self._blocks = [(leaf, u_at, np.empty(p.inputs.size), values[k:k + p.outputs.size])
                        for leaf, u_at, k, p in blocks]
        self._values, self._state = values, values[:state.size]
        self._tau = values[int(at["tau"][0]):int(at["tau"][-1]) + 1]
        self._x = self.DeclareVectorInputPort("plant_state", state.size)
        self.DeclareVectorOutputPort("tau", n, self._calc_tau, prerequisites_of_calc={self.all_input_ports_ticket()})

    def _calc_tau(self, context, output):
        self._state[:] = self._x.Eval(context)
        for leaf, u_at, u, y in self._blocks:
            np.take(self._values, u_at, out=u)
            leaf.evaluate(context, u, y)
        output.get_mutable_value()[:] = self._tau


def mergeable(st: Setup) -> bool:
    """Whether the setup's tick is MERGED's chain on the robot alone (no target): each a packed system of its
    Diagram."""
    return st.ffp.target is None and all(
        st.diagram.HasSubsystemNamed(name) and hasattr(st.diagram.GetSubsystemByName(name), "packed")
        for name in MERGED)


def _copy_chain(b: DiagramBuilder, ffp, period: float, chain: tuple[str, int]):
    """The torque source of a `chain` = (kind, k) run: the robot's plant state held at `period`, through k blocks
    of `kind` ("python": CopyBlock; "selector": a Selector copying all entries) in series, then a Selector of its
    first entries and a zero Gain. Each block is evaluated once per tick, as a tick's systems are."""
    from pydrake.systems.primitives import Gain

    from ffdrake.systems.common import selector
    kind, k = chain
    size = ffp.plant.get_state_output_port(ffp.instance).size()
    n = ffp.plant.get_actuation_input_port().size()
    hold = b.AddSystem(ZeroOrderHold(period, size))
    b.Connect(ffp.plant.get_state_output_port(ffp.instance), hold.get_input_port())
    port = hold.get_output_port()
    for _ in range(k):
        block = b.AddSystem(CopyBlock(size) if kind == "python" else
                            selector([("u", size)], [("y", [(0, j) for j in range(size)])]))
        b.Connect(port, block.get_input_port(0))
        port = block.get_output_port(0)
    first = b.AddSystem(selector([("u", size)], [("y", [(0, j) for j in range(n)])]))
    b.Connect(port, first.get_input_port(0))
    zero = b.AddSystem(Gain(0.0, n))
    b.Connect(first.get_output_port(0), zero.get_input_port())
    return zero.get_output_port()


def _merged_torque(b: DiagramBuilder, ffp, st: Setup):
    """The torque of MergedBlocks of st's MERGED systems on the robot's plant state, with the scenario's hold: the
    state sampled at the control ticks in front of it where the scenario holds the state, else its torque held."""
    s = st.scenario
    period, state = 1.0 / s.control_rate_hz, ffp.robot_state_port()
    if holds_state(s):
        sampler = b.AddSystem(ZeroOrderHold(period, state.size()))
        b.Connect(state, sampler.get_input_port())
        state = sampler.get_output_port()
    merged = b.AddSystem(MergedBlocks(st.plant_model.n, [st.diagram.GetSubsystemByName(name) for name in MERGED]))
    b.Connect(state, merged.GetInputPort("plant_state"))
    if holds_state(s):
        return merged.GetOutputPort("tau")
    hold = b.AddSystem(ZeroOrderHold(period, st.plant_model.n))
    b.Connect(merged.GetOutputPort("tau"), hold.get_input_port())
    return hold.get_output_port()


def _plant_alone(st: Setup, *, holds=(), loggers=(), chain: tuple[str, int] | None = None,
                 merged: Setup | None = None, states: list | None = None) -> Callable[[float], float]:
    """run(duration_s) -> wall time [s] of AdvanceTo of the setup's plant alone (robot and target at st's initial
    state, zero torque, the scenario's integrator), with ZeroOrderHolds of the (period, size) `holds` and
    VectorLogSinks of the (period, size) `loggers`, each fed by a constant source; with `chain`, the zero torque
    comes through `_copy_chain` at the control period instead of a constant source; with `merged` (a Setup of the
    same scenario, which `mergeable`), the torque of `_merged_torque` on its systems. `states`, if given, receives
    the robot's plant state at the end of each run."""
    from pydrake.systems.analysis import Simulator
    s = st.scenario
    b = DiagramBuilder()
    ffp = add_free_floating_plant(b, s.model, ee_frame=s.ee_frame, target=s.target.model or None,
                                  options=model_options(s))
    if merged is not None:
        torque = _merged_torque(b, ffp, merged)
    elif chain is not None:
        torque = _copy_chain(b, ffp, 1.0 / s.control_rate_hz, chain)
    else:
        torque = b.AddSystem(ConstantVectorSource(np.zeros(ffp.plant.get_actuation_input_port().size())))
        torque = torque.get_output_port()
    b.Connect(torque, ffp.plant.get_actuation_input_port())
    for period, size in holds:
        hold = b.AddSystem(ZeroOrderHold(period, size))
        b.Connect(b.AddSystem(ConstantVectorSource(np.zeros(size))).get_output_port(), hold.get_input_port())
    for period, size in loggers:
        log = b.AddSystem(VectorLogSink(size, period))
        b.Connect(b.AddSystem(ConstantVectorSource(np.zeros(size))).get_output_port(), log.get_input_port())
    diagram = b.Build()

    def run(duration_s: float) -> float:
        simulator = Simulator(diagram)
        context = ffp.plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
        ffp.set_robot_state(context, st.x0)
        if ffp.target is not None:
            ffp.plant.SetPositionsAndVelocities(context, ffp.target, st.x0_target)
        simulation.initialize_held_states(diagram, simulator.get_mutable_context())
        simulation.set_integrator(simulator, s)
        simulator.Initialize()
        t0 = time.perf_counter()
        simulator.AdvanceTo(duration_s)
        wall = time.perf_counter() - t0
        if states is not None:
            states.append(ffp.robot_state(context))
        return wall

    return run


def breakdown(s: Scenario, *, duration_s: float, repeats: int) -> dict:
    """The per-tick breakdown of scenario `s` over its first duration_s [s] (see the module's docstring): a JSON
    dict with `parts` [{system, kind, us, calls_per_tick, flagged}] in the order plant, systems (costliest first),
    holds, loggers, monitor; `rest_us`, `total_us` (parts + rest), the instrumented run's total, the calibrated
    harness cost and the method's error, all in us per control tick (medians of `repeats` alternating runs)."""
    if s.control_rate_hz <= 0:
        raise ValueError("breakdown: the scenario has no control ticks (control_rate_hz = 0); give a "
                         "sampled scenario.")
    plain, timer = build_diagram(s), Timer()
    unlogged = build_diagram(with_changes(s, publish_period_s=s.duration_s))  # one logged sample per run
    with instrumented(timer):
        timed = build_diagram(s)
    plain, timed, unlogged = (dataclasses.replace(st, scenario=with_changes(st.scenario, duration_s=duration_s))
                              for st in (plain, timed, unlogged))  # the first duration_s, built as packaged
    owners = leaf_owners(timed.diagram)
    holds = [(h.period(), h.get_input_port().size()) for h in leaves(timed.diagram, ZeroOrderHold)]
    logs = [(s.publish_period_s, lg.get_input_port().size()) for lg in leaves(timed.diagram, VectorLogSink)]
    warm = dataclasses.replace(timed, scenario=with_changes(s, duration_s=min(WARM_UP_S, duration_s)))
    timed_run(warm)  # the first calls (numba's cache loads, first allocations) are not part of a tick
    tick = [(1.0 / s.control_rate_hz, 1)]  # a hold of one entry: the discrete update of every tick
    plant_runs = {"plant": _plant_alone(plain), "holds": _plant_alone(plain, holds=holds) if holds else None,
                  "ticked": _plant_alone(plain, holds=tick) if logs else None,
                  "loggers": _plant_alone(plain, holds=tick, loggers=logs) if logs else None,
                  "chain_0": _plant_alone(plain, chain=("python", 0)),
                  "merged": _plant_alone(plain, merged=build_diagram(s)) if mergeable(plain) else None,
                  **{f"chain_{kind}": _plant_alone(plain, chain=(kind, k)) for kind, k in CHAINS}}
    inside, outside = harness_cost()
    us: dict = {}  # key -> us per tick of each repeat
    calls: dict = {}  # timer key -> calls per tick of each repeat

    def per_tick(wall_s: float, t_stop: float) -> float:
        return wall_s / (t_stop * s.control_rate_hz)

    for _ in range(repeats):
        us.setdefault("total", []).append(per_tick(*timed_run(plain)))
        us.setdefault("unlogged", []).append(per_tick(*timed_run(unlogged)))
        wall, t_stop = timed_run(timed, timer)
        us.setdefault("instrumented", []).append(per_tick(wall, t_stop))
        us.setdefault("harness", []).append(per_tick(sum(timer.calls.values()) * (inside + outside), t_stop))
        for key, seconds in timer.seconds.items():
            own = seconds - timer.calls[key] * inside - timer.child_calls[key] * outside
            us.setdefault(key, []).append(per_tick(own, t_stop))
            calls.setdefault(key, []).append(per_tick(timer.calls[key], t_stop))
        for name, run in plant_runs.items():
            if run is not None:
                us.setdefault(name, []).append(per_tick(run(t_stop), t_stop))
    med = {key: statistics.median(v) * 1e6 for key, v in us.items()}
    rate = {key: statistics.median(v) for key, v in calls.items()}
    systems: dict[str, dict] = {}
    for key in timer.seconds:
        if key == MONITOR:
            continue
        top = owners.get(key)
        name = top.get_name() if top is not None else "(not in the Diagram)"
        row = systems.setdefault(name, {"system": name, "kind": type(top).__name__ if top is not None else "?",
                                        "us": 0.0, "calls_per_tick": 0.0})
        row["us"] += med[key]
        row["calls_per_tick"] += rate[key]
    parts = [{"system": "plant", "kind": "the plant alone", "us": med["plant"], "calls_per_tick": None}]
    parts += sorted(systems.values(), key=lambda r: -r["us"])
    for name, kind, copies, base in (("holds", "ZeroOrderHold", holds, "plant"),
                                     ("loggers", "VectorLogSink", logs, "ticked")):
        parts.append({"system": name, "kind": f"{kind} x{len(copies)}",
                      "us": med[name] - med[base] if copies else 0.0, "calls_per_tick": None})
    parts.append({"system": MONITOR, "kind": "Simulator monitor", "us": med.get(MONITOR, 0.0),
                  "calls_per_tick": rate.get(MONITOR, 0.0)})
    for row in parts:
        row["flagged"] = bool(row["us"] < 0)
    crossing = {kind: (med[f"chain_{kind}"] - med["chain_0"]) / k for kind, k in CHAINS}
    merged_us = {"merged_us": med["merged"]} if "merged" in med else {}
    return account(parts, med["total"], control_rate_hz=s.control_rate_hz, simulated_s=duration_s,
                   crossing_us={**crossing, "blocks": dict(CHAINS)}, **merged_us,
                   repeats=repeats, instrumented_total_us=med["instrumented"], harness_us=med["harness"],
                   harness_per_call_us=(inside + outside) * 1e6, logging_us=med["total"] - med["unlogged"],
                   publish_period_s=s.publish_period_s, untimed=untimed_systems(timed.diagram))


def account(parts: list[dict], total_us: float, **info) -> dict:
    """The breakdown's bookkeeping: rest = total - sum(parts) [us per tick], flagged when below zero; the method's
    error, where `info` has the instrumented total and the harness cost: the instrumented total less the real one
    less the harness cost."""
    rest = total_us - sum(row["us"] for row in parts)
    out = {**info, "parts": parts, "rest_us": rest, "rest_flagged": bool(rest < 0), "total_us": total_us}
    if "instrumented_total_us" in info and "harness_us" in info:
        out["harness_error_us"] = info["instrumented_total_us"] - total_us - info["harness_us"]
    return out
