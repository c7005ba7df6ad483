"""What the numbers of a summary.json (`ffdrake reproduce`, `ffdrake run`) mean to a reader: the paper's claims and
those of the features beyond it, each declared once as data (`CLAIMS`) and checked against a summary (`evaluate`),
and the short table of a run's metrics (`RUN_METRICS`). The command line, the report page and the tests read them.

A claim reads one metric of one or more runs (`summary["runs"][NAME]`, a key path such as "error_mm_at.10") or of a
top-level entry ("campaign"), and compares the worst of them with its bound. Its outcome is True (holds), False
(fails, also when a run it reads has no value: the run ended before the metric was defined) or None (not run: the
summary has none of its runs)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from ffdrake.console import MISSING, quantity, significant, table

AT_MOST, AT_LEAST, WITHIN, IS = "at most", "at least", "within", "is"  # a claim's sense
PAPER, BEYOND = "paper", "beyond the paper"  # a claim's group
MARKS = {True: "✓", False: "✗", None: "–"}


class Reader(Protocol):
    """A value of a run's entry (None: not defined there), and whether the entry has it at all."""

    def __call__(self, entry: dict) -> Any: ...

    def present(self, entry: dict) -> bool: ...


@dataclass(frozen=True)
class Key:
    """The value at a dotted key path of a run's entry ("thrusters.sigma_min_min"): `Key(...)(entry)` (None where a
    key is missing) and `present(entry)` (a None value is present: the run did not define it)."""

    keys: str

    def find(self, entry: dict) -> tuple[bool, Any]:
        x = entry
        for k in self.keys.split("."):
            if not isinstance(x, dict) or k not in x:
                return False, None
            x = x[k]
        return True, x

    def __call__(self, entry: dict):
        return self.find(entry)[1]

    def present(self, entry: dict) -> bool:
        return self.find(entry)[0]


@dataclass(frozen=True)
class RelativeDifference:
    """100 (predicted - simulated) / simulated [%] of two key paths of a run's entry (None without both)."""

    predicted: Key
    simulated: Key

    def __call__(self, entry: dict) -> float | None:
        a, b = self.predicted(entry), self.simulated(entry)
        return None if a is None or not b else 100.0 * (a - b) / b

    def present(self, entry: dict) -> bool:
        return self.predicted.present(entry) and self.simulated.present(entry)


@dataclass(frozen=True)
class StopKind:
    """What ended the run: its stop reason up to the first colon ("left Q", "duration reached")."""

    def __call__(self, entry: dict) -> str | None:
        reason = entry.get("stop_reason")
        return None if reason is None else str(reason).split(":")[0]

    def present(self, entry: dict) -> bool:
        return "stop_reason" in entry


def _has(*keys: str, without: tuple[str, ...] = (), controller: str | None = None) -> Callable[[dict], bool]:
    """A predicate on a run's entry: a value at every key path of `keys`, none of the keys `without`, and the
    `controller` if given."""
    def applies(entry: dict) -> bool:
        return (all(Key(k)(entry) is not None for k in keys) and not any(k in entry for k in without)
                and (controller is None or entry.get("controller") == controller))
    return applies


@dataclass(frozen=True)
class Claim:
    """One claim. Args:
        id: its stable name. text: what it says, for a reader. reference: the paper's equation or figure (or the
        docs page of a feature beyond it). metric: the Reader of one entry's value (Key). unit: the value's.
        sense: AT_MOST, AT_LEAST, WITHIN (|value| <= bound) or IS (value == bound). bound: the bound.
        group: PAPER or BEYOND. runs: the runs of `ffdrake reproduce` it reads (summary["runs"]), the value the
        worst over them. ratio_to: a run whose same metric divides the value of the (one) run in `runs`.
        applies: for a summary without those runs (`ffdrake run`), which runs the metric means the same for (None:
        only reproduce's runs). section: a top-level entry of the summary read instead of the runs ("campaign").
    """

    id: str
    text: str
    reference: str
    metric: Reader
    unit: str
    sense: str
    bound: float | bool
    group: str
    runs: tuple[str, ...] = ()
    ratio_to: str | None = None
    applies: Callable[[dict], bool] | None = None
    section: str = "runs"

    def bound_text(self) -> str:
        """The bound as written ("≤ 0.05 mm", "≥ 20", "± 5 %", "yes")."""
        if self.sense == IS:
            return quantity(self.bound)
        text = significant(self.bound)
        mantissa, e, exponent = text.partition("e")
        if "." in mantissa:  # a bound is exact: no trailing zeros
            text = mantissa.rstrip("0").rstrip(".") + e + exponent
        symbol = {AT_MOST: "≤", AT_LEAST: "≥", WITHIN: "±"}[self.sense]
        return f"{symbol} {text} {self.unit}".rstrip()

    def satisfied_by(self, value) -> bool:
        if self.sense == IS:
            return value == self.bound
        if self.sense == AT_MOST:
            return value <= self.bound
        if self.sense == AT_LEAST:
            return value >= self.bound
        return abs(value) <= self.bound

    def worst(self, values: dict[str, Any]) -> str:
        """The name of the entry whose value is the furthest from holding."""
        if self.sense == IS:
            return next((n for n, v in values.items() if v != self.bound), next(iter(values)))
        key = {AT_MOST: lambda n: values[n], AT_LEAST: lambda n: -values[n], WITHIN: lambda n: abs(values[n])}
        return max(values, key=key[self.sense])


# The claims, in the order the page and the command line list them.
CLAIMS: tuple[Claim, ...] = (
    # The EE converges (Prop. 1; Fig. 2): 0.05 mm is analysis.CONVERGED_ERROR_M, the precision from which the EE
    # counts as converged (about 1e-3 of the 46 mm step). By 10 s the step has had about twice the time the paper's
    # Fig. 2 shows it needs to settle; an error above 0.05 mm then is a control that does not converge as (40) says.
    Claim("converges", "The decoupling control converges: the EE position error at 10 s",
          "Prop. 1, (40); Fig. 2", Key("error_mm_at.10"), "mm", AT_MOST, 0.05, PAPER, runs=("decoupling",)),
    # PD (49) leaves the momentum's disturbance C_eh h uncompensated, so its error does not decay (Sec. VII: "a
    # deviation on the end effector is induced"). A factor 20 between the two runs' errors at the same time separates
    # a persistent deviation from a slower transient (two converging laws with the same gains differ by far less).
    Claim("pd_deviates", "PD does not converge: its EE error at 10 s over the decoupling control's",
          "(49); Fig. 2", Key("error_mm_at.10"), "", AT_LEAST, 20.0, PAPER, runs=("pd",), ratio_to="decoupling"),
    # Without external forces h is constant (Sec. II). The runs integrate with a target accuracy of 1e-8; a drift
    # above it is a force that is not internal (a plant, coupling or logging error), not rounding. Runs with thrust
    # or a grasp (momentum exchanged with the target) change the momentum on purpose and are not read.
    Claim("momentum_conserved", "The momentum is conserved: max |h - h(0)| / |h(0)| over the runs without thrust",
          "Sec. II, (46)", Key("momentum_drift_rel"), "", AT_MOST, 1e-8, PAPER,
          applies=_has("momentum_drift_rel", without=("thrusters", "capture"))),
    # Leaving Q (32) once the EE has converged: the prediction integrates the same free-floating dynamics with the
    # EE held, from the simulated state at convergence. What differs is the residual EE motion below 0.05 mm and
    # the crossing's slope of sigma_min; 5 % of the time is far above the integrator's error and below what a wrong
    # drift (another momentum, another Z) gives.
    # Another run is read if it left Q (one that did not, e.g. without momentum, has no time to compare).
    Claim("leave_Q_predicted", "The time of leaving Q: predicted against simulated",
          "Sec. VI, (32)", RelativeDifference(Key("t_leave_Q_predicted"), Key("t_leave_Q_simulated")), "%", WITHIN, 5.0,
          PAPER, runs=("decoupling", "decoupling_6dof", "decoupling_nullspace"),
          applies=_has("region_Q.t_leave_Q_simulated", without=("thrusters",), controller="decoupling")),
    # Fig. 6: 20 models with 10 % mass and 40 % inertia and CoM uncertainty; the paper's worst deviation from the
    # nominal response is 3.5 mm. A worse worst case (failed members included, over the time they ran) is a
    # control less robust than the paper's.
    Claim("uncertain_models", "The worst uncertain model's deviation from the nominal response",
          "Fig. 6", Key("worst_deviation_mm_all"), "mm", AT_MOST, 3.5, PAPER, section="campaign"),
    # Q (32) with sigma_0 = 0.02, the paper's scenarios'. Sec. VI proposes thrusters against leaving Q; the run
    # without them leaves Q near 18 s, so staying above sigma_0 for the whole run is what the thrusters add.
    Claim("thrusters_in_Q", "Base thrusters keep the arm in Q: the smallest sigma_min(Jhat_m) of the run",
          "Sec. VI, (32); docs/thrusters.md", Key("thrusters.sigma_min_min"), "", AT_LEAST, 0.02, BEYOND,
          runs=("thrusters", "thrusters_naive")),
    # The window with a tumbling target, predicted from the converged state against the simulated one: the same
    # argument and bound as leave_Q_predicted, and another run read if it left Q.
    Claim("tumbling_window", "The tumbling target's window: predicted against simulated",
          "(32), docs/tumbling-target.md", RelativeDifference(Key("tumbling.window_predicted_s"),
                                                                   Key("tumbling.window_simulated_s")),
          "%", WITHIN, 5.0, BEYOND, runs=("tumbling_target",),
          applies=_has("tumbling.window_simulated_s", without=("thrusters", "capture"))),
    # observer_report.H_TOLERANCE: the observer's momentum estimate within 1 % of the truth from 5 s on, the bound
    # its docs state for the paper's momentum with a 30 Hz camera 50 ms late (docs/observer.md).
    Claim("observer_error", "The observer's momentum estimate: max |h_est - h| / |h| from 5 s on",
          "(46)-(48); docs/observer.md", Key("observer.h_error_rel_after_h_t"), "", AT_MOST, 0.01, BEYOND,
          applies=_has("observer")),
    Claim("captured", "The capture: the gripper closed on G", "docs/capture.md", Key("capture.captured"), "",
          IS, True, BEYOND, applies=_has("capture")),
    # capture_summary: the joined momentum below 1 % of its value at the grasp (0.1 mm/s of CoM speed) for good.
    Claim("at_rest", "The capture: the joined system brought to rest", "docs/capture.md",
          Key("capture.detumbled"), "", IS, True, BEYOND, applies=_has("capture")),
)


@dataclass(frozen=True)
class ClaimResult:
    """A claim against one summary: `value` (the worst over what it read; None if not run or without a value),
    `holds` (True, False, None: not run), `runs` (the entries read), `message` (one line)."""

    claim: Claim
    value: Any
    holds: bool | None
    runs: tuple[str, ...]
    message: str

    @property
    def mark(self) -> str:
        return MARKS[self.holds]

    def value_text(self) -> str:
        return value_text(self.claim, self.value)

    def as_dict(self) -> dict:
        c = self.claim
        return {"id": c.id, "text": c.text, "reference": c.reference, "value": self.value, "unit": c.unit,
                "sense": c.sense, "bound": c.bound, "holds": self.holds, "runs": list(self.runs),
                "message": self.message}


def _entries(claim: Claim, summary: dict) -> dict[str, dict]:
    if claim.section != "runs":
        entry = summary.get(claim.section)
        return {claim.section: entry} if isinstance(entry, dict) else {}
    runs = summary.get("runs", {})
    named = claim.runs + ((claim.ratio_to,) if claim.ratio_to else ())
    if named and all(n in runs for n in named):
        return {n: runs[n] for n in claim.runs}
    if claim.applies is None:
        return {}
    return {n: e for n, e in runs.items() if claim.applies(e)}


def _finite(x) -> bool:
    return isinstance(x, bool) or (isinstance(x, (int, float)) and math.isfinite(x))


def evaluate_claim(claim: Claim, summary: dict) -> ClaimResult:
    """`claim` against `summary` (summary.json's content)."""
    entries = _entries(claim, summary)
    if not entries:
        what = claim.section if claim.section != "runs" else ", ".join(claim.runs) or "run it applies to"
        return ClaimResult(claim, None, None, (), f"not run: no {what} in this summary")
    values = {n: claim.metric(e) for n, e in entries.items()}
    read = dict(entries)  # the entries read, the ratio's denominator with them
    missing = [n for n, v in values.items() if not _finite(v)]
    if claim.ratio_to:
        read[claim.ratio_to] = summary["runs"][claim.ratio_to]
        den = claim.metric(read[claim.ratio_to])
        missing += [claim.ratio_to] if not _finite(den) or not den else []
        values = values if missing else {n: v / den for n, v in values.items()}
    names = tuple(entries)
    if missing:
        ended = "; ".join(f"{n} ended at {quantity(read[n].get('t_stop'), 's')} ({StopKind()(read[n])})"
                          if "t_stop" in read[n] else n for n in missing)
        return ClaimResult(claim, None, False, names, f"no value: {ended}")
    worst = claim.worst(values)
    value = values[worst]
    holds = bool(claim.satisfied_by(value))
    where = f" ({worst})" if claim.section == "runs" else ""
    verb = "holds" if holds else "fails"
    return ClaimResult(claim, value, holds, names,
                       f"{verb}: {value_text(claim, value)}{where}, bound {claim.bound_text()}")


def value_text(claim: Claim, value) -> str:
    return quantity(value, "" if claim.sense == IS else claim.unit)


def evaluate(summary: dict, claims: tuple[Claim, ...] = CLAIMS) -> list[ClaimResult]:
    """Every claim against `summary`, in order."""
    return [evaluate_claim(c, summary) for c in claims]


def failed(results: list[ClaimResult]) -> list[ClaimResult]:
    return [r for r in results if r.holds is False]


def claims_table(results: list[ClaimResult], *, reference: bool = True) -> str:
    """The claims as an aligned text table, one line each: the mark, the claim, the value measured, the bound and
    (`reference`) the paper's equation or figure."""
    headers = ["", "claim", "measured", "bound"] + (["reference"] if reference else [])
    return table(headers, [[r.mark, r.claim.text, r.value_text(), r.claim.bound_text()]
                           + ([r.claim.reference] if reference else []) for r in results])


def failure_line(results: list[ClaimResult]) -> str:
    """One line naming each claim that fails and why ("" if none fails)."""
    bad = failed(results)
    if not bad:
        return ""
    return f"{len(bad)} claim(s) fail: " + "; ".join(f"{r.claim.id} ({r.message})" for r in bad)


# ---------------------------------------------------------------------------------------------------------------
# The short table of a run's metrics


@dataclass(frozen=True)
class Metric:
    """One row of a run's short table. Args: label (what it is), unit, read (the Reader of the run's entry),
    column: the header of its column in the command line's table of the runs (None: not a column there)."""

    label: str
    unit: str
    read: Reader
    column: str | None = None

    def present(self, entry: dict) -> bool:
        """Whether the run has this metric at all."""
        return self.read.present(entry)

    def text(self, entry: dict) -> str:
        return quantity(self.read(entry), self.unit)


RUN_METRICS: tuple[Metric, ...] = (
    Metric("ran until", "s", Key("t_stop"), "ended"),
    Metric("stopped by", "", StopKind(), "stopped by"),
    Metric("EE position error at 10 s", "mm", Key("error_mm_at.10"), "error at 10 s"),
    Metric("largest EE position error after 5 s", "mm", Key("max_error_mm_after_5s")),
    Metric("EE within 0.05 mm for good from", "s", Key("t_converged_0p05mm"), "converged"),
    Metric("momentum drift max |h - h(0)| / |h(0)|", "", Key("momentum_drift_rel"), "momentum drift"),
    Metric("momentum estimate error max |h_est - h| / max |h|", "", Key("estimator_error_rel")),
    Metric("leaves Q, predicted", "s", Key("t_leave_Q_predicted"), "leaves Q (pred.)"),
    Metric("leaves Q, simulated", "s", Key("t_leave_Q_simulated"), "leaves Q (sim.)"),
    Metric("thrusters: total impulse", "N s", Key("thrusters.total_impulse_Ns")),
    Metric("thrusters: propellant", "kg", Key("thrusters.propellant_kg")),
    Metric("thrusters: linear momentum below 1 % from", "s", Key("thrusters.t_linear_dumped_s")),
    Metric("thrusters: angular momentum below 1 % from", "s", Key("thrusters.t_angular_dumped_s")),
    Metric("thrusters: smallest sigma_min(Jhat_m)", "", Key("thrusters.sigma_min_min")),
    Metric("tumbling: largest position error of E on G once below 0.1 mm", "mm",
           Key("tumbling.max_position_after_mm")),
    Metric("tumbling: largest attitude error of E on G once below 0.01 deg", "deg",
           Key("tumbling.max_angle_after_deg")),
    Metric("observer: momentum estimate error from 5 s on", "", Key("observer.h_error_rel_after_h_t")),
    Metric("capture: captured", "", Key("capture.captured")),
    Metric("capture: gripper closed at", "s", Key("capture.grasp.t_grasp_s")),
    Metric("capture: relative speed at the grasp", "mm/s", Key("capture.grasp.relative_speed_mm_s")),
    Metric("capture: peak grasp force", "N", Key("capture.grasp.peak_force_N")),
    Metric("capture: at rest", "", Key("capture.detumbled")),
    Metric("capture: detumbled in", "s", Key("capture.detumble.time_to_detumble_s")),
    Metric("capture: propellant", "kg", Key("capture.propellant_kg")),
)


def run_rows(entry: dict) -> list[tuple[str, str]]:
    """The (label, value with unit) rows of a run's short table: the metrics it has, in RUN_METRICS' order."""
    return [(m.label, m.text(entry)) for m in RUN_METRICS if m.present(entry)]


def columns() -> tuple[Metric, ...]:
    """The metrics that are columns of the command line's table of the runs."""
    return tuple(m for m in RUN_METRICS if m.column)


def marks_of_run(name: str, results: list[ClaimResult]) -> str:
    """The claims that read run `name`, with their marks ("converges ✓ momentum_conserved ✓"); MISSING if none."""
    out = [f"{r.claim.id} {r.mark}" for r in results if name in r.runs or name == r.claim.ratio_to]
    return " ".join(out) or MISSING
