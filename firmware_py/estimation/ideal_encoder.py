"""Reference model of an ideal encoder node, for tests and the estimator benchmark. Pure numpy.

Not used at run time. Given a true wheel-angle trajectory (piecewise linear in time, so edge
instants are exact) it produces the WheelEncoder samples an ideal node would send: quadrature
edges at every multiple of 2π/CPR, an up/down count (forward edge at boundary k -> count k,
backward edge at boundary k -> count k - 1), edge times latched on a node timer (floor to the
tick, wrapping), ``SinceEdge`` truncated to ms and saturating at 255, ``NodeReset`` for the
first 100 ms after boot and an alive counter 0..14. Before its first edge the node reports a
pseudo-edge at its boot instant (forward, count at boot), as a node whose registers start at
zero does.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from firmware_py.estimation.sample import (
    ALIVE_COUNTER_MODULUS,
    SINCE_EDGE_LSB_S,
    SINCE_EDGE_SATURATED,
    EncoderSample,
)


class TrajectoryError(ValueError):
    """A trajectory or sampling grid handed to the encoder model is unusable."""


@dataclass(frozen=True)
class EdgeTrain:
    """Quadrature edges of a trajectory: time (s), boundary index k (angle k·2π/CPR), direction."""

    times_s: NDArray[np.float64]
    boundaries: NDArray[np.int64]
    forward: NDArray[np.bool_]

    @property
    def counts_after(self) -> NDArray[np.int64]:
        """Absolute up/down count right after each edge: k forward, k - 1 backward."""
        return self.boundaries - (~self.forward).astype(np.int64)


def _checked_trajectory(
    times_s: ArrayLike, angles_rad: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    times = np.asarray(times_s, dtype=np.float64)
    angles = np.asarray(angles_rad, dtype=np.float64)
    if times.ndim != 1 or times.shape != angles.shape or times.size < 2:
        raise TrajectoryError(
            f"trajectory needs matching 1-D times and angles with >= 2 points, "
            f"got shapes {times.shape} and {angles.shape}"
        )
    if not (np.all(np.isfinite(times)) and np.all(np.isfinite(angles))):
        raise TrajectoryError("trajectory times and angles must be finite")
    if np.any(np.diff(times) <= 0.0):
        raise TrajectoryError("trajectory times must be strictly increasing")
    return times, angles


def edge_train(times_s: ArrayLike, angles_rad: ArrayLike, counts_per_rev: int) -> EdgeTrain:
    """Every edge of the piecewise-linear angle trajectory (times s, angles rad), in time order."""
    times, angles = _checked_trajectory(times_s, angles_rad)
    position = angles * (counts_per_rev / (2.0 * math.pi))  # in edge steps
    chunks_t: list[NDArray[np.float64]] = []
    chunks_k: list[NDArray[np.int64]] = []
    chunks_f: list[NDArray[np.bool_]] = []
    for i in range(times.size - 1):
        ua, ub = position[i], position[i + 1]
        ta, dt = times[i], times[i + 1] - times[i]
        if ub > ua:  # forward crossings of boundaries k with ua < k <= ub
            ks = np.arange(math.floor(ua) + 1, math.floor(ub) + 1, dtype=np.int64)
            t = ta + (ks - ua) / (ub - ua) * dt
        elif ub < ua:  # backward crossings of boundaries k with ub < k <= ua
            ks = np.arange(math.floor(ua), math.floor(ub), -1, dtype=np.int64)
            t = ta + (ua - ks) / (ua - ub) * dt
        else:
            continue
        chunks_t.append(t)
        chunks_k.append(ks)
        chunks_f.append(np.full(ks.size, ub > ua))
    if not chunks_t:
        return EdgeTrain(np.empty(0), np.empty(0, dtype=np.int64), np.empty(0, dtype=bool))
    return EdgeTrain(np.concatenate(chunks_t), np.concatenate(chunks_k), np.concatenate(chunks_f))


def speed_profile(
    segments: Sequence[tuple[float, float]], start_time_s: float = 0.0, start_angle_rad: float = 0.0
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Piecewise-constant-speed trajectory from (duration s, speed rad/s) pairs: (times, angles)."""
    if not segments:
        raise TrajectoryError("speed profile needs at least one (duration, speed) segment")
    times = [start_time_s]
    angles = [start_angle_rad]
    for duration, speed in segments:
        if not (math.isfinite(duration) and duration > 0.0 and math.isfinite(speed)):
            raise TrajectoryError(f"bad speed segment (duration={duration!r}, speed={speed!r})")
        times.append(times[-1] + duration)
        angles.append(angles[-1] + speed * duration)
    return np.asarray(times), np.asarray(angles)


@dataclass(frozen=True)
class EncoderNodeModel:
    """An ideal encoder node: resolution, timer, wraps and its state at boot.

    ``count_at_boot`` / ``timer_at_boot`` are the raw EdgeCount / timer values at the boot
    instant ``boot_time_s`` (set them near the wraps to exercise wrap-around).
    ``host_latency_s`` is added to each sampling instant to make the host receive time.
    """

    counts_per_rev: int
    timer_hz: float = 1.0e6
    count_modulus: int = 2**16
    time_modulus: int = 2**24
    boot_time_s: float = 0.0
    count_at_boot: int = 0
    timer_at_boot: int = 0
    alive_at_first_frame: int = 0
    reset_flag_s: float = 0.1
    host_latency_s: float = 0.0


@dataclass(frozen=True)
class NodeRun:
    """Frames of one node plus the truth behind them, one entry per sampling instant.

    ``true_count`` is edges since boot (unwrapped, the node's count minus ``count_at_boot``);
    ``latest_edge_ticks`` / ``previous_edge_ticks`` are unwrapped node-timer ticks of the two
    latest edges (the boot pseudo-edge counts as the first; -1 where there is no previous one):
    the ideal input of the pure T method, usable where ``edges_since_boot`` >= 2.
    """

    samples: tuple[EncoderSample, ...]
    sample_times_s: NDArray[np.float64]
    true_angle_rad: NDArray[np.float64]
    true_velocity_rad_s: NDArray[np.float64]
    true_count: NDArray[np.int64]
    latest_edge_ticks: NDArray[np.int64]
    previous_edge_ticks: NDArray[np.int64]
    latest_forward: NDArray[np.bool_]
    edges_since_boot: NDArray[np.int64]


def _ticks(node: EncoderNodeModel, t: NDArray[np.float64]) -> NDArray[np.int64]:
    return node.timer_at_boot + np.floor((t - node.boot_time_s) * node.timer_hz).astype(np.int64)


def simulate_node(
    node: EncoderNodeModel,
    times_s: ArrayLike,
    angles_rad: ArrayLike,
    sample_times_s: ArrayLike,
) -> NodeRun:
    """Samples the node sends at ``sample_times_s`` (s) for the trajectory (times s, angles rad).

    The trajectory must cover the boot instant and every sampling instant.
    """
    times, angles = _checked_trajectory(times_s, angles_rad)
    samples_t = np.asarray(sample_times_s, dtype=np.float64)
    boot = node.boot_time_s
    if samples_t.ndim != 1 or samples_t.size == 0 or np.any(np.diff(samples_t) <= 0.0):
        raise TrajectoryError("sample times must be a non-empty, strictly increasing 1-D array")
    if boot < times[0] or samples_t[0] < boot or samples_t[-1] > times[-1]:
        raise TrajectoryError(
            f"trajectory [{times[0]}, {times[-1]}] s must cover boot {boot} s and samples "
            f"[{samples_t[0]}, {samples_t[-1]}] s"
        )
    step_per_rad = node.counts_per_rev / (2.0 * math.pi)
    train = edge_train(times, angles, node.counts_per_rev)
    after_boot = train.times_s > boot
    edge_t = train.times_s[after_boot]
    counts = train.counts_after[after_boot]
    forward = train.forward[after_boot]
    base = math.floor(float(np.interp(boot, times, angles)) * step_per_rad)
    # index 0: the boot pseudo-edge, then the real edges
    all_ticks = np.concatenate(([node.timer_at_boot], _ticks(node, edge_t)))
    all_counts = np.concatenate(([0], counts - base))
    all_forward = np.concatenate(([True], forward))
    latest = np.searchsorted(edge_t, samples_t, side="right")  # index into all_* arrays
    sample_ticks = _ticks(node, samples_t)
    ticks_per_lsb = node.timer_hz * SINCE_EDGE_LSB_S
    since = np.floor((sample_ticks - all_ticks[latest]) / ticks_per_lsb).astype(np.int64)
    since = np.minimum(since, SINCE_EDGE_SATURATED)
    segment = np.clip(np.searchsorted(times, samples_t, side="right") - 1, 0, times.size - 2)
    velocity = np.diff(angles)[segment] / np.diff(times)[segment]
    previous = np.where(latest > 0, all_ticks[np.maximum(latest - 1, 0)], -1)
    raw_counts = (node.count_at_boot + all_counts[latest]) % node.count_modulus
    raw_times = all_ticks[latest] % node.time_modulus
    samples = tuple(
        EncoderSample(
            host_time_s=float(samples_t[j] + node.host_latency_s),
            alive_counter=(node.alive_at_first_frame + j) % ALIVE_COUNTER_MODULUS,
            edge_count=int(raw_counts[j]),
            edge_time=int(raw_times[j]),
            since_edge_ms=int(since[j]),
            forward=bool(all_forward[latest[j]]),
            node_reset=bool(samples_t[j] - boot < node.reset_flag_s),
        )
        for j in range(samples_t.size)
    )
    return NodeRun(
        samples=samples,
        sample_times_s=samples_t,
        true_angle_rad=np.interp(samples_t, times, angles),
        true_velocity_rad_s=velocity,
        true_count=all_counts[latest],
        latest_edge_ticks=all_ticks[latest],
        previous_edge_ticks=previous,
        latest_forward=all_forward[latest],
        edges_since_boot=latest.astype(np.int64),
    )
