"""Loading scenarios: a YAML file or a packaged name into a validated Scenario, and copies with changes."""

import dataclasses
from importlib import resources
from pathlib import Path

from pydrake.common.yaml import yaml_dump, yaml_load, yaml_load_typed

from ffdrake.errors import ScenarioError
from ffdrake.models import absolute_model
from ffdrake.scenario.checks import MODEL_KEYS, validate
from ffdrake.scenario.schema import Scenario


def load_scenario(path: str | Path) -> Scenario:
    """Read a scenario YAML file (a packaged name such as `paper_sec7` also works) and validate it. Model file
    paths in it are relative to its folder: the Scenario returned holds them absolute."""
    p = Path(path)
    if p.name == str(path) and not p.suffix and not p.exists():  # a bare name: a packaged scenario
        p = packaged_scenarios().get(p.name, p)
    if p.is_dir():
        raise ScenarioError(f"scenario file {p} is a folder; give a scenario YAML file or a packaged name "
                            f"({', '.join(sorted(packaged_scenarios()))}).")
    if not p.is_file():
        raise ScenarioError(f"scenario file {p} does not exist; give a YAML file or a packaged name "
                            f"({', '.join(sorted(packaged_scenarios()))}).")
    try:
        scenario = yaml_load_typed(schema=Scenario, filename=str(p))
    except Exception as exc:  # unknown keys name themselves; a wrong type does not: find its key
        raise ScenarioError(f"scenario file {p}: {_bad_key(p) or ''}{exc}") from None
    for key in MODEL_KEYS:
        setattr(scenario, key, absolute_model(getattr(scenario, key), p.parent))
    scenario.target.model = absolute_model(scenario.target.model, p.parent)
    scenario.packages = {name: str((p.parent / folder).resolve()) for name, folder in scenario.packages.items()}
    validate(scenario, source=str(p))
    return scenario


def _bad_key(path: Path) -> str | None:
    """The first top-level key of a YAML file whose value does not fit the schema, as "'key': "."""
    try:
        raw = yaml_load(filename=str(path))
    except Exception:
        return None
    if not isinstance(raw, dict):
        return "the file must hold a mapping of keys to values; "
    for key, value in raw.items():
        try:
            yaml_load_typed(schema=Scenario, data=yaml_dump({key: value}))
        except Exception:
            return f"'{key}' = {value!r} has the wrong type: "
    return None


def packaged_scenarios() -> dict[str, Path]:
    """The scenario files shipped with the package, by name (the installed resources, importlib.resources)."""
    folder = resources.files("ffdrake") / "scenarios"
    return {Path(p).stem: Path(p) for p in sorted(folder.iterdir(), key=lambda p: p.name) if p.name.endswith(".yaml")}



def with_changes(s: Scenario, **changes) -> Scenario:
    """A copy of `s` with fields replaced (nested, at any depth: gains={"D_n": 5.0}, target={"sensor": {...}});
    validated."""
    out = _replaced(s, changes)
    validate(out)
    return out


def _replaced(obj, changes: dict):
    """dataclasses.replace of obj, a dict of changes given for a field that is itself a dataclass replacing into it."""
    for key, value in list(changes.items()):
        current = getattr(obj, key, None)
        if isinstance(value, dict) and dataclasses.is_dataclass(current):
            changes[key] = _replaced(current, dict(value))
    return dataclasses.replace(obj, **changes)
