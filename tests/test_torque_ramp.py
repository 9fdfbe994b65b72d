"""The torque ramp after a (re-)enable: no torque step into a freshly enabled drive."""

from __future__ import annotations

import pytest

from firmware_py.safety.torque_ramp import TorqueRamp

INF, NAN = float("inf"), float("nan")


def test_torque_starts_at_zero_on_enable_and_grows_linearly_to_the_command():
    ramp = TorqueRamp(full_nm=40.0, ramp_time_s=0.5)
    assert ramp.apply(40.0, 1.0, enabled=True) == 0.0
    assert ramp.apply(40.0, 1.125, enabled=True) == pytest.approx(10.0)
    assert ramp.apply(-40.0, 1.25, enabled=True) == pytest.approx(-20.0)
    assert ramp.apply(40.0, 1.5, enabled=True) == pytest.approx(40.0)
    assert ramp.apply(40.0, 9.0, enabled=True) == pytest.approx(40.0)


def test_a_small_command_inside_the_allowance_passes_unchanged():
    ramp = TorqueRamp(full_nm=40.0, ramp_time_s=0.5)
    ramp.apply(0.0, 0.0, enabled=True)
    assert ramp.apply(3.5, 0.25, enabled=True) == 3.5


def test_a_disable_sends_zero_and_the_next_enable_ramps_again():
    ramp = TorqueRamp(full_nm=40.0, ramp_time_s=0.5)
    ramp.apply(0.0, 0.0, enabled=True)
    assert ramp.apply(26.0, 2.0, enabled=True) == 26.0
    assert ramp.apply(26.0, 2.002, enabled=False) == 0.0  # the drive disabled itself
    assert ramp.allowance(2.004) == 0.0
    assert ramp.apply(26.0, 2.3, enabled=True) == 0.0  # re-enabled: from zero, not 26 N·m
    assert ramp.apply(26.0, 2.35, enabled=True) == pytest.approx(4.0)


def test_no_ramp_time_means_no_ramp():
    ramp = TorqueRamp(full_nm=40.0, ramp_time_s=0.0)
    assert ramp.apply(12.0, 0.0, enabled=True) == 12.0


@pytest.mark.parametrize(("full", "time"), [(0.0, 0.5), (40.0, -1.0), (float("nan"), 0.5)])
def test_unusable_parameters_are_refused(full, time):
    with pytest.raises(ValueError, match="TorqueRamp"):
        TorqueRamp(full_nm=full, ramp_time_s=time)


@pytest.mark.parametrize("ramp_time", [0.0, 0.5])
def test_apply_clips_to_exactly_the_allowance_at_every_time(ramp_time):
    """apply() computes the allowance inline: the same float as allowance(now) clipped, before,
    on and after the end of the ramp (and on a clock read that goes back)."""
    ramp = TorqueRamp(full_nm=40.0, ramp_time_s=ramp_time)
    ramp.apply(0.0, 1.0, enabled=True)
    times = [0.999, 1.0, 1.0 + 1e-12, 1.1, 1.3, 1.5 - 1e-15, 1.5, 1.5 + 1e-15, 2.0, float("nan")]
    for now in times:
        limit = ramp.allowance(now)
        for torque in (45.0, 39.0, 7.3, 0.0, -0.0, -7.3, -45.0, INF, -INF, NAN, 3):
            got = ramp.apply(torque, now, enabled=True)
            expected = min(max(torque, -limit), limit)
            assert repr(got) == repr(expected), (now, torque)
