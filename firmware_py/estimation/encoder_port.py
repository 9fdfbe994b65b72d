"""The encoder port: decoded WheelEncoder1..4 frames -> per-wheel angle, velocity, validity, age.

Each wheel has its own :class:`~firmware_py.estimation.MTEstimator` (mixed frequency/period
velocity, see ``docs/velocity-estimation.md``). The port maps frame names to wheels, turns the
raw signals into :class:`~firmware_py.estimation.EncoderSample` and adds the host-side freshness
check. It never reads a clock: frames carry their receive time and callers pass ``now`` (both on
the runtime's clock). Units: rad, rad/s, s; angles and velocities of the wheel about its axle,
positive when it drives the platform forward (per-wheel ``wheel_signs`` fix mirrored mounting).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

from firmware_py.estimation import (
    AnomalyCounters,
    EncoderSample,
    EncoderSampleError,
    FrameVerdict,
    MTEstimator,
    MTParameters,
    VelocityEstimate,
)
from firmware_py.estimation.sample import ALIVE_COUNTER_MODULUS, SINCE_EDGE_SATURATED
from ssmp_config.schema import EstimatorSection

WHEEL_COUNT = 4
_SIGNALS = (
    "AliveCounter",
    "NodeReset",
    "EdgeDirection",
    "SensorFault",
    "EdgeCount",
    "EdgeTime",
    "SinceEdge",
)
_FLAGS = ("NodeReset", "EdgeDirection", "SensorFault")
_WHEEL_INDEX = {f"WheelEncoder{w}": w - 1 for w in range(1, WHEEL_COUNT + 1)}


class EncoderPortError(ValueError):
    """Bad use of the encoder port: wheel index, ``now``, or configuration."""


class EncoderFrameError(ValueError):
    """A WheelEncoder frame lacks a signal or carries a value its signal cannot hold."""


class EncoderFrame(Protocol):
    """What the port needs of a decoded frame (``hal.codec.DecodedFrame`` fits)."""

    @property
    def name(self) -> str:
        """Frame name from the DBC, e.g. ``"WheelEncoder3"``."""
        ...

    @property
    def signals(self) -> Mapping[str, Any]:
        """Raw integer signal values by signal name."""
        ...

    @property
    def timestamp(self) -> float:
        """Host receive time (s) on the runtime's clock."""
        ...


@dataclass(frozen=True)
class EncoderPortConfig:
    """Estimator parameters shared by the four wheels, plus each wheel's mounting sign (+1/-1)."""

    estimator: MTParameters
    wheel_signs: tuple[int, int, int, int] = (1, 1, 1, 1)

    def __post_init__(self) -> None:
        if not isinstance(self.estimator, MTParameters):
            raise EncoderPortError(
                f"estimator must be MTParameters, got {type(self.estimator).__name__}"
            )
        signs = tuple(self.wheel_signs)
        if len(signs) != WHEEL_COUNT or any(isinstance(s, bool) or s not in (1, -1) for s in signs):
            raise EncoderPortError(
                f"estimator.wheel_signs must be four values of +1 or -1, got {self.wheel_signs!r}"
            )

    @classmethod
    def from_section(cls, section: EstimatorSection) -> EncoderPortConfig:
        """From the typed, validated ``estimator`` section (no checks again); every wheel
        mounted with sign +1."""
        return cls(
            estimator=MTParameters(
                counts_per_rev=section.counts_per_rev,
                timer_hz=section.timer_hz,
                max_edge_age_s=section.max_edge_age_s,
                stale_after_s=section.stale_after_s,
            )
        )


@dataclass(frozen=True, slots=True)
class WheelReading:
    """One wheel as the controller sees it at ``now``.

    ``angle_rad``: accumulated angle (rad, continuous across node resets); ``velocity_rad_s``:
    angular velocity (rad/s), 0.0 when not ``valid``; ``valid``: fresh, no fault, initialised;
    ``bounded``: the velocity is an upper-bound estimate (no edge recently), not an exact mean;
    ``age_s``: time since the frame behind the estimate was received (s, inf if none);
    ``reset_count``: node resets seen on this wheel (flagged or inferred).
    """

    angle_rad: float
    velocity_rad_s: float
    valid: bool
    bounded: bool
    age_s: float
    reset_count: int


def _int_signal(frame_name: str, signals: Mapping[str, Any], signal: str) -> int:
    try:
        value = signals[signal]
    except KeyError:
        raise EncoderFrameError(f"{frame_name}: signal {signal} missing") from None
    if isinstance(value, bool):
        return int(value)
    if isinstance(value, int):
        return value
    if isinstance(value, float) and value.is_integer():
        return int(value)
    raise EncoderFrameError(f"{frame_name}: signal {signal}={value!r} is not an integer")


def sample_from_frame(frame: EncoderFrame) -> EncoderSample:
    """Raw signals of a WheelEncoder frame as an estimator sample (checks flags are 0/1)."""
    name = frame.name
    raw = {s: _int_signal(name, frame.signals, s) for s in _SIGNALS}
    for flag in _FLAGS:
        if raw[flag] not in (0, 1):
            raise EncoderFrameError(f"{name}: signal {flag}={raw[flag]!r} is not 0 or 1")
    timestamp = frame.timestamp
    if isinstance(timestamp, bool) or not isinstance(timestamp, int | float):
        raise EncoderFrameError(f"{name}: timestamp {timestamp!r} is not a number")
    return EncoderSample(
        host_time_s=float(timestamp),
        alive_counter=raw["AliveCounter"],
        edge_count=raw["EdgeCount"],
        edge_time=raw["EdgeTime"],
        since_edge_ms=raw["SinceEdge"],
        forward=raw["EdgeDirection"] == 1,
        node_reset=raw["NodeReset"] == 1,
        sensor_fault=raw["SensorFault"] == 1,
    )


def _within(signal: Any, limit: int | None) -> bool:
    """Every value of ``signal`` decodes as a plain int in ``0..limit - 1``."""
    if limit is None or not signal.is_identity or signal.is_signed:
        return False
    low, high = signal.raw_range
    return low >= 0 and high < limit


_INF = math.inf
WheelColumns = tuple[tuple[float, ...], tuple[bool, ...], tuple[float, ...]]
"""Four wheels' ``(velocities rad/s, valid flags, ages s)`` (:meth:`EncoderPort.columns`)."""


class EncoderPort:
    """Four wheel estimators fed from decoded WheelEncoder1..4 frames (wheels numbered 1..4)."""

    def __init__(self, config: EncoderPortConfig) -> None:
        if not isinstance(config, EncoderPortConfig):
            raise EncoderPortError(f"config must be EncoderPortConfig, got {type(config).__name__}")
        self._config = config
        self._estimators = tuple(MTEstimator(config.estimator) for _ in range(WHEEL_COUNT))
        self._wheels = tuple(zip(self._estimators, config.wheel_signs, strict=True))
        self._stale_after_s = config.estimator.stale_after_s

    @property
    def config(self) -> EncoderPortConfig:
        """The configuration the port was built with."""
        return self._config

    def update(self, frame: EncoderFrame) -> None:
        """Feed one decoded frame; frames not named WheelEncoder1..4 are ignored."""
        index = _WHEEL_INDEX.get(frame.name)
        if index is None:
            return
        signals = frame.signals
        try:
            alive = signals["AliveCounter"]
            reset = signals["NodeReset"]
            direction = signals["EdgeDirection"]
            fault = signals["SensorFault"]
            count = signals["EdgeCount"]
            edge_time = signals["EdgeTime"]
            since = signals["SinceEdge"]
        except KeyError:
            alive = None  # sample_from_frame names the missing signal
        timestamp = frame.timestamp
        if (
            alive.__class__ is int
            and reset.__class__ is int
            and direction.__class__ is int
            and fault.__class__ is int
            and count.__class__ is int
            and edge_time.__class__ is int
            and since.__class__ is int
            and timestamp.__class__ is float
            and reset in (0, 1)
            and direction in (0, 1)
            and fault in (0, 1)
        ):  # the decoder's plain ints: straight to the estimator's fields
            try:
                self._estimators[index].update_fields(
                    timestamp,
                    alive,
                    count,
                    edge_time,
                    since,
                    direction == 1,
                    reset == 1,
                    fault == 1,
                )
            except EncoderSampleError as exc:
                raise EncoderFrameError(f"{frame.name}: {exc}") from exc
            return
        sample = sample_from_frame(frame)  # the exact checks: raises naming signal and value
        try:
            self._estimators[index].update(sample)
        except EncoderSampleError as exc:
            raise EncoderFrameError(f"{frame.name}: {exc}") from exc

    def updater(self, wheel: int, *, checked: bool = True) -> Callable[..., FrameVerdict]:
        """The estimator update of ``wheel`` (1..4) on a frame's plain values, what
        :meth:`update` does for a decoded frame without building one:
        ``update(timestamp s, alive, count, edge_time, since, forward, reset, fault)``, the
        flags bool or 0/1 (:meth:`MTEstimator.update_fields`, bound once; it raises
        ``EncoderSampleError`` on a bad field). ``checked=False``: for values already known
        good (:meth:`MTEstimator.update_in_range`: a decoder whose ranges are the
        estimator's)."""
        estimator = self._estimators[self._index(wheel)]
        return estimator.update_fields if checked else estimator.update_in_range

    def frame_updater(self, wheel: int, signals: Iterable[Any]) -> Callable[..., FrameVerdict]:
        """:meth:`updater` for the decoder of a WheelEncoder frame whose ``signals`` (the DBC's
        signal specs: ``name``, ``is_identity``, ``is_signed``, ``raw_range``) are given: the
        unchecked update when every value the decoder accepts is a plain int the estimator
        takes (its ranges inside the estimator's moduli: the decoder's checks are the
        estimator's), else the checked one."""
        params = self._config.estimator
        limits = {
            "AliveCounter": ALIVE_COUNTER_MODULUS,
            "EdgeCount": params.count_modulus,
            "EdgeTime": params.time_modulus,
            "SinceEdge": SINCE_EDGE_SATURATED + 1,
        }
        fits = {signal.name for signal in signals if _within(signal, limits.get(signal.name))}
        return self.updater(wheel, checked=not fits.issuperset(limits))

    def _index(self, wheel: int) -> int:
        if isinstance(wheel, bool) or not isinstance(wheel, int) or not 1 <= wheel <= WHEEL_COUNT:
            raise EncoderPortError(f"wheel must be an integer 1..{WHEEL_COUNT}, got {wheel!r}")
        return wheel - 1

    def estimate(self, wheel: int) -> VelocityEstimate:
        """The estimator's own latest estimate of ``wheel`` (no freshness check, no sign)."""
        return self._estimators[self._index(wheel)].estimate

    def anomalies(self, wheel: int) -> AnomalyCounters:
        """Anomaly counters of ``wheel``: missing, repeated, late, faults, resets, gaps."""
        return self._estimators[self._index(wheel)].counters

    def condition_counts(self) -> tuple[tuple[int, int, int], ...]:
        """Wheels 1..4: ``(fault_frames, reset_count, stale_gaps)`` of each :meth:`anomalies`
        (:attr:`MTEstimator.condition_counts`, no snapshot objects)."""
        first, second, third, fourth = self._estimators
        return (
            first.condition_counts,
            second.condition_counts,
            third.condition_counts,
            fourth.condition_counts,
        )

    def reading(self, wheel: int, now: float) -> WheelReading:
        """Angle, velocity, validity and age of ``wheel`` (1..4) at host time ``now`` (s)."""
        index = self._index(wheel)
        if isinstance(now, bool) or not isinstance(now, int | float) or not math.isfinite(now):
            raise EncoderPortError(f"now must be a finite time in s, got {now!r}")
        estimator = self._estimators[index]
        est = estimator.estimate
        sign = self._config.wheel_signs[index]
        age = max(0.0, now - est.host_time_s) if math.isfinite(est.host_time_s) else math.inf
        valid = est.valid and age <= self._config.estimator.stale_after_s
        return WheelReading(
            angle_rad=sign * est.angle_rad,
            velocity_rad_s=sign * est.velocity_rad_s if valid else 0.0,
            valid=valid,
            bounded=valid and est.bounded,
            age_s=age,
            reset_count=estimator.reset_count,
        )

    def readings(self, now: float) -> tuple[WheelReading, WheelReading, WheelReading, WheelReading]:
        """Readings of wheels 1, 2, 3, 4 at host time ``now`` (s) (each as :meth:`reading`)."""
        reading = self.reading
        return (reading(1, now), reading(2, now), reading(3, now), reading(4, now))

    def columns(self, now: float) -> WheelColumns:
        """What a tick needs of the four wheels at host time ``now`` (s), as plain tuples in
        wheel order 1..4: ``(velocities rad/s, valid flags, ages s)`` — each the same value as
        the :meth:`reading`'s ``velocity_rad_s``, ``valid`` and ``age_s``, without building
        readings (the loop's hot path: :class:`~firmware_py.runtime.io.FirmwareIO`)."""
        if not (now.__class__ is float and now - now == 0.0):
            return _columns_of(self.readings(now))  # checks ``now``; ints as :meth:`reading`
        stale = self._stale_after_s
        (first, s1), (second, s2), (third, s3), (fourth, s4) = self._wheels
        # each wheel: its estimate's velocity, valid flag and receive time; the age since then
        # (0 for a frame stamped after ``now``, inf before any), fresh within ``stale``
        v1, ok1, _, _, _, _, _, t1 = first.estimate_values
        v2, ok2, _, _, _, _, _, t2 = second.estimate_values
        v3, ok3, _, _, _, _, _, t3 = third.estimate_values
        v4, ok4, _, _, _, _, _, t4 = fourth.estimate_values
        a1 = (now - t1 if now > t1 else 0.0) if t1 - t1 == 0.0 else _INF
        a2 = (now - t2 if now > t2 else 0.0) if t2 - t2 == 0.0 else _INF
        a3 = (now - t3 if now > t3 else 0.0) if t3 - t3 == 0.0 else _INF
        a4 = (now - t4 if now > t4 else 0.0) if t4 - t4 == 0.0 else _INF
        ok1, ok2, ok3, ok4 = (
            ok1 and a1 <= stale,
            ok2 and a2 <= stale,
            ok3 and a3 <= stale,
            ok4 and a4 <= stale,
        )
        return (
            (
                s1 * v1 if ok1 else 0.0,
                s2 * v2 if ok2 else 0.0,
                s3 * v3 if ok3 else 0.0,
                s4 * v4 if ok4 else 0.0,
            ),
            (ok1, ok2, ok3, ok4),
            (a1, a2, a3, a4),
        )


def _columns_of(readings: tuple[WheelReading, ...]) -> WheelColumns:
    return (
        tuple(r.velocity_rad_s for r in readings),
        tuple(r.valid for r in readings),
        tuple(r.age_s for r in readings),
    )
