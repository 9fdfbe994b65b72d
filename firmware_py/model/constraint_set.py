"""Constraint sets: which wheels are assumed not to slip longitudinally."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from itertools import combinations

from firmware_py.model.parameters import WHEELS


class ConstraintSetError(ValueError):
    """A constraint set that is not a non-empty subset of wheels 1..4."""


@dataclass(frozen=True, slots=True)
class ConstraintSet:
    """A non-empty set S ⊆ {1, 2, 3, 4} of wheels without longitudinal slip.

    ``label`` is the paper's notation ("1234", "124", "14", …).  The wheels not in S are *free*;
    each free wheel adds one auxiliary velocity (its longitudinal slip rate, rad/s).
    """

    wheels: tuple[int, ...]

    def __post_init__(self) -> None:
        if not self.wheels:
            raise ConstraintSetError(
                "constraint set is empty: name at least one wheel of 1, 2, 3, 4"
            )
        bad = [w for w in self.wheels if w not in WHEELS]
        if bad:
            raise ConstraintSetError(
                f"constraint set names wheel {bad[0]!r}: wheels are 1, 2, 3, 4"
            )
        if len(set(self.wheels)) != len(self.wheels):
            raise ConstraintSetError(f"constraint set {self.label!r} repeats a wheel")
        if tuple(sorted(self.wheels)) != self.wheels:
            object.__setattr__(self, "wheels", tuple(sorted(self.wheels)))

    @classmethod
    def parse(cls, value: str | int | Iterable[int]) -> ConstraintSet:
        """From "124", 124 or (1, 2, 4)."""
        if isinstance(value, bool):
            raise ConstraintSetError(f"constraint set {value!r} is not a set of wheels")
        if isinstance(value, int):
            value = str(value)
        if isinstance(value, str):
            text = value.strip()
            if not text:
                raise ConstraintSetError(
                    "constraint set is empty: name at least one wheel of 1, 2, 3, 4"
                )
            if not text.isdigit():
                raise ConstraintSetError(
                    f"constraint set {value!r} is not a string of wheel numbers like '124'"
                )
            return cls(tuple(int(c) for c in text))
        try:
            wheels = tuple(int(w) for w in value)
        except (TypeError, ValueError) as exc:
            raise ConstraintSetError(f"constraint set {value!r} is not a set of wheels") from exc
        return cls(wheels)

    @property
    def label(self) -> str:
        return "".join(str(w) for w in self.wheels)

    @property
    def free_wheels(self) -> tuple[int, ...]:
        """Wheels allowed to slip longitudinally, in ascending order (one extra η each)."""
        return tuple(w for w in WHEELS if w not in self.wheels)

    @property
    def dof(self) -> int:
        """m = n − l: number of auxiliary velocities (3 chassis + one per free wheel)."""
        return 3 + len(self.free_wheels)

    def __str__(self) -> str:
        return self.label


PAPER_SETS: tuple[str, ...] = ("1234", "124", "134", "14", "23")


def all_constraint_sets() -> tuple[ConstraintSet, ...]:
    """All 15 non-empty subsets of the four wheels, largest first."""
    sets = []
    for size in (4, 3, 2, 1):
        sets.extend(ConstraintSet(c) for c in combinations(WHEELS, size))
    return tuple(sets)
