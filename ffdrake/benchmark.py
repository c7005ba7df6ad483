"""The benchmark of `ffdrake bench`: cost of one evaluation of each block and of the dynamics, the cost of one
control tick through the Drake systems, wall time per simulated second, a robustness campaign on all cores, the
growth with the number of joints, and where each microsecond of a control tick goes (ffdrake.tick_profile). It
prints and returns figures; nothing here is a test (no figure is checked).

Every timing is repeated: `time_call` reports the median, min and max over `repeats` timings (each the mean of
`number` calls, after a warm-up call); the wall times per simulated second are the median over repeated runs.
The machine's load (os.getloadavg) is recorded before and after: the figures are only comparable at a low load.
The README's performance section has the figures of this machine and where the time goes.
"""

from __future__ import annotations

import os
import platform
import statistics
import tempfile
import time
from functools import partial
from pathlib import Path
from typing import Callable

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem, ValueProducer

from ffdrake import controllers as ctl
from ffdrake import dynamics as dy
from ffdrake import layouts, tick_profile
from ffdrake.atomic import write_json
from ffdrake.console import MISSING, quantity, significant
from ffdrake.console import table as table_text
from ffdrake.errors import UsageError
from ffdrake.fast import MODE_DECOUPLING, FastModel
from ffdrake.models import chain_sdf, generated_chain
from ffdrake.plant import add_free_floating_plant, robot_model
from ffdrake.scenario import (build_diagram, initial_state, linear_target, load_scenario, scenario_gains, target_pose,
                              with_changes)
from ffdrake.simulation import set_integrator, simulate
from ffdrake.systems.evaluators import Compiled, workspace_of

SCENARIO = "paper_sec7"
OBSERVER_SCENARIO = "paper_sec7_camera30hz"  # the momentum-aware observer with a 30 Hz camera 50 ms late
# The tumbling target's scenarios, timed in one run with SCENARIO: the target-state input and the tracking laws
# (ffdrake.systems.target), and the same seen by the 30 Hz / 50 ms camera through the observer, with thrusters.
TRACKING_SCENARIOS = ("tumbling_target", "tumbling_target_camera30hz")
CONTROLLERS = ("pd", "decoupling", "fl")
# (label, control rate [Hz], scenario changes). The packaged scenario takes fixed RK3 steps of its 0.5 ms control
# period; continuous control needs the error control (to 1e-8, steps up to 10 ms). The last two: the sampled run
# with error control (the same run, "max_state_difference" in the JSON says how far) and the fixed-step RK2 on the
# control period (cheaper, less accurate near the singularity: see the README).
ERROR_CONTROLLED = {"fixed_step": False, "max_step_s": 0.01}
MODES = (("continuous", 0.0, ERROR_CONTROLLED), ("sampled_2khz", 2000.0, {}),
         ("sampled_2khz_error_controlled", 2000.0, ERROR_CONTROLLED),
         ("sampled_2khz_runge_kutta2", 2000.0, {"integrator": "runge_kutta2"}))
SCALING_JOINTS = (6, 7, 12, 24)
# The scenario families of the per-tick breakdown: the paper's, the observer's, the tumbling target's, the capture's.
BREAKDOWN_SCENARIOS = ("paper_sec7", "paper_sec7_camera30hz", "tumbling_target", "capture_tumbling")
CAMPAIGN_MEMBERS = 20
CAMPAIGN_DURATION_S = 15.0  # s, as `ffdrake montecarlo` (the step response of Fig. 6)


def time_call(fn: Callable[[], object], *, repeats: int, number: int) -> dict[str, float]:
    """Median and spread [us] of `repeats` timings, each the mean of `number` calls (after one warm-up call)."""
    fn()
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        samples.append((time.perf_counter() - t0) / number * 1e6)
    return {"median": statistics.median(samples), "min": min(samples), "max": max(samples), "repeats": repeats,
            "number": number}


def _spread(samples: list[float]) -> dict[str, float]:
    return {"median": statistics.median(samples), "min": min(samples), "max": max(samples), "repeats": len(samples)}


def _paper_point(model: dy.RobotModel, scenario):
    """A state of the paper's scenario (its initial state, in the target frame), with its measurements."""
    x0 = initial_state(scenario, model)
    X_WT = target_pose(scenario, model, x0)
    R_WT = X_WT.rotation().matrix()
    R_TB, p_TB = R_WT.T @ x0.R_WB, R_WT.T @ (x0.p_WB - X_WT.translation())
    kin = model.kinematics(R_TB, p_TB, x0.q, x0.v)
    meas = ctl.Measurements(q=x0.q, qdot=x0.qdot, R_TE=kin.R_RE, p_TE=kin.p_RE, nu_e=dy.ee_jacobian(kin) @ x0.v)
    return x0, X_WT, R_TB, p_TB, meas


def _chain_point(n: int):
    """A generated n-joint chain and a non-singular bent state of it, with its measurements."""
    ffp = add_free_floating_plant(DiagramBuilder(), model_text=chain_sdf(generated_chain(n)))
    model = robot_model(ffp)
    rng = np.random.default_rng(n)
    q = 0.6 * np.sign(np.sin(np.arange(n) + 1.0)) * (np.arange(n) % 2) + 0.05 * rng.normal(size=n)
    v = np.concatenate([0.01 * rng.normal(size=6), 0.02 * rng.normal(size=n)])
    kin = model.kinematics(np.eye(3), np.zeros(3), q, v)
    meas = ctl.Measurements(q=q, qdot=v[6:], R_TE=kin.R_RE, p_TE=kin.p_RE, nu_e=dy.ee_jacobian(kin) @ v)
    return model, meas


# ---------------------------------------------------------------------------------------------------------------
# One evaluation of each block and of the dynamics quantities.


def eval_figures(*, quick: bool) -> tuple[dict, dict]:
    """(fast, reference): cost [us] of one evaluation of each block and of the dynamics quantities, as time_call
    dicts. Fast: the kernels of ffdrake.fast through FastModel; reference: ffdrake.controllers / dynamics."""
    scenario = load_scenario(SCENARIO)
    model = build_diagram(scenario).controller_model
    x0, X_WT, R_TB, p_TB, meas = _paper_point(model, scenario)
    gains = scenario_gains(scenario, model.r)
    fm = FastModel(model)
    h, v_n, nu_b = fm.estimate(meas)
    v = np.concatenate([nu_b, meas.qdot])
    target = linear_target(model, x0, X_WT, gains)
    reps, num = (3, 50) if quick else (9, 2000)
    rnum = 5 if quick else 40

    def fast_fl():  # as the FeedbackLinearizationController's compiled evaluator
        t = fm.measured_terms(meas)
        return ctl.feedback_linearization_from_terms(t["M_N"], t["C_N"], t["Jhat_m"], t["N"][:, 6:], meas, h, v_n,
                                                     gains, target)

    fast = {
        "estimator": time_call(lambda: fm.estimate(meas), repeats=reps, number=num),
        "pd": time_call(lambda: fm.pd_torque(meas, gains), repeats=reps, number=num),
        "decoupling": time_call(lambda: fm.decoupling_torque(meas, h, v_n, gains), repeats=reps, number=num),
        "decoupling_with_estimator": time_call(
            lambda: fm.decoupling_torque(meas, *fm.estimate(meas)[:2], gains), repeats=reps, number=num),
        "fl_with_estimator": time_call(fast_fl, repeats=reps, number=max(num // 4, 10)),
        "camera_ee_state": time_call(lambda: fm.ee_state(R_TB, p_TB, meas.q, v), repeats=reps, number=num),
        "sigma_min": time_call(lambda: fm.sigma_min(meas.q), repeats=reps, number=num),
        "terms_H_S_TNinv_TNinvdot_CN": time_call(lambda: fm.terms(R_TB, p_TB, meas.q, v), repeats=reps, number=num),
    }
    kin = model.kinematics(R_TB, p_TB, meas.q, v)
    t = dy.evaluate(model, R_TB, p_TB, meas.q, v)
    T_N_dot = -t.T_N @ t.T_N_inv_dot @ t.T_N
    ref = {
        "estimator": time_call(lambda: ctl.estimate(model, meas), repeats=reps, number=rnum),
        "pd": time_call(lambda: ctl.pd_torque(model, meas, gains), repeats=reps, number=rnum),
        "decoupling": time_call(lambda: ctl.decoupling_torque(model, meas, h, v_n, gains), repeats=reps,
                                number=rnum),
        "kinematics": time_call(lambda: model.kinematics(R_TB, p_TB, meas.q, v), repeats=reps, number=rnum),
        "H": time_call(lambda: dy.mass_matrix(kin), repeats=reps, number=rnum),
        "S": time_call(lambda: dy.coriolis_matrix(kin), repeats=reps, number=rnum),
        "T_N_inv": time_call(lambda: dy.T_N_inverse(t.T, t.Z, t.H), repeats=reps, number=rnum),
        "T_N_inv_dot": time_call(lambda: dy.T_N_inverse_dot(t.T_N_inv, T_N_dot), repeats=reps, number=rnum),
        "C_N": time_call(lambda: dy.transformed_dynamics(t.H, t.S, t.T_N_inv, t.T_N_inv_dot), repeats=reps,
                         number=rnum),
        "evaluate_all": time_call(lambda: dy.evaluate(model, R_TB, p_TB, meas.q, v), repeats=reps, number=rnum),
    }
    return fast, ref


# ---------------------------------------------------------------------------------------------------------------
# One control tick through the Drake systems.


def tick_figures(*, quick: bool) -> dict:
    """Cost [us] of one control tick through the Diagram of the paper's scenario, per controller: after a change
    of the sampled plant state (the `state_sampler` hold's state, or the plant's continuous state when the torque
    is held), the controller's `tau` (which evaluates the camera, the joint sensors and, for the decoupling
    control, the estimator), less the cost of the state change alone. This is the systems' cost per tick (kernels
    and Python glue), without the plant's integration."""
    reps, num = (3, 20) if quick else (7, 1000)
    out = {}
    for controller in ("pd", "decoupling"):
        st = build_diagram(with_changes(load_scenario(SCENARIO), controller=controller))
        ctx = st.diagram.CreateDefaultContext()
        x = st.x0.copy()
        ctx.SetContinuousState(x)
        systems = {sys.get_name(): sys for sys in st.diagram.GetSystems()}
        sampler = systems.get("state_sampler")
        held = sampler.GetMyMutableContextFromRoot(ctx) if sampler is not None else None
        ctrl = systems["controller"]
        cc = ctrl.GetMyContextFromRoot(ctx)
        tau = ctrl.GetOutputPort("tau")
        flip = [0]

        def change():
            flip[0] ^= 1
            x[8] = st.x0[8] + 1e-9 * flip[0]
            if held is not None:
                held.SetDiscreteState(0, x)
            else:
                ctx.SetContinuousState(x)

        base = time_call(change, repeats=reps, number=num)
        both = time_call(lambda: (change(), tau.Eval(cc)), repeats=reps, number=num)
        out[controller] = {"median": both["median"] - base["median"], "with_state_change": both,
                           "state_change": base, "sampled": "state" if held is not None else "torque"}
    return out


# ---------------------------------------------------------------------------------------------------------------
# Wall time per simulated second.


def plant_floor(*, duration_s: float, repeats: int) -> dict:
    """Wall time [s] per simulated second of the plant alone (continuous MultibodyPlant, the scenario's
    integrator and accuracy) behind a 2 kHz zero-order hold of constant torques: the floor of the simulations."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.primitives import ConstantVectorSource, ZeroOrderHold
    s = load_scenario(SCENARIO)
    x0 = build_diagram(s).x0
    samples = []
    for _ in range(repeats):
        b = DiagramBuilder()
        ffp = add_free_floating_plant(b, s.model, ee_frame=s.ee_frame)
        src = b.AddSystem(ConstantVectorSource(np.zeros(ffp.n)))
        zoh = b.AddSystem(ZeroOrderHold(1.0 / 2000.0, ffp.n))
        b.Connect(src.get_output_port(), zoh.get_input_port())
        b.Connect(zoh.get_output_port(), ffp.plant.get_actuation_input_port())
        sim = Simulator(b.Build())
        ffp.plant.SetPositionsAndVelocities(ffp.plant.GetMyMutableContextFromRoot(sim.get_mutable_context()), x0)
        set_integrator(sim, s)
        sim.Initialize()
        t0 = time.perf_counter()
        sim.AdvanceTo(duration_s)
        samples.append((time.perf_counter() - t0) / duration_s)
    return _spread(samples)


def wall_figures(*, quick: bool) -> tuple[dict, dict]:
    """(medians, details): wall time [s] per simulated second of the paper's scenario (the whole `simulate` call,
    setup included), per controller and mode (MODES); details with the spread, the simulated time of each run (a
    run that leaves Q earlier counts its own simulated time) and, for the other sampled modes, the largest
    difference of their logged states from the packaged run's."""
    duration, repeats = (0.2, 1) if quick else (5.0, 3)
    base = load_scenario(SCENARIO)
    simulate(with_changes(base, duration_s=0.01), progress=False)  # warm-up (numba cache load)
    medians: dict[str, dict] = {}
    details: dict[str, dict] = {}
    for controller in CONTROLLERS:
        medians[controller], details[controller] = {}, {}
        states = {}
        for label, rate, changes in MODES:
            s = with_changes(base, controller=controller, control_rate_hz=rate, duration_s=duration, **changes)
            samples, simulated = [], []
            for _ in range(repeats):
                t0 = time.perf_counter()
                tr = simulate(s, progress=False)
                wall = time.perf_counter() - t0
                samples.append(wall / tr.t_stop)
                simulated.append(tr.t_stop)
            states[label] = tr.state
            d = _spread(samples)
            d.update(simulated_s=min(simulated), faster_than_real_time=1.0 / d["median"])
            if rate and changes:
                ref = states["sampled_2khz"]
                k = min(len(ref), len(tr.state))
                d["max_state_difference"] = float(np.abs(tr.state[:k] - ref[:k]).max())
            medians[controller][label] = d["median"]
            details[controller][label] = d
    return medians, details


def observer_figures(*, quick: bool) -> dict:
    """Wall time [s] per simulated second of the observer's scenario (OBSERVER_SCENARIO: encoders at 2 kHz, the
    camera at 30 Hz 50 ms late, the observer re-propagating its history at each frame), per controller of the
    comparison (decoupling, PD): median and spread of `repeats` runs."""
    duration, repeats = (0.2, 1) if quick else (3.0, 3)
    base = load_scenario(OBSERVER_SCENARIO)
    simulate(with_changes(base, duration_s=0.01), progress=False)  # warm-up (numba cache load)
    out = {}
    for controller in ("decoupling", "pd"):
        s = with_changes(base, controller=controller, duration_s=duration)
        samples = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            tr = simulate(s, progress=False)
            samples.append((time.perf_counter() - t0) / tr.t_stop)
        out[controller] = _spread(samples)
    return out


def tracking_figures(*, quick: bool) -> dict:
    """Wall time [s] per simulated second of the tumbling target's scenarios (TRACKING_SCENARIOS) and of the
    paper's decoupling scenario (SCENARIO, packaged) in the same run, alternating: median and spread of `repeats`
    runs of each (the whole `simulate` call, setup included), and each one's ratio to the paper's."""
    duration, repeats = (0.2, 1) if quick else (3.0, 3)
    runs = {name: with_changes(load_scenario(name), duration_s=duration) for name in (SCENARIO,) + TRACKING_SCENARIOS}
    for s in runs.values():
        simulate(with_changes(s, duration_s=0.01), progress=False)  # warm-up (numba cache load)
    samples: dict[str, list[float]] = {name: [] for name in runs}
    for _ in range(repeats):
        for name, s in runs.items():
            t0 = time.perf_counter()
            tr = simulate(s, progress=False)
            samples[name].append((time.perf_counter() - t0) / tr.t_stop)
    out: dict = {name: _spread(v) for name, v in samples.items()}
    for name in TRACKING_SCENARIOS:
        out[name]["over_paper"] = out[name]["median"] / out[SCENARIO]["median"]
    return out


# ---------------------------------------------------------------------------------------------------------------
# The packed systems against a plain LeafSystem.


class PlainDecouplingController(LeafSystem):
    """MomentumDecouplingController as one plain LeafSystem: its named input ports, one cache entry (the packed
    input and the law's outputs, computed by the same compiled evaluator) that the named output ports read. What a
    Drake user expects to read; measured against the packed Diagram (a Python block between two Selectors) by
    `packed_vs_plain`. `workspace` as MomentumDecouplingController's (the estimator's, given by the law stage)."""

    def __init__(self, model: dy.RobotModel, gains: ctl.Gains, *, workspace: FastModel | None = None):
        super().__init__()
        gains.check(model.r)
        n, r = model.n, model.r
        inputs, outputs = layouts.law_inputs(n, r), layouts.law_outputs(n, r)
        self._ports = [(self.DeclareVectorInputPort(name, size), slice(k, k + size)) for name, k, size in inputs]
        self._u, self._y = slice(0, inputs.size), slice(inputs.size, inputs.size + outputs.size)
        self._evaluate = Compiled(MODE_DECOUPLING, workspace_of(model, workspace), inputs, outputs, K=gains.K,
                                  D=gains.D, Dn=gains.D_n)
        value = AbstractValue.Make(BasicVector(inputs.size + outputs.size))
        self._cache = self.DeclareCacheEntry("[u; y]", ValueProducer(allocate=value.Clone, calc=self._calc),
                                             {self.all_input_ports_ticket()})
        for name, k, size in outputs:
            self.DeclareVectorOutputPort(name, size, partial(self._output, slice(inputs.size + k,
                                                                                 inputs.size + k + size)),
                                         prerequisites_of_calc={self._cache.ticket()})

    def _calc(self, context, value):
        x = value.get_mutable_value().get_mutable_value()
        u = x[self._u]
        for port, sl in self._ports:
            u[sl] = port.Eval(context)
        self._evaluate(u, x[self._y])

    def _output(self, part: slice, context, output):
        output.get_mutable_value()[:] = self._cache.Eval(context).get_value()[part]


def packed_vs_plain(*, quick: bool) -> dict:
    """Wall time [s] per simulated second of the paper's scenario (decoupling, its packaged 2 kHz sampled loop)
    with the packed MomentumDecouplingController and with PlainDecouplingController, alternating in one process,
    and whether their traces are the same."""
    from unittest import mock

    from ffdrake.scenario import stages
    duration, repeats = (0.5, 3) if quick else (5.0, 5)
    s = with_changes(load_scenario(SCENARIO), duration_s=duration)
    samples: dict[str, list[float]] = {"packed": [], "plain": []}
    states = {}
    for _ in range(repeats):
        for label in ("packed", "plain"):
            cls = PlainDecouplingController if label == "plain" else stages.MomentumDecouplingController
            with mock.patch.object(stages, "MomentumDecouplingController", cls):  # the law stage's class
                st = build_diagram(s)
            t0 = time.perf_counter()
            tr = simulate(s, setup=st, progress=False)
            samples[label].append((time.perf_counter() - t0) / tr.t_stop)
            states[label] = tr.state
    out = {label: _spread(v) for label, v in samples.items()}
    out["plain_over_packed"] = out["plain"]["median"] / out["packed"]["median"]
    out["same_traces"] = bool(np.array_equal(states["packed"], states["plain"]))
    return out


# ---------------------------------------------------------------------------------------------------------------
# Where the time of a control tick goes.


def breakdown_figures(*, quick: bool, scenarios=BREAKDOWN_SCENARIOS) -> dict:
    """Per scenario of `scenarios`: tick_profile.breakdown over its first second (0.05 s quick), medians of 3
    alternating repeats (1 quick), with the load average when it ended."""
    duration, repeats = (0.05, 1) if quick else (1.0, 3)
    return {name: {**tick_profile.breakdown(load_scenario(name), duration_s=duration, repeats=repeats),
                   "load_average": list(os.getloadavg())} for name in scenarios}


def breakdown_rows(b: dict) -> list[list[str]]:
    """One scenario's breakdown as table rows: system, kind, us per tick, share of the total; then the rest and
    the total. A flagged figure (below zero: noise) is marked (!)."""
    total = b["total_us"]

    def share(x: float) -> str:
        return quantity(100.0 * x / total, "%") if total > 0 else MISSING

    rows = [[r["system"] + (" (!)" if r["flagged"] else ""), r["kind"], quantity(r["us"], "us"), share(r["us"])]
            for r in b["parts"]]
    rows.append(["rest" + (" (!)" if b["rest_flagged"] else ""), "Drake's stepping, C++ systems, Python crossings",
                 quantity(b["rest_us"], "us"), share(b["rest_us"])])
    rows.append(["total", "the real run", quantity(total, "us"), share(total)])
    return rows


def breakdown_untimed(b: dict) -> str:
    """The line under a breakdown table: the C++ systems whose cost is in the rest, what one Python system and one
    Selector cost per tick beside the plant (crossing_us, where the breakdown has it) and the tick's blocks merged
    into one Python system (merged_us, where it has it)."""
    listed = ", ".join(f"{k} x{v}" for k, v in b["untimed"].items()) or "none"
    c = b.get("crossing_us")
    blocks = "" if c is None else (
        f"; beside the plant alone, a Python system that only copies its input costs {quantity(c['python'], 'us')}"
        f" per tick and a Selector {quantity(c['selector'], 'us')} (chains of {c['blocks']['python']} and "
        f"{c['blocks']['selector']})")
    merged = "" if "merged_us" not in b else (
        f"; the plant driven by one Python system that runs the camera's, the estimator's and the law's blocks in "
        f"one call (tick_profile.MergedBlocks, with the hold and nothing else) costs "
        f"{quantity(b['merged_us'], 'us')} per tick, {significant(b['merged_us'] / plant_us(b))}x the plant alone")
    return f"C++ systems in the rest: {listed}{blocks}{merged}"


def plant_us(b: dict) -> float:
    """A breakdown's `plant` part [us per tick]."""
    return next(row["us"] for row in b["parts"] if row["system"] == "plant")


def breakdown_title(name: str, b: dict) -> str:
    """A breakdown table's title: the scenario, the run, the load and the method's error."""
    return (f"{name}: one control tick ({significant(b['control_rate_hz'])} Hz, the first "
            f"{quantity(b['simulated_s'], 's')}, median of {b['repeats']}, load "
            f"{significant(b['load_average'][0])}); timing harness {quantity(b['harness_us'], 'us')} per tick, "
            f"error {quantity(b['harness_error_us'], 'us')}; all logging (loggers and what only they read) "
            f"{quantity(b['logging_us'], 'us')} at {quantity(b['publish_period_s'], 's')}")


def breakdown_markdown(bench: dict) -> str:
    """The breakdown of a bench JSON as Markdown tables, one per scenario (docs/performance.md), or a note that
    says how to measure it where the JSON has none."""
    if "breakdown" not in bench:
        return ("```{note}\nThe committed bench has no per-tick breakdown yet: `python scripts/docs_results.py "
                "bench` measures it.\n```\n")
    out = []
    for name, b in bench["breakdown"].items():
        lines = [f"**{breakdown_title(name, b)}**", "", "| system | kind | per tick | share |", "|---|---|--:|--:|"]
        lines += [f"| {' | '.join(row)} |" for row in breakdown_rows(b)]
        out.append("\n".join(lines + ["", breakdown_untimed(b) + "."]) + "\n")
    return "\n".join(out)


# ---------------------------------------------------------------------------------------------------------------
# The figures the bench is held to.

# (figure, what it is, bound, kind): each figure of `goal_figures`, at most `bound`; kind "required" or "target".
_PAPER_GOAL = "the paper's scenario at 2 kHz over the plant alone (wall s per simulated s)"
_EVAL_GOAL = "one evaluation of the estimator and the decoupling law [us]"
GOALS = (
    ("paper_over_plant", _PAPER_GOAL, 2.0, "required"),
    ("eval_us", _EVAL_GOAL, 20.0, "required"),
    ("paper_over_plant", _PAPER_GOAL, 1.5, "target"),
    ("observer_over_plant", f"{OBSERVER_SCENARIO}: one tick over its plant alone's (breakdown)", 2.5, "target"),
    ("tumbling_over_plant", "tumbling_target: one tick over its plant alone's (breakdown)", 2.5, "target"),
    ("capture_over_plant", "capture_tumbling: one tick over its plant alone's (breakdown)", 2.5, "target"),
    ("eval_us", _EVAL_GOAL, 15.0, "target"),
    ("campaign_20_s", f"a {CAMPAIGN_MEMBERS}-member campaign of {CAMPAIGN_DURATION_S:g} s on all cores [s]", 30.0,
     "target"),
)
_GOAL_SCENARIOS = {"observer_over_plant": OBSERVER_SCENARIO, "tumbling_over_plant": "tumbling_target",
                   "capture_over_plant": "capture_tumbling"}


def goal_figures(bench: dict) -> dict[str, float | None]:
    """GOALS' figures from a bench JSON (None where its section is missing): the paper's decoupling run at 2 kHz
    over the plant floor of the same run (wall_per_sim_s, plant_floor_per_sim_s), `decoupling_with_estimator`,
    each scenario's breakdown total over its `plant` part, and campaign_20_s."""
    out: dict[str, float | None] = {"paper_over_plant": None, "eval_us": None, "campaign_20_s": None}
    wall, floor = bench.get("wall_per_sim_s", {}).get("decoupling", {}), bench.get("plant_floor_per_sim_s")
    if "sampled_2khz" in wall and floor:
        out["paper_over_plant"] = wall["sampled_2khz"] / floor["median"]
    out["eval_us"] = bench.get("eval_us", {}).get("decoupling_with_estimator")
    for key, name in _GOAL_SCENARIOS.items():
        b = bench.get("breakdown", {}).get(name)
        plant = None if b is None else next((r["us"] for r in b["parts"] if r["system"] == "plant"), None)
        out[key] = None if not plant else b["total_us"] / plant
    out["campaign_20_s"] = bench.get("campaign_20_s")
    return out


def goal_rows(bench: dict) -> list[list[str]]:
    """GOALS as table rows: kind, what, bound, measured, met (yes / no / - where not measured)."""
    figures = goal_figures(bench)
    rows = []
    for key, what, bound, kind in GOALS:
        x = figures[key]
        rows.append([kind, what, significant(bound), MISSING if x is None else significant(x),
                     MISSING if x is None else ("yes" if x <= bound else "no")])
    return rows


def goals_markdown(bench: dict) -> str:
    """GOALS against a bench JSON as a Markdown table (docs/performance.md)."""
    lines = ["| kind | figure | at most | measured | met |", "|---|---|--:|--:|:-:|"]
    return "\n".join(lines + [f"| {' | '.join(row)} |" for row in goal_rows(bench)]) + "\n"


# ---------------------------------------------------------------------------------------------------------------
# Growth with the number of joints.


def scaling_figures(*, quick: bool, joints=SCALING_JOINTS) -> dict:
    """Median cost [us] of one decoupling evaluation with the estimator (fast) and of the reference decoupling law,
    per number of joints (generated chains), and the exponents of a log-log fit."""
    reps, num = (3, 20) if quick else (7, 500)
    fast, ref, spread = {}, {}, {}
    for n in joints:
        model, meas = _chain_point(n)
        fm = FastModel(model)
        gains = ctl.Gains.diagonal(165, 20, 175, 20, 40, model.r)
        f = time_call(lambda: fm.decoupling_torque(meas, *fm.estimate(meas)[:2], gains), repeats=reps, number=num)
        h, v_n, _ = ctl.estimate(model, meas)
        r = time_call(lambda: ctl.decoupling_torque(model, meas, h, v_n, gains), repeats=reps,
                      number=3 if quick else 20)
        fast[str(n)], ref[str(n)], spread[str(n)] = f["median"], r["median"], {"fast": f, "reference": r}
    ns = np.log(np.array(joints, dtype=float))

    def exponent(d):
        return float(np.polyfit(ns, np.log([d[str(n)] for n in joints]), 1)[0])

    return {"fast": fast, "reference": ref, "spread": spread, "exponent_fast": exponent(fast),
            "exponent_reference": exponent(ref),
            "exponent_fast_12_24": float(np.log(fast["24"] / fast["12"]) / np.log(2.0))
            if {"12", "24"} <= set(fast) else None}


# ---------------------------------------------------------------------------------------------------------------
# A robustness campaign on all cores.


def campaign_figure(*, quick: bool) -> dict:
    """Wall time [s] of a robustness campaign of the paper's scenario on all cores (20 members, 15 s each, plus
    the nominal response): ffdrake.campaign.runner.run_campaign on its process pool, pool start-up included."""
    from ffdrake.campaign.executors import process_pool
    from ffdrake.campaign.runner import run_campaign
    n, duration = (2, 0.2) if quick else (CAMPAIGN_MEMBERS, CAMPAIGN_DURATION_S)
    workers = os.cpu_count() or 1
    scenario = with_changes(load_scenario(SCENARIO), duration_s=duration)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        executor = process_pool(workers)
        try:
            summary = run_campaign(scenario, Path(tmp) / "campaign", n=n, executor=executor, progress=False,
                                   plot=False)
        finally:
            executor.shutdown(wait=True)
        wall = time.perf_counter() - t0
    return {"members": n, "duration_s": duration, "workers": workers,
            "method": f"ffdrake.campaign.runner.run_campaign: the nominal response and {n} perturbed-model members "
                      f"on a process pool of {workers} workers (pool start-up included)",
            "wall_s": wall, "failed": summary.get("failed"), "worst_deviation_mm": summary.get("worst_deviation_mm"),
            "member_wall_s_total": summary.get("member_wall_s_total")}


# ---------------------------------------------------------------------------------------------------------------


def _versions() -> dict:
    from importlib.metadata import version
    return {"python": platform.python_version(), "numpy": np.__version__, "numba": version("numba"),
            "drake": version("drake")}


# The sections of `run`, in order (`only` selects some).
SECTIONS = ("eval", "tick", "wall", "observer", "tracking", "packed_vs_plain", "scaling", "campaign", "breakdown")


def run(*, quick: bool = False, log: Callable[[str], None] | None = None, only=None, peer: str | None = None) -> dict:
    """All figures, as the JSON of `ffdrake bench` (`log` reports progress); `only`: the SECTIONS to run (all by
    default); `peer` ("pinocchio"): the decoupling law written with a peer's terms, timed beside the compiled law
    (`peer_figures`). Raises UsageError for an unknown section."""
    say = log or (lambda msg: None)
    chosen = set(SECTIONS if only is None else only)
    if chosen - set(SECTIONS):
        raise UsageError(f"unknown bench section(s) {sorted(chosen - set(SECTIONS))}: give some of {list(SECTIONS)}.")
    t_start = time.perf_counter()
    result: dict = {
        "machine": {"cpus": os.cpu_count(), "processor": platform.processor() or platform.machine(),
                    "load_average_before": list(os.getloadavg()), **_versions()},
        "quick": quick, "sections": [k for k in SECTIONS if k in chosen],
    }
    if "eval" in chosen:
        say("one evaluation of each block ...")
        fast, ref = eval_figures(quick=quick)
        result["eval_us"] = {k: v["median"] for k, v in fast.items()}
        result["eval_us_spread"] = fast
        result["eval_us_reference"] = {k: v["median"] for k, v in ref.items()}
        result["eval_us_reference_spread"] = ref
    if "tick" in chosen:
        say("one control tick through the systems ...")
        result["tick_us"] = tick_figures(quick=quick)
    if "wall" in chosen:
        say("wall time per simulated second ...")
        result["wall_per_sim_s"], result["wall_per_sim_s_spread"] = wall_figures(quick=quick)
        result["plant_floor_per_sim_s"] = plant_floor(duration_s=0.2 if quick else 3.0, repeats=1 if quick else 3)
    if "observer" in chosen:
        say("the observer's scenario ...")
        result["observer_per_sim_s"] = observer_figures(quick=quick)
    if "tracking" in chosen:
        say("the tumbling target's scenarios ...")
        result["tracking_per_sim_s"] = tracking_figures(quick=quick)
    if "packed_vs_plain" in chosen:
        say("packed systems against a plain LeafSystem ...")
        result["packed_vs_plain"] = packed_vs_plain(quick=quick)
    if "scaling" in chosen:
        say("scaling with the number of joints ...")
        sc = scaling_figures(quick=quick)
        result["scaling_us"] = sc["fast"]
        result["scaling"] = sc
    if "campaign" in chosen:
        say("robustness campaign on all cores ...")
        result["campaign"] = campaign_figure(quick=quick)
        result["campaign_20_s"] = result["campaign"]["wall_s"]
    if "breakdown" in chosen:
        say("where the time of a control tick goes ...")
        result["breakdown"] = breakdown_figures(quick=quick)
    if peer is not None:
        say(f"the decoupling law with {peer}'s terms ...")
        result["peer"] = {"name": peer, **peer_figures(quick=quick)}
    result["machine"]["load_average_after"] = list(os.getloadavg())
    result["bench_wall_s"] = time.perf_counter() - t_start
    return result


def peer_figures(*, quick: bool) -> dict:
    """The decoupling law with Pinocchio's terms and numpy (ffdrake.pinocchio_peer), timed in one call with the
    compiled law at the paper's initial state, and how far Pinocchio's C and ffdrake's S differ there."""
    from ffdrake.pinocchio_peer import PinocchioPeer, coriolis_difference, time_peer
    scenario = load_scenario(SCENARIO)
    model = build_diagram(scenario).controller_model
    meas = _paper_point(model, scenario)[-1]
    gains = scenario_gains(scenario, model.r)
    peer, fm = PinocchioPeer(model), FastModel(model)
    h, v_n, _ = fm.estimate(meas)
    reps, num = (3, 20) if quick else (9, 500)
    out = time_peer(peer, fm, meas, h, v_n, gains, timer=time_call, repeats=reps, number=num)
    out["coriolis_difference"] = coriolis_difference(peer, meas, h, v_n, gains)
    return out


def write(path: Path, result: dict) -> None:
    """The figures as strict JSON in `path`, written atomically (ffdrake.atomic: a non-finite figure is null)."""
    write_json(path, result, indent=2)


def _spread_text(d: dict, unit: str) -> str:
    """A median with its unit and the spread: "0.52 s/s (0.51-0.53)"."""
    return f"{quantity(d['median'], unit)} ({significant(d['min'])}-{significant(d['max'])})"


def table(result: dict) -> str:
    """The figures as plain-text tables, one per section the result holds, each under its title (console.table:
    3 significant figures, units)."""
    m = result["machine"]
    parts = [f"ffdrake bench{' --quick' if result.get('quick') else ''}: {m['cpus']} CPUs, load average "
             f"{significant(m['load_average_before'][0])} -> {significant(m['load_average_after'][0])}"]
    if "eval_us" in result:
        ref, spread = result["eval_us_reference"], result["eval_us_spread"]
        rows = [[k, _spread_text(spread[k], "us"), quantity(ref.get(k.replace("_with_estimator", "")), "us")]
                for k in result["eval_us"]]
        rows += [[f"reference {k}", MISSING, quantity(ref[k], "us")]
                 for k in ("kinematics", "H", "S", "T_N_inv", "T_N_inv_dot", "C_N", "evaluate_all")]
        parts.append("one evaluation, median (min-max)\n" + table_text(["block", "fast", "reference"], rows))
    if "tick_us" in result:
        parts.append("one control tick through the systems\n" + table_text(
            ["controller", "tick"], [[c, quantity(d["median"], "us")] for c, d in result["tick_us"].items()]))
    if "wall_per_sim_s" in result:
        labels = [label for label, _, _ in MODES]
        sp = result["wall_per_sim_s_spread"]
        rows = [[c] + [_spread_text(sp[c][k], "s/s") for k in labels] for c in result["wall_per_sim_s"]]
        rows.append(["plant alone (2 kHz hold)", _spread_text(result["plant_floor_per_sim_s"], "s/s")]
                    + [MISSING] * (len(labels) - 1))
        parts.append("wall time per simulated second, median (min-max)\n" + table_text(["controller"] + labels,
                                                                                         rows))
    if "observer_per_sim_s" in result:
        parts.append("the observer (camera 30 Hz, 50 ms late), wall time per simulated second, median (min-max)\n"
                     + table_text(["controller", "wall time"],
                                  [[c, _spread_text(d, "s/s")] for c, d in result["observer_per_sim_s"].items()]))
    if "tracking_per_sim_s" in result:
        parts.append("tumbling target, wall time per simulated second, median (min-max)\n" + table_text(
            ["scenario", "wall time", "over the paper's"],
            [[name, _spread_text(d, "s/s"), significant(d.get("over_paper"))]
             for name, d in result["tracking_per_sim_s"].items()]))
    if "packed_vs_plain" in result:
        pp = result["packed_vs_plain"]
        parts.append(f"decoupling at 2 kHz, packed Diagram against a plain LeafSystem (same traces: "
                     f"{significant(pp['same_traces'])})\n" + table_text(
                         ["controller system", "wall time", "over packed"],
                         [["packed Diagram", _spread_text(pp["packed"], "s/s"), MISSING],
                          ["plain LeafSystem", _spread_text(pp["plain"], "s/s"),
                           significant(pp["plain_over_packed"])]]))
    if "scaling" in result:
        sc = result["scaling"]
        parts.append(f"decoupling + estimator against the joints (growth exponent, log-log fit: fast "
                     f"{significant(sc['exponent_fast'])}, reference {significant(sc['exponent_reference'])})\n"
                     + table_text(["joints", "fast", "reference"],
                                  [[n, quantity(v, "us"), quantity(sc["reference"][n], "us")]
                                   for n, v in sc["fast"].items()]))
    if "campaign" in result:
        c = result["campaign"]
        parts.append(f"campaign: {c['members']} members x {quantity(c['duration_s'], 's')} on {c['workers']} "
                     f"workers: {quantity(c['wall_s'], 's')}\n  ({c['method']})")
    for name, b in result.get("breakdown", {}).items():
        parts.append(breakdown_title(name, b) + "\n" + table_text(["system", "kind", "per tick", "share"],
                                                                  breakdown_rows(b)) + "\n" + breakdown_untimed(b))
    if any(x is not None for x in goal_figures(result).values()):
        parts.append("against the goals\n" + table_text(["kind", "figure", "at most", "measured", "met"],
                                                           goal_rows(result)))
    if "peer" in result:
        p, cd = result["peer"], result["peer"]["coriolis_difference"]
        rows = [[k, _spread_text(u, "us"), significant(p["over_fast"].get(k))] for k, u in p["us"].items()]
        parts.append(f"the decoupling law: the {p['name']} peer against ffdrake's compiled law, median (min-max); "
                     f"|C_peer - S| / |S| = {significant(cd['C_rel'])}, torque {significant(cd['tau_rel'])}\n"
                     + table_text(["evaluation", "time", "over compiled"], rows))
    return "\n\n".join(parts)
