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

The one-time cost in front of it is the look-ahead's turn-limit table (the steady-turn solves
at :data:`~firmware_py.control.corner_lookahead.TABLE_SPEEDS`, built once per platform and
process): ``--setup`` times building it for the shipped platform (CPU s, median of
``--setup-repeats``), and with ``--against REV`` also with the steady-turn solver of revision
``REV`` (loaded beside this tree's, alternated), and says whether the two tables are equal.

Run: ``python -m ssmp_tools.benchmarks.bench_governor [--setup [--against REV]]``.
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


def _table(steady_turn: Any, params: Any) -> tuple[tuple[float, float], ...]:
    """(left, right) largest steady yaw rates (rad/s) at every table speed, built anew."""
    from firmware_py.control.corner_lookahead import TABLE_SPEEDS

    model = steady_turn.SteadyTurnModel(params)
    limits = (model.limits(v) for v in TABLE_SPEEDS)
    return tuple((lim.max_yaw_rate_left, lim.max_yaw_rate_right) for lim in limits)


def setup_cost(against: str | None = None, repeats: int = 5) -> dict[str, Any]:
    """CPU s to build the shipped platform's turn-limit table (median of ``repeats``), with
    this tree's steady-turn solver and, given ``against``, with that revision's."""
    from firmware_py.model import steady_turn

    params = platform_parameters(load_config())
    solvers = {"new": steady_turn}
    if against is not None:
        from ssmp_tools.benchmarks.bench_revision import load_module

        path = "firmware_py/model/steady_turn.py"
        solvers["old"] = load_module(against, path, "old_steady_turn", {})
    seconds: dict[str, list[float]] = {name: [] for name in solvers}
    tables = {}
    for _ in range(repeats):
        for name, module in solvers.items():
            start = time.process_time()
            tables[name] = _table(module, params)
            seconds[name].append(time.process_time() - start)
    result: dict[str, Any] = {"new_s": statistics.median(seconds["new"]), "against": against}
    if against is not None:
        result["old_s"] = statistics.median(seconds["old"])
        result["tables_equal"] = tables["old"] == tables["new"]
    return result


def format_setup(result: dict[str, Any]) -> str:
    line = f"turn-limit table build (shipped platform): {result['new_s'] * 1e3:.1f} ms CPU"
    if result["against"] is not None:
        line += (
            f"; {result['against']}: {result['old_s'] * 1e3:.1f} ms "
            f"({result['old_s'] / result['new_s']:.1f}x), tables "
            f"{'equal' if result['tables_equal'] else 'DIFFERENT'}"
        )
    return line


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
    parser.add_argument("--setup", action="store_true", help="also time the turn-limit table")
    parser.add_argument("--against", metavar="REV", help="with --setup: an earlier revision")
    parser.add_argument("--setup-repeats", type=int, default=5, help="table builds per solver")
    args = parser.parse_args(argv)
    if args.against is not None and not args.setup:
        parser.error("--against: needs --setup")
    if args.setup_repeats < 1:
        parser.error(f"--setup-repeats: must be >= 1, got {args.setup_repeats}")
    print(format_table(run(args.trajectories, args.repeats, args.ticks)))
    if args.setup:
        print(format_setup(setup_cost(args.against, args.setup_repeats)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
