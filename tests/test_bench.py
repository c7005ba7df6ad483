"""`ffdrake bench --quick` runs and writes valid JSON with the documented keys (a benchmark: no timed assertion)."""

import json
import math

import pytest

from ffdrake import benchmark
from ffdrake.cli import main
from ffdrake.errors import UsageError


def _positive(x) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x) and x > 0


@pytest.mark.slow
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
    printed = capsys.readouterr().out
    assert "wall time per simulated second" in printed and str(out) in printed


def test_bench_refuses_an_unknown_section_and_writes_strict_json(tmp_path):
    with pytest.raises(UsageError, match="unknown bench section"):
        benchmark.run(only=["tracking", "no_such_section"])
    out = tmp_path / "bench.json"
    benchmark.write(out, {"figure": float("nan"), "ok": 1.5})
    assert json.loads(out.read_text()) == {"figure": None, "ok": 1.5}
