"""Validation of numeric parameters for the simulator's settings (one place for all of them).

Each check returns the value as a float or raises ``error`` (``ValueError`` or a subclass) with a
one-line message naming ``key``.
"""

from __future__ import annotations

import math
from typing import Any


def real(key: str, value: Any, error: type[ValueError] = ValueError) -> float:
    """``value`` as a finite float."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise error(f"{key}: expected a number, got {value!r}")
    number = float(value)
    if not math.isfinite(number):
        raise error(f"{key}: expected a finite number, got {value!r}")
    return number


def positive(key: str, value: Any, error: type[ValueError] = ValueError) -> float:
    """``value`` as a finite float > 0."""
    number = real(key, value, error)
    if number <= 0.0:
        raise error(f"{key}: must be > 0, got {value!r}")
    return number


def non_negative(key: str, value: Any, error: type[ValueError] = ValueError) -> float:
    """``value`` as a finite float >= 0."""
    number = real(key, value, error)
    if number < 0.0:
        raise error(f"{key}: must be >= 0, got {value!r}")
    return number
