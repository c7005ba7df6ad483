"""Bad input, property-tested: scenario files drawn around the packaged ones (wrong types, NaN, inf, negative, huge,
zero and empty values, missing and unknown keys at any depth, and the features target x observer x thrusters x
controller combined) are either refused with one FfdrakeError of one line naming a key, or they build and run a
short horizon to a clean end or a clean stop (Traces.stop_reason), never another exception.

Fast layer: drawing and validation only (load_scenario; no Diagram is built), a few dozen examples. Slow layer: the
same validation properties with their full example counts, and a few drawn files that pass validation are built and
run for a few control periods. Both are derandomized (the same examples every run) and keep no example database.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import math
import re
import typing

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydrake.common.yaml import yaml_dump, yaml_load

from ffdrake.cli import main
from ffdrake.errors import FfdrakeError
from ffdrake.scenario import Scenario, load_scenario, packaged_scenarios, with_changes
from ffdrake.scenario.checks import max_tumble_rate_deg_s
from ffdrake.simulation import DURATION_REACHED, simulate, stop_kind

PACKAGED = sorted(packaged_scenarios())
RUN_S = 0.01  # s: the horizon of a drawn run (20 control periods at 2 kHz)
FEATURES = {  # each a change to the raw file that switches a feature on
    "target": {"target": {"model": "target_satellite", "rate_deg_s": 2.0}},
    "observer": {"observer": {"enabled": True}, "camera": {"sample_rate_hz": 2000.0}, "control_rate_hz": 2000.0},
    "thrusters": {"thrusters": {"enabled": True}},
    "pd": {"controller": "pd"},
    "fl": {"controller": "fl"},
    "truth": {"momentum_source": "truth"},
    "continuous": {"control_rate_hz": 0.0, "fixed_step": False, "max_step_s": 0.01},
}


def _schema_paths(cls=Scenario, prefix: str = "") -> dict[str, type]:
    """Every key path of the schema ("gains.K_t") with its type (nested dataclasses expanded)."""
    out = {}
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        path, tp = prefix + f.name, hints[f.name]
        if dataclasses.is_dataclass(tp):
            out[path] = dict
            out.update(_schema_paths(tp, path + "."))
        else:
            out[path] = tp
    return out


PATHS = _schema_paths()
NUMERIC = sorted(p for p, tp in PATHS.items() if tp is float)
LISTS = sorted(p for p, tp in PATHS.items() if typing.get_origin(tp) is list)
KEY_IN_MESSAGE = re.compile(r"'([A-Za-z_][A-Za-z0-9_./]*)'")

finite = st.sampled_from([0.0, -1.0, 1e-300, 1e300, -1e300, 1e6, -1e6, 0.5, 3.0])
non_finite = st.sampled_from([math.nan, math.inf, -math.inf])
wrong_type = st.sampled_from(["ten", True, None, {"a": 1.0}, [1.0, "x"], ""])
values = st.one_of(finite, non_finite, wrong_type, st.lists(st.one_of(finite, non_finite), max_size=8))
# plausible values (most pass validation): what the build-and-run property feeds the Diagram
mild = st.sampled_from([0.0, 1e-3, 0.5, 1.0, 3.0, -1.0, 100.0])


def _set(raw: dict, path: str, value) -> None:
    *parents, leaf = path.split(".")
    for key in parents:
        child = raw.get(key)
        raw[key] = child = child if isinstance(child, dict) else {}
        raw = child
    raw[leaf] = value


def _delete(raw: dict, path: str) -> None:
    *parents, leaf = path.split(".")
    for key in parents:
        raw = raw.get(key)
        if not isinstance(raw, dict):
            return
    raw.pop(leaf, None)


def _merge(raw: dict, change: dict) -> None:
    for key, value in change.items():
        if isinstance(value, dict) and isinstance(raw.get(key), dict):
            _merge(raw[key], value)
        else:
            raw[key] = value


def _packaged_raw(name: str) -> dict:
    """A fresh copy of the packaged file `name` as a raw mapping (each file parsed once: Drake's YAML reader is
    pure Python and the drawn examples would otherwise spend most of their time in it)."""
    return copy.deepcopy(_parsed(name))


@functools.cache
def _parsed(name: str) -> dict:
    return yaml_load(filename=str(packaged_scenarios()[name]))


@st.composite
def scenario_files(draw, values=values, kinds=("value", "value", "list", "delete", "unknown"),
                   changes=(1, 3), paths=tuple(sorted(PATHS))) -> tuple[dict, list[str]]:
    """(a raw scenario mapping, the key paths changed): a packaged scenario with features switched on and
    `changes` (a range) keys of `paths` set to drawn `values`, deleted, or unknown keys added (`kinds`)."""
    raw = _packaged_raw(draw(st.sampled_from(PACKAGED)))
    for feature in draw(st.lists(st.sampled_from(sorted(FEATURES)), max_size=3, unique=True)):
        _merge(raw, FEATURES[feature])
    changed = []
    for _ in range(draw(st.integers(*changes))):
        kind = draw(st.sampled_from(kinds))
        if kind == "unknown":
            parent = draw(st.sampled_from([""] + [p + "." for p, tp in PATHS.items() if tp is dict]))
            path = parent + draw(st.sampled_from(["rate", "Kt", "extra_key"]))
            _set(raw, path, 1.0)
        elif kind == "delete":
            path = draw(st.sampled_from(sorted(PATHS)))
            _delete(raw, path)
        else:
            path = draw(st.sampled_from(LISTS if kind == "list" else paths))
            _set(raw, path, draw(values))
        changed.append(path)
    return raw, changed


def _load_or_refusal(tmp_path, raw: dict, changed: tuple[str, ...] = ()):
    """load_scenario on raw written as YAML: the Scenario, or the refusal's message (checked: one FfdrakeError of
    one line naming, in quotes, a key of the schema or one of the `changed` paths)."""
    path = tmp_path / "drawn.yaml"
    path.write_text(yaml_dump(raw))
    try:
        return load_scenario(path)
    except FfdrakeError as exc:
        message = str(exc)
        assert "\n" not in message, message
        named = {k for match in KEY_IN_MESSAGE.findall(message) for k in match.split("/")}
        keys = set(PATHS) | {p for path in changed for p in (path, path.split(".")[0], path.split(".")[-1])}
        assert named & keys, message
        return message


PROPERTY = settings(derandomize=True, database=None, deadline=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


def _drawn_file_is_loaded_or_refused(tmp_path, drawn):
    raw, changed = drawn
    _load_or_refusal(tmp_path, raw, tuple(changed))


def _non_finite_or_mistyped_number_is_refused(tmp_path, name, path, value):
    """Exactly one numeric key set to NaN, an infinity or a value of the wrong type: refused, naming that key (the
    full path, or its top-level key for a type error, which the YAML reader reports per top-level key)."""
    raw = _packaged_raw(name)
    _set(raw, path, value)
    result = _load_or_refusal(tmp_path, raw)
    assert isinstance(result, str), f"{path} = {value!r} was accepted"
    assert f"'{path}'" in result or f"'{path.split('.')[0]}'" in result, result


def _fast_and_full(prop, fast: int, full: int, **strategies):
    """The property `prop` as two tests: `fast` examples in the fast layer, `full` in the slow one (both
    derandomized from prop itself, so from the same seed)."""
    def test(examples: int):
        return settings(PROPERTY, max_examples=examples)(given(**strategies)(prop))
    return test(fast), pytest.mark.timeout(300)(pytest.mark.slow(test(full)))


(test_drawn_files_are_loaded_or_refused_in_one_line_naming_a_key,
 test_150_drawn_files_are_loaded_or_refused_in_one_line_naming_a_key) = _fast_and_full(
    _drawn_file_is_loaded_or_refused, 40, 150, drawn=scenario_files())
(test_a_non_finite_or_mistyped_number_is_refused_naming_its_key,
 test_60_non_finite_or_mistyped_numbers_are_refused_naming_their_key) = _fast_and_full(
    _non_finite_or_mistyped_number_is_refused, 20, 60, name=st.sampled_from(PACKAGED), path=st.sampled_from(NUMERIC),
    value=st.one_of(non_finite, wrong_type))


@pytest.mark.slow
@settings(PROPERTY, max_examples=80)
@given(drawn=scenario_files(values=mild, kinds=("value", "value", "value", "delete"), changes=(0, 2),
                            paths=tuple(NUMERIC)))
def test_drawn_files_that_load_build_and_run_to_a_clean_end(tmp_path, drawn):
    """What validation accepts builds (or is refused by the build's own checks) and runs RUN_S to its duration or a
    clean stop."""
    raw, changed = drawn
    raw["duration_s"] = RUN_S
    s = _load_or_refusal(tmp_path, raw, tuple(changed))
    if isinstance(s, str):
        return
    try:
        tr = simulate(s, progress=False)
    except FfdrakeError as exc:  # the build's checks (sampling stability, joint counts)
        assert "\n" not in str(exc), str(exc)
        return
    assert tr.stop_reason == DURATION_REACHED or stop_kind(tr.stop_reason) in ("left Q", "non-finite", "error"), \
        tr.stop_reason
    assert tr.t[-1] <= tr.t_stop <= RUN_S + 1e-9


def test_tumble_rate_beyond_resolution_is_refused_naming_the_key(tmp_path):
    raw = yaml_load(filename=str(packaged_scenarios()["tumbling_target"]))
    raw["target"]["rate_deg_s"] = 2.0e6
    message = _load_or_refusal(tmp_path, raw)
    assert isinstance(message, str) and "'target.rate_deg_s'" in message, message


@pytest.mark.slow
def test_the_largest_accepted_tumble_rate_runs_cleanly():
    s = load_scenario("tumbling_target")
    rate = max_tumble_rate_deg_s(s)
    tr = simulate(with_changes(s, target={"rate_deg_s": rate}, duration_s=0.05), progress=False)
    assert tr.stop_reason == DURATION_REACHED, tr.stop_reason
    with pytest.raises(FfdrakeError, match="target.rate_deg_s"):
        with_changes(s, target={"rate_deg_s": rate * (1 + 1e-9)})


def test_the_cli_refuses_a_bad_file_in_one_line_with_exit_2(tmp_path, capsys):
    raw = yaml_load(filename=str(packaged_scenarios()["tumbling_target"]))
    raw["target"]["rate_deg_s"] = 2.0e6
    path = tmp_path / "fast_tumble.yaml"
    path.write_text(yaml_dump(raw))
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("ffdrake run: error: ") and "target.rate_deg_s" in err, err
