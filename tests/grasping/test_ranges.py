"""grasping.ranges: declared ranges and the NaN / inf walker shared by the scenario and training-config readers."""

import math
from dataclasses import dataclass
from typing import ClassVar

import pytest
from hypothesis import given
from hypothesis import strategies as st

from grasping.ranges import Range, check_ranges, non_finite


@dataclass
class _Config:
    RANGES: ClassVar[dict] = {"x": Range(0.0, 1.0, "m", open_lo=True), "xs": Range(1, 5)}
    x: float = 0.5
    xs: tuple = (1, 2)
    free: float = -7.0  # no range declared: left alone


def test_check_ranges_names_the_field_the_value_and_the_range():
    check_ranges(_Config())
    with pytest.raises(ValueError, match=r"^cfg\.x: expected > 0 and <= 1 m, got 0\.0$"):
        check_ranges(_Config(x=0.0), "cfg.")
    with pytest.raises(ValueError, match=r"^xs\[1\]: expected >= 1 and <= 5, got 6$"):
        check_ranges(_Config(xs=(1, 6)))
    with pytest.raises(ValueError, match=r"^x: expected a finite number, got nan$"):
        check_ranges(_Config(x=math.nan))


def test_non_finite_names_every_bad_number_by_its_key_in_file_order():
    data = {"a": 1.0, "b": {"c": [0.0, math.inf], "_tag": math.nan}, "d": -math.inf, "e": "nan"}
    assert non_finite(data) == ["b.c[1]: expected a finite number, got inf", "d: expected a finite number, got -inf"]
    assert non_finite(math.nan) == ["value: expected a finite number, got nan"]
    assert non_finite({"x": [1.0] * 10}, limit=5)[-1].startswith("more than 5 values")


finite = st.floats(allow_nan=False, allow_infinity=False)
nested = st.recursive(finite | st.integers() | st.text(max_size=3),
                      lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=3), inner, max_size=4),
                      max_leaves=30)


@given(nested)
def test_finite_data_has_no_complaint(data):
    assert non_finite(data) == []


@given(nested, st.sampled_from([math.nan, math.inf, -math.inf]))
def test_one_bad_number_anywhere_is_found(data, bad):
    assert len(non_finite({"k": [data, bad]})) == 1
