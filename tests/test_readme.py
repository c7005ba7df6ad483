"""The README's Python examples run as written (in a scratch folder), and its suite times are the committed
measurement's."""

import json
import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parent.parent / "README.md"
BLOCKS = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


@pytest.mark.parametrize("index", range(len(BLOCKS)))
def test_readme_python_block_runs(index, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    exec(compile(BLOCKS[index], f"README.md python block {index}", "exec"), {"__name__": "__readme__"})


CI_TIMING = README.parent / "docs" / "measurements" / "ci" / "ci.json"
# "The fast layer takes N s and `.ci/run` on a fresh clone M min (pytest P min)", as the README states them
STATED = re.compile(r"fast layer takes (?P<fast>\d+) s.*?`\.ci/run` on a fresh clone takes (?P<ci>[\d.]+) min "
                    r"\(pytest (?P<pytest>[\d.]+) min", flags=re.S)


def test_readme_states_the_suite_times_that_were_measured():
    """The README's figures for the fast layer and the whole suite are those of the committed measurement
    (scripts/docs_results.py ci), rounded as stated: to the second, and to the tenth of a minute. Skipped only before
    the first measurement is committed (its run clones a HEAD that has none)."""
    if not CI_TIMING.exists():
        pytest.skip(f"no committed CI measurement ({CI_TIMING.name}): run scripts/docs_results.py ci")
    ci = json.loads(CI_TIMING.read_text())["ci"]
    stated = STATED.search(README.read_text())
    assert stated, "the README no longer states the suite's times in the form STATED reads"
    assert int(stated["fast"]) == round(ci["fast_layer_pytest_s"])
    assert float(stated["ci"]) == round(ci["ci_run_s"] / 60, 1)
    assert float(stated["pytest"]) == round(ci["pytest_s"] / 60, 1)
