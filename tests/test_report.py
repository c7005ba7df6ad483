"""The report page's HTML (ffdrake.report) without a browser, from the committed `ffdrake reproduce` summary and its
figures: the headline first, one row per claim with its value, bound and mark as claims.evaluate gives them, a
claim made to fail shown failing; each figure in the section of the run it belongs to; every link relative and to
a file of the folder. tests/test_browser.py opens the same page in Chromium."""

from __future__ import annotations

import copy
import json
import re
import shutil
from html.parser import HTMLParser
from pathlib import Path

import ffdrake
from ffdrake.claims import CLAIMS, evaluate
from ffdrake.console import quantity
from ffdrake.report import INDEX, ReportInput, RunFiles, write_report

COMMITTED = Path(ffdrake.__file__).parents[1] / "docs" / "measurements" / "reproduce"
# The runs each committed figure shows, the one it belongs to first (what run_all writes as figure_runs).
FIGURE_RUNS = {"fig2_error_norm": ["decoupling", "pd"], "fig3_joint_angles": ["decoupling"],
               "fig4_base_attitude": ["decoupling"], "fig5_nullspace_velocity": ["decoupling_nullspace", "decoupling"],
               "thrusters_momentum": ["thrusters", "thrusters_naive", "decoupling"], "thrusters_thrusts": ["thrusters"],
               "thrusters_error_norm": ["thrusters", "thrusters_naive", "decoupling"],
               "thrusters_sigma_min": ["thrusters", "thrusters_naive", "decoupling"],
               "tumbling_errors": ["tumbling_target"], "tumbling_sigma_min": ["tumbling_target"]}
BROKEN = "converges"  # the claim made to fail: the decoupling run as if it had ended at 3 s


def write_claims_page(folder: Path) -> dict:
    """index.html in `folder` from the committed summary with its figures (the capture's are not committed: left
    out), the decoupling run cut at 3 s so that `converges` fails; returns the summary the page shows."""
    folder.mkdir(parents=True, exist_ok=True)
    summary = copy.deepcopy(json.loads((COMMITTED / "summary.json").read_text()))
    summary["figures"] = {k: f for k, f in summary["figures"].items() if (COMMITTED / f).is_file()}
    summary["figure_runs"] = {k: FIGURE_RUNS[k] for k in summary["figures"]}
    for f in summary["figures"].values():
        shutil.copy(COMMITTED / f, folder / f)
    dec = summary["runs"]["decoupling"]
    dec.update(t_stop=3.0, stop_reason="duration reached")
    dec["error_mm_at"]["10"] = None
    (folder / "summary.json").write_text(json.dumps(summary))
    files = {name: RunFiles(traces=None) for name in summary["runs"]}
    write_report(folder, ReportInput(title="ffdrake reproduce (test)", runs={}, summary=summary, files=files))
    return summary


class Page(HTMLParser):
    """The page's structure: the headline's rows {claim: {cell class: text}}, the order of the sections, the run
    section each image is in, and every link."""

    def __init__(self):
        super().__init__()
        self.rows: dict[str, dict[str, str]] = {}
        self.row_class: dict[str, str] = {}
        self.sections: list[str] = []
        self.images: dict[str, str | None] = {}
        self.links: list[str] = []
        self._claim = self._cell = self._run = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "section":
            self.sections.append(a.get("id", ""))
            if a.get("class") == "run":
                self._run = a["id"].removeprefix("run-")
        if tag == "tr" and "data-claim" in a:
            self._claim = a["data-claim"]
            self.rows[self._claim], self.row_class[self._claim] = {}, a.get("class", "")
        if tag == "td" and self._claim:
            self._cell = a.get("class", "").split()[0]
            self.rows[self._claim][self._cell] = ""
        if tag == "img":
            self.images[a["src"]] = self._run
        for key in ("href", "src"):
            if key in a:
                self.links.append(a[key])

    def handle_endtag(self, tag):
        if tag == "tr":
            self._claim = None
        if tag == "td":
            self._cell = None
        if tag == "section":
            self._run = None

    def handle_data(self, data):
        if self._claim and self._cell:
            self.rows[self._claim][self._cell] += data


def parsed(folder: Path) -> Page:
    p = Page()
    p.feed((folder / INDEX).read_text())
    return p


def test_the_headline_comes_first_with_every_claim_as_evaluated(tmp_path):
    summary = write_claims_page(tmp_path)
    page = parsed(tmp_path)
    assert page.sections[0] == "headline"
    results = evaluate(summary)
    assert list(page.rows) == [c.id for c in CLAIMS]
    for r in results:
        row = page.rows[r.claim.id]
        assert row["claim"].startswith(r.claim.text) and row["reference"] == r.claim.reference
        assert (row["value"], row["bound"], row["mark"]) == (r.value_text(), r.claim.bound_text(), r.mark)
        assert page.row_class[r.claim.id] == {True: "holds", False: "fails", None: "not-run"}[r.holds]
    assert page.rows[BROKEN]["mark"] == "✗" and "decoupling ended at 3.00 s" in page.rows[BROKEN]["claim"]
    assert page.rows["momentum_conserved"]["mark"] == "✓" and page.rows["uncertain_models"]["mark"] == "–"


def test_each_figure_is_in_the_section_of_its_run_and_every_link_is_a_file_here(tmp_path):
    summary = write_claims_page(tmp_path)
    page = parsed(tmp_path)
    for key, file in summary["figures"].items():
        assert page.images[file] == FIGURE_RUNS[key][0], key
    for link in page.links:
        target = link.split("#")[0]
        assert "://" not in link and not link.startswith("/"), link
        assert not target or (tmp_path / target).is_file(), link
    text = (tmp_path / INDEX).read_text()
    assert text.count("<details>") >= len(summary["runs"])  # every number of each run, collapsed


def test_the_numbers_outside_the_collapsed_summary_have_three_figures_and_units(tmp_path):
    summary = write_claims_page(tmp_path)
    text = (tmp_path / INDEX).read_text()
    shown = re.sub(r"<details>.*?</details>", "", text, flags=re.S)
    e = summary["runs"]["decoupling_nullspace"]["error_mm_at"]["10"]
    assert f'<td class="num">{quantity(e, "mm")}</td>' in shown and repr(e) not in shown and repr(e) in text
