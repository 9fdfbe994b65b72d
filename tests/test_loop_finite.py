"""The loop's finite check (a finite sum first, element by element only when it is not) says
exactly what ``math.isfinite`` on every value says, overflowing sums of finite values included."""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_py.runtime.loop import _all_finite

SPECIAL = (math.nan, math.inf, -math.inf, 1e308, -1e308, 0.0, -0.0, 5e-324)


def _reference(values: np.ndarray, *more: float) -> bool:
    return all(math.isfinite(v) for v in values.ravel().tolist()) and all(map(math.isfinite, more))


@pytest.mark.parametrize("seed", range(20))
def test_the_check_agrees_with_isfinite_on_random_and_special_values(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(200):
        values = rng.normal(scale=10.0 ** rng.integers(0, 300), size=rng.integers(0, 9))
        for index in rng.integers(0, max(1, len(values)), size=rng.integers(0, 3)):
            if len(values):
                values[index] = SPECIAL[rng.integers(len(SPECIAL))]
        more = tuple(float(SPECIAL[i]) for i in rng.integers(len(SPECIAL), size=3))
        assert _all_finite(values, *more) == _reference(values, *more)
        assert _all_finite(values) == _reference(values)
        assert _all_finite(tuple(values.tolist()), *more[:2]) == _reference(values, *more[:2])


def test_finite_values_whose_sum_overflows_are_finite() -> None:
    assert _all_finite(np.array([1e308, 1e308, -1e308]), 1e308, 1e308)
    assert not _all_finite(np.array([1e308, 1e308]), math.nan)
    assert not _all_finite(np.array([math.inf, -math.inf]))
    assert _all_finite(np.zeros((2, 3)))  # a matrix is checked element by element too
    assert not _all_finite(np.array([[0.0, math.nan]]))
