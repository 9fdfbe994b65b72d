"""sd_notify over real AF_UNIX datagram sockets, the watchdog period, and the deployment unit."""

from __future__ import annotations

import configparser
import logging
import os
import shlex
import shutil
import socket
import subprocess
import sys
import threading
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from firmware_py.config import load_config
from firmware_py.runtime.systemd import (
    Notifier,
    NotifyConfigError,
    WatchdogSchedule,
    notify_address,
    watchdog_interval_s,
    watchdog_timeout_s,
)
from ssmp_tools.cli import build_parser

REPO = Path(__file__).resolve().parents[1]
UNIT = REPO / "deploy" / "ssmp.service"
VEHICLE = REPO / "config" / "vehicle.yaml"


@pytest.fixture
def receiver(tmp_path: Path) -> Iterator[tuple[socket.socket, str]]:
    path = tmp_path / "notify.sock"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(path))
    sock.settimeout(2.0)
    yield sock, str(path)
    sock.close()


@pytest.fixture
def abstract_receiver() -> Iterator[tuple[socket.socket, str]]:
    name = f"ssmp-test-{uuid.uuid4().hex}"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(b"\0" + name.encode())
    sock.settimeout(2.0)
    yield sock, "@" + name
    sock.close()


def lines(sock: socket.socket) -> list[str]:
    return sock.recv(4096).decode().split("\n")


# -- Notifier ---------------------------------------------------------------------------------


def test_ready_watchdog_stopping_status_arrive_on_a_path_socket(receiver) -> None:
    sock, path = receiver
    with Notifier.from_environment({"NOTIFY_SOCKET": path}) as notifier:
        assert notifier.enabled
        assert notifier.ready(status="loop running at 500 Hz")
        assert lines(sock) == ["READY=1", "STATUS=loop running at 500 Hz"]
        assert notifier.watchdog()
        assert lines(sock) == ["WATCHDOG=1"]
        assert notifier.status("FAULT: encoder 2 silent")
        assert lines(sock) == ["STATUS=FAULT: encoder 2 silent"]
        assert notifier.stopping()
        assert lines(sock) == ["STOPPING=1"]
        assert notifier.sent == 4 and notifier.send_errors == 0


def test_abstract_namespace_socket(abstract_receiver) -> None:
    sock, name = abstract_receiver
    notifier = Notifier.from_environment({"NOTIFY_SOCKET": name})
    assert notifier.address == b"\0" + name[1:].encode()
    assert notifier.ready()
    assert lines(sock) == ["READY=1"]
    notifier.close()


def test_a_newline_in_a_status_cannot_inject_an_assignment(receiver) -> None:
    sock, path = receiver
    notifier = Notifier.from_environment({"NOTIFY_SOCKET": path})
    notifier.status("bad\nREADY=1")
    assert lines(sock) == ["STATUS=bad READY=1"]
    notifier.close()


def test_unset_notify_socket_makes_every_call_a_no_op() -> None:
    def no_socket() -> socket.socket:
        raise AssertionError("no socket may be created without NOTIFY_SOCKET")

    for env in ({}, {"NOTIFY_SOCKET": ""}):
        notifier = Notifier.from_environment(env, socket_factory=no_socket)
        assert not notifier.enabled
        results = [
            notifier.ready("x"),
            notifier.watchdog(),
            notifier.stopping(),
            notifier.status("x"),
        ]
        assert results == [False] * 4
        assert notifier.sent == 0 and notifier.send_errors == 0


@pytest.mark.parametrize("value", ["relative/notify", "@", "vsock:2:1234"])
def test_unusable_notify_socket_is_a_clear_error(value: str) -> None:
    with pytest.raises(NotifyConfigError, match="NOTIFY_SOCKET="):
        Notifier.from_environment({"NOTIFY_SOCKET": value})
    with pytest.raises(NotifyConfigError):
        notify_address(value)


def test_send_errors_are_counted_logged_once_and_never_raised(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    path = tmp_path / "not-yet.sock"
    notifier = Notifier.from_environment({"NOTIFY_SOCKET": str(path)})
    with caplog.at_level(logging.INFO, logger="firmware_py.runtime.systemd"):
        assert not notifier.watchdog()
        assert not notifier.watchdog()
        assert not notifier.ready()
        assert notifier.send_errors == 3
        assert isinstance(notifier.last_error, OSError)
        warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
        assert len(warnings) == 1 and "sd_notify" in warnings[0].getMessage()

        sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        sock.bind(str(path))
        sock.settimeout(2.0)
        try:
            assert notifier.watchdog()
            assert lines(sock) == ["WATCHDOG=1"]
        finally:
            sock.close()
        assert any("works again after 3 errors" in r.getMessage() for r in caplog.records)
    notifier.close()


def test_a_full_receiver_queue_fails_the_send_instead_of_blocking(receiver) -> None:
    _sock, path = receiver  # never read: its queue fills up
    notifier = Notifier.from_environment({"NOTIFY_SOCKET": path})

    def flood() -> None:
        for _ in range(2000):
            notifier.watchdog()

    thread = threading.Thread(target=flood, daemon=True)
    thread.start()
    thread.join(10.0)
    assert not thread.is_alive(), "sd_notify blocked on a full socket queue"
    assert notifier.send_errors > 0
    assert notifier.sent + notifier.send_errors == 2000
    notifier.close()


def test_after_close_sends_fail_quietly(receiver) -> None:
    _sock, path = receiver
    notifier = Notifier.from_environment({"NOTIFY_SOCKET": path})
    notifier.close()
    notifier.close()
    assert not notifier.watchdog()
    assert notifier.send_errors == 1


# -- watchdog period ------------------------------------------------------------------------------


def test_watchdog_interval_is_half_the_timeout() -> None:
    assert watchdog_timeout_s({"WATCHDOG_USEC": "1000000"}) == 1.0
    assert watchdog_interval_s({"WATCHDOG_USEC": "1000000"}) == 0.5
    mine = {"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": str(os.getpid())}
    assert watchdog_interval_s(mine) == 1.0
    assert watchdog_interval_s({}) is None
    assert watchdog_interval_s({"WATCHDOG_USEC": ""}) is None


def test_watchdog_meant_for_another_process_is_off() -> None:
    env = {"WATCHDOG_USEC": "1000000", "WATCHDOG_PID": "4242"}
    assert watchdog_interval_s(env, pid=4243) is None
    assert watchdog_interval_s(env, pid=4242) == 0.5


@pytest.mark.parametrize(
    ("env", "names"),
    [
        ({"WATCHDOG_USEC": "abc"}, "WATCHDOG_USEC='abc'"),
        ({"WATCHDOG_USEC": "0"}, "WATCHDOG_USEC='0'"),
        ({"WATCHDOG_USEC": "-5"}, "WATCHDOG_USEC='-5'"),
        ({"WATCHDOG_USEC": "1000", "WATCHDOG_PID": "me"}, "WATCHDOG_PID='me'"),
    ],
)
def test_bad_watchdog_variables_are_clear_errors(env: dict[str, str], names: str) -> None:
    with pytest.raises(NotifyConfigError, match=names):
        watchdog_interval_s(env)


def test_watchdog_schedule_pings_once_per_interval_without_bursts() -> None:
    schedule = WatchdogSchedule(0.5)
    pings = [schedule.due(t) for t in (0.0, 0.1, 0.49, 0.5, 0.7)]
    assert pings == [True, False, False, True, False]
    assert schedule.due(3.0)  # a long stall: one ping, then the interval again
    assert not schedule.due(3.1)
    assert schedule.due(3.5)
    with pytest.raises(ValueError, match="interval must be > 0"):
        WatchdogSchedule(0.0)


# -- the unit file and the vehicle config -----------------------------------------------------


def read_unit() -> configparser.ConfigParser:
    parser = configparser.ConfigParser(strict=False, interpolation=None)
    parser.optionxform = str  # type: ignore[assignment,method-assign]  # keys are case-sensitive
    parser.read(UNIT, encoding="utf-8")
    return parser


def test_unit_has_the_key_settings() -> None:
    unit = read_unit()
    service = unit["Service"]
    assert service["Type"] == "notify"
    assert service["NotifyAccess"] == "main"
    assert service["Restart"] == "on-failure"
    assert service["KillSignal"] == "SIGTERM"
    assert service["TimeoutStopSec"] == "5"
    assert service["LimitRTPRIO"] == "99"
    assert service["LimitMEMLOCK"] == "infinity"
    assert set(service["AmbientCapabilities"].split()) == {"CAP_SYS_NICE", "CAP_IPC_LOCK"}
    assert service["ExecStart"] == ("/opt/ssmp/.venv/bin/ssmp run --config /etc/ssmp/vehicle.yaml")
    device = "sys-subsystem-net-devices-can0.device"
    assert unit["Unit"]["After"] == device
    assert unit["Unit"]["BindsTo"] == device
    assert unit["Install"]["WantedBy"] == "multi-user.target"


def test_unit_watchdog_gives_the_daemon_a_half_second_ping_period() -> None:
    watchdog = read_unit()["Service"]["WatchdogSec"]
    assert watchdog.endswith("s")
    usec = round(float(watchdog[:-1]) * 1e6)
    # What systemd would pass the daemon, and the period the daemon derives from it.
    assert watchdog_interval_s({"WATCHDOG_USEC": str(usec)}) == pytest.approx(usec / 2e6)
    assert 0.25 <= usec / 2e6 <= 1.0


def test_unit_checks_the_same_config_it_runs_with_a_real_cli_command() -> None:
    service = read_unit()["Service"]
    pre = shlex.split(service["ExecStartPre"])
    run = shlex.split(service["ExecStart"])
    assert pre[0] == run[0] == "/opt/ssmp/.venv/bin/ssmp"
    args = build_parser().parse_args(pre[1:])
    assert args.command == "check-config"
    assert str(args.file) == run[run.index("--config") + 1]


def test_unit_has_no_inline_comments() -> None:
    # systemd takes '#' after a value as part of the value.
    for number, line in enumerate(UNIT.read_text(encoding="utf-8").splitlines(), start=1):
        stripped = line.strip()
        if stripped and not stripped.startswith(("#", ";")):
            assert "#" not in stripped, f"{UNIT.name}:{number}: inline comment: {line!r}"


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="no systemd-analyze here")
def test_systemd_analyze_verify_accepts_every_directive(tmp_path: Path) -> None:
    # The installed path does not exist here: point the commands at this venv's ssmp.
    ssmp = Path(sys.executable).with_name("ssmp")
    copy = tmp_path / "ssmp.service"
    copy.write_text(UNIT.read_text().replace("/opt/ssmp/.venv/bin/ssmp", str(ssmp)))
    done = subprocess.run(
        ["systemd-analyze", "verify", str(copy)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert done.stderr == "", done.stderr  # unknown keys and bad values are only warnings


def test_vehicle_config_validates_with_the_real_bus_and_realtime_settings() -> None:
    cfg = load_config(VEHICLE)
    assert cfg["bus"] == {
        "interface": "socketcan",
        "channel": "can0",
        "bitrate": 1_000_000,
        "fd": False,
        "receive_own_messages": False,
        "port": None,
    }
    assert cfg["drivers"]["protocol"] == "native"
    assert cfg["runtime"]["realtime"] == {
        "sched_fifo_priority": 80,
        "mlockall": True,
        "cpu_affinity": [1],
        "gc_freeze": True,
    }
    assert cfg["runtime"]["telemetry"]["path"] == "/var/lib/ssmp/telemetry.csv"
    # Everything else is inherited from default.yaml.
    assert cfg["controller"] == load_config(REPO / "config" / "default.yaml")["controller"]
