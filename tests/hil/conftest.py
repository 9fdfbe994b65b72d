"""HIL fixtures: real SocketCAN (vcan0), the plant and the daemon as processes, a candump recorder.

Prerequisites: the link ``vcan0`` exists and is up (``ip link show vcan0``), as inside
``tools/vcan-run`` or on a host prepared with ``modprobe vcan``, and can-utils (``candump``,
``cansend``) are installed. Without them the tests skip; ``SSMP_REQUIRE_VCAN=1`` (CI) turns the
skip into a failure.

Processes are started as ``sys.executable -m firmware_py plant|run --config F --bus
socketcan:vcan0`` and are ready when they say so: the plant prints ``READY plant vcan0`` on
stdout, the daemon logs ``event=ready`` on stderr. Every wait has a deadline and fails naming
what it waited for, with the tail of the process output; nothing sleeps and hopes. Their output
is kept in memory and written to the test's directory (``plant.stderr``, ``daemon.stderr``,
``candump.log``, ...) when the rig closes, which also ends whatever is still running.

The candump recorder proves it is listening before anything else starts, and that it has
written every frame before it stops, with marker frames on id :data:`MARKER_ID` (not in the DBC)
that it sends itself and removes from the log it returns.
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import re
import secrets
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import cantools
import pytest
import yaml
from cantools.database.can import Database

REPO = Path(__file__).resolve().parents[2]
HIL_CONFIG = REPO / "config" / "hil.yaml"
DBC_PATH = REPO / "config" / "ssmp.dbc"
CHANNEL = "vcan0"
REQUIRE_VCAN_VAR = "SSMP_REQUIRE_VCAN"

PROCESS_START_TIMEOUT_S = 60.0  # Python start-up in a loaded user-mode-Linux guest: ~1-5 s
PROCESS_STOP_TIMEOUT_S = 10.0  # SIGTERM -> exit
MARKER_ID = 0x7FF  # the recorder's own frames; not a DBC id
MARKER_RETRY_S = 0.2  # re-send a start marker this often until candump shows it
LOG_LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL")
TAIL_LINES = 20

Predicate = Callable[[str], bool]
ProcessT = TypeVar("ProcessT", bound="ManagedProcess")


class HilSetupError(RuntimeError):
    """The HIL harness was used wrongly (the message names the value)."""


class CandumpFormatError(ValueError):
    """A line of ``candump -L`` output does not have the log format (the message quotes it)."""


class LogFormatError(ValueError):
    """A daemon log line has a malformed ``key=value`` field (the message quotes it)."""


# ------------------------------------------------------------------ prerequisites


def _vcan_problem(channel: str) -> str | None:
    """Why the HIL tests cannot run on ``channel`` here, or None."""
    ip = shutil.which("ip")
    if ip is None:
        return "iproute2's `ip` is not installed"
    probe = subprocess.run(
        [ip, "-o", "link", "show", channel], capture_output=True, text=True, timeout=30, check=False
    )
    if probe.returncode != 0:
        reason = probe.stderr.strip() or f"exit status {probe.returncode}"
        return f"`ip link show {channel}` failed ({reason}); run inside tools/vcan-run"
    flags = re.search(r"<([^>]*)>", probe.stdout)
    if flags is None or "UP" not in flags.group(1).split(","):
        return f"{channel} is down: sudo ip link set {channel} up"
    return None


def _skip_or_fail(problem: str) -> None:
    if os.environ.get(REQUIRE_VCAN_VAR) == "1":
        pytest.fail(f"{REQUIRE_VCAN_VAR}=1 but {problem}", pytrace=False)
    pytest.skip(problem)


@pytest.fixture(scope="session")
def vcan_channel() -> str:
    """``vcan0`` when it exists and is up; otherwise skip (fail under SSMP_REQUIRE_VCAN=1)."""
    problem = _vcan_problem(CHANNEL)
    if problem is not None:
        _skip_or_fail(problem)
    return CHANNEL


@pytest.fixture(scope="session")
def can_utils(vcan_channel: str) -> None:
    """candump and cansend on PATH; otherwise skip (fail under SSMP_REQUIRE_VCAN=1)."""
    missing = [tool for tool in ("candump", "cansend") if shutil.which(tool) is None]
    if missing:
        _skip_or_fail(f"can-utils missing ({', '.join(missing)}): apt-get install can-utils")


@pytest.fixture(scope="session")
def link_admin(vcan_channel: str) -> None:
    """Root, so that ``ip link set CHANNEL down|up`` works (as inside tools/vcan-run's guest);
    otherwise skip (fail under SSMP_REQUIRE_VCAN=1)."""
    if os.geteuid() != 0:
        _skip_or_fail(f"setting {vcan_channel} down and up needs root: run inside tools/vcan-run")


def set_link(channel: str, up: bool) -> None:
    """``ip link set CHANNEL up|down``; HilSetupError naming the link if it fails."""
    state = "up" if up else "down"
    done = subprocess.run(
        ["ip", "link", "set", channel, state],
        capture_output=True,
        text=True,
        timeout=30,
        check=False,
    )
    if done.returncode != 0:
        raise HilSetupError(f"ip link set {channel} {state} failed: {done.stderr.strip()}")


# ------------------------------------------------------------------ frames on the bus


def cansend(channel: str, can_id: int, data: bytes) -> None:
    """Put one classical frame on ``channel`` with can-utils' ``cansend``."""
    if not 0 <= can_id <= 0x7FF:
        raise HilSetupError(f"can_id 0x{can_id:X} is not an 11-bit id")
    if len(data) > 8:
        raise HilSetupError(f"frame 0x{can_id:03X}: {len(data)} data bytes, at most 8")
    spec = f"{can_id:03X}#{data.hex().upper()}"
    done = subprocess.run(
        ["cansend", channel, spec], capture_output=True, text=True, timeout=30, check=False
    )
    if done.returncode != 0:
        raise HilSetupError(f"cansend {channel} {spec} failed: {done.stderr.strip()}")


@dataclass(frozen=True)
class LoggedFrame:
    """One frame of a ``candump -L`` log: kernel receive time (s, Unix), id, payload."""

    timestamp: float
    channel: str
    can_id: int
    extended: bool
    remote: bool
    data: bytes
    line: str


_CANDUMP_LINE = re.compile(
    r"\((?P<ts>\d+\.\d+)\)\s+(?P<channel>\S+)\s+"
    r"(?P<id>[0-9A-Fa-f]{3}|[0-9A-Fa-f]{8})#(?P<data>R\d?|[0-9A-Fa-f]*)"
)


def parse_candump_line(line: str) -> LoggedFrame:
    """A ``candump -L`` line (``(1.000000) vcan0 123#0011``); CandumpFormatError otherwise."""
    match = _CANDUMP_LINE.fullmatch(line.strip())
    if match is None:
        raise CandumpFormatError(f"not a candump -L line: {line!r}")
    payload = match["data"]
    remote = payload.startswith("R")
    if not remote and len(payload) % 2:
        raise CandumpFormatError(f"odd number of hex digits in the payload of {line!r}")
    return LoggedFrame(
        timestamp=float(match["ts"]),
        channel=match["channel"],
        can_id=int(match["id"], 16),
        extended=len(match["id"]) == 8,
        remote=remote,
        data=b"" if remote else bytes.fromhex(payload),
        line=line.strip(),
    )


@functools.cache
def dbc() -> Database:
    """The project's DBC, loaded by cantools (an independent decoder of what is on the bus)."""
    database = cantools.database.load_file(str(DBC_PATH))
    if not isinstance(database, Database):
        raise HilSetupError(f"{DBC_PATH} is not a CAN database")
    return database


@dataclass(frozen=True)
class BusFrame:
    """A logged frame decoded with the DBC: receive time (s), frame name, raw-choice signals."""

    timestamp: float
    name: str
    signals: Mapping[str, Any]


class BusLog:
    """The frames candump recorded (markers removed), in bus order, and DBC views of them.

    ``path`` is the marker-free log file, in ``candump -L`` format (input for ``cantools decode``).
    """

    def __init__(self, frames: Sequence[LoggedFrame], path: Path) -> None:
        self.frames = tuple(frames)
        self.path = path

    def ids(self) -> set[int]:
        """Every standard id seen."""
        return {f.can_id for f in self.frames if not f.extended}

    def decoded(self, name: str) -> list[BusFrame]:
        """The frames of DBC message ``name`` that have its length, decoded (choices as numbers)."""
        message = dbc().get_message_by_name(name)
        out = []
        for frame in self.frames:
            if frame.extended or frame.remote or frame.can_id != message.frame_id:
                continue
            if len(frame.data) != message.length:
                continue
            signals = message.decode(frame.data, decode_choices=False)
            out.append(BusFrame(frame.timestamp, name, signals))
        return out

    def with_id(self, can_id: int) -> list[LoggedFrame]:
        """Every standard frame of ``can_id`` (whatever its length)."""
        return [f for f in self.frames if not f.extended and f.can_id == can_id]


# ------------------------------------------------------------------ structured daemon logs


@dataclass(frozen=True)
class LogEvent:
    """One ``LEVEL event=NAME key=value ...`` line of the daemon (``index``: stderr line no.)."""

    level: str
    name: str
    fields: Mapping[str, str]
    line: str
    index: int

    def get(self, key: str, default: str | None = None) -> str | None:
        """The field ``key`` as text (quoted values unquoted), or ``default``."""
        return self.fields.get(key, default)

    def number(self, key: str) -> float:
        """The field ``key`` as a number; LogFormatError naming the key if absent or not one."""
        text = self.fields.get(key)
        if text is None:
            raise LogFormatError(f"no field {key!r} in {self.line!r}")
        try:
            return float(text)
        except ValueError:
            raise LogFormatError(f"field {key}={text!r} is not a number in {self.line!r}") from None


_FIELD = re.compile(r'([A-Za-z_][\w.]*)=("(?:[^"\\]|\\.)*"|[^\s"]*)')
_JOURNAL_PREFIX = re.compile(r"<\d>")


def parse_log_line(line: str, index: int = -1) -> LogEvent | None:
    """The event of one stderr line, or None for a line that is not ``LEVEL ... event=NAME``.

    Tokens without ``=`` (a free-text message) are ignored; double-quoted values are JSON
    strings. A journald ``<N>`` priority prefix is accepted.
    """
    text = _JOURNAL_PREFIX.sub("", line.strip(), count=1)
    level, _, rest = text.partition(" ")
    if level not in LOG_LEVELS:
        return None
    fields: dict[str, str] = {}
    for match in _FIELD.finditer(rest):
        key, raw = match.groups()
        if raw.startswith('"'):
            try:
                value = json.loads(raw)
            except json.JSONDecodeError:
                raise LogFormatError(f"bad quoted value of {key} in {line!r}") from None
            fields[key] = str(value)
        else:
            fields[key] = raw
    name = fields.get("event")
    if name is None:
        return None
    return LogEvent(level, name, fields, line.rstrip("\n"), index)


# ------------------------------------------------------------------ processes


def _child_env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    env.pop("JOURNAL_STREAM", None)  # plain log lines, no <N> priority prefix
    return env


class ManagedProcess:
    """A child in its own session whose stdout/stderr lines are collected as they arrive."""

    def __init__(self, name: str, argv: Sequence[str], workdir: Path) -> None:
        self.name = name
        self.argv = tuple(str(a) for a in argv)
        self.workdir = workdir
        self._cond = threading.Condition()
        self._lines: dict[str, list[str]] = {"stdout": [], "stderr": []}
        self._open = {"stdout": True, "stderr": True}
        self.proc = subprocess.Popen(
            self.argv,
            cwd=REPO,
            env=_child_env(),
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            encoding="utf-8",
            errors="replace",
            bufsize=1,
            start_new_session=True,
        )
        self._pumps = [
            threading.Thread(
                target=self._pump,
                args=(stream_name, stream),
                name=f"{name}-{stream_name}",
                daemon=True,
            )
            for stream_name, stream in (("stdout", self.proc.stdout), ("stderr", self.proc.stderr))
        ]
        for pump in self._pumps:
            pump.start()
        self._saved = False
        self.stopped_on_purpose = False

    def _pump(self, stream_name: str, stream: Any) -> None:
        for line in stream:
            with self._cond:
                self._lines[stream_name].append(line.rstrip("\n"))
                self._cond.notify_all()
        with self._cond:
            self._open[stream_name] = False
            self._cond.notify_all()

    # -- views
    @property
    def returncode(self) -> int | None:
        """Exit status once ended (negative: killed by that signal), else None."""
        return self.proc.poll()

    def lines(self, stream: str) -> list[str]:
        """The lines of ``stream`` (``stdout``/``stderr``) so far."""
        with self._cond:
            return list(self._lines[stream])

    def tail(self) -> str:
        """The last lines of both streams, for failure messages."""
        parts = [f"{self.name} ({' '.join(self.argv[1:4])} ...), exit {self.returncode}:"]
        for stream in ("stdout", "stderr"):
            lines = self.lines(stream)[-TAIL_LINES:]
            parts.append(f"  last {stream} lines:")
            parts.extend(f"    {line}" for line in lines or ["-"])
        parts.append(f"  full output in {self.workdir}")
        return "\n".join(parts)

    # -- waiting
    def search(
        self, stream: str, predicate: Predicate, timeout_s: float, start: int = 0
    ) -> tuple[int, str] | None:
        """First line at index >= ``start`` of ``stream`` that ``predicate`` accepts, waiting
        up to ``timeout_s``; None on timeout or when the stream ended without one."""
        deadline = time.monotonic() + timeout_s
        index = start
        with self._cond:
            while True:
                lines = self._lines[stream]
                while index < len(lines):
                    if predicate(lines[index]):
                        return index, lines[index]
                    index += 1
                remaining = deadline - time.monotonic()
                if not self._open[stream] or remaining <= 0:
                    return None
                self._cond.wait(remaining)

    def wait_for_line(
        self, stream: str, predicate: Predicate, *, timeout_s: float, what: str, start: int = 0
    ) -> tuple[int, str]:
        """Like :meth:`search`, but fail the test naming ``what`` when no line comes."""
        found = self.search(stream, predicate, timeout_s, start)
        if found is None:
            ended = self.returncode is not None
            why = "ended" if ended else f"timed out after {timeout_s:g} s"
            pytest.fail(f"{self.name} {why} before {what}\n{self.tail()}", pytrace=False)
        return found

    # -- stopping
    def terminate(
        self, signum: int = signal.SIGTERM, timeout_s: float = PROCESS_STOP_TIMEOUT_S
    ) -> int:
        """Send ``signum`` (if still running), wait for the exit and every output line; the
        exit status. Fails the test (after SIGKILL) when it does not exit in ``timeout_s``."""
        self.stopped_on_purpose = True
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                self.proc.send_signal(signum)
        try:
            self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self._kill()
            pytest.fail(
                f"{self.name} did not exit within {timeout_s:g} s of "
                f"{signal.Signals(signum).name}\n{self.tail()}",
                pytrace=False,
            )
        self._join()
        return self.proc.returncode

    def _kill(self) -> None:
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait(PROCESS_STOP_TIMEOUT_S)

    def _join(self) -> None:
        for pump in self._pumps:
            pump.join(PROCESS_STOP_TIMEOUT_S)

    def close(self) -> None:
        """End the process if it still runs (SIGTERM, then SIGKILL) and save its output."""
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(PROCESS_STOP_TIMEOUT_S / 2)
            except subprocess.TimeoutExpired:
                self._kill()
        self._join()
        self.save()

    def save(self) -> None:
        """Write ``NAME.stdout`` and ``NAME.stderr`` to the work directory (once)."""
        if self._saved:
            return
        self._saved = True
        for stream in ("stdout", "stderr"):
            text = "\n".join(self.lines(stream))
            (self.workdir / f"{self.name}.{stream}").write_text(text + "\n", encoding="utf-8")


class DaemonProcess(ManagedProcess):
    """``ssmp run``: its structured stderr events and supervisor transitions."""

    def events(self, name: str | None = None) -> list[LogEvent]:
        """Every event so far (or those called ``name``), in order."""
        parsed = (parse_log_line(line, i) for i, line in enumerate(self.lines("stderr")))
        return [e for e in parsed if e is not None and (name is None or e.name == name)]

    def transitions(self) -> list[LogEvent]:
        """The ``event=state`` lines: supervisor transitions (fields from, to, reason, detail)."""
        return self.events("state")

    def wait_for_event(
        self,
        name: str,
        *,
        timeout_s: float,
        where: Callable[[LogEvent], bool] = lambda _e: True,
        after: int = -1,
        fail_on: Callable[[LogEvent], bool] = lambda _e: False,
        what: str | None = None,
    ) -> LogEvent:
        """The first event ``name`` on a stderr line after index ``after`` that ``where``
        accepts; fails at the deadline, at the end of the process, or at an earlier event
        that ``fail_on`` accepts (e.g. an unexpected FAULT)."""
        label = what or f"event={name}"

        def accept(line: str) -> bool:
            event = parse_log_line(line)
            if event is None:
                return False
            return fail_on(event) or (event.name == name and where(event))

        index, line = self.wait_for_line(
            "stderr", accept, timeout_s=timeout_s, what=label, start=after + 1
        )
        event = parse_log_line(line, index)
        assert event is not None
        if event.name != name or not where(event):
            pytest.fail(f"{self.name}: {line!r} came before {label}\n{self.tail()}", pytrace=False)
        return event

    def wait_for_state(self, target: str, *, timeout_s: float, after: int = -1) -> LogEvent:
        """The transition ``to=target``; fails on a transition to FAULT/ESTOP/SAFE before it
        (unless that is the target) or at the deadline."""
        terminal = {"FAULT", "ESTOP", "SAFE"} - {target}
        return self.wait_for_event(
            "state",
            timeout_s=timeout_s,
            where=lambda e: e.get("to") == target,
            after=after,
            fail_on=lambda e: e.name == "state" and e.get("to") in terminal,
            what=f"event=state to={target}",
        )


class CandumpRecorder(ManagedProcess):
    """``candump -L CHANNEL``, listening (start marker seen) when constructed."""

    def __init__(self, channel: str, workdir: Path) -> None:
        super().__init__("candump", ["candump", "-L", channel], workdir)
        self.channel = channel
        self._token = secrets.token_bytes(4)
        self._await_marker(1, PROCESS_START_TIMEOUT_S, repeat=True)

    def _marker(self, kind: int) -> bytes:
        return b"HIL" + bytes([kind]) + self._token

    def _is_marker(self, frame: LoggedFrame) -> bool:
        data = frame.data
        return frame.can_id == MARKER_ID and data[:3] == b"HIL" and data[4:] == self._token

    def _await_marker(self, kind: int, timeout_s: float, *, repeat: bool) -> None:
        marker = f"{MARKER_ID:03X}#{self._marker(kind).hex().upper()}"
        deadline = time.monotonic() + timeout_s
        while True:
            cansend(self.channel, MARKER_ID, self._marker(kind))
            wait = min(MARKER_RETRY_S if repeat else timeout_s, deadline - time.monotonic())
            if self.search("stdout", lambda line: line.endswith(marker), max(wait, 0.0)):
                return
            if self.returncode is not None or time.monotonic() >= deadline:
                pytest.fail(
                    f"candump on {self.channel} did not record marker {marker} within "
                    f"{timeout_s:g} s\n{self.tail()}",
                    pytrace=False,
                )

    def stop(self) -> BusLog:
        """Wait until every frame sent so far is written (end marker), stop candump and
        return the log without markers (also saved as ``candump.log``)."""
        self._await_marker(2, PROCESS_STOP_TIMEOUT_S, repeat=False)
        code = self.terminate(signal.SIGTERM)
        if code != 0:
            pytest.fail(f"candump exited with {code}\n{self.tail()}", pytrace=False)
        frames = [parse_candump_line(line) for line in self.lines("stdout") if line.strip()]
        kept = [f for f in frames if not self._is_marker(f)]
        path = self.workdir / "candump.log"
        path.write_text("".join(f"{f.line}\n" for f in kept), encoding="utf-8")
        self.save()
        return BusLog(kept, path)


# ------------------------------------------------------------------ the rig


class HilRig:
    """The processes of one HIL scenario on ``channel``, with their files in ``workdir``.

    Use as a context manager (or the ``hil`` fixture): leaving it ends every process still
    running, latest started first, and saves their output.
    """

    def __init__(self, workdir: Path, channel: str) -> None:
        self.workdir = workdir
        self.channel = channel
        self.bus_arg = f"socketcan:{channel}"
        self._processes: list[ManagedProcess] = []

    def __enter__(self) -> HilRig:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def write_config(self, name: str, overrides: Mapping[str, Any] | None = None) -> Path:
        """``NAME.yaml`` in the work directory: ``extends`` config/hil.yaml, plus ``overrides``
        (a nested mapping of config sections)."""
        if not re.fullmatch(r"[\w-]+", name):
            raise HilSetupError(f"config name {name!r}: use letters, digits, _ and -")
        data: dict[str, Any] = {"extends": str(HIL_CONFIG), **dict(overrides or {})}
        path = self.workdir / f"{name}.yaml"
        path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
        return path

    def ssmp_argv(self, command: str, config: Path) -> list[str]:
        """``python -m ssmp_tools COMMAND --config F --bus socketcan:CHANNEL``."""
        return [
            sys.executable,
            "-m",
            "ssmp_tools",
            command,
            "--config",
            str(config),
            "--bus",
            self.bus_arg,
        ]

    def start_candump(self) -> CandumpRecorder:
        """A recorder of everything on the channel, listening when this returns."""
        return self._track(CandumpRecorder(self.channel, self.workdir))

    def start_plant(self, config: Path) -> ManagedProcess:
        """``ssmp plant``, returned once it printed ``READY plant CHANNEL``."""
        plant = self._track(ManagedProcess("plant", self.ssmp_argv("plant", config), self.workdir))
        ready = f"READY plant {self.channel}"
        plant.wait_for_line(
            "stdout",
            lambda line: line.strip() == ready,
            timeout_s=PROCESS_START_TIMEOUT_S,
            what=repr(ready),
        )
        return plant

    def start_daemon(self, config: Path) -> DaemonProcess:
        """``ssmp run``, returned once it logged ``event=ready``."""
        daemon = self._track(DaemonProcess("daemon", self.ssmp_argv("run", config), self.workdir))
        daemon.wait_for_event(
            "ready",
            timeout_s=PROCESS_START_TIMEOUT_S,
            fail_on=lambda e: e.name == "state" and e.get("to") in ("FAULT", "ESTOP", "SAFE"),
        )
        return daemon

    def run_for(self, seconds: float) -> None:
        """Let the scenario run ``seconds`` (wall time); fails at once if a process ends."""
        deadline = time.monotonic() + seconds
        while (remaining := deadline - time.monotonic()) > 0:
            for process in self._processes:
                if process.returncode is not None and not process.stopped_on_purpose:
                    pytest.fail(
                        f"{process.name} ended during the run\n{process.tail()}", pytrace=False
                    )
            time.sleep(min(0.1, remaining))

    def close(self) -> None:
        """End every process still running, latest started first, and save the output."""
        for process in reversed(self._processes):
            process.close()

    def _track(self, process: ProcessT) -> ProcessT:
        self._processes.append(process)
        return process


@pytest.fixture
def hil(vcan_channel: str, can_utils: None, tmp_path: Path) -> Iterator[HilRig]:
    """A :class:`HilRig` on vcan0 whose files go to the test's tmp_path."""
    with HilRig(tmp_path, vcan_channel) as rig:
        yield rig
