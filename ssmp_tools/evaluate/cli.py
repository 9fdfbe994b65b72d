"""``ssmp evaluate``'s command line: one line on bad input (exit 2) or on a runtime failure
(exit 1); the outputs and the optional plotting extra are checked before any run."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import NoReturn

from firmware_py.config import ConfigError
from ssmp_tools.evaluate.spec import (
    CONFIG_SNAPSHOT,
    CONTROLLERS,
    GROUNDS,
    LINKS,
    QUICK_DURATION_S,
    SURFACE_LEVELS,
    TRAJECTORIES,
    EvaluationError,
)
from ssmp_tools.evaluate.study import evaluate
from ssmp_tools.preflight import UsageError, matplotlib_available, writable_directory

CONVERGENCE_DURATION_S = 60.0  # s per --ground-convergence run without --duration

#: ``--surfaces`` takes a level or the name of its preset (asphalt = high, …).
LEVEL_OF_NAME: dict[str, str] = {
    **{level: level for level in SURFACE_LEVELS},
    **{preset: level for level, preset in SURFACE_LEVELS.items()},
}


class _OneLineParser(argparse.ArgumentParser):
    """Bad arguments: one line on stderr, exit 2 (no usage block)."""

    def error(self, message: str) -> NoReturn:
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        raise SystemExit(2)


def surface_levels(names: Sequence[str] | None) -> list[str] | None:
    """Levels for ``--surfaces`` names (levels or preset names); EvaluationError naming one
    that is neither."""
    if names is None:
        return None
    levels = []
    for name in names:
        level = LEVEL_OF_NAME.get(name.lower())
        if level is None:
            known = ", ".join(f"{lv} ({preset})" for lv, preset in SURFACE_LEVELS.items())
            raise EvaluationError(f"--surfaces: {name!r} is not a surface (known: {known})")
        levels.append(level)
    return list(dict.fromkeys(levels))


def build_parser() -> argparse.ArgumentParser:
    parser = _OneLineParser(
        prog="ssmp evaluate",
        description="Factitious-force law vs baseline on the physical plant (docs/evaluation.md).",
    )
    parser.add_argument("--config", default=None, help="config file (default config/default.yaml)")
    parser.add_argument("--out", required=True, type=Path, help="output directory")
    parser.add_argument(
        "--sets", nargs="+", default=None, help="constraint sets (default: every solvable one)"
    )
    parser.add_argument(
        "--trajectories",
        nargs="+",
        default=list(TRAJECTORIES),
        help=f"paths to drive (default: {' '.join(TRAJECTORIES)})",
    )
    parser.add_argument(
        "--surfaces",
        nargs="+",
        default=None,
        help="levels or their presets: high|asphalt medium|grass low|ice (default: all three)",
    )
    parser.add_argument(
        "--duration", type=float, default=None, help="simulated s per run (default: config)"
    )
    parser.add_argument(
        "--workers", type=int, default=None, help="processes (default: one per CPU)"
    )
    parser.add_argument(
        "--link",
        choices=LINKS,
        default="bus",
        help="bus: every measurement through the DBC frames (default); direct: the truth",
    )
    parser.add_argument(
        "--scheduler",
        default=None,
        help="Dask scheduler ADDRESS (tcp://host:8786): run the jobs there (default: local pool)",
    )
    parser.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    parser.add_argument(
        "--controllers",
        nargs="+",
        choices=CONTROLLERS,
        default=None,
        help="which rows to run (default: all)",
    )
    parser.add_argument(
        "--ground",
        choices=GROUNDS,
        default="matched",
        help="matched: the controller's ground model from each surface; unmatched: the config's "
        "on every surface (only the online estimation learns it)",
    )
    parser.add_argument(
        "--run-plots", action="store_true", help="a figure per run in DIR/runs (matplotlib)"
    )
    parser.add_argument(
        "--no-plots",
        dest="plots",
        action="store_false",
        help="tables only: no bar chart (without matplotlib this is the default)",
    )
    parser.add_argument(
        "--ground-convergence",
        action="store_true",
        help="instead of the study: trace the online ground estimate against each surface's "
        "true parameters (DIR/ground_convergence.json and a PNG per trajectory)",
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help=f"{QUICK_DURATION_S:g} s per run, medium friction only (a smoke test)",
    )
    return parser


def _ground_convergence(args: argparse.Namespace, plots: bool) -> int:
    """``--ground-convergence``: the traces of :mod:`ssmp_tools.evaluate.convergence`."""
    from ssmp_tools.evaluate.convergence import write_convergence

    levels = surface_levels(args.surfaces) or list(SURFACE_LEVELS)
    for trajectory in args.trajectories:
        if trajectory not in TRAJECTORIES:
            raise EvaluationError(
                f"--trajectories: unknown value {trajectory!r}; expected one of "
                f"{', '.join(TRAJECTORIES)}"
            )
    duration = args.duration if args.duration is not None else CONVERGENCE_DURATION_S
    if not duration > 0.0:
        raise EvaluationError(f"--duration: must be > 0 s, got {duration!r}")
    try:
        written = write_convergence(
            args.config,
            args.out,
            [SURFACE_LEVELS[level] for level in levels],
            args.trajectories,
            duration,
            link=args.link,
            plots=plots,
        )
    except ValueError as exc:
        raise EvaluationError(str(exc)) from None
    for path in written:
        print(f"wrote {path}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``ssmp evaluate``; exit status 0, 2 with one line on bad input, 1 on a failure."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        writable_directory(args.out, "--out")
        plots = args.plots
        if args.run_plots and not matplotlib_available():
            raise UsageError(
                "ssmp evaluate: --run-plots: plotting needs matplotlib, which is not "
                "installed: pip install 'ssmp[plot]'"
            )
        if args.ground_convergence:
            return _ground_convergence(args, plots and matplotlib_available())
        if plots and not matplotlib_available():
            print(
                "ssmp evaluate: matplotlib is not installed: tables only "
                "(pip install 'ssmp[plot]' for the bar chart)",
                file=sys.stderr,
            )
            plots = False
        table = evaluate(
            args.config,
            args.out,
            sets=args.sets,
            trajectories=args.trajectories,
            surfaces=surface_levels(args.surfaces),
            duration=args.duration,
            workers=args.workers,
            link=args.link,
            seed=args.seed,
            run_plots=args.run_plots,
            quick=args.quick,
            scheduler=args.scheduler,
            plots=plots,
            controllers=args.controllers,
            ground=args.ground,
        )
    except (EvaluationError, ConfigError) as exc:
        print(f"ssmp evaluate: error: {exc}", file=sys.stderr)
        return 2
    except UsageError as exc:
        print(exc, file=sys.stderr)
        return 2
    print(f"ssmp evaluate: {len(table.runs)} runs in {table.wall_time_s:.1f} s")
    names = ["evaluation.md", "evaluation.json", CONFIG_SNAPSHOT]
    if plots and table.runs:
        names.append("rms_position_error.png")
    for name in names:
        print(f"wrote {args.out / name}")
    if args.run_plots:
        print(f"wrote {args.out / 'runs'}/*.png")
    return 0
