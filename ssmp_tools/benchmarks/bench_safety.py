"""Safety benchmark: what the per-tick safety bookkeeping adds to the firmware's health check.

A 1 s lockstep run of the shipped config (ideal plant) leaves a firmware whose IO has seen real
frames from every node. On that IO, :meth:`FirmwareIO.health` is timed as the loop calls it
once per tick, with the run's :class:`~firmware_py.runtime.tick_safety.TickSafety` (encoder
conditions and frame gaps, the wheel slips, the second-sender count, the fault-reset state) and
without it (``io.safety = None``: the health check of the previous sessions); samples of the
two alternate. The difference is the safety code's cost per tick in the health check; the
two torque-ramp applications of :meth:`FirmwareIO.command` are timed beside it. CPU time
(``time.process_time``), garbage collector off, median per call over ``repeats`` samples of
``loops`` calls.

Run: ``python -m ssmp_tools.benchmarks.bench_safety`` (or ``ssmp bench safety``).
"""

from __future__ import annotations

import argparse
import gc
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

from firmware_py.config import load_config
from ssmp_tools.simulation import run_simulation


def _per_call_us(call: Callable[[], Any], loops: int) -> float:
    start = time.process_time()
    for _ in range(loops):
        call()
    return (time.process_time() - start) / loops * 1e6


def run(repeats: int = 200, loops: int = 50) -> dict[str, Any]:
    """Median µs per call of the health check with and without the safety state (module doc),
    and of the safety calls of a tick's command and receive path."""
    outcome = run_simulation(load_config(overrides={"sim": {"duration_s": 1.0}}))
    if outcome.loop is None:
        raise RuntimeError("the lockstep run returned no firmware loop")
    io = outcome.loop.io
    safety = io.safety
    if safety is None:
        raise RuntimeError("the shipped config built no safety state")
    now = outcome.loop.clock.now()

    def with_safety() -> Any:
        io.safety = safety
        return io.health(now, 0, False)

    def without_safety() -> Any:
        io.safety = None
        return io.health(now, 0, False)

    ramp = safety.ramps[0]

    def ramps() -> None:
        ramp.apply(3.0, now, True)
        ramp.apply(-3.0, now, True)

    samples: dict[str, list[float]] = {"with": [], "without": [], "ramps": []}
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        for _ in range(repeats):
            samples["with"].append(_per_call_us(with_safety, loops))
            samples["without"].append(_per_call_us(without_safety, loops))
            samples["ramps"].append(_per_call_us(ramps, loops))
    finally:
        io.safety = safety
        if gc_was_enabled:
            gc.enable()
    with_us = statistics.median(samples["with"])
    without_us = statistics.median(samples["without"])
    return {
        "repeats": repeats,
        "loops": loops,
        "health_with_safety_us": with_us,
        "health_without_safety_us": without_us,
        "safety_in_health_us": with_us - without_us,
        "torque_ramps_us": statistics.median(samples["ramps"]),
    }


def format_table(result: dict[str, Any]) -> str:
    return "\n".join(
        [
            "safety bookkeeping per tick, CPU-time median per call (interleaved)",
            f"health check with the safety state: {result['health_with_safety_us']:.2f} µs",
            f"health check without it: {result['health_without_safety_us']:.2f} µs",
            f"safety's share of the health check: {result['safety_in_health_us']:.2f} µs",
            f"two torque-ramp applications (a tick's command): {result['torque_ramps_us']:.2f} µs",
        ]
    )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=200, help="samples per variant")
    parser.add_argument("--loops", type=int, default=50, help="calls per sample")
    args = parser.parse_args(argv)
    print(format_table(run(args.repeats, args.loops)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
