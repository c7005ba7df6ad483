"""`ffdrake bench --quick` runs and writes valid JSON with the documented keys (a benchmark: no timed assertion);
the per-tick breakdown's harness (ffdrake.tick_profile) and bookkeeping on short runs."""

import json
import math
import time

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource, Selector

from ffdrake import benchmark, tick_profile
from ffdrake.cli import main
from ffdrake.errors import UsageError
from ffdrake.plant import add_free_floating_plant
from ffdrake.scenario import build_diagram, load_scenario, with_changes
from ffdrake.simulation import set_integrator, simulate


def _has_python_leaf(system) -> bool:
    inside = tick_profile.leaves(system, LeafSystem) if isinstance(system, Diagram) else [system]
    return any(not type(leaf).__module__.startswith("pydrake") for leaf in inside)


def _positive(x) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x) and x > 0


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_bench_quick_writes_json_with_the_keys(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert main(["bench", "--quick", "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result["quick"] is True
    for block in ("estimator", "pd", "decoupling", "decoupling_with_estimator", "terms_H_S_TNinv_TNinvdot_CN"):
        assert _positive(result["eval_us"][block]), block
        spread = result["eval_us_spread"][block]
        assert spread["min"] <= spread["median"] <= spread["max"] and spread["repeats"] >= 3
    for quantity in ("H", "S", "T_N_inv", "T_N_inv_dot", "C_N", "estimator", "pd", "decoupling"):
        assert _positive(result["eval_us_reference"][quantity]), quantity
    for controller in ("pd", "decoupling"):
        for mode in ("continuous", "sampled_2khz"):
            assert _positive(result["wall_per_sim_s"][controller][mode]), (controller, mode)
            assert result["wall_per_sim_s_spread"][controller][mode]["simulated_s"] > 0
        assert isinstance(result["tick_us"][controller]["median"], float)
    assert _positive(result["campaign_20_s"]) and result["campaign"]["method"]
    assert set(result["scaling_us"]) == {"6", "7", "12", "24"}
    assert all(_positive(v) for v in result["scaling_us"].values())
    assert math.isfinite(result["scaling"]["exponent_fast"])
    assert _positive(result["plant_floor_per_sim_s"]["median"])
    assert all(_positive(result["observer_per_sim_s"][c]["median"]) for c in ("decoupling", "pd"))
    tracking = result["tracking_per_sim_s"]
    assert _positive(tracking[benchmark.SCENARIO]["median"])
    for name in benchmark.TRACKING_SCENARIOS:  # timed against the paper's
        assert _positive(tracking[name]["over_paper"]), name
    assert set(result["breakdown"]) == set(benchmark.BREAKDOWN_SCENARIOS)
    for name, b in result["breakdown"].items():
        assert _positive(b["total_us"]) and b["parts"][0]["system"] == "plant", name
    printed = capsys.readouterr().out
    assert "wall time per simulated second" in printed and str(out) in printed
    assert all(f"{name}: one control tick" in printed for name in benchmark.BREAKDOWN_SCENARIOS)


def test_bench_refuses_an_unknown_section_and_writes_strict_json(tmp_path):
    with pytest.raises(UsageError, match="unknown bench section"):
        benchmark.run(only=["tracking", "no_such_section"])
    out = tmp_path / "bench.json"
    benchmark.write(out, {"figure": float("nan"), "ok": 1.5})
    assert json.loads(out.read_text()) == {"figure": None, "ok": 1.5}


def test_the_timer_keeps_each_callbacks_own_time():
    # outer sleeps 20 ms and calls inner, which sleeps 40 ms: outer's own time leaves inner's out. Tolerances: a
    # sleep lasts at least its time and, on a loaded machine, up to ~15 ms more.
    timer = tick_profile.Timer()
    inner = timer.wrap("inner", lambda: time.sleep(0.04))
    outer = timer.wrap("outer", lambda: (time.sleep(0.02), inner()))
    outer()
    assert timer.calls == {"inner": 1, "outer": 1} and timer.child_calls == {"inner": 0, "outer": 1}
    assert 0.04 <= timer.seconds["inner"] < 0.055
    assert 0.02 <= timer.seconds["outer"] < 0.035


def test_account_makes_parts_and_rest_the_total_and_flags_what_is_below_zero():
    ok = tick_profile.account([{"us": 3.0}, {"us": 1.5}], 10.0, instrumented_total_us=11.0, harness_us=0.5)
    assert ok["rest_us"] == 5.5 and not ok["rest_flagged"] and ok["harness_error_us"] == 0.5
    assert tick_profile.account([{"us": 8.0}, {"us": 3.0}], 10.0)["rest_flagged"]


def test_a_timed_diagram_runs_the_same_as_the_real_one():
    # the harness wraps the callbacks without changing them: the same traces, bit for bit
    s = with_changes(load_scenario("paper_sec7"), duration_s=0.01)
    timer = tick_profile.Timer()
    with tick_profile.instrumented(timer):
        timed = build_diagram(s)
    real = simulate(s, progress=False)
    again = simulate(s, setup=timed, progress=False)
    assert np.array_equal(real.state, again.state) and np.array_equal(real.signals["tau"], again.signals["tau"])
    assert timer.calls and all(n > 0 for n in timer.calls.values() if n)


def test_breakdown_bookkeeping_on_a_short_run():
    # 20 ticks of the paper's scenario, once: parts + rest = total (to rounding), every part >= 0 or flagged, the
    # systems named are the Diagram's, and every Python system of the Diagram is timed.
    s = load_scenario("paper_sec7")
    b = tick_profile.breakdown(s, duration_s=0.01, repeats=1)
    assert math.isclose(sum(r["us"] for r in b["parts"]) + b["rest_us"], b["total_us"], rel_tol=1e-12)
    assert all(r["us"] >= 0 or r["flagged"] for r in b["parts"]) and (b["rest_us"] >= 0 or b["rest_flagged"])
    assert _positive(b["total_us"]) and _positive(b["parts"][0]["us"])  # the plant alone
    diagram = build_diagram(s).diagram
    names = {system.get_name() for system in diagram.GetSystems()}
    python = {system.get_name() for system in diagram.GetSystems() if _has_python_leaf(system)}
    timed = {r["system"] for r in b["parts"][1:] if r["calls_per_tick"] is not None and r["system"] != "stop monitor"}
    assert timed <= names and timed == python and "joint_sensors" not in timed  # exact sensors: one Selector
    rows = {r["system"]: r for r in b["parts"]}
    # the state is held at the ticks: the controller computes its torque once per tick (the integrator's stages
    # read the cached value); the last tick at t = duration adds one call at most (1/20)
    assert 1.0 <= rows["controller"]["calls_per_tick"] <= 1.0 + 1 / 20
    assert rows["holds"]["kind"] == "ZeroOrderHold x1" and rows["loggers"]["kind"] == "VectorLogSink x5"
    assert b["untimed"] == {"Selector": sum(1 for system in tick_profile.leaves(diagram, Selector))}
    assert set(b["crossing_us"]) == {"python", "selector", "blocks"} and b["crossing_us"]["blocks"]["python"] > 0
    assert all(math.isfinite(b["crossing_us"][kind]) for kind in ("python", "selector"))
    assert _positive(b["merged_us"])
    with pytest.raises(ValueError, match="no control ticks"):
        tick_profile.breakdown(with_changes(s, control_rate_hz=0.0), duration_s=0.01, repeats=1)


def _plant_state_after(s, duration_s: float, chain=None) -> np.ndarray:
    """The paper's robot alone from its initial state after duration_s, at zero torque from a constant source or
    through tick_profile's copy chain."""
    b = DiagramBuilder()
    ffp = add_free_floating_plant(b, s.model, ee_frame=s.ee_frame)
    n = ffp.plant.get_actuation_input_port().size()
    torque = (b.AddSystem(ConstantVectorSource(np.zeros(n))).get_output_port() if chain is None else
              tick_profile._copy_chain(b, ffp, 1.0 / s.control_rate_hz, chain))
    b.Connect(torque, ffp.plant.get_actuation_input_port())
    sim = Simulator(b.Build())
    context = ffp.plant.GetMyMutableContextFromRoot(sim.get_mutable_context())
    ffp.set_robot_state(context, build_diagram(s).x0)
    set_integrator(sim, s)
    sim.AdvanceTo(duration_s)
    return ffp.plant.GetPositionsAndVelocities(context)


def test_the_copy_chain_drives_the_plant_at_zero_torque_and_each_block_runs_once_a_tick(monkeypatch):
    # crossing_us times blocks that a tick evaluates once each (as a tick's systems) and that change nothing: the
    # plant moves as at a constant zero torque (to rounding: the held run's steps end at the ticks' times, the
    # other's at sums of steps), and each CopyBlock copies once per tick (the 20 ticks from 0 to 9.5 ms)
    s = load_scenario("paper_sec7")
    calls = []
    copy = tick_profile.CopyBlock._calc_y

    def counted(self, context, output):
        calls.append(context.get_time())
        copy(self, context, output)

    monkeypatch.setattr(tick_profile.CopyBlock, "_calc_y", counted)
    chained = _plant_state_after(s, 0.01, chain=("python", 2))
    np.testing.assert_allclose(chained, _plant_state_after(s, 0.01), rtol=0, atol=1e-13)
    assert len(calls) == 2 * 20 and len(set(calls)) == 20


@pytest.mark.parametrize("camera", [{}, {"position": 1e-4}], ids=["state held", "torque held"])
def test_the_merged_blocks_run_the_scenarios_loop(camera):
    # merged_us times the paper's tick with its camera, estimator and law in one Python system: the same loop, so
    # the same states bit for bit after 100 ticks (the same kernels on the same inputs, in the same order), with
    # the state held (exact sensors) or, with a noisy camera, the torque held (the noise drawn at the same times)
    s = with_changes(load_scenario("paper_sec7"), duration_s=0.05, camera=camera)
    plain = build_diagram(s)
    assert tick_profile.mergeable(plain)
    states = []
    tick_profile._plant_alone(plain, merged=build_diagram(s), states=states)(s.duration_s)
    real = simulate(s, setup=plain, progress=False)
    assert real.t[-1] == pytest.approx(s.duration_s) and np.array_equal(states[0], real.state[-1])
    assert not tick_profile.mergeable(build_diagram(load_scenario("tumbling_target")))


def test_breakdown_markdown_shows_the_tables_or_says_how_to_measure_them():
    assert "python scripts/docs_results.py bench" in benchmark.breakdown_markdown({})
    part = {"system": "controller", "kind": "MomentumDecouplingController", "us": 40.0, "calls_per_tick": 1.0,
            "flagged": False}
    b = tick_profile.account([part], 100.0, control_rate_hz=2000.0, simulated_s=1.0, repeats=3,
                             instrumented_total_us=103.0, harness_us=2.0, logging_us=1.0, publish_period_s=0.01,
                             untimed={"Selector": 7}, load_average=[1.5, 1.4, 1.3])
    text = benchmark.breakdown_markdown({"breakdown": {"paper_sec7": b}})
    assert "paper_sec7" in text and "| controller | MomentumDecouplingController | 40.0 us | 40.0 % |" in text
    assert "| rest |" in text and "60.0 us" in text and "MergedBlocks" not in text
    plant = {"system": "plant", "kind": "the plant alone", "us": 50.0, "calls_per_tick": None, "flagged": False}
    merged = {**b, "parts": [plant, part], "merged_us": 95.0}
    assert "costs 95.0 us per tick, 1.90x the plant alone" in benchmark.breakdown_markdown(
        {"breakdown": {"paper_sec7": merged}})


def test_goal_figures_are_the_ratios_of_the_bench_figures_and_say_what_is_missing():
    """goal_figures divides the paper's 2 kHz decoupling run by the plant floor and each breakdown's total by its
    plant part; a section the JSON lacks gives None, shown as not measured."""
    part = lambda us: {"system": "plant", "kind": "the plant alone", "us": us, "calls_per_tick": None,
                       "flagged": False}
    bench = {"wall_per_sim_s": {"decoupling": {"sampled_2khz": 0.3}}, "plant_floor_per_sim_s": {"median": 0.12},
             "eval_us": {"decoupling_with_estimator": 18.0},
             "breakdown": {"tumbling_target": {"parts": [part(40.0)], "total_us": 130.0}}}
    got = benchmark.goal_figures(bench)
    assert got["paper_over_plant"] == pytest.approx(0.3 / 0.12, rel=1e-15)
    assert got["tumbling_over_plant"] == pytest.approx(130.0 / 40.0, rel=1e-15)
    assert got["eval_us"] == 18.0
    assert got["capture_over_plant"] is None and got["campaign_20_s"] is None
    met = {(key, bound): row[4] for (key, _, bound, _), row in zip(benchmark.GOALS, benchmark.goal_rows(bench))}
    assert (met["eval_us", 20.0], met["eval_us", 15.0]) == ("yes", "no")  # 18 us
    assert (met["paper_over_plant", 2.0], met["paper_over_plant", 1.5]) == ("no", "no")  # 2.5
    assert met["capture_over_plant", 2.5] == met["campaign_20_s", 30.0] == benchmark.MISSING
    assert "| required |" in benchmark.goals_markdown(bench)
