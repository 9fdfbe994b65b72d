"""The ``ssmp`` command line.

Bad input → one line on stderr and exit code 2, before anything runs or any bus opens; a
runtime failure (a bus that cannot open) → one line and exit 1; a traceback only with
``ssmp --debug …``.  SIGINT/SIGTERM during ``ssmp sim`` stop it at the next tick with the
partial report and figure written (marked partial), exit 130/143.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import os
import signal
import sys
import threading
import traceback
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, NoReturn

from firmware_py.config import DEFAULT_CONFIG, ConfigError, dump, settings_of
from ssmp_tools.preflight import (
    HostError,
    UsageError,
    blame_cli,
    check_bus_spec,
    require_matplotlib,
    writable_directory,
    writable_output,
)
from ssmp_tools.settings import load_config

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_USAGE = 2
TRAJECTORY_KINDS = ("circle", "square", "figure8")

#: Exit status of a run stopped by a signal: 128 + the signal number, as a shell reports it.
EXIT_SIGNAL = {signal.SIGINT: 130, signal.SIGTERM: 143}


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, exit 2
        raise UsageError(f"{self.prog}: error: {message}")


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
    p.add_argument(
        "--constraint-set",
        dest="constraint_set",
        help="wheels without longitudinal slip, e.g. 1234, 124, 134, 14",
    )
    p.add_argument(
        "--trajectory",
        help="circle | square | figure8 | a CSV file with columns t,x,y (its length is the "
        "default --duration)",
    )
    p.add_argument("--plant", choices=("ideal", "physical"), help="plant model")
    p.add_argument(
        "--duration", type=_positive_float, help="simulated seconds, at most 86400 (one day)"
    )
    p.add_argument("--rate", type=_positive_float, help="control rate in Hz")
    p.add_argument(
        "--slip-compensation",
        dest="slip_compensation",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="feed the lateral-slip estimate into the kinematic law",
    )


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="ssmp", description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--debug", action="store_true", help="show the traceback of an error (before the command)"
    )
    sub = parser.add_subparsers(
        dest="command", required=True, parser_class=_Parser, help="ssmp COMMAND --help for more"
    )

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
    sim.add_argument(
        "--can-log",
        dest="can_log",
        type=Path,
        help="log frames (.asc, .blf, .log, .csv); not with --link direct (no bus)",
    )
    sim.add_argument(
        "--commands",
        type=Path,
        help="CSV t,v,omega: sent as MotionCommand frames (trajectory.kind command)",
    )
    sim.add_argument("--telemetry", type=Path, help="the daemon's telemetry: F.mcap or F.csv")

    plant = sub.add_parser("plant", help="the simulator alone on a bus, in real time (HIL peer)")
    plant.add_argument("--config", type=Path, default=None, help="YAML file (default: shipped)")
    plant.add_argument("--bus", help="INTERFACE:CHANNEL, e.g. socketcan:vcan0 (default: config)")

    run = sub.add_parser("run", help="the deployment daemon on a real bus")
    run.add_argument("--config", type=Path, default=None, help="YAML file (default: shipped)")
    run.add_argument("--bus", help="INTERFACE:CHANNEL override of the config's bus section")
    run.add_argument(
        "--log-level",
        default="INFO",
        choices=("DEBUG", "INFO", "WARNING", "ERROR"),
        help="least severe log level written (default INFO)",
    )
    run.add_argument("--log-json", action="store_true", help="JSON log lines")

    check = sub.add_parser("check-config", help="validate a config file and print it resolved")
    check.add_argument("file", type=Path, help="the YAML file to check")

    paper = sub.add_parser("reproduce-paper", help="the paper's section-6 study")
    paper.add_argument("--config", type=Path, default=None, help="YAML file (default: shipped)")
    paper.add_argument(
        "--out", type=Path, default=Path("out/paper"), help="output folder (default out/paper)"
    )
    paper.add_argument(
        "--duration", type=_positive_float, default=None, help="simulated seconds per run"
    )
    paper.add_argument(
        "--no-plots", dest="plots", action="store_false", help="tables only, no figures"
    )

    feas = sub.add_parser("feasibility", help="verdict of the method for all 15 constraint sets")
    feas.add_argument("--config", type=Path, default=None, help="YAML file (default: shipped)")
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
        "name",
        nargs="?",
        choices=(
            "estimator",
            "codec",
            "controller",
            "safety",
            "glue",
            "plant",
            "loop",
            "memory",
            "mission",
            "all",
        ),
        default="all",
        help="which benchmark (default all: every one but memory)",
    )
    bench.add_argument("--config", type=Path, default=None, help="YAML file (default: shipped)")
    bench.add_argument(
        "--duration", type=_positive_float, default=None, help="run length of plant/loop/memory"
    )
    bench.add_argument("--out", type=Path, default=None, help="write DIR/benchmarks.json and plots")
    bench.add_argument(
        "--no-plots", dest="plots", action="store_false", help="with --out: no figures"
    )
    return parser


def _overrides(args: argparse.Namespace) -> tuple[dict[str, Any], dict[str, str]]:
    """The config overrides the options give, and each option's text as the user typed it."""
    out: dict[str, dict[str, Any]] = {}
    given: dict[str, str] = {}
    argv_text = getattr(args, "typed", {})
    if getattr(args, "constraint_set", None) is not None:
        out.setdefault("controller", {})["constraint_set"] = args.constraint_set
        given["--constraint-set"] = args.constraint_set
    if getattr(args, "rate", None) is not None:
        out.setdefault("controller", {})["rate_hz"] = args.rate
        given["--rate"] = argv_text.get("--rate", f"{args.rate:g}")
    if getattr(args, "slip_compensation", None) is not None:
        out.setdefault("controller", {})["slip_compensation"] = args.slip_compensation
        given["--slip-compensation"] = str(args.slip_compensation).lower()
    if getattr(args, "trajectory", None) is not None:
        text = args.trajectory
        given["--trajectory"] = text
        if text in TRAJECTORY_KINDS:
            out["trajectory"] = {"kind": text}
        else:
            path = Path(text)
            if not path.is_file():
                raise UsageError(
                    f"ssmp: --trajectory {text}: neither circle, square, figure8 nor a file"
                )
            out["trajectory"] = {"kind": "file", "file": str(path.resolve())}
    if getattr(args, "plant", None) is not None:
        out.setdefault("sim", {})["plant"] = args.plant
        given["--plant"] = args.plant
    if getattr(args, "duration", None) is not None:
        out.setdefault("sim", {})["duration_s"] = args.duration
        given["--duration"] = argv_text.get("--duration", f"{args.duration:g}")
    if getattr(args, "link", None) is not None:
        out.setdefault("sim", {})["link"] = args.link
        given["--link"] = args.link
    return out, given


def _config_path(args: argparse.Namespace, attribute: str = "config") -> Path:
    path = getattr(args, attribute, None)
    return Path(path) if path is not None else DEFAULT_CONFIG


def _load(
    args: argparse.Namespace,
    attribute: str = "config",
    extra: Mapping[str, Mapping[str, Any]] | None = None,
) -> dict[str, Any]:
    """The merged config: the file, then the options (``extra``: sections an option implies,
    e.g. ``--commands`` → ``trajectory.kind: command``); an error blames an option the user gave
    (as typed) before the file. A CSV trajectory without --duration sets the run's length."""
    overrides, given = _overrides(args)
    for section, values in (extra or {}).items():
        overrides.setdefault(section, {}).update(values)
    path = getattr(args, attribute, None)
    source = str(_config_path(args, attribute))
    try:
        cfg = load_config(path, overrides)
        if overrides.get("trajectory", {}).get("kind") == "file" and "--duration" not in given:
            from firmware_py.config import trajectory_section
            from firmware_py.trajectory import make_trajectory

            length = make_trajectory(trajectory_section(cfg)).duration_s
            if length is not None:
                overrides.setdefault("sim", {})["duration_s"] = length
                cfg = load_config(path, overrides)
    except ConfigError as exc:
        raise blame_cli(exc, source, overrides, given) from None
    return cfg


def _provenance(args: argparse.Namespace, attribute: str = "config") -> dict[str, Any]:
    """Where the run's settings came from: the config file, its SHA-256 and the options."""
    path = _config_path(args, attribute)
    _, given = _overrides(args)
    return {
        "config_path": str(path),
        "config_sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
        "options": given,
    }


class _StopSignal:
    """SIGINT/SIGTERM during a run: remember which and ask the run to stop at the next tick."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self.received: signal.Signals | None = None

    def __call__(self, signum: int, frame: object) -> None:
        self.received = signal.Signals(signum)
        self.event.set()

    @contextlib.contextmanager
    def installed(self) -> Iterator[_StopSignal]:
        previous = {sig: signal.signal(sig, self) for sig in EXIT_SIGNAL}
        try:
            yield self
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)


def _check_sim_args(args: argparse.Namespace, cfg: dict[str, Any]) -> None:
    """Everything about the outputs and the bus, before the run."""
    check_bus_spec(args.bus)
    if args.can_log is not None:
        if args.can_log.suffix.lower() not in (".asc", ".blf", ".log", ".csv"):
            raise UsageError(
                f"ssmp: --can-log {args.can_log}: must end in .asc, .blf, .log or .csv"
            )
        realtime = args.realtime or (args.bus is not None and not args.bus.startswith("virtual"))
        if settings_of(cfg).sim.link == "direct" and not realtime:
            raise UsageError(
                f"ssmp: --can-log {args.can_log}: the direct link has no bus, so no frames to "
                "log; drop --link direct (or the log)"
            )
    writable_output(args.report, "--report")
    writable_output(args.plot, "--plot")
    writable_output(args.can_log, "--can-log")
    telemetry = settings_of(cfg).runtime.telemetry.path
    if telemetry is not None:
        writable_output(Path(telemetry), "runtime.telemetry.path")
    if args.plot is not None:
        require_matplotlib("--plot")


def _command_rows(args: argparse.Namespace, realtime: bool) -> Any:
    """``--commands F.csv``: the checked rows (one line naming the file's problem), or None."""
    if args.commands is None:
        return None
    if realtime or args.link == "direct" or args.trajectory is not None:
        raise UsageError("ssmp: --commands: runs in lockstep on the bus link, without --trajectory")
    from sim_bus.command_source import CommandFileError, read_command_csv

    try:
        return read_command_csv(args.commands)
    except CommandFileError as exc:
        raise UsageError(f"ssmp: --commands: {exc}") from None


def _check_telemetry(path: Path | None, realtime: bool) -> None:
    if path is None:
        return
    if path.suffix.lower() not in (".mcap", ".csv"):
        raise UsageError(f"ssmp: --telemetry: {str(path)!r} must end in .mcap or .csv")
    if realtime:
        raise UsageError("ssmp: --telemetry: lockstep simulations only (ssmp run writes its own)")


def _cmd_sim(args: argparse.Namespace) -> int:
    realtime = args.realtime or (args.bus is not None and not args.bus.startswith("virtual"))
    commands = _command_rows(args, realtime)
    _check_telemetry(args.telemetry, realtime)
    cfg = _load(args, extra={"trajectory": {"kind": "command"}} if commands is not None else None)
    _check_sim_args(args, cfg)
    writable_output(args.telemetry, "--telemetry")
    from firmware_py.config import trajectory_section
    from firmware_py.trajectory import make_trajectory
    from ssmp_tools.console import ProgressBar, format_summary
    from ssmp_tools.simulation import run_simulation

    trajectory = make_trajectory(trajectory_section(cfg))
    stopper = _StopSignal()
    with stopper.installed():
        if realtime:
            from ssmp_tools.simulation import run_realtime_simulation

            outcome = run_realtime_simulation(
                cfg,
                bus_spec=args.bus,
                progress=ProgressBar("ssmp sim"),
                can_log=args.can_log,
                interrupt=stopper.event,
            )
        else:
            outcome = run_simulation(
                cfg,
                trajectory=trajectory,
                progress=ProgressBar("ssmp sim"),
                can_log=args.can_log,
                commands=commands,
                telemetry=args.telemetry,
                interrupt=stopper.event,
            )
    report = outcome.report
    report["provenance"] = {**report.get("provenance", {}), **_provenance(args)}
    if stopper.received is not None:
        report["partial"] = True
        report["stopped_by"] = stopper.received.name
    print(format_summary(report))
    written: list[Path] = []
    if args.report is not None:
        args.report.write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
        written.append(args.report)
    if args.plot is not None and len(outcome.record.time):
        from ssmp_tools.plotting import plot_run

        title = f"set {report['constraint_set']}, {report['trajectory']}"
        if stopper.received is not None:
            title += f" (partial: stopped by {stopper.received.name})"
        plot_run(outcome.record, args.plot, title)
        written.append(args.plot)
    if args.can_log is not None:
        written.append(args.can_log)
    for path in written:
        print(f"wrote {path}")
    if stopper.received is not None:
        print(
            f"ssmp sim: stopped by {stopper.received.name} after {report['duration_s']:.1f} s "
            f"simulated; the report{' and figure are' if args.plot else ' is'} partial",
            file=sys.stderr,
        )
        return EXIT_SIGNAL[stopper.received]
    return EXIT_FAILURE if report["faults"] else EXIT_OK


def _cmd_plant(args: argparse.Namespace) -> int:
    check_bus_spec(args.bus)
    cfg = load_config(args.config)
    from ssmp_tools.plant_process import run_plant

    return run_plant(cfg, args.bus)


def _cmd_run(args: argparse.Namespace) -> int:
    from firmware_py.runtime.buses import BusSpecError, parse_bus_spec

    if args.bus is not None:
        try:
            parse_bus_spec(args.bus)
        except BusSpecError as exc:
            raise UsageError(f"ssmp: {exc}") from None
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

    spec = settings_of(cfg).sim.physical.surface if surface_arg == "config" else surface_arg
    try:
        surface = TyreSurface.from_section(spec)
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
    writable_directory(args.out, "--out")
    if args.plots:
        require_matplotlib("reproduce-paper (figures; --no-plots for tables only)")
    table = reproduce_paper(cfg_path, args.out, duration=args.duration, plots=args.plots)
    print(table)
    for name in ("results.md", "results.json"):
        print(f"wrote {args.out / name}")
    if args.plots:
        print(f"wrote {args.out}/set*.png")
    return EXIT_OK


def _cmd_bench(args: argparse.Namespace) -> int:
    from ssmp_tools.benchmarks.runner import run_benchmarks

    cfg = load_config(args.config)
    writable_directory(args.out, "--out")
    if args.out is not None and args.plots:
        require_matplotlib("bench --out (figures; --no-plots for benchmarks.json only)")
    return run_benchmarks(args.name, args.out, cfg, args.duration, plots=args.plots)


COMMANDS = {
    "sim": _cmd_sim,
    "plant": _cmd_plant,
    "run": _cmd_run,
    "check-config": _cmd_check,
    "reproduce-paper": _cmd_paper,
    "feasibility": _cmd_feasibility,
    "bench": _cmd_bench,
}


def _typed_values(argv: Sequence[str]) -> dict[str, str]:
    """``--option value`` pairs as the user typed them (``--rate 1e3`` stays ``1e3``)."""
    typed: dict[str, str] = {}
    for index, item in enumerate(argv):
        if item.startswith("--") and "=" in item:
            name, _, value = item.partition("=")
            typed[name] = value
        elif item.startswith("--") and index + 1 < len(argv):
            typed[item] = argv[index + 1]
    return typed


def _dispatch(argv: list[str]) -> int:
    if argv[:1] == ["evaluate"]:  # its own parser: ssmp_tools.evaluate
        from ssmp_tools.evaluate import main as evaluate_main

        return evaluate_main(argv[1:])
    if argv[:1] == ["ctl"]:  # its own parser: firmware_py.mission.client (the mission socket)
        from firmware_py.mission.client import main as ctl_main

        return ctl_main(argv[1:])
    args = build_parser().parse_args(argv)
    args.typed = _typed_values(argv)
    return COMMANDS[args.command](args)


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if text.startswith("ssmp") else f"ssmp: error: {text}"


def main(argv: Sequence[str] | None = None) -> int:
    """The console script: one line per error (exit 2 bad input, 1 runtime failure)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = argv[:1] == ["--debug"]
    if debug:
        argv = argv[1:]
    try:
        return _dispatch(argv)
    except (UsageError, ConfigError) as exc:
        if debug:
            traceback.print_exc()
        print(_one_line(exc), file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("ssmp: interrupted", file=sys.stderr)
        return EXIT_SIGNAL[signal.SIGINT]
    except BrokenPipeError:  # e.g. `ssmp sim | head`: the reader left, nothing more to say
        with contextlib.suppress(OSError):
            sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - keep interpreter exit quiet
        return EXIT_OK
    except (HostError, Exception) as exc:  # the boundary: a runtime failure is one line
        if debug:
            traceback.print_exc()
        print(_one_line(exc), file=sys.stderr)
        return EXIT_FAILURE


if __name__ == "__main__":
    sys.exit(main())
