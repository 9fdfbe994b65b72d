"""Memory of a long lockstep ``ssmp sim``: resident set size at 10 % and at 100 % of the run.

The growth between the two marks divided by the ticks between them is what a longer run costs
per tick (the first 10 % hold the imports, the first chunks and the caches); the end mark is
taken when the loop stops, before the run's arrays are joined into its record (reported too).
The target is ≤ 0.2 kB per tick over a 1000 s run at 500 Hz (``ssmp bench memory``;
``--duration`` for a shorter one). Linux: RSS from ``/proc/self/statm``; elsewhere the peak
RSS of the process.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time
from collections.abc import Sequence
from typing import Any

from firmware_py.config import settings_of
from ssmp_tools.settings import load_config

TARGET_KB_PER_TICK = 0.2
FIRST_MARK = 0.1  # share of the run after which the first RSS is taken


def rss_bytes() -> int:
    """Resident set size of this process now (bytes); its peak where /proc is missing."""
    try:
        with open("/proc/self/statm", encoding="ascii") as statm:
            pages = int(statm.read().split()[1])
        return pages * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        return peak if sys.platform == "darwin" else peak * 1024


def run(
    duration_s: float = 1000.0, plant: str = "physical", first_mark_s: float | None = None
) -> dict[str, Any]:
    """Run ``duration_s`` simulated seconds of the default circle in lockstep and measure; the
    first RSS mark at ``first_mark_s`` (default: 10 % of the run)."""
    first_share = FIRST_MARK if first_mark_s is None else first_mark_s / duration_s
    if not 0.0 < first_share < 1.0:
        raise ValueError(f"first_mark_s: {first_mark_s!r} must lie inside (0, {duration_s}) s")
    from ssmp_tools.simulation import run_simulation

    cfg = load_config(None, {"sim": {"duration_s": duration_s, "plant": plant}})
    rate = settings_of(cfg).controller.rate_hz
    marks: dict[str, float] = {}

    def progress(fraction: float) -> None:
        if "first" not in marks and fraction >= first_share:
            marks["first"] = float(rss_bytes())
            marks["first_fraction"] = fraction
        if fraction >= 1.0:  # the loop has ended; the record is not made yet
            marks["end"] = float(rss_bytes())

    start_rss = rss_bytes()
    wall0, cpu0 = time.perf_counter(), time.process_time()
    outcome = run_simulation(cfg, progress=progress)
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    after_record = float(rss_bytes())
    end_rss = marks.get("end", after_record)
    ticks = len(outcome.record.time)
    first = marks.get("first", float(start_rss))
    first_fraction = marks.get("first_fraction", 0.0)
    ticks_between = max(1.0, ticks * (1.0 - first_fraction))
    per_tick = (end_rss - first) / ticks_between
    return {
        "simulated_s": duration_s,
        "plant": plant,
        "rate_hz": rate,
        "ticks": ticks,
        "rss_start_mb": start_rss / 1e6,
        "rss_first_mark_mb": first / 1e6,
        "first_mark_s": first_fraction * duration_s,
        "rss_end_mb": end_rss / 1e6,
        "rss_with_the_record_mb": after_record / 1e6,
        "growth_kb_per_tick": per_tick / 1e3,
        "target_kb_per_tick": TARGET_KB_PER_TICK,
        "meets_target": per_tick / 1e3 <= TARGET_KB_PER_TICK,
        "wall_s": wall,
        "cpu_s": cpu,
        "faults": outcome.report.get("faults", []),
    }


def format_table(result: dict[str, Any]) -> str:
    verdict = "meets" if result["meets_target"] else "MISSES"
    return "\n".join(
        [
            f"lockstep ssmp sim, {result['plant']} plant, {result['simulated_s']:.0f} s at "
            f"{result['rate_hz']:.0f} Hz ({result['ticks']} ticks, CPU {result['cpu_s']:.1f} s)",
            f"  RSS at start            {result['rss_start_mb']:8.1f} MB",
            f"  RSS at t = {result['first_mark_s']:6.1f} s      "
            f"{result['rss_first_mark_mb']:8.1f} MB",
            f"  RSS at the end          {result['rss_end_mb']:8.1f} MB",
            f"  RSS with the record     {result['rss_with_the_record_mb']:8.1f} MB",
            f"  growth per tick         {result['growth_kb_per_tick']:8.3f} kB "
            f"(target ≤ {result['target_kb_per_tick']} kB: {verdict})",
        ]
    )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="bench_memory", description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=1000.0, help="simulated seconds")
    parser.add_argument("--plant", choices=("physical", "ideal"), default="physical")
    parser.add_argument(
        "--first-mark", type=float, default=None, help="simulated s of the first RSS mark"
    )
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    args = parser.parse_args(argv)
    if not args.duration > 0:
        parser.error(f"--duration: must be > 0 s, got {args.duration}")
    if args.first_mark is not None and not 0 < args.first_mark < args.duration:
        parser.error(f"--first-mark: must lie inside the run, got {args.first_mark}")
    result = run(args.duration, args.plant, args.first_mark)
    print(json.dumps(result, indent=2) if args.json else format_table(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
