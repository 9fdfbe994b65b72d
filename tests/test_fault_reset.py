"""The fault-reset protocol: a rising edge, a pulse, then wait for ready or fail with a reason."""

from __future__ import annotations

import pytest

from firmware_py.safety.fault_reset import FaultResetSequence, ResetPhase
from sim_bus.devices.motor_driver import DriveState, EmulatedDriver

OK = (False, False)
FRESH = (True, True)


def test_levels_are_low_then_high_for_the_pulse_then_low():
    seq = FaultResetSequence(pulse_s=0.015, timeout_s=1.0)
    seq.begin(0.0)
    levels = [seq.step(0.01 * k, (True, True), FRESH) for k in range(6)]
    assert levels[0] == (False, False)  # rising edge guaranteed for CiA 402 bit 7
    assert levels[1:3] == [(True, True), (True, True)]
    assert levels[3:] == [(False, False)] * 3
    assert seq.phase is ResetPhase.WAITING


def test_done_once_both_drives_report_ready_after_the_pulse_began():
    seq = FaultResetSequence()
    seq.begin(0.0)
    assert seq.step(0.0, OK, FRESH) == (False, False)  # ready before any reset: not yet done
    assert seq.phase is ResetPhase.PULSE
    seq.step(0.01, (True, False), FRESH)
    seq.step(0.02, OK, FRESH)
    assert seq.phase is ResetPhase.DONE
    assert not seq.active and seq.failure is None


@pytest.mark.parametrize(
    ("faulted", "fresh", "words"),
    [
        ((False, True), FRESH, "right drive still reports FAULT 1.00 s after the fault reset"),
        (OK, (False, True), "left drive: no fresh status 1.00 s after the fault reset"),
    ],
)
def test_a_drive_that_does_not_come_back_fails_with_its_reason(faulted, fresh, words):
    seq = FaultResetSequence(timeout_s=1.0)
    seq.begin(5.0)
    t = 5.0
    while seq.active:
        seq.step(t, faulted, fresh)
        t += 0.01
    assert seq.phase is ResetPhase.FAILED
    assert seq.failure is not None and words in seq.failure
    assert t == pytest.approx(6.0, abs=0.02)


def test_a_native_drive_latched_by_a_command_timeout_is_cleared_by_the_sequence():
    drive = EmulatedDriver("L", torque_limit_nm=40.0, command_timeout_s=0.02)
    enable = {"Enable": 1, "FaultReset": 0, "TorqueSetpoint": 5.0, "CommandTimeout": 0}
    drive.on_command(enable, 0)
    drive.update(100_000)  # the loop stalled for 0.1 s
    assert drive.state is DriveState.FAULT
    seq = FaultResetSequence()
    seq.begin(0.1)
    t = 0.1
    while seq.active:
        level, _ = seq.step(t, (drive.state is DriveState.FAULT, False), FRESH)
        command = {"Enable": 0, "FaultReset": int(level), "TorqueSetpoint": 0.0}
        drive.on_command(command | {"CommandTimeout": 0}, round(t * 1e6))
        t += 0.002
    assert seq.phase is ResetPhase.DONE
    assert drive.state is DriveState.DISABLED


@pytest.mark.parametrize(("pulse", "timeout"), [(0.0, 1.0), (0.5, 0.4)])
def test_unusable_times_are_refused_naming_the_key(pulse, timeout):
    with pytest.raises(ValueError, match=r"safety\.fault_reset"):
        FaultResetSequence(pulse_s=pulse, timeout_s=timeout)
