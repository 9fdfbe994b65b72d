"""Governor benchmark: the governor's work in one tick, ``desired`` then ``advance``.

The governor is built as the shipped config builds it (``controller.governor`` with the
platform of ``platform.*``, so the look-ahead's turn limits are the default ground's) and
run along each trajectory from its start as the loop runs it once per control period — the
reference ``desired(trajectory, path)``, then ``advance(path, usage, trajectory=trajectory)``
(the corner look-ahead and the heading shaper included); the path state of one tick feeds the
next, with a constant limit usage (0.5, below the target, so ṡ
stays near 1 and s moves on as fast as it can — every tick reaches new path intervals).  The
path intervals' turn ratios are memoised on first use, so a first pass over ``ticks`` periods
warms the memo and the samples then time the steady per-tick cost.  A sample is ``ticks``
calls (CPU time, ``time.process_time``, garbage collector off); the median per call over
``repeats`` samples is reported.

Run: ``python -m ssmp_tools.benchmarks.bench_governor``.
"""

from __future__ import annotations

import argparse
import gc
import statistics
import sys
import time
from collections.abc import Sequence
from typing import Any

from firmware_py.config import (
    controller_settings,
    load_config,
    platform_parameters,
    settings_of,
    trajectory_section,
)
from firmware_py.control.governor import PathState, SpeedGovernor
from firmware_py.trajectory.base import Trajectory
from firmware_py.trajectory.factory import make_trajectory

TRAJECTORIES: tuple[str, ...] = ("circle", "square", "figure8")
USAGE = 0.5  # the constant limit usage fed back (below target_usage: ṡ rises towards 1)


def _governor_and_paths(names: Sequence[str]) -> tuple[SpeedGovernor, dict[str, Trajectory]]:
    cfg = load_config()
    settings = settings_of(cfg)
    governor_settings = controller_settings(cfg).governor
    dt = 1.0 / settings.controller.rate_hz
    governor = SpeedGovernor(governor_settings, dt, platform_parameters(cfg))
    section = trajectory_section(cfg)
    return governor, {name: make_trajectory(section, name) for name in names}


def _sample(governor: SpeedGovernor, trajectory: Trajectory, ticks: int) -> float:
    desired, advance = governor.desired, governor.advance
    path = PathState()
    start = time.process_time()
    for _ in range(ticks):
        desired(trajectory, path)
        path = advance(path, USAGE, trajectory=trajectory)
    return (time.process_time() - start) / ticks


def run(
    trajectories: Sequence[str] = TRAJECTORIES, repeats: int = 30, ticks: int = 2000
) -> dict[str, Any]:
    """Median µs per tick (``desired`` + ``advance``) on each trajectory (see the module doc)."""
    governor, paths = _governor_and_paths(trajectories)
    rows = []
    for name, trajectory in paths.items():
        _sample(governor, trajectory, ticks)  # warm the memo over the sampled stretch
        samples = []
        gc_was_enabled = gc.isenabled()
        gc.disable()
        try:
            for _ in range(repeats):
                samples.append(_sample(governor, trajectory, ticks))
        finally:
            if gc_was_enabled:
                gc.enable()
        rows.append({"trajectory": name, "tick_us": statistics.median(samples) * 1e6})
    return {"repeats": repeats, "ticks": ticks, "rows": rows}


def format_table(result: dict[str, Any]) -> str:
    lines = [
        f"governor desired + advance, CPU-time median per tick ({result['ticks']} ticks a sample)",
        "| trajectory | µs per tick |",
        "|---|---:|",
    ]
    lines += [f"| {row['trajectory']} | {row['tick_us']:.2f} |" for row in result["rows"]]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trajectories", nargs="+", default=list(TRAJECTORIES))
    parser.add_argument("--repeats", type=int, default=30, help="samples per trajectory")
    parser.add_argument("--ticks", type=int, default=2000, help="ticks per sample")
    args = parser.parse_args(argv)
    print(format_table(run(args.trajectories, args.repeats, args.ticks)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
