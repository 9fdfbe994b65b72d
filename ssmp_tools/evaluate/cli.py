"""``ssmp evaluate``'s command line (one line on bad input, exit 2)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import NoReturn

from firmware_py.config import ConfigError
from ssmp_tools.evaluate.spec import (
    CONTROLLERS,
    GROUNDS,
    LINKS,
    QUICK_DURATION_S,
    TRAJECTORIES,
    EvaluationError,
)
from ssmp_tools.evaluate.study import evaluate


class _OneLineParser(argparse.ArgumentParser):
    """Bad arguments: one line on stderr, exit 2 (no usage block)."""

    def error(self, message: str) -> NoReturn:
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        raise SystemExit(2)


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
    parser.add_argument("--trajectories", nargs="+", default=list(TRAJECTORIES))
    parser.add_argument("--surfaces", nargs="+", default=None, help="high medium low")
    parser.add_argument("--duration", type=float, default=None, help="s per run")
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--link", choices=LINKS, default="bus")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--controllers", nargs="+", choices=CONTROLLERS, default=None, help="default: all"
    )
    parser.add_argument(
        "--ground",
        choices=GROUNDS,
        default="matched",
        help="matched: the controller's ground model from each surface; unmatched: the config's "
        "on every surface (only the online estimation learns it)",
    )
    parser.add_argument("--run-plots", action="store_true", help="a figure per run in DIR/runs")
    parser.add_argument(
        "--quick",
        action="store_true",
        help=f"{QUICK_DURATION_S:g} s per run, medium friction only (a smoke test)",
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """``ssmp evaluate``; exit status 0, or 2 with one error line on bad arguments."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        table = evaluate(
            args.config,
            args.out,
            sets=args.sets,
            trajectories=args.trajectories,
            surfaces=args.surfaces,
            duration=args.duration,
            workers=args.workers,
            link=args.link,
            seed=args.seed,
            run_plots=args.run_plots,
            quick=args.quick,
            controllers=args.controllers,
            ground=args.ground,
        )
    except (EvaluationError, ConfigError) as exc:
        print(f"ssmp evaluate: error: {exc}", file=sys.stderr)
        return 2
    print(f"ssmp evaluate: {len(table.runs)} runs in {table.wall_time_s:.1f} s -> {args.out}")
    return 0
