"""trajectory.kind: command — the reference unicycle integrated from motion commands."""

from __future__ import annotations

import itertools
import math

import pytest

from firmware_py.config import ConfigError, parse_section
from firmware_py.trajectory import (
    CommandLimits,
    CommandMode,
    CommandReference,
    CommandState,
    CommandVerdict,
    MotionCommand,
    TrajectoryError,
    make_trajectory,
)
from ssmp_config.schema import TrajectorySection

DT = 0.002  # s, the default control period
LIMITS = CommandLimits(
    max_speed_m_s=1.0,
    max_yaw_rate_rad_s=1.0,
    max_accel_m_s2=0.5,
    max_yaw_accel_rad_s2=1.0,
    max_jerk_m_s3=2.0,
    max_yaw_jerk_rad_s3=4.0,
    stop_decel_m_s2=0.4,
    timeout_s=0.5,
)


def drive(
    reference: CommandReference, v: float, omega: float, until: float, start: float = 0.0
) -> list:
    """Send (v, omega) at 50 Hz and sample at 500 Hz from ``start`` to ``until`` (s)."""
    samples = []
    steps = round((until - start) / DT)
    for k in range(steps + 1):
        t = start + k * DT
        if k % 10 == 0:
            reference.command(t, MotionCommand(v, omega), running=True)
        samples.append(reference.sample(t))
    return samples


def test_follows_a_command_within_acceleration_and_jerk_limits() -> None:
    reference = CommandReference(LIMITS)
    samples = drive(reference, 0.8, 0.0, until=5.0)
    speeds = [s.v for s in samples]
    accels = [s.v_dot for s in samples]
    assert max(abs(a) for a in accels) <= LIMITS.max_accel_m_s2 + 1e-9
    jerks = [(b - a) / DT for a, b in itertools.pairwise(accels)]
    assert max(abs(j) for j in jerks) <= LIMITS.max_jerk_m_s3 + 1e-6
    assert speeds[-1] == pytest.approx(0.8)
    assert max(speeds) <= 0.8 + 1e-9  # no overshoot
    assert samples[-1].y == pytest.approx(0.0, abs=1e-12)
    # the path is the integral of the speed
    distance = sum(0.5 * (a + b) * DT for a, b in itertools.pairwise(speeds))
    assert samples[-1].x == pytest.approx(distance, rel=1e-6)
    assert reference.state is CommandState.FOLLOWING


def test_a_constant_turn_traces_a_circle_of_radius_v_over_omega() -> None:
    reference = CommandReference(LIMITS)
    samples = drive(reference, 0.5, 0.25, until=30.0)
    late = [s for s in samples if s.t > 10.0]
    assert all(s.v == pytest.approx(0.5) and s.omega == pytest.approx(0.25) for s in late)
    radius = 0.5 / 0.25
    centres = [(s.x - radius * math.sin(s.phi), s.y + radius * math.cos(s.phi)) for s in late]
    xs, ys = zip(*centres, strict=True)
    assert max(xs) - min(xs) < 1e-6 and max(ys) - min(ys) < 1e-6  # one fixed centre


def test_commands_above_the_limits_are_clipped_and_flagged() -> None:
    reference = CommandReference(LIMITS)
    verdict = reference.command(0.0, MotionCommand(3.0, -2.0), running=True)
    assert verdict is CommandVerdict.CLIPPED and reference.last_clipped
    assert reference.clipped_commands == 1
    samples = drive(reference, 3.0, -2.0, until=8.0, start=0.02)
    assert samples[-1].v == pytest.approx(LIMITS.max_speed_m_s)
    assert samples[-1].omega == pytest.approx(-LIMITS.max_yaw_rate_rad_s)
    assert reference.command(8.0, MotionCommand(0.5, 0.1), running=True) is CommandVerdict.ACCEPTED
    assert not reference.last_clipped


def test_commands_while_not_running_are_ignored_and_counted() -> None:
    reference = CommandReference(LIMITS)
    for k in range(5):
        verdict = reference.command(k * 0.02, MotionCommand(0.5, 0.0), running=False)
        assert verdict is CommandVerdict.IGNORED
    assert reference.ignored_commands == 5
    sample = reference.sample(1.0)
    assert (sample.v, sample.x) == (0.0, 0.0) and reference.state is CommandState.HOLDING


def test_non_finite_commands_are_rejected_and_change_nothing() -> None:
    reference = CommandReference(LIMITS)
    drive(reference, 0.5, 0.0, until=2.0)
    before = reference.sample(2.0)
    assert reference.command(2.0, MotionCommand(math.nan, 0.0), running=True) == "rejected"
    assert reference.command(2.0, MotionCommand(0.1, math.inf), running=True) == "rejected"
    assert reference.rejected_commands == 2
    assert reference.sample(2.0) == before


def test_timeout_stops_at_the_configured_deceleration_then_holds() -> None:
    reference = CommandReference(LIMITS)
    drive(reference, 1.0, 0.0, until=6.0)  # at full speed, last command at t = 6.0 s
    samples = [reference.sample(6.0 + k * DT) for k in range(1, 3001)]
    assert reference.timeouts == 1
    before_timeout = [s for s in samples if s.t <= 6.0 + LIMITS.timeout_s]
    assert all(s.v == pytest.approx(1.0) for s in before_timeout)  # still following
    decels = [s.v_dot for s in samples]
    assert min(decels) == pytest.approx(-LIMITS.stop_decel_m_s2, rel=1e-6)
    assert samples[-1].v == 0.0 and samples[-1].v_dot == 0.0
    assert reference.state is CommandState.HOLDING
    stopped = [s for s in samples if s.v == 0.0]
    assert stopped[0].x == pytest.approx(stopped[-1].x)  # holds its position
    # stop distance: v²/(2d) plus what the jerk-limited ramp of the deceleration adds
    travelled = stopped[0].x - reference_x_at(samples, 6.0 + LIMITS.timeout_s)
    d, j = LIMITS.stop_decel_m_s2, LIMITS.max_jerk_m_s3
    assert 1.0 / (2 * d) < travelled < 1.0 / (2 * d) + 1.0 * d / j + 1e-3


def reference_x_at(samples: list, t: float) -> float:
    return min(samples, key=lambda s: abs(s.t - t)).x


def test_a_timed_out_stop_in_a_turn_stays_on_the_arc() -> None:
    reference = CommandReference(LIMITS)
    drive(reference, 0.5, 0.2, until=10.0)
    samples = [reference.sample(10.0 + k * DT) for k in range(1, 3001)]
    moving = [s for s in samples if s.v > 1e-3]
    assert all(s.omega / s.v == pytest.approx(0.4) for s in moving)  # curvature kept
    radius = 2.5
    centres = [(s.x - radius * math.sin(s.phi), s.y + radius * math.cos(s.phi)) for s in samples]
    xs, ys = zip(*centres, strict=True)
    assert max(xs) - min(xs) < 1e-6 and max(ys) - min(ys) < 1e-6
    assert reference.state is CommandState.HOLDING


def test_a_new_command_after_the_stop_resumes() -> None:
    reference = CommandReference(LIMITS)
    drive(reference, 0.5, 0.0, until=1.0)
    reference.sample(5.0)
    assert reference.state is CommandState.HOLDING
    samples = drive(reference, 0.3, 0.0, until=10.0, start=5.0)
    assert reference.state is CommandState.FOLLOWING and samples[-1].v == pytest.approx(0.3)


def test_mode_stop_and_pause_stop_without_a_timeout() -> None:
    reference = CommandReference(LIMITS)
    drive(reference, 0.5, 0.0, until=3.0)
    stop = MotionCommand(0.5, 0.0, CommandMode.STOP)
    assert reference.command(3.0, stop, running=True) is CommandVerdict.ACCEPTED
    assert reference.state is CommandState.STOPPING
    assert reference.sample(3.1).v < 0.5
    reference.sample(6.0)
    assert reference.state is CommandState.HOLDING and reference.timeouts == 0
    drive(reference, 0.5, 0.0, until=9.0, start=6.0)
    reference.stop(9.0)
    assert reference.state is CommandState.STOPPING


def test_reset_starts_at_the_given_pose_at_rest() -> None:
    reference = CommandReference(LIMITS)
    drive(reference, 0.5, 0.0, until=3.0)
    reference.reset(3.0, (1.0, 2.0, math.pi / 2))
    sample = reference.sample(3.0)
    assert (sample.x, sample.y, sample.phi, sample.v) == (1.0, 2.0, math.pi / 2, 0.0)
    samples = drive(reference, 0.5, 0.0, until=6.0, start=3.0)
    assert samples[-1].x == pytest.approx(1.0) and samples[-1].y > 2.0


def test_sample_times_must_not_go_back() -> None:
    reference = CommandReference(LIMITS)
    reference.sample(1.0)
    with pytest.raises(TrajectoryError, match="before the last sample"):
        reference.sample(0.5)


def command_trajectory(raw: dict) -> object:
    return make_trajectory(parse_section(TrajectorySection, raw, "trajectory"))


def test_factory_builds_the_command_kind_with_its_limits() -> None:
    reference = command_trajectory({"kind": "command", "command": {"timeout_s": 0.25}})
    assert isinstance(reference, CommandReference)
    assert reference.limits.timeout_s == 0.25 and reference.limits.max_speed_m_s == 1.0
    circle = parse_section(TrajectorySection, {"kind": "circle"}, "trajectory")
    assert isinstance(make_trajectory(circle, override="command"), CommandReference)
    ramped = command_trajectory({"kind": "command", "start_ramp_s": 5.0})
    assert isinstance(ramped, CommandReference)  # its own limits replace the start ramp


@pytest.mark.parametrize(
    ("section", "message"),
    [
        ({"kind": "command", "command": {"timeout_s": 0}}, r"^trajectory\.command\.timeout_s:"),
        ({"kind": "circle", "command": {"max_jerk": 1}}, r"^trajectory\.command\.max_jerk:"),
        ({"kind": "command", "command": [1]}, r"^trajectory\.command: must be a mapping"),
        ({"kind": "command", "command": {"max_speed_m_s": "fast"}}, "max_speed_m_s"),
    ],
)
def test_factory_rejects_bad_limits_naming_the_key(section: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message) as info:
        command_trajectory(section)
    assert "\n" not in str(info.value)


def test_a_decoded_frame_becomes_a_command() -> None:
    from hal.codec import Codec

    tx, rx = Codec.default(), Codec.default()
    frame = rx.decode(
        tx.encode("MotionCommand", {"Mode": 1, "LinearVelocity": 0.5, "YawRate": -0.2})
    )
    assert frame is not None
    assert MotionCommand.from_signals(frame.signals) == MotionCommand(
        0.5, -0.2, CommandMode.VELOCITY
    )
    stop = MotionCommand.from_signals({"Mode": 0, "LinearVelocity": 0.0, "YawRate": 0.0})
    assert stop is not None and stop.mode is CommandMode.STOP
    assert MotionCommand.from_signals({"Mode": 3, "LinearVelocity": 0.0, "YawRate": 0.0}) is None
