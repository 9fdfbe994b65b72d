"""The supervisor's state machine, input by input (pure: no bus, no clock)."""

from __future__ import annotations

import dataclasses

import pytest

from firmware_py.runtime.supervisor import (
    FaultReason,
    Health,
    State,
    Supervisor,
    SupervisorLimits,
)


def healthy(now: float, **changes) -> Health:
    base = Health(
        now=now,
        encoder_age=(0.001,) * 4,
        encoder_valid=(True,) * 4,
        localization_age=0.001,
        driver_age=(0.002, 0.002),
        driver_fault=(False, False),
        driver_enabled=(True, True),
        rejected_frames=0,
        consecutive_misses=0,
    )
    return dataclasses.replace(base, **changes)


def running() -> Supervisor:
    sup = Supervisor(SupervisorLimits())
    sup.start()
    assert sup.update(healthy(0.0, driver_enabled=(False, False))) is State.READY
    assert sup.update(healthy(0.002)) is State.RUNNING
    return sup


def test_init_ready_running_only_with_enabled_drivers():
    sup = Supervisor(SupervisorLimits())
    assert sup.update(healthy(0.0, localization_age=None)) is State.INIT
    assert sup.update(healthy(0.001, encoder_valid=(True, False, True, True))) is State.INIT
    assert sup.update(healthy(0.002, driver_enabled=(False, False))) is State.READY
    assert sup.update(healthy(0.004)) is State.READY  # start() not asked yet
    sup.start()
    assert sup.update(healthy(0.006, driver_enabled=(True, False))) is State.READY
    assert sup.update(healthy(0.008)) is State.RUNNING
    assert sup.torque_allowed


@pytest.mark.parametrize(
    ("changes", "reason"),
    [
        ({"encoder_age": (0.001, 0.5, 0.001, 0.001)}, FaultReason.ENCODER_SILENT),
        ({"localization_age": 0.3}, FaultReason.LOCALIZATION_SILENT),
        ({"driver_age": (0.002, 0.2)}, FaultReason.DRIVER_SILENT),
        ({"driver_fault": (True, False)}, FaultReason.DRIVER_FAULT),
        ({"rejected_frames": 21}, FaultReason.E2E_REJECTIONS),
        ({"non_finite": True}, FaultReason.NON_FINITE),
        ({"consecutive_misses": 5}, FaultReason.DEADLINE_MISSES),
        ({"bus_error": "bus off"}, FaultReason.BUS_ERROR),
        (
            {"driver_error": "right driver: torque 19 N·m commanded while not enabled"},
            FaultReason.DRIVER_FAULT,
        ),
    ],
)
def test_each_fault_path_leaves_running(changes, reason):
    sup = running()
    assert sup.update(healthy(0.004, **changes)) is State.FAULT
    assert sup.reason is reason
    assert not sup.torque_allowed
    assert sup.transitions[-1].source is State.RUNNING
    # FAULT is latched: healthy inputs do not leave it, only reset() does.
    assert sup.update(healthy(0.006)) is State.FAULT
    assert sup.reset(0.008)
    assert sup.update(healthy(0.010)) is State.READY


def test_rejections_below_the_limit_within_the_window_are_tolerated():
    sup = running()
    for k in range(200):  # 20 rejections spread over 2 s: never more than 10 in 1 s
        assert sup.update(healthy(0.01 * k, rejected_frames=k // 10)) is State.RUNNING


def test_estop_overrides_and_needs_release_and_reset():
    sup = running()
    assert sup.update(healthy(0.004, estop_active=True)) is State.ESTOP
    assert sup.reason is FaultReason.ESTOP
    assert sup.update(healthy(0.006)) is State.ESTOP  # released, but no reset yet
    assert sup.reset(0.008)
    assert sup.update(healthy(0.010, driver_enabled=(False, False))) is State.READY


def test_stop_request_is_terminal():
    sup = running()
    sup.request_stop(0.004, "SIGTERM")
    assert sup.state is State.SAFE
    assert sup.update(healthy(0.006)) is State.SAFE
    assert not sup.reset(0.008)


def test_startup_timeout_when_an_input_never_arrives():
    sup = Supervisor(SupervisorLimits(startup_timeout_s=0.1))
    for k in range(60):
        state = sup.update(healthy(0.002 * k, driver_age=(0.002, None)))
    assert state is State.FAULT
    assert sup.reason is FaultReason.STARTUP_TIMEOUT


def test_an_encoder_invalid_for_longer_than_its_timeout_is_a_fault():
    sup = running()
    invalid = (True, True, False, True)
    assert sup.update(healthy(0.004, encoder_valid=invalid)) is State.RUNNING  # one frame: fine
    assert sup.update(healthy(0.006)) is State.RUNNING
    for k in range(12):
        state = sup.update(healthy(0.008 + 0.002 * k, encoder_valid=invalid))
    assert state is State.FAULT
    assert sup.reason is FaultReason.ENCODER_FAULT
    assert "encoder 3" in sup.detail


def test_states_and_fault_reasons_match_the_dbc_value_tables():
    from firmware_py.runtime.supervisor import DBC_NAMES
    from hal.codec import Codec

    codec = Codec.default()
    for reason in FaultReason:
        assert codec.choice_value("ControllerHeartbeat", "FaultReason", DBC_NAMES[reason]) == reason
    names = {State.ESTOP: "EStop"}
    for state in State:
        name = names.get(state, state.name.capitalize())
        assert codec.choice_value("ControllerHeartbeat", "State", name) == state


def test_fault_lines_count_from_the_run_start() -> None:
    from ssmp_tools.simulation import fault_lines

    sup = running()
    sup.update(healthy(0.5, driver_fault=(True, False)))
    assert fault_lines(sup) == ["FAULT at t = 0.500 s: driver_fault (left driver reports FAULT)"]
    assert fault_lines(sup, origin=0.25)[0].startswith("FAULT at t = 0.250 s: driver_fault")
