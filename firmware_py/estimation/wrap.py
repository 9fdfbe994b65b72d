"""Modular arithmetic for wrapping node counters (edge count, edge timer, alive counter).

A node counter that wraps at ``modulus`` only tells us its value modulo ``modulus``; the host
recovers differences from two readings. Pure integer code: no floats, no clocks.
"""

from __future__ import annotations


def forward_delta(new: int, old: int, modulus: int) -> int:
    """Difference ``new - old`` of a counter that wraps at ``modulus``, in ``[0, modulus)``.

    Use it for counters that only run forward (a timer): the true difference is this value plus
    an unknown whole number of ``modulus``.
    """
    return (new - old) % modulus


def signed_delta(new: int, old: int, modulus: int) -> int:
    """Difference ``new - old`` of a wrapping up/down counter, in ``[-modulus/2, modulus/2)``.

    This is the true difference whenever the counter moved by less than half its range between
    the two readings (for a 16-bit edge count: fewer than 32768 edges).
    """
    half = modulus // 2
    return (new - old + half) % modulus - half
