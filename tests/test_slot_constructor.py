"""The fast constructor's objects are the dataclass's own: type, fields, equality, hash,
immutability and pickling; slots inherited from a base dataclass take the descriptor path."""

from __future__ import annotations

import dataclasses
import pickle

import pytest

from firmware_py.slot_constructor import slot_constructor
from firmware_py.trajectory.base import TrajectorySample, new_sample


@dataclasses.dataclass(frozen=True, slots=True)
class _Base:
    a: float


@dataclasses.dataclass(frozen=True, slots=True)
class _Derived(_Base):
    b: float = 2.0


def test_a_built_sample_is_the_dataclass_object():
    values = (1.0, 2.0, 3.0, 0.1, 1.0, 0.1, -0.5, 0.25)
    built, reference = new_sample(*values), TrajectorySample(*values)
    assert type(built) is TrajectorySample
    assert built == reference and hash(built) == hash(reference)
    assert dataclasses.astuple(built) == values
    assert pickle.loads(pickle.dumps(built)) == reference
    with pytest.raises(dataclasses.FrozenInstanceError):
        built.x = 0.0  # type: ignore[misc]


def test_inherited_slots_are_stored_through_their_descriptors():
    make = slot_constructor(_Derived)
    built = make(1.0)
    assert type(built) is _Derived and built == _Derived(1.0, 2.0)
    assert make(a=3.0, b=4.0) == _Derived(3.0, 4.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        built.a = 0.0  # type: ignore[misc]


def test_the_ios_health_constructor_builds_the_dataclass_with_its_defaults():
    from firmware_py.safety.supervisor import Health, new_health

    fields = dict(
        now=1.0,
        encoder_age=(0.001,) * 4,
        encoder_valid=(True,) * 4,
        localization_age=0.002,
        driver_age=(0.003, None),
        driver_fault=(False, True),
        driver_enabled=(True, False),
        rejected_frames=3,
        consecutive_misses=1,
        bus_error="bus off",
    )
    built = new_health(**fields)
    assert type(built) is Health and built == Health(**fields)
    assert built.wheel_slip is None and built.commanded_torque == (0.0, 0.0)
