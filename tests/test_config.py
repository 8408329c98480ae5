"""Shared config validation: errors name the field and the allowed range."""

from __future__ import annotations

import math

import pytest

from common.config import check_bool, check_range


@pytest.mark.parametrize("value", [-0.1, 1.5, math.nan, math.inf, "0.5", True, None])
def test_out_of_range_or_non_number_names_field_and_range(value):
    with pytest.raises(ValueError, match=r"^rate: .* is outside \[0, 1\]$"):
        check_range("rate", value, 0, 1)


def test_open_lower_bound_and_custom_wording():
    check_range("speed", 0.5, 0.0, 1.0, low_open=True)
    with pytest.raises(ValueError, match=r"outside \(0.0, 1.0\]"):
        check_range("speed", 0.0, 0.0, 1.0, low_open=True)
    with pytest.raises(ValueError, match=r"outside \(0, 1\] m/s"):
        check_range("speed", 2.0, 0.0, 1.0, low_open=True, allowed="(0, 1] m/s")


def test_bool_must_be_a_bool():
    check_bool("lockstep", False)
    with pytest.raises(ValueError, match="lockstep: 1 must be true or false"):
        check_bool("lockstep", 1)
