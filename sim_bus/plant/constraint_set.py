"""Parsing of a constraint set S: the wheels assumed not to slip longitudinally."""

from __future__ import annotations

from collections.abc import Sequence

WHEEL_NUMBERS: tuple[int, ...] = (1, 2, 3, 4)


def parse_constraint_set(constraint_set: str | Sequence[int]) -> tuple[int, ...]:
    """Return S as a sorted tuple of wheel numbers (1..4).

    Accepts a string of digits ("1234", "124", "14", "23") or a sequence of ints. Raises
    ``ValueError`` naming ``constraint_set`` for an empty set, an unknown wheel or a repeat.
    """
    if isinstance(constraint_set, str):
        text = constraint_set.strip()
        if not text.isdigit():
            raise ValueError(
                f"constraint_set: expected digits 1-4 such as '124', got {constraint_set!r}"
            )
        wheels = [int(character) for character in text]
    elif isinstance(constraint_set, Sequence) and not isinstance(constraint_set, bytes):
        wheels = []
        for item in constraint_set:
            if isinstance(item, bool) or not isinstance(item, int):
                raise ValueError(
                    f"constraint_set: expected wheel numbers 1-4, got {constraint_set!r}"
                )
            wheels.append(int(item))
    else:
        raise ValueError(
            f"constraint_set: expected a string or a sequence of ints, got {constraint_set!r}"
        )
    if not wheels:
        raise ValueError("constraint_set: must name at least one wheel, got an empty set")
    unknown = [wheel for wheel in wheels if wheel not in WHEEL_NUMBERS]
    if unknown:
        raise ValueError(f"constraint_set: unknown wheel(s) {unknown} in {constraint_set!r}")
    if len(set(wheels)) != len(wheels):
        raise ValueError(f"constraint_set: repeated wheel in {constraint_set!r}")
    return tuple(sorted(wheels))


def constraint_set_name(wheels: Sequence[int]) -> str:
    """The canonical string of a parsed set, e.g. (1, 2, 4) -> "124"."""
    return "".join(str(wheel) for wheel in wheels)
