"""ffdrake.console: rounding to significant figures (it reads back within half a unit of the last figure), the
aligned table."""

import math

import pytest
from hypothesis import given, strategies as st

from ffdrake.console import MISSING, quantity, significant, table

finite = st.floats(allow_nan=False, allow_infinity=False, min_value=-1e300, max_value=1e300).filter(
    lambda x: x == 0.0 or abs(x) > 1e-300)


@given(finite)
def test_significant_reads_back_within_half_a_unit_of_the_third_figure(x):
    text = significant(x)
    back = float(text)
    # 3 figures: the rounding error is at most half a unit of the third, 5e-3 of the leading figure's unit
    assert abs(back - x) <= 5e-3 * 10 ** math.floor(math.log10(abs(x))) * (1 + 1e-9) if x else back == 0.0
    mantissa = text.lstrip("-").split("e")[0]
    figures = mantissa.replace(".", "").lstrip("0")
    assert len(figures if "." in mantissa else figures.rstrip("0")) <= 3  # no more figures than asked (1230: 3)


@pytest.mark.parametrize("x, text", [(0.0002762504599351275, "2.76e-4"), (18.117, "18.1"), (99.96, "100"),
                                     (1234.5, "1230"), (0.0157, "0.0157"), (None, MISSING), (True, "yes"), (7, "7")])
def test_significant_examples(x, text):
    assert significant(x) == text


def test_quantity_has_its_unit_only_for_a_value():
    assert quantity(2.76e-4, "mm") == "2.76e-4 mm"
    assert quantity(None, "mm") == MISSING
    assert quantity(False, "s") == "no"


def test_table_aligns_numbers_right_and_text_left():
    lines = table(["run", "error"], [["decoupling", "2.76e-4 mm"], ["pd", "0.0123 mm"]]).splitlines()
    assert lines[0].startswith("run ") and lines[1].startswith("----------  ")
    assert lines[2].endswith("2.76e-4 mm") and lines[3].endswith(" 0.0123 mm")
    assert len({len(line) for line in lines}) == 1
    with pytest.raises(ValueError):
        table(["a", "b"], [["only one"]])


def test_stop_keeps_the_kind_and_rounds_the_time():
    from ffdrake.console import stop
    from ffdrake.simulation import DURATION_REACHED, stop_kind, stop_reason
    reason = stop_reason("left Q", "sigma_min(Jhat_m) = 0.01995 < sigma_0 = 0.02", 18.117)
    assert stop(reason, 18.117) == f"{stop_kind(reason)} at 18.1 s"
    assert stop(DURATION_REACHED, 15.0) == DURATION_REACHED and stop(None) == MISSING
