"""What the commands print: an aligned table of numbers rounded to 3 significant figures with their units, and the
folder written; with --json one line that json.loads reads, whose numbers the table shows (each cell within half a
unit of its third figure of the JSON's value, so a table showing another field fails); simulate's progress bar.

Fast: the campaigns' simulations are replaced by made-up traces (their summaries computed by the real code), or
the work by a made-up summary of the real shape where nothing cheaper exists (the capture cases, the comparison,
the tumbling study); tune, singularity --no-simulation and the bench's cheap sections run for real."""

from __future__ import annotations

import contextlib
import functools
import io
import json
import math
import re

import numpy as np
import pytest

from ffdrake.cli import main
from ffdrake.console import MISSING
from ffdrake.traces import Traces

# A number as the tables print it: decimals and/or an exponent, not part of a name (noise_1e-04m, cam30hz).
NUMBER = re.compile(r"(?<![\w.])-?(\d+\.\d+(?:e[+-]?\d+)?|\d+e[+-]?\d+)(?![\w.])")


def figures(number: str) -> int:
    """The significant figures a printed decimal number shows ("0.0200": 3, "2.76e-4": 3, "18.1": 3)."""
    return len(number.lstrip("-").split("e")[0].replace(".", "").lstrip("0") or "0")


def assert_rounded(text: str) -> None:
    """No number in `text` shows more than 3 significant figures."""
    long = [m.group(0) for m in NUMBER.finditer(text) if figures(m.group(0)) > 3]
    assert not long, f"printed with more than 3 significant figures: {long}\n{text}"


def test_the_rounding_check_catches_a_raw_float():
    assert_rounded("error 2.76e-4 mm at 18.1 s, sigma_0 0.0200, level noise_1e-04m")
    with pytest.raises(AssertionError, match="0.0002762504599351275"):
        assert_rounded("error at 10 s: 0.0002762504599351275 mm")
    with pytest.raises(AssertionError, match="18.117"):
        assert_rounded("stop 18.117 s")


def table_rows(text: str, first_header: str, n: int) -> tuple[list[str], list[list[str]]]:
    """The headers and the first `n` rows of the table of `text` whose header line matches `first_header` (a
    regular expression, after the indent), cut at the columns its rule of dashes marks."""
    lines = text.splitlines()
    k = next(i for i, line in enumerate(lines) if re.match(r"\s*" + first_header, line) and i + 1 < len(lines)
             and set(lines[i + 1]) <= {"-", " "})
    spans = [m.span() for m in re.finditer(r"-+", lines[k + 1])]
    spans[-1] = (spans[-1][0], None)

    def cells(line):
        return [line[a:b].strip() for a, b in spans]
    return cells(lines[k]), [cells(line) for line in lines[k + 2:k + 2 + n]]


def agrees(cell: str, value, unit: str = "") -> bool:
    """Whether `cell` shows `value` rounded to 3 significant figures (within half a unit of the third), with `unit`;
    a missing value shows MISSING."""
    if value is None:
        return cell == MISSING
    number, _, shown_unit = cell.partition(" ")
    if shown_unit != unit:
        return False
    x = float(number)
    return abs(x - value) <= 5e-3 * 10 ** math.floor(math.log10(abs(value))) * (1 + 1e-9) if value else x == 0.0


def once(monkeypatch, module, name: str) -> None:
    """`module.name` computed at its first call only, its result returned again after (the table's run and the
    --json run print the same work, done once)."""
    real, done = getattr(module, name), []

    def first(*args, **kw):
        if not done:
            done.append(real(*args, **kw))
        return done[0]
    monkeypatch.setattr(module, name, first)


def run(argv: list[str], capsys) -> tuple[int, str]:
    capsys.readouterr()
    rc = main(argv)
    return rc, capsys.readouterr().out


def run_both(argv: list[str], capsys, tmp_path, expected_rc: int = 0) -> tuple[str, dict]:
    """`ffdrake ARGV --out tmp_path/table` and `... --out tmp_path/json --json`: the table's text (the folder
    replaced by OUT) and the JSON line, read."""
    rc, text = run(argv + ["--out", str(tmp_path / "table")], capsys)
    assert rc == expected_rc, text
    rc, line = run(argv + ["--out", str(tmp_path / "json"), "--json"], capsys)
    assert rc == expected_rc, line
    assert len(line.splitlines()) == 1, line
    assert f"written to {tmp_path / 'table'}" in text
    text = text.replace(str(tmp_path / "table"), "OUT")
    assert_rounded(text)
    assert "{" not in text, "a JSON line after the table"
    return text, json.loads(line)


# ---------------------------------------------------------------------------------------------------------------
# montecarlo


def made_up_traces(task, model_text):
    """A member's response without simulating: the error decays from a value of its own; member 1 leaves Q early
    (a failed member)."""
    t = np.linspace(0.0, 0.1, 11)
    e0 = 0.05 + 7e-4 * (task.index + 1) + (3e-5 * task.index ** 2 if task.index >= 0 else 0.0)
    stop, t_stop = "duration reached", 0.1
    if task.index == 1:
        stop, t_stop, t = "left Q: sigma_min(Jhat_m) = 0.01995 < sigma_0 = 0.02 at t = 0.0500 s", 0.05, t[:6]
    return Traces(t=t, state=np.zeros((len(t), 1)), state_names=["x"], X_WT=np.eye(4), model_sdf="", ee_frame="ee",
                  controller="decoupling", stop_reason=stop, t_stop=t_stop,
                  signals={"ee_position_error_norm": (e0 * np.exp(-3.0 * t))[:, None]})


@pytest.fixture
def campaigns_made_up(monkeypatch):
    from ffdrake.campaign import runner, sweeps
    made_up = functools.partial(runner.run_campaigns, member_fn=made_up_traces, plot=False)
    for module in (runner, sweeps):
        monkeypatch.setattr(module, "run_campaigns", made_up)


def test_montecarlo_prints_the_campaign_table(campaigns_made_up, tmp_path, capsys):
    text, js = run_both(["montecarlo", "--n", "3", "--duration", "0.1", "--workers", "0", "--quiet"], capsys,
                        tmp_path)
    headers, rows = table_rows(text, "campaign", 1)
    assert headers == ["campaign", "worst deviation", "member", "median deviation", "nominal final error",
                       "nominal stop", "failed", "missing", "worst with failed", "member"]
    (c,) = js["campaigns"]
    assert js["out"] == str(tmp_path / "json") and js["sweep"] is False
    row = rows[0]
    assert row[0] == "table" and c["campaign"] == "json"  # the folder's name
    assert agrees(row[1], c["worst_deviation_mm"], "mm") and row[2] == str(c["worst_member"])
    assert agrees(row[3], c["median_deviation_mm"], "mm") and agrees(row[4], c["nominal_final_error_mm"], "mm")
    assert row[5] == "duration reached" and (row[6], row[7]) == ("1", "0") and c["failed"] == 1
    assert agrees(row[8], c["worst_deviation_mm_all"], "mm") and row[9] == str(c["worst_member_all"])
    assert c["worst_deviation_mm"] != c["median_deviation_mm"]  # the columns can tell the fields apart
    assert f"(Fig. 6): {js['paper_worst_deviation_mm']:g}" in text


def test_montecarlo_sweep_prints_a_row_per_campaign(campaigns_made_up, tmp_path, capsys):
    text, js = run_both(["montecarlo", "--n", "1", "--duration", "0.1", "--workers", "0", "--quiet", "--sweep",
                         "momentum_scale=0,1"], capsys, tmp_path)
    _, rows = table_rows(text, "campaign", 2)
    assert js["sweep"] is True and [r[0] for r in rows] == [c["campaign"] for c in js["campaigns"]] == \
        ["momentum_scale=0", "momentum_scale=1"]
    for row, c in zip(rows, js["campaigns"]):
        assert agrees(row[1], c["worst_deviation_mm"], "mm") and agrees(row[4], c["nominal_final_error_mm"], "mm")


def test_montecarlo_capture_prints_the_cases(monkeypatch, tmp_path, capsys):
    from ffdrake.campaign import capture_campaign as cc

    def made_up(scenario, out, rates, momenta, **kw):
        rows = []
        for k, (r, m) in enumerate((r, m) for r in rates for m in momenta):
            row = {"folder": f"rate={r:g}_momentum={m:g}", "captured_share": (k + 1) / 3, "detumbled_share": k / 7,
                   "done": 3, "missing": 0, **{cc.failure_column(f): 0 for f in cc.FAILURES}}
            row[cc.failure_column("thrust")] = k
            rows.append(row)
        return {"cases": rows}
    monkeypatch.setattr(cc, "run_capture", made_up)
    text, js = run_both(["montecarlo", "--capture", "--n", "3", "--rates", "1", "--momenta", "0,1", "--workers", "0",
                         "--quiet"], capsys, tmp_path)
    headers, rows = table_rows(text, "case", 2)
    assert headers == ["case", "captured", "at rest", "members", "failed", "missing"] and js["capture"] is True
    for row, c in zip(rows, js["cases"]):
        assert row[0] == c["case"] and agrees(row[1], 100 * c["captured_share"], "%")
        assert agrees(row[2], 100 * c["detumbled_share"], "%") and row[3] == str(c["done"])
        assert row[4] == (", ".join(f"{k} {v}" for k, v in c["failed"].items()) or "none")
    assert rows[1][4] == "thrust 1"


# ---------------------------------------------------------------------------------------------------------------
# singularity


def test_singularity_prints_the_prediction(monkeypatch, tmp_path, capsys):
    from ffdrake import singularity_study as study
    once(monkeypatch, study, "drift_study")
    text, js = run_both(["singularity", "--scenario", "paper_sec7", "--no-simulation", "--grid", "2", "--scales", "0",
                         "--horizon", "20", "--quiet"], capsys, tmp_path)
    headers, rows = table_rows(text, "quantity", 6)
    assert headers == ["quantity", "value"]
    v = dict(rows)
    assert agrees(v["sigma_min(q0)"], js["sigma_min_initial"]) and agrees(v["sigma_0"], js["sigma_0"])
    assert agrees(v["leave Q, predicted"], js["t_leave_Q_predicted"], "s")
    when, _, joint = v["joint limit, predicted"].partition(" (")
    assert agrees(when, js["t_joint_limit_predicted"], "s") and joint == f"joint {js['joint_at_limit']})"
    assert v["leave Q, simulated"] == "not simulated" and js["t_leave_Q_simulated"] is None
    assert js["t_leave_Q_predicted"] != js["t_joint_limit_predicted"]


def test_singularity_of_a_tumbling_target_prints_the_window(monkeypatch, tmp_path, capsys):
    from ffdrake import singularity_study as study

    def made_up(scenario, out, **kw):
        return {"rate_deg_s": scenario.target.rate_deg_s, "sigma_0": scenario.sigma_0, "horizon_s": 60.0,
                "t_leave_Q_predicted": 23.456789, "t_leave_Q_simulated": None}, None
    monkeypatch.setattr(study, "tumbling_study", made_up)
    text, js = run_both(["singularity", "--scenario", "tumbling_target", "--no-simulation"], capsys, tmp_path)
    _, rows = table_rows(text, "quantity", 3)
    v = dict(rows)
    assert agrees(v["tumble rate"], js["rate_deg_s"], "deg/s")
    assert agrees(v["window, predicted"], js["t_leave_Q_predicted"], "s") and v["window, simulated"] == "not simulated"


# ---------------------------------------------------------------------------------------------------------------
# observer


def made_up_observer_run(scenario, rms_scale: float) -> Traces:
    """A run of the observer's report without simulating: the error decays, the estimate of h converges."""
    t = np.linspace(0.0, 12.0, 121)
    h_true = np.tile([1.0, -2.0, 0.5, 0.1, 0.2, -0.3], (len(t), 1))
    h_est = h_true * (1.0 + 0.3 * np.exp(-t))[:, None]
    signals = {"ee_position_error_norm": (rms_scale * (1e-4 + 1e-2 * np.exp(-t)))[:, None],
               "observer_ready": (t >= 0.5).astype(float)[:, None], "h_true": h_true, "h_est": h_est,
               "innovation": 1e-3 * np.sin(t)[:, None] * np.ones((1, 6)), "innovation_std": 2e-3 * np.ones((len(t), 6))}
    return Traces(t=t, state=np.zeros((len(t), 1)), state_names=["x"], X_WT=np.eye(4), model_sdf="", ee_frame="ee",
                  controller=scenario.controller, stop_reason="duration reached", t_stop=12.0, signals=signals)


def test_observer_report_prints_a_row_per_run(monkeypatch, tmp_path, capsys):
    from ffdrake import observer_report
    monkeypatch.setattr(observer_report, "runs", lambda s: {
        name: made_up_observer_run(s, k + 1.37) for k, name in
        enumerate(("with_observer", "pd_with_observer", "without_observer"))})
    once(monkeypatch, observer_report, "write_report")
    text, js = run_both(["observer"], capsys, tmp_path)
    headers, rows = table_rows(text, "run", 3)
    assert headers[0] == "run" and headers[1].startswith("RMS error after ") and headers[-1] == "stop"
    for row in rows:
        r = js["runs"][row[0]]
        assert agrees(row[1], r["rms_error_after_settled_mm"], "mm") and agrees(row[2], r["final_error_mm"], "mm")
        assert agrees(row[3], r["h_error_rel_after_h_t"]) and agrees(row[4], r["t_h_error_below_1pc_s"], "s")
        assert row[5] == "duration reached" and js[row[0]] == r["rms_error_after_settled_mm"]
    assert f"PD / decoupling RMS error: {float(text.split('RMS error: ')[1].split()[0]):.3g}" == \
        f"PD / decoupling RMS error: {js['pd_over_decoupling_rms']:.3g}"


def made_up_comparison(cases_of, **extra):
    """run_comparison replaced: a summary of the real shape whose cases are `cases_of(levels, controllers)`."""
    def made_up(out, *, levels, controllers, n, duration_s, seed, **kw):
        cases = cases_of(levels, controllers)
        adv = {lv.name: {"verdict": "holds" if k == 0 else "lost", "ratio_pd_over_decoupling": 31.4159 / (k + 1)}
               for k, lv in enumerate(levels)}
        lost = {}
        for lv in levels:
            if adv[lv.name]["verdict"] != "holds":
                lost.setdefault(lv.family, lv.name)
        return {"cases": cases, "findings": {"advantage": adv, "advantage_lost_at": lost}, "runs": 2 * len(cases),
                "lost": 0, "wall_s": 12.3456, "n": n, "duration_s": duration_s, "seed": seed, **extra}
    return made_up


def test_observer_sweep_prints_a_row_per_case(monkeypatch, tmp_path, capsys):
    from ffdrake.campaign import compare as cmp

    def cases_of(levels, controllers):
        return [{"level": lv.name, "controller": c, "nominal_status": "ok", "nominal_final_error_mm": 0.01234 * (k + 1),
                 "nominal_max_error_last_mm": 0.02, "members_final_error_median_mm": 0.0456789 * (k + 1),
                 "members_final_error_max_mm": 0.0987654 * (k + 1), "members": 1, "failed": k % 2}
                for k, (lv, c) in enumerate((lv, c) for lv in levels for c in controllers)]
    monkeypatch.setattr(cmp, "run_comparison", made_up_comparison(cases_of))
    text, js = run_both(["observer", "--sweep", "--rates", "10", "--latencies-ms", "0,50", "--noise", "1", "--n", "1",
                         "--workers", "0", "--quiet"], capsys, tmp_path)
    headers, rows = table_rows(text, "camera", 4)
    assert headers[:5] == ["camera", "latency", "noise", "controller", "nominal final error"] and len(js["rows"]) == 4
    for row, r in zip(rows, js["rows"]):
        assert agrees(row[0], r["camera_hz"], "Hz") and agrees(row[1], r["latency_ms"], "ms")
        assert row[3] == r["controller"] and agrees(row[4], r["nominal_final_error_mm"], "mm")
        assert agrees(row[6], r["members_final_error_median_mm"], "mm")
        assert agrees(row[7], r["members_final_error_max_mm"], "mm") and row[8] == str(r["failed"])
    assert f"{js['runs']} runs" in text


# ---------------------------------------------------------------------------------------------------------------
# compare


def test_compare_prints_the_cases_and_the_findings(monkeypatch, tmp_path, capsys):
    from ffdrake.campaign import compare as cmp
    from ffdrake.campaign.compare_tables import CASE_COLUMNS

    def cases_of(levels, controllers):
        out = []
        for k, (lv, c) in enumerate((lv, c) for lv in levels for c in controllers):
            row = dict.fromkeys(CASE_COLUMNS)
            row.update(level=lv.name, controller=c, nominal_final_error_mm=1.23456e-4 * (k + 1),
                       members_final_error_median_mm=2.3456e-4 * (k + 1), members_final_error_max_mm=9.87654e-4,
                       worst_deviation_mm=0.0345678 * (k + 1), nominal_peak_tau_Nm=12.3456 + k,
                       nominal_peak_tau_late_Nm=0.456789, nominal_t_leave_Q_s=None if k % 2 else 18.1234,
                       runs_done=3, failed=k % 3, stop_reasons="duration: 3")
            out.append(row)
        return out
    monkeypatch.setattr(cmp, "run_comparison", made_up_comparison(cases_of))
    text, js = run_both(["compare", "--quick", "--workers", "0", "--quiet", "--controllers", "decoupling,pd"], capsys,
                        tmp_path)
    headers, rows = table_rows(text, "level", len(js["cases"]))
    assert headers == ["level", "controller", "final error", "members median", "members max", "worst deviation",
                       "peak tau", "late peak tau", "leave Q", "runs", "failed", "stops"]
    for row, c in zip(rows, js["cases"]):
        assert row[:2] == [c["level"], c["controller"]]
        for cell, key, unit in zip(row[2:9], ("nominal_final_error_mm", "members_final_error_median_mm",
                                              "members_final_error_max_mm", "worst_deviation_mm",
                                              "nominal_peak_tau_Nm", "nominal_peak_tau_late_Nm",
                                              "nominal_t_leave_Q_s"), ("mm",) * 4 + ("N m",) * 2 + ("s",)):
            assert agrees(cell, c[key], unit), (cell, key)
        assert row[9:] == [str(c["runs_done"]), str(c["failed"]), c["stop_reasons"]]
    adv = js["findings"]["advantage"]
    headers, rows = table_rows(text, r"level\s+decoupling", len(adv))
    assert headers == ["level", "decoupling vs PD", "PD / decoupling final error"]
    for row in rows:
        assert row[1] == adv[row[0]]["verdict"] and agrees(row[2], adv[row[0]]["ratio_pd_over_decoupling"])
    assert "advantage lost first at: " in text


# ---------------------------------------------------------------------------------------------------------------
# bench


@pytest.fixture
def cheap_bench(monkeypatch):
    from ffdrake import benchmark
    full = benchmark.run  # the sections that take seconds, whatever `only` the command passes
    monkeypatch.setattr(benchmark, "run", lambda **kw: full(**{**kw, "only": ("eval", "tick", "scaling")}))
    once(monkeypatch, benchmark, "run")


def test_bench_prints_its_sections_as_tables(cheap_bench, tmp_path, capsys):
    rc, text = run(["bench", "--quick", "--quiet", "--out", str(tmp_path / "b.json")], capsys)
    assert rc == 0 and f"written to {tmp_path / 'b.json'}" in text
    assert_rounded(text.replace(str(tmp_path), "OUT"))
    written = json.loads((tmp_path / "b.json").read_text())
    headers, rows = table_rows(text, "block", len(written["eval_us"]))
    assert headers == ["block", "fast", "reference"]
    for row in rows:
        median, spread = row[1].split(" us ")
        assert agrees(f"{median} us", written["eval_us"][row[0]], "us")
        lo, hi = spread.strip("()").split("-")
        d = written["eval_us_spread"][row[0]]
        assert agrees(lo, d["min"]) and agrees(hi, d["max"])
    headers, rows = table_rows(text, "joints", 4)
    assert [r[0] for r in rows] == list(written["scaling"]["fast"])
    sc = written["scaling"]
    for n, fast, ref in rows:
        assert agrees(fast, sc["fast"][n], "us") and agrees(ref, sc["reference"][n], "us")
    _, rows = table_rows(text, r"controller\s+tick", 2)
    assert all(agrees(t, written["tick_us"][c]["median"], "us") for c, t in rows)
    rc, line = run(["bench", "--quick", "--quiet", "--json", "--out", str(tmp_path / "c.json")], capsys)
    assert rc == 0 and len(line.splitlines()) == 1
    assert set(json.loads(line)) >= {"out", "eval_us", "tick_us", "scaling"}


def test_bench_table_of_the_timed_runs():
    """The sections that simulate, on made-up figures of the shape `run` gives (its own _spread)."""
    from ffdrake import benchmark as bm
    rng = np.random.default_rng(0)

    def spread():
        return bm._spread(list(rng.uniform(0.1, 0.9, 3)))
    wall = {c: {label: {**spread(), "simulated_s": 0.2} for label, _, _ in bm.MODES} for c in bm.CONTROLLERS}
    result = {"machine": {"cpus": 2, "load_average_before": [1.23456], "load_average_after": [2.34567]},
              "quick": True, "wall_per_sim_s": {c: {k: d["median"] for k, d in v.items()} for c, v in wall.items()},
              "wall_per_sim_s_spread": wall, "plant_floor_per_sim_s": spread(),
              "observer_per_sim_s": {"decoupling": spread(), "pd": spread()},
              "tracking_per_sim_s": {name: {**spread(), "over_paper": 1.23456} for name in bm.TRACKING_SCENARIOS},
              "packed_vs_plain": {"packed": spread(), "plain": spread(), "plain_over_packed": 1.0123,
                                  "same_traces": True},
              "campaign": {"members": 2, "duration_s": 0.2, "workers": 2, "wall_s": 12.3456, "method": "a pool"}}
    text = bm.table(result)
    assert_rounded(text)
    assert "wall time per simulated second" in text and "campaign: 2 members x 0.200 s on 2 workers: 12.3 s" in text
    labels = [label for label, _, _ in bm.MODES]
    headers, rows = table_rows(text, r"controller\s+continuous", len(bm.CONTROLLERS) + 1)
    assert headers == ["controller"] + labels
    for row in rows[:-1]:
        for cell, label in zip(row[1:], labels):
            d = wall[row[0]][label]
            median, _, spread_text = cell.partition(" s/s ")
            lo, hi = spread_text.strip("()").split("-")
            assert agrees(f"{median} s/s", d["median"], "s/s") and agrees(lo, d["min"]) and agrees(hi, d["max"])


# ---------------------------------------------------------------------------------------------------------------
# tune


def test_tune_prints_the_proposal(tmp_path, capsys):
    rc, text = run(["tune", "paper_sec7", "--out", str(tmp_path / "t.yaml"), "--bandwidth", "100"], capsys)
    assert rc == 0 and f"written to {tmp_path / 't.yaml'}" in text
    assert_rounded(text.replace(str(tmp_path), "OUT"))
    rc, line = run(["tune", "paper_sec7", "--out", str(tmp_path / "j.yaml"), "--bandwidth", "100", "--json"], capsys)
    assert rc == 0 and len(line.splitlines()) == 1
    js = json.loads(line)
    headers, rows = table_rows(text, "quantity", 11)
    assert headers == ["quantity", "value", "from"]
    v = {r[0]: r[1] for r in rows}
    assert js["lowered"] and agrees(v["bandwidth w"], js["bandwidth_rad_s"], "rad/s")
    for name, unit in (("K_t", "N/m"), ("K_r", "N m/rad"), ("D_t", "N s/m"), ("D_r", "N m s/rad"),
                       ("D_n", "N m s/rad")):
        assert agrees(v[name], js["gains"][name], unit), name
    assert agrees(v["dt lambda_max(M^-1 D)"], js["sampling_ratio"]) and agrees(v["sigma_0"], js["sigma_0"])
    assert agrees(v["sigma_min(Jhat_m) at q0"], js["sigma_min_q0"])


# ---------------------------------------------------------------------------------------------------------------
# simulate's progress bar


def test_simulate_shows_a_bar_in_simulated_seconds_to_the_end():
    from ffdrake.scenario import load_scenario, with_changes
    from ffdrake.simulation import simulate
    s = with_changes(load_scenario("paper_sec7"), duration_s=0.2)
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        tr = simulate(s, progress=True, name="paper_sec7")
    last = err.getvalue().replace("\r", "\n").strip().splitlines()[-1]
    assert last.startswith("paper_sec7: 100%") and "0.2/0.2 s" in last and tr.stop_reason in last
    assert "sim s/s" in err.getvalue() or "s/sim s" in last  # the rate in simulated seconds
    quiet = io.StringIO()
    with contextlib.redirect_stderr(quiet):
        again = simulate(s, progress=False)
    assert quiet.getvalue() == "" and np.array_equal(again.state, tr.state)
