"""Odometry out: signals within the DBC ranges (encodable), and the send schedule."""

from __future__ import annotations

import math

import pytest

from firmware_py.mission.odometry import (
    POSE_FRAME,
    TWIST_FRAME,
    OdometrySchedule,
    odometry_signals,
)
from hal.codec import Codec


def test_a_sample_encodes_and_decodes_to_itself() -> None:
    signals = odometry_signals((12.345, -6.5, 3.0), (0.8, -0.05, 0.3), 2, 0.04)
    assert signals.saturated == ()
    tx, rx = Codec.default(), Codec.default()
    pose = rx.decode(tx.encode(POSE_FRAME, signals.pose))
    twist = rx.decode(tx.encode(TWIST_FRAME, signals.twist))
    assert pose is not None and twist is not None
    assert pose.signals["PositionX"] == pytest.approx(12.345, abs=5e-4)
    assert pose.signals["SlipEstimate"] == pytest.approx(0.04, abs=1e-3)
    assert twist.signals["Heading"] == pytest.approx(3.0, abs=2e-4)
    assert twist.signals["State"] == 2 and twist.signals["YawRate"] == pytest.approx(0.3)


def test_out_of_range_and_non_finite_values_are_saturated_and_named() -> None:
    signals = odometry_signals((2000.0, 0.0, 7.0), (9.0, -2.0, 0.0), 3, math.nan)
    assert set(signals.saturated) == {
        "OdometryPose.PositionX",
        "OdometryPose.SlipEstimate",
        "OdometryTwist.VelocityX",
        "OdometryTwist.VelocityY",
    }
    assert signals.pose["SlipEstimate"] == 0.0 and signals.pose["PositionX"] == 1048.575
    assert signals.twist["Heading"] == pytest.approx(7.0 - 2 * math.pi)  # wrapped, not clipped
    codec = Codec.default()
    codec.encode(POSE_FRAME, signals.pose)  # the codec accepts every saturated value
    codec.encode(TWIST_FRAME, signals.twist)


def test_schedule_is_due_once_per_period_without_bursts() -> None:
    schedule = OdometrySchedule(0.02)
    ticks = [k * 0.002 for k in range(101)]  # 0.2 s at 500 Hz
    due = [t for t in ticks if schedule.due(t)]
    assert len(due) == 11 and due[0] == 0.0
    assert schedule.due(1.0) and not schedule.due(1.001)  # a gap: one send, not 40
    with pytest.raises(ValueError, match="period_s must be > 0"):
        OdometrySchedule(0.0)
