"""The supervisor's state machine, input by input (pure: no bus, no clock)."""

from __future__ import annotations

import dataclasses
import math

import pytest

from firmware_py.safety.supervisor import (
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
    from firmware_py.safety.supervisor import DBC_NAMES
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


# -- the conditions of issue 12 -----------------------------------------------------------------


@pytest.mark.parametrize(
    ("changes", "reason", "words"),
    [
        ({"tick_gap": 0.3}, FaultReason.LOOP_STALL, "no command to the drives for 300.0 ms"),
        ({"flood_ticks": 3}, FaultReason.RECEIVE_FLOOD, "3 ticks in a row"),
        (
            {"fault_reset_failure": "left drive still in FAULT 1.0 s after the reset"},
            FaultReason.FAULT_RESET_FAILED,
            "left drive still in FAULT",
        ),
        (
            {"foreign_frames": 2, "foreign_frame": "TorqueCommandL (0x020)"},
            FaultReason.FOREIGN_SENDER,
            "2 frame(s) on the daemon's own ids (TorqueCommandL (0x020))",
        ),
        (
            {"driver_disabled": (False, True)},
            FaultReason.DRIVER_DISABLED,
            "right drive not enabled",
        ),
    ],
)
def test_each_new_condition_leaves_running_at_once_and_names_it(changes, reason, words):
    sup = running()
    assert sup.update(healthy(0.004, **changes)) is State.FAULT
    assert sup.reason is reason
    assert words in sup.detail
    assert not sup.torque_allowed


def test_a_tick_gap_within_the_drive_timeout_and_a_short_flood_are_tolerated():
    sup = running()
    assert sup.update(healthy(0.004, tick_gap=0.019, flood_ticks=2)) is State.RUNNING


def test_a_momentarily_unknown_enable_state_is_not_a_disabled_drive():
    sup = running()  # a status not fresh this tick: driver silence decides, not DriverDisabled
    assert sup.update(healthy(0.004, driver_enabled=(True, False))) is State.RUNNING


def test_estop_silence_after_it_was_heard_is_an_active_stop():
    sup = running()
    assert sup.update(healthy(0.004, estop_age=0.1)) is State.RUNNING
    assert sup.update(healthy(0.304, estop_age=0.301)) is State.ESTOP
    assert sup.reason is FaultReason.ESTOP_SILENT
    assert "silent for 301 ms" in sup.detail
    assert sup.reset(0.31)
    assert sup.update(healthy(0.32, estop_age=0.4)) is State.ESTOP  # still silent: no way out
    assert sup.reset(0.33)
    assert sup.update(healthy(0.34, estop_age=0.01, driver_enabled=(False, False))) is State.READY


def test_a_required_estop_node_must_be_heard_before_ready():
    sup = Supervisor(SupervisorLimits(estop_required=True))
    assert sup.update(healthy(0.0, driver_enabled=(False, False))) is State.INIT
    assert sup.update(healthy(0.002, driver_enabled=(False, False), estop_age=0.0)) is State.READY


def test_torque_implausible_only_once_it_lasts_longer_than_its_time():
    sup = running()
    spoofed = {"driver_torque": (40.0, -12.0), "commanded_torque": (-20.0, -12.0)}
    assert sup.update(healthy(0.010, **spoofed)) is State.RUNNING
    assert sup.update(healthy(0.100, **spoofed)) is State.RUNNING
    assert sup.update(healthy(0.112, **spoofed)) is State.FAULT
    assert sup.reason is FaultReason.TORQUE_IMPLAUSIBLE
    assert "left drive applies +40.0 N·m, commanded -20.0 N·m" in sup.detail


def test_a_short_torque_mismatch_within_the_time_is_forgiven():
    sup = running()
    sup.update(healthy(0.010, driver_torque=(30.0, 0.0), commanded_torque=(0.0, 0.0)))
    sup.update(healthy(0.090, driver_torque=(1.0, 0.0), commanded_torque=(0.0, 0.0)))
    assert sup.update(healthy(0.2, driver_torque=(30.0, 0.0))) is State.RUNNING


def test_a_foreign_frame_counted_before_a_reset_is_not_reported_again():
    sup = running()
    sup.update(healthy(0.004, foreign_frames=1))
    assert sup.reason is FaultReason.FOREIGN_SENDER
    assert sup.update(healthy(0.005, foreign_frames=3)) is State.FAULT  # more while latched
    assert sup.reset(0.006)
    assert sup.update(healthy(0.008, foreign_frames=3, driver_enabled=(False, False))) is (
        State.READY
    )
    assert sup.update(healthy(0.010, foreign_frames=4)) is State.FAULT  # the sender is back
    assert sup.detail.startswith("1 frame(s)")


def _invalid_for(sup: Supervisor, wheel: int, **changes) -> State:
    valid = tuple(w != wheel for w in range(1, 5))
    state = State.RUNNING
    for k in range(15):
        state = sup.update(healthy(0.004 + 0.002 * k, encoder_valid=valid, **changes))
    return state


def test_a_late_encoder_is_not_reported_as_an_encoder_fault():
    from firmware_py.safety.supervisor import EncoderCondition

    late = (EncoderCondition.OK, EncoderCondition.LATE, EncoderCondition.OK, EncoderCondition.OK)
    sup = running()
    assert _invalid_for(sup, 2, encoder_condition=late, encoder_gap=(None, 0.035, None, None)) is (
        State.FAULT
    )
    assert sup.reason is FaultReason.ENCODER_LATE
    assert "encoder 2 late" in sup.detail and "35.0 ms between its frames" in sup.detail


@pytest.mark.parametrize(
    ("condition", "words"),
    [("SENSOR_FAULT", "reports SensorFault"), ("REINITIALISING", "re-initialising")],
)
def test_an_invalid_encoder_names_why(condition, words):
    from firmware_py.safety.supervisor import EncoderCondition

    conditions = [EncoderCondition.OK] * 4
    conditions[2] = EncoderCondition[condition]
    sup = running()
    assert _invalid_for(sup, 3, encoder_condition=tuple(conditions)) is State.FAULT
    assert sup.reason is FaultReason.ENCODER_FAULT
    assert f"encoder 3 {words}" in sup.detail


def test_a_spun_out_wheel_is_wheel_spin_not_an_encoder_fault():
    sup = running()
    slip = (0.0, 3.0, 0.0, 0.0)
    for k in range(200):
        state = sup.update(healthy(0.004 + 0.002 * k, wheel_slip=slip))
        if state is State.FAULT:
            break
    assert sup.reason is FaultReason.WHEEL_SPIN
    assert "wheel 2 spun out: slip +3.00 m/s" in sup.detail
    assert sup.transitions[-1].time == pytest.approx(0.004 + 0.2, abs=0.003)


def test_slip_below_the_limit_is_normal_skid_steering():
    sup = running()
    for k in range(200):
        assert sup.update(healthy(0.004 + 0.002 * k, wheel_slip=(0.4, -0.6, 0.6, -0.4))) is (
            State.RUNNING
        )


@pytest.mark.parametrize(
    "limits",
    [{"estop_timeout_s": 0.0}, {"flood_ticks": 0}, {"torque_tolerance_nm": math.nan}],
)
def test_unusable_limits_are_refused_naming_the_field(limits):
    key = next(iter(limits))
    with pytest.raises(ValueError, match=f"SupervisorLimits.{key}"):
        SupervisorLimits(**limits)


def test_the_deploy_fault_table_lists_every_reason_with_its_dbc_name_and_code():
    import re
    from pathlib import Path

    from firmware_py.safety.supervisor import DBC_NAMES

    doc = (Path(__file__).resolve().parents[1] / "docs" / "deploy.md").read_text(encoding="utf-8")
    section = doc.split("## Faults and how to clear them", 1)[1]
    rows = re.findall(r"^\| `(\w+)` \| (\d+) \| (\w+) \| (.+?) \| (.+?) \|$", section, re.M)
    table = {name: int(code) for name, code, _state, _trigger, _reset in rows}
    expected = {DBC_NAMES[r]: int(r) for r in FaultReason if r is not FaultReason.NONE}
    assert table == expected
    states = {name: state for name, _code, state, _t, _r in rows}
    assert states["EStop"] == states["EStopTimeout"] == "ESTOP"
    assert states["Shutdown"] == "SAFE"


@pytest.mark.parametrize(
    ("changes", "reason"),
    [
        ({"fault_reset_failure": "left drive still reports FAULT"}, FaultReason.FAULT_RESET_FAILED),
        ({"foreign_frames": 1}, FaultReason.FOREIGN_SENDER),
    ],
)
def test_a_failed_reset_or_a_second_sender_ends_init_at_once_with_its_own_reason(changes, reason):
    sup = Supervisor(SupervisorLimits(startup_timeout_s=2.0))
    assert sup.update(healthy(0.0, driver_fault=(True, False))) is State.INIT
    assert sup.update(healthy(0.01, driver_fault=(True, False), **changes)) is State.FAULT
    assert sup.reason is reason


def test_a_drive_fault_during_init_still_waits_for_the_startup_timeout():
    sup = Supervisor(SupervisorLimits(startup_timeout_s=0.1))
    assert sup.update(healthy(0.0, driver_fault=(True, False))) is State.INIT
    assert sup.update(healthy(0.05, driver_fault=(True, False))) is State.INIT  # reset under way
    assert sup.update(healthy(0.2, driver_fault=(True, False))) is State.FAULT
    assert sup.reason is FaultReason.STARTUP_TIMEOUT
