"""The machine's own wake-up limit: how late a thread that only sleeps to a period wakes up.

``cyclictest`` (rt-tests) when it is installed, otherwise :func:`python_probe`, a loop that does
nothing but sleep to absolute deadlines on ``time.monotonic`` (on this kind of VM it wakes up as
well as cyclictest: what is left of the loop's lateness above it is the loop's own work). Both
give a :class:`WakeupProfile`: the lateness percentiles (µs) and how many wake-ups came a whole
period or more late (what a loop that did no work at all would count as deadline misses).

Run as ``python -m ssmp_tools.benchmarks.wakeup --rate HZ --duration S [--fifo PRIO]``: it
prints the profile as JSON (the loop benchmark starts it beside the loop it measures).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # numpy is imported where it is used: the probe process starts lean
    import numpy as np


@dataclass(frozen=True)
class WakeupProfile:
    """Wake-up lateness of a sleep-only thread at ``rate_hz``: percentiles and maximum (µs), the
    samples, and ``late_by_a_period`` (wake-ups ≥ one period late). ``source``: the tool."""

    source: str
    rate_hz: float
    samples: int
    p50_us: float
    p99_us: float
    p999_us: float
    max_us: float
    late_by_a_period: int

    def as_dict(self) -> dict[str, float | int | str]:
        return asdict(self)


def _profile(source: str, rate_hz: float, lateness_us: np.ndarray, max_us: float) -> WakeupProfile:
    import numpy as np

    period_us = 1e6 / rate_hz
    if lateness_us.size == 0:
        nan = math.nan
        return WakeupProfile(source, rate_hz, 0, nan, nan, nan, nan, 0)
    p50, p99, p999 = np.percentile(lateness_us, [50, 99, 99.9])
    return WakeupProfile(
        source,
        rate_hz,
        int(lateness_us.size),
        float(p50),
        float(p99),
        float(p999),
        float(max(max_us, lateness_us.max())),
        int(np.count_nonzero(lateness_us >= period_us)),
    )


def python_probe(rate_hz: float, duration_s: float) -> WakeupProfile:
    """Sleep to each absolute deadline of a ``rate_hz`` period for ``duration_s`` s and record
    how late each wake-up is (a late wake-up moves on to the next deadline, like the loop)."""
    import numpy as np

    period = 1.0 / rate_hz
    count = max(1, int(rate_hz * duration_s))
    lateness = np.empty(count)
    clock, sleep = time.monotonic, time.sleep
    deadline = clock() + period
    for index in range(count):
        remaining = deadline - clock()
        if remaining > 0.0:
            sleep(remaining)
        now = clock()
        lateness[index] = now - deadline
        deadline += period
        if now > deadline:  # skip the deadlines already past, as a periodic loop does
            deadline += math.ceil((now - deadline) / period) * period
    lateness_us = lateness * 1e6
    return _profile("python sleep probe", rate_hz, lateness_us, float(lateness_us.max()))


def parse_cyclictest(output: str, rate_hz: float) -> WakeupProfile:
    """The profile from ``cyclictest -q -h N`` output (one thread): the histogram's 1-µs bins
    below N µs; wake-ups in its overflow are taken at the reported maximum."""
    import numpy as np

    values: list[float] = []
    counts: list[int] = []
    overflows = 0
    max_us = 0.0
    for line in output.splitlines():
        fields = line.split()
        if len(fields) == 2 and fields[0].isdigit() and fields[1].isdigit():
            values.append(float(fields[0]))
            counts.append(int(fields[1]))
        elif line.startswith("# Histogram Overflows:"):
            overflows = sum(int(v) for v in line.split(":", 1)[1].split())
        elif line.startswith("# Max Latencies:"):
            max_us = max(float(v) for v in line.split(":", 1)[1].split())
    if not values:
        raise ValueError("cyclictest printed no histogram")
    samples = np.repeat(np.asarray(values), np.asarray(counts))
    samples = np.concatenate([samples, np.full(overflows, max_us)])
    profile = _profile("cyclictest", rate_hz, samples, max_us)
    return WakeupProfile(**{**asdict(profile), "late_by_a_period": overflows})


def cyclictest_profile(
    rate_hz: float, duration_s: float, fifo_priority: int | None = None
) -> WakeupProfile | None:
    """cyclictest's profile at ``rate_hz`` over ``duration_s`` s (SCHED_FIFO at
    ``fifo_priority`` if given), its histogram bounded at one period; None if it is not
    installed or fails (e.g. no permission for SCHED_FIFO)."""
    tool = shutil.which("cyclictest")
    if tool is None:
        return None
    period_us = max(1, round(1e6 / rate_hz))
    loops = max(1, int(rate_hz * duration_s))
    command = [tool, "-q", "-t1", f"-i{period_us}", f"-l{loops}", f"-h{period_us}"]
    if fifo_priority is not None:
        command.append(f"-p{fifo_priority}")
    try:
        done = subprocess.run(
            command, capture_output=True, text=True, timeout=duration_s * 3 + 10, check=False
        )
    except (OSError, subprocess.TimeoutExpired):
        return None
    if done.returncode != 0:
        return None
    try:
        return parse_cyclictest(done.stdout, rate_hz)
    except ValueError:
        return None


def machine_profile(
    rate_hz: float, duration_s: float, fifo_priority: int | None = None
) -> WakeupProfile:
    """cyclictest where it works, the Python sleep probe otherwise."""
    profile = cyclictest_profile(rate_hz, duration_s, fifo_priority)
    if profile is not None:
        return profile
    if fifo_priority is not None:  # refused: measured without, like a loop refused FIFO
        with contextlib.suppress(OSError, AttributeError):
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(fifo_priority))
    return python_probe(rate_hz, duration_s)


def start_beside(
    rate_hz: float, duration_s: float, fifo_priority: int | None = None
) -> subprocess.Popen[str]:
    """Start :func:`machine_profile` in its own process (read it with :func:`collect`)."""
    command = [sys.executable, "-m", "ssmp_tools.benchmarks.wakeup"]
    command += ["--rate", str(rate_hz), "--duration", str(duration_s)]
    if fifo_priority is not None:
        command += ["--fifo", str(fifo_priority)]
    return subprocess.Popen(command, stdout=subprocess.PIPE, text=True)


def collect(process: subprocess.Popen[str], timeout_s: float) -> WakeupProfile | None:
    """The profile a :func:`start_beside` process printed; None if it failed or took longer."""
    try:
        out, _ = process.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        process.kill()
        process.communicate()
        return None
    if process.returncode != 0:
        return None
    try:
        return WakeupProfile(**json.loads(out))
    except (ValueError, TypeError):
        return None


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="wakeup", description=__doc__.splitlines()[0])
    parser.add_argument("--rate", type=float, default=1000.0, help="Hz")
    parser.add_argument("--duration", type=float, default=10.0, help="s")
    parser.add_argument("--fifo", type=int, default=None, help="SCHED_FIFO priority")
    parser.add_argument("--python", action="store_true", help="the Python probe, not cyclictest")
    args = parser.parse_args(argv)
    if not (args.rate > 0 and args.duration > 0):
        parser.error(f"--rate and --duration must be > 0, got {args.rate}, {args.duration}")
    if args.python:
        profile = python_probe(args.rate, args.duration)
    else:
        profile = machine_profile(args.rate, args.duration, args.fifo)
    print(json.dumps(profile.as_dict()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
