"""What a person reads on the command line and in tables: numbers at a sensible precision with their units, plain
aligned tables, and a progress bar in simulated seconds (tqdm, on stderr)."""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence

from tqdm import tqdm

DIGITS = 3
MISSING = "–"


def significant(x, digits: int = DIGITS) -> str:
    """`x` rounded to `digits` significant figures: fixed notation for 1e-3 <= |x| < 1e5 (18.1, 0.0157, 1230),
    else scientific with a short exponent (2.76e-4, 1.2e+7). Integers stay whole, booleans read yes / no, None reads
    MISSING, anything else is its str()."""
    if x is None:
        return MISSING
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, int):
        return str(x)
    if not isinstance(x, float):
        try:
            x = float(x)
        except (TypeError, ValueError):
            return str(x)
    if not math.isfinite(x):
        return str(x)
    if x == 0.0:
        return "0"
    rounded = float(f"{x:.{digits - 1}e}")  # 99.96 -> 100.0, so the decimals below count from the rounded value
    if 1e-3 <= abs(rounded) < 1e5:
        return f"{rounded:.{max(digits - 1 - math.floor(math.log10(abs(rounded))), 0)}f}"
    mantissa, exponent = f"{x:.{digits - 1}e}".split("e")
    return f"{mantissa}e{int(exponent):+d}" if int(exponent) > 0 else f"{mantissa}e{int(exponent)}"


def quantity(x, unit: str = "", digits: int = DIGITS) -> str:
    """`significant(x)` followed by its unit ("2.76e-4 mm"); no unit for a missing value or a dimensionless one."""
    text = significant(x, digits)
    return f"{text} {unit}" if unit and not isinstance(x, bool) and text != MISSING else text


def stop(reason: str | None, t_stop=None) -> str:
    """A run's stop reason for a table: its kind (the text before the colon of "KIND: WHAT at t = T s") and the time
    rounded ("left Q at 18.1 s"); a reason without a kind ("duration reached") as it is, None as MISSING."""
    if reason is None:
        return MISSING
    kind, colon, _ = reason.partition(":")
    return f"{kind} at {quantity(t_stop, 's')}" if colon and t_stop is not None else (kind if colon else reason)


def _numeric(text: str) -> bool:
    head = text.split(" ")[0]
    try:
        float(head)
    except ValueError:
        return head == MISSING
    return True


def table(headers: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """`rows` of text under `headers`, in columns two spaces apart: a column whose every cell is a number (with a
    unit) is right-aligned, the others left-aligned; a rule of dashes under the headers."""
    cells = [[str(c) for c in headers]] + [[str(c) for c in row] for row in rows]
    if any(len(r) != len(headers) for r in cells):
        raise ValueError("table: every row needs one cell per header.")
    widths = [max(len(r[k]) for r in cells) for k in range(len(headers))]
    right = [bool(rows) and all(_numeric(r[k]) for r in cells[1:]) for k in range(len(headers))]

    def line(row):
        return "  ".join(c.rjust(w) if r else c.ljust(w) for c, w, r in zip(row, widths, right)).rstrip()

    return "\n".join([line(cells[0]), "  ".join("-" * w for w in widths), *(line(r) for r in cells[1:])])


def simulated_time_bar(duration_s: float, desc: str, *, enabled: bool) -> tqdm:
    """A progress bar (stderr) of a run of `duration_s` simulated seconds: the simulated time done, the rate in
    simulated seconds per wall second, the wall time left and the postfix (`bar.set_postfix_str`). Move it with
    `bar.update(t - bar.n)`."""
    return tqdm(total=duration_s, desc=desc, unit="sim s", disable=not enabled, file=sys.stderr, leave=True,
                smoothing=0.1, dynamic_ncols=True,
                bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:g} s [{elapsed}<{remaining}, "
                           "{rate_fmt}{postfix}]")
