"""Benchmark: relative velocity error of the pure M, pure T and M/T methods across speeds.

An ideal quadrature encoder (``firmware_py.estimation.ideal_encoder``) with an edge-latching
node timer (quantised edge times, wrapping counters started near their wraps) turns at a
constant speed, optionally with a sinusoidal ripple; each method gets the information it would
get on the vehicle: M the edge count per host sample period, T the two latest edge times, M/T
the WheelEncoder frames through :class:`~firmware_py.estimation.MTEstimator`. All three are
scored on the same samples (after each has produced its first value) against the true speed at
the sampling instant.

The cost of one M/T update is a separate stage: CPU-time medians (``time.process_time``, garbage
collector off) of the frames of one 10 rad/s run through the previous implementation
(``ssmp_tools.benchmarks.reference_mt``: ``update`` + ``estimate``), the current one the same
way, and the current one through ``update_fields`` + ``estimate_values`` (no object per
frame), the three interleaved sample by sample in one run; old, new and their ratio are
printed. Target <= 2 µs.

Run: ``ssmp bench estimator`` or ``python -m ssmp_tools.benchmarks.bench_estimator [--help]``.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import statistics
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from firmware_py.estimation import (
    CountPerWindowEstimator,
    MTEstimator,
    MTParameters,
    edge_period_velocity,
)
from firmware_py.estimation.ideal_encoder import EncoderNodeModel, NodeRun, simulate_node

DEFAULT_COUNTS_PER_REV = 4 * 1024  # 1024-line encoder on the wheel axle, 4 edges per line
DEFAULT_TIMER_HZ = 1.0e6
DEFAULT_SAMPLE_HZ = 500.0  # controller.rate_hz of config/default.yaml
DEFAULT_SAMPLES = 1000
DEFAULT_SPEEDS: tuple[float, ...] = tuple(float(v) for v in np.geomspace(0.05, 200.0, 15))
WARMUP_S = 0.5  # the wheel turns (and the node runs) this long before the first sample
MT_TARGET = 1.0e-3  # M/T relative error target from 1 rad/s up
UPDATE_TARGET_US = 2.0  # one M/T update on the fast path
COST_SPEED_RAD_S = 10.0


def _trajectory(
    speed: float, duration_s: float, ripple: float, ripple_hz: float, sample_hz: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Piecewise-linear angle (times s, angles rad) of speed·(1 + ripple·cos 2πft)."""
    start, stop = -WARMUP_S, duration_s + 1.0 / sample_hz
    if ripple == 0.0:
        times = np.array([start, stop])
        return times, speed * times
    segment = min(1.0 / (64.0 * ripple_hz), 0.25 / sample_hz)
    times = np.linspace(start, stop, math.ceil((stop - start) / segment) + 1)
    omega = 2.0 * math.pi * ripple_hz
    return times, speed * (times + ripple / omega * np.sin(omega * times))


def _true_speed(
    speed: float, ripple: float, ripple_hz: float, t: NDArray[np.float64]
) -> NDArray[np.float64]:
    return speed * (1.0 + ripple * np.cos(2.0 * math.pi * ripple_hz * t))


def _run_methods(
    run: NodeRun, params: MTParameters
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], float]:
    """Velocity of M, T and M/T at every sample (NaN where a method has no value yet)."""
    n = len(run.samples)
    m_est = np.full(n, np.nan)
    t_est = np.full(n, np.nan)
    mt_est = np.full(n, np.nan)
    counter = CountPerWindowEstimator(params.counts_per_rev, params.count_modulus)
    for j, sample in enumerate(run.samples):
        value = counter.update(sample.edge_count, sample.host_time_s)
        if value is not None:
            m_est[j] = value
        if run.edges_since_boot[j] >= 2:
            period = int(run.latest_edge_ticks[j] - run.previous_edge_ticks[j])
            t_est[j] = edge_period_velocity(
                period, bool(run.latest_forward[j]), params.counts_per_rev, params.timer_hz
            )
    estimator = MTEstimator(params)
    seen_mt = False
    started = time.perf_counter()
    for j, sample in enumerate(run.samples):
        estimator.update(sample)
        est = estimator.estimate
        seen_mt = seen_mt or est.source.value == "mt"
        if seen_mt and est.valid:
            mt_est[j] = est.velocity_rad_s
    per_update_s = (time.perf_counter() - started) / n
    return m_est, t_est, mt_est, per_update_s


def update_cost_us(samples: Sequence[Any], params: MTParameters, repeats: int = 9) -> dict:
    """Median CPU µs per frame of the old estimator, the new one and its field path (module
    doc), interleaved; ``ratio`` = old / new fields path."""
    from ssmp_tools.benchmarks.reference_mt import MTEstimator as ReferenceMTEstimator

    fields = [
        (
            s.host_time_s,
            s.alive_counter,
            s.edge_count,
            s.edge_time,
            s.since_edge_ms,
            s.forward,
            s.node_reset,
            s.sensor_fault,
        )
        for s in samples
    ]

    def through_samples(cls: type) -> float:
        estimator = cls(params)
        update = estimator.update
        start = time.process_time()
        for sample in samples:
            update(sample)
            estimator.estimate  # noqa: B018 (what a consumer reads per frame)
        return time.process_time() - start

    def through_fields() -> float:
        estimator = MTEstimator(params)
        update = estimator.update_fields
        start = time.process_time()
        for values in fields:
            update(*values)
            estimator.estimate_values  # noqa: B018
        return time.process_time() - start

    costs: dict[str, list[float]] = {"old": [], "new_sample": [], "new_fields": []}
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        for _ in range(repeats):
            costs["old"].append(through_samples(ReferenceMTEstimator))
            costs["new_sample"].append(through_samples(MTEstimator))
            costs["new_fields"].append(through_fields())
    finally:
        if was_enabled:
            gc.enable()
    out = {f"{k}_us": statistics.median(v) / len(samples) * 1e6 for k, v in costs.items()}
    out["ratio"] = out["old_us"] / out["new_fields_us"]
    out["frames"] = len(samples)
    out["target_us"] = UPDATE_TARGET_US
    return out


def _stats(errors: NDArray[np.float64]) -> tuple[float, float]:
    return float(np.median(errors)), float(np.max(errors))


def run(
    counts_per_rev: int = DEFAULT_COUNTS_PER_REV,
    timer_hz: float = DEFAULT_TIMER_HZ,
    sample_hz: float = DEFAULT_SAMPLE_HZ,
    speeds: Sequence[float] = DEFAULT_SPEEDS,
    n_samples: int = DEFAULT_SAMPLES,
    ripple: float = 0.0,
    ripple_hz: float = 5.0,
) -> dict[str, Any]:
    """Relative errors |ω̂ − ω| / |ω| (median, max) of M, T and M/T at each speed (rad/s > 0).

    ``ripple`` is the relative speed-ripple amplitude at ``ripple_hz``; ``n_samples`` samples
    at ``sample_hz`` per speed. Returns a JSON-serialisable dict (see ``main`` for the table).
    """
    if not speeds or any(not (math.isfinite(v) and v > 0.0) for v in speeds):
        raise ValueError(f"speeds must be positive finite rad/s values, got {list(speeds)!r}")
    if n_samples < 10:
        raise ValueError(f"n_samples must be >= 10, got {n_samples}")
    if not 0.0 <= ripple < 1.0:
        raise ValueError(f"ripple must be in [0, 1), got {ripple}")
    params = MTParameters(
        counts_per_rev=counts_per_rev,
        timer_hz=timer_hz,
        stale_after_s=max(0.02, 5.0 / sample_hz),
        clock_tolerance_s=max(0.02, 2.0 / sample_hz),
    )
    node = EncoderNodeModel(
        counts_per_rev=counts_per_rev,
        timer_hz=timer_hz,
        boot_time_s=-WARMUP_S,
        count_at_boot=params.count_modulus - 100,
        timer_at_boot=params.time_modulus - int(0.3 * timer_hz) % params.time_modulus,
    )
    sample_times = np.arange(n_samples) / sample_hz
    rows = []
    update_costs = []
    for speed in speeds:
        times, angles = _trajectory(speed, sample_times[-1], ripple, ripple_hz, sample_hz)
        node_run = simulate_node(node, times, angles, sample_times)
        truth = _true_speed(speed, ripple, ripple_hz, sample_times)
        m_est, t_est, mt_est, cost = _run_methods(node_run, params)
        update_costs.append(cost)
        started = np.isfinite(m_est) & np.isfinite(t_est) & np.isfinite(mt_est)
        first = int(np.argmax(started)) if started.any() else n_samples
        scored = slice(first, n_samples)
        errors = {
            name: np.abs(est[scored] - truth[scored]) / np.abs(truth[scored])
            for name, est in (("m", m_est), ("t", t_est), ("mt", mt_est))
        }
        invalid_mt = int(np.count_nonzero(~np.isfinite(errors["mt"])))
        row: dict[str, Any] = {
            "speed_rad_s": float(speed),
            "edges_per_sample": float(speed * counts_per_rev / (2.0 * math.pi) / sample_hz),
            "scored_samples": n_samples - first,
            "mt_invalid_samples": invalid_mt,
        }
        for name, err in errors.items():
            median, worst = _stats(err[np.isfinite(err)])
            row[f"{name}_median"] = median
            row[f"{name}_max"] = worst
        rows.append(row)
    from_one = [r for r in rows if r["speed_rad_s"] >= 1.0]
    times, angles = _trajectory(COST_SPEED_RAD_S, sample_times[-1], 0.0, ripple_hz, sample_hz)
    cost = update_cost_us(simulate_node(node, times, angles, sample_times).samples, params)
    return {
        "counts_per_rev": counts_per_rev,
        "timer_hz": timer_hz,
        "sample_hz": sample_hz,
        "n_samples": n_samples,
        "ripple": ripple,
        "ripple_hz": ripple_hz,
        "rows": rows,
        "mt_max_error_from_1_rad_s": max((r["mt_max"] for r in from_one), default=math.nan),
        "mt_target": MT_TARGET,
        "mt_not_worse_anywhere": all(
            r["mt_max"] <= min(r["m_max"], r["t_max"]) * (1.0 + 1e-9)
            and r["mt_median"] <= min(r["m_median"], r["t_median"]) * (1.0 + 1e-9)
            for r in rows
        ),
        "mt_update_us_median": float(np.median(update_costs) * 1e6),
        "mt_update_cost": cost,
    }


def format_table(result: dict[str, Any]) -> str:
    """The result as a Markdown table of relative errors in percent."""
    head = (
        f"CPR {result['counts_per_rev']} edges/rev, timer {result['timer_hz']:.0f} Hz, "
        f"samples at {result['sample_hz']:g} Hz x {result['n_samples']}, "
        f"ripple {100 * result['ripple']:g} % at {result['ripple_hz']:g} Hz\n\n"
        "| speed rad/s | edges/sample | M median % | M max % | T median % | T max % "
        "| M/T median % | M/T max % |\n"
        "|---:|---:|---:|---:|---:|---:|---:|---:|\n"
    )
    lines = [
        f"| {r['speed_rad_s']:.3g} | {r['edges_per_sample']:.3g} "
        f"| {100 * r['m_median']:.3g} | {100 * r['m_max']:.3g} "
        f"| {100 * r['t_median']:.3g} | {100 * r['t_max']:.3g} "
        f"| {100 * r['mt_median']:.3g} | {100 * r['mt_max']:.3g} |"
        for r in result["rows"]
    ]
    tail = (
        f"\n\nM/T max error from 1 rad/s up: {100 * result['mt_max_error_from_1_rad_s']:.3g} % "
        f"(target {100 * result['mt_target']:g} %); M/T never worse than M and T: "
        f"{result['mt_not_worse_anywhere']}; M/T update {result['mt_update_us_median']:.1f} us"
    )
    cost = result["mt_update_cost"]
    tail += (
        f"\nM/T update, CPU µs per frame (median, {cost['frames']} frames at "
        f"{COST_SPEED_RAD_S:g} rad/s, interleaved): old {cost['old_us']:.2f}, new "
        f"{cost['new_sample_us']:.2f} (update + estimate), new fields path "
        f"{cost['new_fields_us']:.2f} (update_fields + estimate_values), ratio old/new "
        f"{cost['ratio']:.2f}; target {cost['target_us']:.1f} µs: "
        f"{'met' if cost['new_fields_us'] <= cost['target_us'] else 'MISSED'}"
    )
    return head + "\n".join(lines) + tail


def plot(result: dict[str, Any], path: str | Path) -> None:
    """Log-log plot of median (solid) and max (dashed) relative error vs speed to ``path``."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:  # optional dependency (extra "plot")
        raise RuntimeError("plotting needs matplotlib: pip install 'ssmp[plot]'") from exc
    speeds = [r["speed_rad_s"] for r in result["rows"]]
    fig, ax = plt.subplots(figsize=(7.0, 4.5))
    for name, label, color in (("m", "M", "C0"), ("t", "T", "C1"), ("mt", "M/T", "C2")):
        ax.loglog(
            speeds,
            [100 * r[f"{name}_median"] for r in result["rows"]],
            color=color,
            marker="o",
            label=f"{label} median",
        )
        ax.loglog(
            speeds,
            [100 * r[f"{name}_max"] for r in result["rows"]],
            color=color,
            ls="--",
            label=f"{label} max",
        )
    ax.axhline(100 * result["mt_target"], color="k", lw=0.6, ls=":", label="0.1 % target")
    ax.set_xlabel("wheel speed (rad/s)")
    ax.set_ylabel("relative velocity error (%)")
    ax.set_title(
        f"CPR {result['counts_per_rev']}, {result['sample_hz']:g} Hz samples, "
        f"{result['timer_hz'] / 1e6:g} MHz edge timer"
    )
    ax.grid(True, which="both", lw=0.3)
    ax.legend(fontsize=7, ncol=3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: print the table; optional ``--json`` and ``--plot`` outputs."""
    parser = argparse.ArgumentParser(prog="bench_estimator", description=__doc__.splitlines()[0])
    parser.add_argument("--counts-per-rev", type=int, default=DEFAULT_COUNTS_PER_REV)
    parser.add_argument("--timer-hz", type=float, default=DEFAULT_TIMER_HZ)
    parser.add_argument("--sample-hz", type=float, default=DEFAULT_SAMPLE_HZ)
    parser.add_argument("--samples", type=int, default=DEFAULT_SAMPLES)
    parser.add_argument("--ripple", type=float, default=0.0, help="relative speed ripple")
    parser.add_argument("--ripple-hz", type=float, default=5.0)
    parser.add_argument("--json", type=Path, default=None, help="write the result here")
    parser.add_argument("--plot", type=Path, default=None, help="write a PNG plot here")
    args = parser.parse_args(argv)
    result = run(
        counts_per_rev=args.counts_per_rev,
        timer_hz=args.timer_hz,
        sample_hz=args.sample_hz,
        n_samples=args.samples,
        ripple=args.ripple,
        ripple_hz=args.ripple_hz,
    )
    print(format_table(result))
    if args.json is not None:
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    if args.plot is not None:
        plot(result, args.plot)
    return 0


if __name__ == "__main__":
    sys.exit(main())
