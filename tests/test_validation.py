"""The package's shared argument checks."""

import numpy as np
import pytest

from sb3_difffp.common.validation import is_count, is_finite_number, is_int, is_number


@pytest.mark.parametrize("value", [0, 3, -2, np.int64(5), np.int32(-1)])
def test_integers(value):
    assert is_int(value) and is_number(value)


@pytest.mark.parametrize("value", [True, False, 1.0, "1", None, np.float32(2.0), [1]])
def test_not_integers(value):
    assert not is_int(value)


def test_minimum_and_counts():
    assert is_int(5, 5) and not is_int(4, 5)
    assert is_count(0) and is_count(np.int64(7)) and not is_count(-1) and not is_count(True)


@pytest.mark.parametrize("value", [0.5, -3, np.float32(1.5), np.int16(2)])
def test_numbers(value):
    assert is_number(value)


@pytest.mark.parametrize("value", [True, "0.5", None, complex(1, 0), np.array([1.0])])
def test_not_numbers(value):
    assert not is_number(value)


@pytest.mark.parametrize("value, finite", [(1.5, True), (np.float32(-2), True), (float("inf"), False), (float("nan"), False)])
def test_finite_numbers(value, finite):
    assert is_finite_number(value) is finite
