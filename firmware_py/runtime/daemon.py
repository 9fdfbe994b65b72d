"""``ssmp run``: the deployment daemon on a real bus.

Start-up: the config was validated before this runs (the bus is never opened on a bad config);
real-time settings are applied and reported; the bus and the drivers are opened; the loop runs on
:class:`RealClock` until SIGTERM/SIGINT, which end in zero torque, disabled drivers and exit 0.
SIGHUP reloads the gains if the file still validates (the constraint set and rate cannot change at
run time); SIGUSR1 is the explicit reset that leaves FAULT/ESTOP.  Structured log lines on stderr
(`LEVEL event=NAME key=value …`), sd_notify READY/WATCHDOG/STOPPING when run by systemd, and a
telemetry file per run written off the hot path.
"""

from __future__ import annotations

import logging
import math
import signal
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from firmware_py.config import (
    ConfigError,
    Settings,
    controller_settings,
    load_settings,
    platform_parameters,
    settings_of,
)
from firmware_py.control.factory import build_controller
from firmware_py.mission.protocol import MissionMailbox
from firmware_py.mission.runtime import MissionRuntime
from firmware_py.mission.server import MissionServer, MissionSocketError, ServerLimits
from firmware_py.runtime.buses import bus_section, open_node_bus
from firmware_py.runtime.firmware import build_firmware, mission_runtime_settings, stop_safely
from firmware_py.runtime.logs import log_event
from firmware_py.runtime.loop import FirmwareLoop, TickResult
from firmware_py.runtime.realtime import NoGcInLoop, apply_realtime
from firmware_py.runtime.systemd import Notifier, WatchdogSchedule, watchdog_interval_s
from firmware_py.runtime.telemetry import FULL_COLUMN_NAMES, config_digest, open_telemetry
from firmware_py.runtime.telemetry_rows import telemetry_row
from firmware_py.safety.supervisor import State
from hal.clock import RealClock
from hal.codec import Codec
from hal.errors import HalError
from hal.timestamps import KernelTimestamps
from ssmp_config.schema import BusSection, MissionSection

LOG = logging.getLogger("ssmp.run")
STATS_PERIOD_S = 1.0


def event(level: int, name: str, **fields: Any) -> None:
    log_event(LOG, level, f"event={name}", **fields)


@dataclass
class Signals:
    """Flags set by signal handlers, read by the loop between ticks."""

    stop: str | None = None
    reload: bool = False
    reset: bool = False
    previous: dict[int, Any] = field(default_factory=dict)

    def install(self) -> None:
        handlers = {
            signal.SIGTERM: self._on_stop,
            signal.SIGINT: self._on_stop,
            signal.SIGHUP: self._on_reload,
            signal.SIGUSR1: self._on_reset,
        }
        for sig, handler in handlers.items():
            self.previous[sig] = signal.signal(sig, handler)

    def restore(self) -> None:
        for sig, handler in self.previous.items():
            signal.signal(sig, handler)

    def _on_stop(self, signum: int, frame: object) -> None:
        self.stop = signal.Signals(signum).name

    def _on_reload(self, signum: int, frame: object) -> None:
        self.reload = True

    def _on_reset(self, signum: int, frame: object) -> None:
        self.reset = True


LOOP_GIL_SWITCH_S = 0.0005
"""CPython's thread switch interval (s) in the daemon: the longest a helper thread keeps the GIL
from the control loop (CPython's default is 5 ms, a quarter of a 50 Hz period)."""


def run_daemon(
    cfg: Settings | Mapping[str, Any], config_path: Path | None, bus_spec: str | None = None
) -> int:
    """Run until a stop signal; 0 after a clean stop, 1 if the bus or the drivers failed."""
    settings = settings_of(cfg)
    notifier = Notifier.from_environment()
    for result in apply_realtime(settings.runtime.realtime):
        event(
            logging.INFO if result.applied else logging.WARNING,
            "realtime",
            setting=result.name,
            applied=result.applied,
            detail=result.message,
        )
    section = bus_section(settings, bus_spec)
    codec = Codec.default()
    signals = Signals()
    signals.install()
    try:
        # no own nodes: the daemon's own ids pass the filters (the kernel never echoes its own
        # sends to its socket), so a second sender's frames on them are seen (ForeignSender)
        with open_node_bus(settings, section, (), codec) as bus:
            clock = RealClock()
            loop = build_firmware(
                settings, clock, bus=bus, codec=codec, timestamps=KernelTimestamps(clock.now)
            )
            return _serve(settings, config_path, loop, signals, notifier, section)
    except (HalError, OSError) as exc:
        event(
            logging.ERROR,
            "bus_error",
            interface=section.interface,
            channel=section.channel,
            detail=str(exc),
        )
        notifier.stopping(f"bus error: {exc}")
        return 1
    finally:
        signals.restore()
        notifier.close()


def _serve(
    settings: Settings,
    config_path: Path | None,
    loop: FirmwareLoop,
    signals: Signals,
    notifier: Notifier,
    section: BusSection,
) -> int:
    """Run ``loop`` until a stop signal, with logging, telemetry and the systemd watchdog."""
    sup, clock = loop.supervisor, loop.clock
    # the telemetry writer and the mission socket run on threads of their own: hand the GIL back
    # to the control thread within LOOP_GIL_SWITCH_S instead of CPython's default 5 ms, so a
    # busy socket or writer cannot hold a tick past its deadline
    sys.setswitchinterval(LOOP_GIL_SWITCH_S)
    telemetry = open_telemetry(
        settings.runtime.telemetry,
        FULL_COLUMN_NAMES,
        metadata={"config_sha256": config_digest(settings), "bus": section.channel},
    )
    mission_section = settings.runtime.mission
    mailbox = MissionMailbox() if mission_section.socket_path else None
    runtime = MissionRuntime(
        loop,
        mission_runtime_settings(settings.runtime),
        mailbox=mailbox,
        reset_faults=lambda requester: explicit_reset(loop, requester),
    )
    server = (
        MissionServer(
            mission_section.socket_path,
            mailbox,
            server_limits(mission_section),
            group=mission_section.socket_group,
        )
        if mailbox is not None
        else None
    )
    interval = watchdog_interval_s()
    watchdog = WatchdogSchedule(interval) if interval else None
    seen_transitions = 0
    last_stats = -math.inf
    last_rejected = last_refused = 0
    drivers = loop.io.driver_set  # type: ignore[attr-defined]

    def observe(result: TickResult) -> None:
        nonlocal seen_transitions, last_stats, last_rejected, last_refused
        for t in sup.transitions[seen_transitions:]:
            event(
                logging.WARNING if t.target in (State.FAULT, State.ESTOP) else logging.INFO,
                "state",
                **{"from": t.source.name, "to": t.target.name},
                reason=t.reason.name.lower(),
                detail=t.detail,
            )
            notifier.status(f"{t.target.name}: {t.detail}")
        seen_transitions = len(sup.transitions)
        now = result.time
        rejected = sum(loop.io.codec.rejections.values())  # type: ignore[attr-defined]
        if telemetry is not None:
            telemetry.record(telemetry_row(result, loop, rejected - last_rejected, runtime))
        if now - last_stats >= STATS_PERIOD_S:
            last_stats = now
            refused, latest_refusal = drivers.refused_frames  # malformed CANopen frames
            if refused > last_refused:
                event(
                    logging.WARNING, "protocol_frames_refused", count=refused, latest=latest_refusal
                )
                last_refused = refused
            event(
                logging.INFO,
                "stats",
                state=sup.state.name,
                ticks=loop.stats.count,
                misses=loop.stats.misses,
                rejected=rejected,
                protocol_refused=refused,
                max_lateness_ms=round(loop.stats.max_lateness * 1e3, 3),
                max_tick_ms=round(loop.stats.max_tick * 1e3, 3),
                max_sync_gap_ms=round(loop.stats.max_sync_gap * 1e3, 3),
                commands_ignored=runtime.counters.ignored,
                commands_clipped=runtime.counters.clipped,
            )
        last_rejected = rejected
        if watchdog is not None and watchdog.due(now) and sup.state is not State.FAULT:
            notifier.watchdog()

    loop.observer = observe

    def between_ticks() -> bool:
        if signals.reset:
            signals.reset = False
            explicit_reset(loop, "SIGUSR1")
        if signals.reload:
            signals.reload = False
            _reload(loop, config_path, settings)
        return signals.stop is not None

    event(
        logging.INFO,
        "ready",
        interface=section.interface,
        channel=section.channel,
        rate_hz=settings.controller.rate_hz,
        constraint_set=settings.controller.constraint_set,
    )
    if server is not None:
        try:
            server.start()
        except MissionSocketError as exc:
            event(logging.ERROR, "mission_socket", path=server.path, detail=str(exc))
            stop_safely(loop)
            if telemetry is not None:
                telemetry.close()
            return 1
        event(logging.INFO, "mission_socket", path=server.path)
    notifier.ready("control loop running")
    gc_guard = NoGcInLoop() if settings.runtime.realtime.gc_freeze else None
    try:
        if gc_guard is not None:
            gc_guard.start()
        loop.run(stop=between_ticks)
    finally:
        if gc_guard is not None:
            gc_guard.stop()
        if server is not None:
            server.close()
        notifier.stopping(f"stopping: {signals.stop or sup.detail}")
        # The SAFE tick already sent zero torque with the drivers disabled; repeat it so a
        # single lost frame cannot leave a drive enabled.
        stop_safely(loop)
        observe(TickResult(clock.now(), sup.state, (0.0, 0.0), None, None))
        if telemetry is not None:
            stats = telemetry.close()
            event(
                logging.INFO,
                "telemetry",
                path=settings.runtime.telemetry.path,
                rows=stats.rows_written,
                dropped=stats.dropped,
            )
    event(
        logging.INFO,
        "stopped",
        signal=signals.stop,
        ticks=loop.stats.count,
        misses=loop.stats.misses,
        max_tick_ms=round(loop.stats.max_tick * 1e3, 3),
        max_sync_gap_ms=round(loop.stats.max_sync_gap * 1e3, 3),
        gc_collections=gc_guard.collections if gc_guard else None,
    )
    return 0


def explicit_reset(loop: FirmwareLoop, requester: str) -> bool:
    """The explicit reset out of FAULT/ESTOP (SIGUSR1, the mission socket's ``reset``): the
    supervisor back to INIT and the latched bus/driver errors forgotten. True if it reset."""
    if not loop.supervisor.reset(loop.clock.now()):
        return False
    loop.io.clear_latched()
    event(logging.INFO, "reset", detail=f"explicit reset ({requester})")
    return True


def server_limits(mission: MissionSection) -> ServerLimits:
    """The mission socket's per-connection limits from ``runtime.mission``."""
    return ServerLimits(
        max_clients=mission.max_clients,
        max_line_bytes=mission.max_line_bytes,
        idle_timeout_s=mission.idle_timeout_s,
        reply_timeout_s=mission.reply_timeout_s,
        max_requests_per_s=mission.max_requests_per_s,
        max_pending=mission.max_pending,
    )


def _reload(loop: FirmwareLoop, config_path: Path | None, current: Settings) -> None:
    """SIGHUP: new gains if the file validates and the structure (set, rate) is unchanged."""
    try:
        cfg = load_settings(config_path)
    except ConfigError as exc:
        event(logging.WARNING, "reload_refused", detail=str(exc))
        return
    for key in ("constraint_set", "rate_hz", "kind"):
        if getattr(cfg.controller, key) != getattr(current.controller, key):
            event(
                logging.WARNING,
                "reload_refused",
                detail=f"controller.{key} cannot change at run time",
            )
            return
    loop.controller = build_controller(
        cfg.controller, platform_parameters(cfg), controller_settings(cfg)
    )
    event(
        logging.INFO,
        "reloaded",
        k1=cfg.controller.k1,
        k2=cfg.controller.k2,
        kd=list(cfg.controller.kd),
    )
