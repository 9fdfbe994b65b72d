"""`FirmwareIO.health` builds its `Health` by position (a keyword call of 25 fields costs µs a
tick): the order it passes them in must stay the dataclass's."""

from __future__ import annotations

import inspect

from firmware_py.safety.supervisor import Health, new_health

# what FirmwareIO.health passes, argument by argument (firmware_py/runtime/io.py)
PASSED_IN_ORDER = (
    "now",
    "encoder_age",
    "encoder_valid",
    "localization_age",
    "driver_age",
    "driver_fault",
    "driver_enabled",
    "rejected_frames",
    "consecutive_misses",
    "non_finite",
    "bus_error",
    "estop_active",
    "driver_error",
    "estop_age",
    "driver_disabled",
    "encoder_condition",
    "encoder_gap",
    "driver_torque",
    "commanded_torque",
    "foreign_frames",
    "foreign_frame",
    "tick_gap",
    "flood_ticks",
    "wheel_slip",
    "fault_reset_failure",
)


def test_health_takes_its_fields_in_the_order_the_io_passes_them() -> None:
    assert tuple(inspect.signature(new_health).parameters) == PASSED_IN_ORDER
    assert tuple(Health.__dataclass_fields__) == PASSED_IN_ORDER
