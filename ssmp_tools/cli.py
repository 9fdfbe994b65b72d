"""The ``ssmp`` command line.  Bad input → one line on stderr and exit code 2; nothing runs."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

from firmware_py.config import ConfigError, dump
from ssmp_tools.settings import load_config

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_USAGE = 2
TRAJECTORY_KINDS = ("circle", "square", "figure8")


class UsageError(Exception):
    """Bad command-line input."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, exit 2
        raise UsageError(f"{self.prog}: {message}")


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text!r}")
    return value


def _add_config_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--config", type=Path, default=None, help="YAML file (default config/default.yaml)"
    )
    p.add_argument("--constraint-set", dest="constraint_set", help="e.g. 1234, 124, 134, 14")
    p.add_argument("--trajectory", help="circle | square | figure8 | a CSV file with columns t,x,y")
    p.add_argument("--plant", choices=("ideal", "physical"), help="plant model")
    p.add_argument("--duration", type=_positive_float, help="simulated seconds")
    p.add_argument("--rate", type=_positive_float, help="control rate in Hz")
    p.add_argument(
        "--slip-compensation",
        dest="slip_compensation",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="feed the lateral-slip estimate into the kinematic law",
    )


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="ssmp", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    sim = sub.add_parser("sim", help="closed-loop simulation: firmware and plant")
    _add_config_args(sim)
    sim.add_argument("--report", type=Path, help="write the report JSON here")
    sim.add_argument("--plot", type=Path, help="write a PNG figure here (needs matplotlib)")
    sim.add_argument(
        "--bus",
        help="virtual (default, in process) or INTERFACE:CHANNEL, e.g. socketcan:vcan0: "
        "the plant runs as a separate ssmp plant process, in real time",
    )
    sim.add_argument("--realtime", action="store_true", help="pace by the wall clock")
    sim.add_argument(
        "--link", choices=("bus", "direct"), help="bus: CAN frames (default); direct: core only"
    )
    sim.add_argument("--can-log", dest="can_log", type=Path, help="log frames (.asc, .blf, .log)")

    plant = sub.add_parser("plant", help="the simulator alone on a bus, in real time (HIL peer)")
    plant.add_argument("--config", type=Path, default=None)
    plant.add_argument("--bus", help="INTERFACE:CHANNEL, e.g. socketcan:vcan0 (default: config)")

    run = sub.add_parser("run", help="the deployment daemon on a real bus")
    run.add_argument("--config", type=Path, default=None)
    run.add_argument("--bus", help="INTERFACE:CHANNEL override of the config's bus section")
    run.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    run.add_argument("--log-json", action="store_true", help="JSON log lines")

    check = sub.add_parser("check-config", help="validate a config file and print it resolved")
    check.add_argument("file", type=Path)

    paper = sub.add_parser("reproduce-paper", help="the paper's section-6 study")
    paper.add_argument("--config", type=Path, default=None)
    paper.add_argument("--out", type=Path, default=Path("out/paper"))
    paper.add_argument("--duration", type=_positive_float, default=None)
    paper.add_argument("--no-plots", dest="plots", action="store_false")

    feas = sub.add_parser("feasibility", help="verdict of the method for all 15 constraint sets")
    feas.add_argument("--config", type=Path, default=None)
    feas.add_argument("--markdown", action="store_true", help="print a Markdown table")
    feas.add_argument(
        "--surface",
        help="asphalt | grass | ice | config (the config's sim.physical.surface, preset or "
        "mapping): print the steady turns the ground allows instead",
    )
    feas.add_argument(
        "--speed", type=_positive_float, action="append", help="m/s (repeatable; default 0.5 1 2)"
    )

    sub.add_parser(
        "evaluate",
        help="the method vs a baseline on the physical plant (ssmp evaluate --help)",
        add_help=False,
    )

    bench = sub.add_parser("bench", help="benchmarks")
    bench.add_argument(
        "name", nargs="?", choices=("estimator", "codec", "plant", "loop", "all"), default="all"
    )
    bench.add_argument("--config", type=Path, default=None)
    bench.add_argument("--out", type=Path, default=None, help="write DIR/benchmarks.json and plots")
    return parser


def _overrides(args: argparse.Namespace) -> dict[str, Any]:
    out: dict[str, dict[str, Any]] = {}
    if getattr(args, "constraint_set", None) is not None:
        out.setdefault("controller", {})["constraint_set"] = args.constraint_set
    if getattr(args, "rate", None) is not None:
        out.setdefault("controller", {})["rate_hz"] = args.rate
    if getattr(args, "slip_compensation", None) is not None:
        out.setdefault("controller", {})["slip_compensation"] = args.slip_compensation
    if getattr(args, "trajectory", None) is not None:
        text = args.trajectory
        if text in TRAJECTORY_KINDS:
            out["trajectory"] = {"kind": text}
        else:
            path = Path(text)
            if not path.is_file():
                raise UsageError(
                    f"ssmp: --trajectory: {text!r} is neither circle, square, figure8 nor a file"
                )
            out["trajectory"] = {"kind": "file", "file": str(path.resolve())}
    if getattr(args, "plant", None) is not None:
        out.setdefault("sim", {})["plant"] = args.plant
    if getattr(args, "duration", None) is not None:
        out.setdefault("sim", {})["duration_s"] = args.duration
    return out


def _check_bus_spec(spec: str | None) -> None:
    from firmware_py.runtime.buses import BusSpecError, parse_bus_spec

    if spec is not None:
        try:
            parse_bus_spec(spec)
        except BusSpecError as exc:
            raise UsageError(f"ssmp: {exc}") from None


def _check_can_log(path: Path | None) -> None:
    if path is not None and path.suffix.lower() not in (".asc", ".blf", ".log", ".csv"):
        raise UsageError(f"ssmp: --can-log: {str(path)!r} must end in .asc, .blf, .log or .csv")


def _cmd_sim(args: argparse.Namespace) -> int:
    _check_bus_spec(args.bus)
    _check_can_log(args.can_log)
    cfg = load_config(args.config, _overrides(args))
    from firmware_py.config import trajectory_section
    from firmware_py.trajectory import make_trajectory
    from ssmp_tools.console import ProgressBar, format_summary
    from ssmp_tools.simulation import run_simulation

    trajectory = make_trajectory(trajectory_section(cfg))
    if args.plot is not None:
        from ssmp_tools.plotting import _pyplot

        _pyplot()  # fail before the run, not after it
    realtime = args.realtime or (args.bus is not None and not args.bus.startswith("virtual"))
    if realtime:
        from ssmp_tools.simulation import run_realtime_simulation

        outcome = run_realtime_simulation(
            cfg, bus_spec=args.bus, progress=ProgressBar("sim"), can_log=args.can_log
        )
    else:
        outcome = run_simulation(
            cfg,
            trajectory=trajectory,
            progress=ProgressBar("sim"),
            link=args.link,
            can_log=args.can_log,
        )
    print(format_summary(outcome.report))
    if args.report is not None:
        args.report.parent.mkdir(parents=True, exist_ok=True)
        args.report.write_text(json.dumps(outcome.report, indent=2) + "\n", encoding="utf-8")
    if args.plot is not None:
        from ssmp_tools.plotting import plot_run

        title = f"set {outcome.report['constraint_set']}, {outcome.report['trajectory']}"
        plot_run(outcome.record, args.plot, title)
    return EXIT_FAILURE if outcome.report["faults"] else EXIT_OK


def _cmd_plant(args: argparse.Namespace) -> int:
    _check_bus_spec(args.bus)
    cfg = load_config(args.config)
    from ssmp_tools.plant_process import run_plant

    return run_plant(cfg, args.bus)


def _cmd_run(args: argparse.Namespace) -> int:
    _check_bus_spec(args.bus)
    cfg = load_config(args.config)  # before anything touches the bus
    from firmware_py.runtime.daemon import run_daemon
    from firmware_py.runtime.logs import configure_logging

    configure_logging(args.log_level, json=args.log_json)
    return run_daemon(cfg, args.config, args.bus)


def _cmd_check(args: argparse.Namespace) -> int:
    cfg = load_config(args.file)
    sys.stdout.write(dump(cfg))
    return EXIT_OK


def _cmd_turn_feasibility(cfg: dict[str, Any], surface_arg: str, speeds: list[float]) -> int:
    """``ssmp feasibility --surface``: largest steady yaw rate and smallest radius per speed."""
    from firmware_py.config import platform_parameters
    from firmware_py.model.steady_turn import ground_from_surface, turn_limits
    from sim_bus.physical_parameters import TyreSurface

    spec = (
        cfg["sim"]["physical"].get("surface", "asphalt") if surface_arg == "config" else surface_arg
    )
    try:
        surface = TyreSurface.from_config(spec)
    except ValueError as exc:
        raise UsageError(f"ssmp: --surface: {exc}") from None
    ground = ground_from_surface(surface.mu, surface.lateral_stiffness, surface.rolling_resistance)
    params = platform_parameters(cfg).with_ground(ground)
    print(
        f"surface {surface.name}: mu {surface.mu:g}, lateral stiffness "
        f"{surface.lateral_stiffness:g} s/m, rolling {surface.rolling_resistance:g} "
        f"(model: v_s = {ground.smoothing_velocity:.4g} m/s, static loads, set 1234)"
    )
    print(
        "| speed [m/s] | max yaw rate left [rad/s] | min radius left [m] "
        "| max yaw rate right [rad/s] | min radius right [m] |"
    )
    print("|---|---|---|---|---|")
    for lim in turn_limits(params, tuple(speeds)):
        print(
            f"| {lim.speed:g} | {lim.max_yaw_rate_left:.4f} | {lim.min_radius_left:.2f} "
            f"| {lim.max_yaw_rate_right:.4f} | {lim.min_radius_right:.2f} |"
        )
    return EXIT_OK


def _cmd_feasibility(args: argparse.Namespace) -> int:
    from firmware_py.config import platform_parameters
    from firmware_py.model.feasibility import feasibility_table

    cfg = load_config(args.config)
    if args.surface is not None:
        return _cmd_turn_feasibility(cfg, args.surface, args.speed or [0.5, 1.0, 2.0])
    rows = feasibility_table(platform_parameters(cfg))
    if args.markdown:
        print("| set | m | factitious inputs | rank of ∂u_v/∂η̇x,r | chassis actuated | verdict |")
        print("|---|---|---|---|---|---|")
        for v in rows:
            print(
                f"| {v.label} | {v.m} | {v.factitious_count} ({', '.join(v.factitious_inputs)}) "
                f"| {v.equation_rank} of {v.factitious_count} "
                f"| {'yes' if v.chassis_actuated else 'no'} "
                f"| {v.reason} |"
            )
    else:
        for v in rows:
            print(f"{v.label:>5}  m={v.m}  rank {v.equation_rank}/{v.factitious_count}  {v.reason}")
    return EXIT_OK


def _cmd_paper(args: argparse.Namespace) -> int:
    from ssmp_tools.paper import reproduce_paper

    cfg_path = args.config
    load_config(cfg_path)  # validate before any work
    table = reproduce_paper(cfg_path, args.out, duration=args.duration, plots=args.plots)
    print(table)
    print(f"wrote {args.out / 'results.md'}")
    return EXIT_OK


def _cmd_bench(args: argparse.Namespace) -> int:
    from ssmp_tools.benchmarks.runner import run_benchmarks

    return run_benchmarks(args.name, args.out, load_config(args.config))


COMMANDS = {
    "sim": _cmd_sim,
    "plant": _cmd_plant,
    "run": _cmd_run,
    "check-config": _cmd_check,
    "reproduce-paper": _cmd_paper,
    "feasibility": _cmd_feasibility,
    "bench": _cmd_bench,
}


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["evaluate"]:  # its own parser: ssmp_tools.evaluate
        from ssmp_tools.evaluate import main as evaluate_main

        return evaluate_main(argv[1:])
    try:
        args = build_parser().parse_args(argv)
        return COMMANDS[args.command](args)
    except (UsageError, ConfigError) as exc:
        print(f"ssmp: error: {exc}" if isinstance(exc, ConfigError) else str(exc), file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("ssmp: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. `ssmp sim | head`: the reader left, nothing more to say
        with contextlib.suppress(OSError):
            sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - keep interpreter exit quiet
        return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
