"""The mission socket with a real Unix socket in a temp dir, and ``ssmp ctl`` against it.

A small stand-in loop thread polls the mailbox every 2 ms the way the control loop will
(take → Mission.apply → complete; publish a status snapshot), so these tests exercise the
hand-over; the loop's timing under socket load is measured by a benchmark, not here.
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import stat
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from firmware_py.mission import client as ctl
from firmware_py.mission.protocol import Mission, MissionMailbox, MissionStatus
from firmware_py.mission.server import MissionServer, MissionSocketError, ServerLimits

LIMITS = ServerLimits(
    max_clients=4,
    max_line_bytes=1024,
    idle_timeout_s=0.5,
    reply_timeout_s=0.5,
    max_requests_per_s=20.0,
    max_pending=2,
)


class StandInLoop:
    """Polls the mailbox every 2 ms in supervisor state ``state``; records every verb done."""

    def __init__(self, mailbox: MissionMailbox, state: str = "READY") -> None:
        self.mailbox = mailbox
        self.state = state
        self.mission = Mission()
        self.executed: list[str] = []
        self.ticks = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> StandInLoop:
        self._thread.start()
        return self

    def __exit__(self, *_: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)

    def _run(self) -> None:
        while not self._stop.is_set():
            for request in self.mailbox.take():
                decision = self.mission.apply(request.command, self.state)
                if decision.ok:
                    self.executed.append(request.command.verb)
                request.complete(decision, mission=str(self.mission.phase))
            self.ticks += 1
            self.mailbox.publish(
                MissionStatus(
                    t_s=self.ticks * 0.002,
                    tick=self.ticks,
                    state=self.state,
                    fault_reason="NONE",
                    mission=str(self.mission.phase),
                    trajectory=self.mission.source,
                    pose=(0.0, 0.0, 0.0),
                    path_time_s=0.0,
                    progress=None,
                    path_speed_ratio=0.0,
                )
            )
            time.sleep(0.002)


@pytest.fixture
def socket_path(tmp_path: Path) -> Path:
    return tmp_path / "mission.sock"


@pytest.fixture
def served(socket_path: Path) -> Iterator[tuple[MissionServer, StandInLoop]]:
    mailbox = MissionMailbox(capacity=4)
    with MissionServer(socket_path, mailbox, LIMITS) as server, StandInLoop(mailbox) as loop:
        yield server, loop


def connect(path: Path) -> socket.socket:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    sock.settimeout(3.0)
    sock.connect(str(path))
    return sock


def read_lines(sock: socket.socket, count: int) -> list[dict]:
    data = b""
    while data.count(b"\n") < count:
        chunk = sock.recv(65536)
        if not chunk:
            break
        data += chunk
    return [json.loads(line) for line in data.splitlines()]


def ask(path: Path, payload: dict | bytes) -> dict:
    with connect(path) as sock:
        line = payload if isinstance(payload, bytes) else json.dumps(payload).encode() + b"\n"
        sock.sendall(line)
        return read_lines(sock, 1)[0]


def test_socket_has_mode_0660_and_is_removed_on_close(socket_path: Path) -> None:
    with MissionServer(socket_path, MissionMailbox()):
        info = socket_path.stat()
        assert stat.S_ISSOCK(info.st_mode) and stat.S_IMODE(info.st_mode) == 0o660
    assert not socket_path.exists()


def test_a_mission_over_the_socket(served, socket_path: Path, tmp_path: Path) -> None:
    _, loop = served
    lap = tmp_path / "lap.csv"
    lap.write_text("t,x,y\n0,0,0\n1,1,0\n2,2,0\n", encoding="utf-8")
    assert ask(socket_path, {"verb": "load", "path": str(lap), "id": "a"}) == {
        "ok": True,
        "verb": "load",
        "id": "a",
        "mission": "loaded",
    }
    assert ask(socket_path, {"verb": "start"})["ok"]
    status = ask(socket_path, {"verb": "status", "id": 3})
    assert status["ok"] and status["id"] == 3 and status["mission"] == "active"
    assert status["state"] == "READY" and status["tick"] > 0
    refused = ask(socket_path, {"verb": "resume"})
    assert refused["ok"] is False and "not paused" in refused["error"]
    assert loop.executed == ["load", "start"]


def test_garbage_gets_an_error_and_the_connection_stays_usable(served, socket_path) -> None:
    _, loop = served
    with connect(socket_path) as sock:
        sock.sendall(b"\x00\xffgarbage\n{not json}\n[]\n" + b'{"verb": "status"}\n')
        replies = read_lines(sock, 4)
    assert [r["ok"] for r in replies] == [False, False, False, True]
    assert "not UTF-8" in replies[0]["error"] and "not JSON" in replies[1]["error"]
    assert "JSON object" in replies[2]["error"]
    assert loop.executed == []  # nothing reached the loop


def test_an_overlong_line_is_refused_and_the_connection_closed(served, socket_path) -> None:
    with connect(socket_path) as sock:
        sock.sendall(b"x" * (LIMITS.max_line_bytes + 10))
        replies = read_lines(sock, 1)
        assert "longer than 1024 bytes" in replies[0]["error"]
        assert sock.recv(100) == b""  # closed


def test_a_stalled_client_does_not_hold_up_others_and_is_closed(served, socket_path) -> None:
    with connect(socket_path) as stalled:
        stalled.sendall(b'{"verb": "sta')  # never finishes its line
        started = time.monotonic()
        for _ in range(5):
            assert ask(socket_path, {"verb": "status"})["ok"]
        assert time.monotonic() - started < LIMITS.idle_timeout_s  # served meanwhile
        closing = read_lines(stalled, 1)
        assert "idle for 0.5 s" in closing[0]["error"]
        assert stalled.recv(100) == b""


def test_a_flood_is_served_no_faster_than_the_rate_limit(served, socket_path) -> None:
    server, loop = served
    flood = 60  # 20 at once (the burst), then 20 per second
    latencies = []
    with connect(socket_path) as sock:
        sock.sendall(b'{"verb": "reset"}\n' * flood)
        started = time.monotonic()
        while len(latencies) < 5:  # meanwhile another client is served at once
            latencies.append(time.monotonic())
            assert ask(socket_path, {"verb": "status"})["ok"]
            latencies[-1] = time.monotonic() - latencies[-1]
        replies = read_lines(sock, flood)
        elapsed = time.monotonic() - started
    # a reader slowed by a loaded machine may get the idle close in the same chunk as the last
    # reply: that line is the server's, not a 61st answer
    replies, closing = replies[:flood], replies[flood:]
    assert all("idle for" in line["error"] for line in closing), closing
    assert len(replies) == flood and all(r["ok"] is False for r in replies)  # refused: READY
    rate = LIMITS.max_requests_per_s
    assert elapsed >= 0.9 * (flood - rate) / rate  # the excess waited for its tokens
    assert max(latencies) < 0.5
    assert loop.executed == []
    assert server.mailbox.pending <= server.mailbox.capacity


def test_garbage_floods_cost_no_more_than_the_rate(served, socket_path) -> None:
    server, _ = served
    with connect(socket_path) as sock:
        sock.settimeout(0.05)
        sent = 0
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:  # send as fast as the socket takes it
            with contextlib.suppress(TimeoutError):
                sent += sock.send(b"garbage\n" * 512)
            with contextlib.suppress(TimeoutError):
                sock.recv(1 << 20)
        elapsed = time.monotonic() - deadline + 1.0
    handled = server.requests
    assert handled <= LIMITS.max_requests_per_s * (1.0 + elapsed) + 1  # burst + rate x time
    assert sent > 10 * handled * len(b"garbage\n")  # most of the flood was never even parsed


def test_too_many_clients_are_refused(served, socket_path) -> None:
    server, _ = served
    held: list[socket.socket] = []
    try:
        for _ in range(LIMITS.max_clients):  # each accepted and answered at once (a client idle
            sock = connect(socket_path)  # for idle_timeout_s would be closed: a loaded machine)
            held.append(sock)
            sock.sendall(b'{"verb": "status"}\n')
            assert read_lines(sock, 1)[0]["ok"]
        with connect(socket_path) as extra:
            assert "too many clients" in read_lines(extra, 1)[0]["error"]
        assert server.refused == 1
    finally:
        for sock in held:
            sock.close()


def test_without_a_loop_requests_time_out_and_are_never_executed_later(socket_path) -> None:
    mailbox = MissionMailbox()
    with MissionServer(socket_path, mailbox, LIMITS):
        reply = ask(socket_path, {"verb": "load", "trajectory": {"kind": "circle"}})
        assert reply["ok"] is False and "did not take the request within 0.5 s" in reply["error"]
        assert "no status yet" in ask(socket_path, {"verb": "status"})["error"]
        assert mailbox.take() == []  # the timed-out request is gone for good


def test_stale_socket_is_replaced_but_a_live_one_or_a_file_is_refused(socket_path: Path) -> None:
    stale = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    stale.bind(str(socket_path))
    stale.close()  # the file stays, nobody listens
    with (
        MissionServer(socket_path, MissionMailbox()),
        pytest.raises(MissionSocketError, match="served by another process"),
    ):
        MissionServer(socket_path, MissionMailbox()).start()
    socket_path.write_text("not a socket", encoding="utf-8")
    with pytest.raises(MissionSocketError, match="exists and is not a socket"):
        MissionServer(socket_path, MissionMailbox()).start()


def test_unknown_group_is_refused(socket_path: Path) -> None:
    with pytest.raises(MissionSocketError, match="no group named 'no-such-group-ssmp'"):
        MissionServer(socket_path, MissionMailbox(), group="no-such-group-ssmp").start()
    assert not socket_path.exists()


def test_ctl_prints_the_reply_and_exits_by_verdict(served, socket_path, capsys) -> None:
    assert ctl.main(["status", "--socket", str(socket_path)]) == 0
    assert json.loads(capsys.readouterr().out)["verb"] == "status"
    assert ctl.main(["pause", "--socket", str(socket_path)]) == 1
    captured = capsys.readouterr()
    assert "refused: pause: no active mission" in captured.err
    spec = '{"kind": "circle", "circle": {"radius": 5.0}}'
    assert ctl.main(["load", spec, "--socket", str(socket_path)]) == 0
    capsys.readouterr()


def test_ctl_usage_and_connection_errors_are_one_line(tmp_path: Path, capsys) -> None:
    missing = tmp_path / "none.sock"
    assert ctl.main(["status", "--socket", str(missing)]) == 2
    assert "no mission socket" in capsys.readouterr().err
    assert ctl.main(["start", "now", "--socket", str(missing)]) == 2
    assert "takes no argument" in capsys.readouterr().err
    assert ctl.main(["load", "{bad", "--socket", str(missing)]) == 2
    assert "spec is not JSON" in capsys.readouterr().err
    assert ctl.main(["fly"]) == 2


def test_ctl_resolves_a_relative_csv_path(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert ctl.build_request("load", "lap.csv") == {
        "verb": "load",
        "path": str(tmp_path / "lap.csv"),
    }
    monkeypatch.setenv(ctl.SOCKET_ENV, "/tmp/x.sock")
    assert ctl.socket_path(None, None) == "/tmp/x.sock"
    assert os.environ[ctl.SOCKET_ENV] == "/tmp/x.sock"


def test_a_reply_json_cannot_carry_is_an_error_and_the_server_lives_on(socket_path) -> None:
    from firmware_py.mission.protocol import Decision

    mailbox = MissionMailbox()
    with MissionServer(socket_path, mailbox, LIMITS), connect(socket_path) as sock:
        sock.sendall(b'{"verb": "start"}\n')
        deadline = time.monotonic() + 2.0
        taken = []
        while not taken and time.monotonic() < deadline:
            taken = mailbox.take()
            time.sleep(0.001)
        taken[0].complete(Decision(True), oddity=object())
        assert "not JSON-serialisable" in read_lines(sock, 1)[0]["error"]
        assert "no status yet" in ask(socket_path, {"verb": "status"})["error"]


def test_ssmp_ctl_imports_neither_numpy_nor_the_simulator(tmp_path: Path) -> None:
    """The client runs beside the daemon many times a minute: it must stay a socket client."""
    import subprocess
    import sys

    probe = (
        "import sys\n"
        "from ssmp_tools.entry import main\n"
        f"status = main(['ctl', 'status', '--socket', {str(tmp_path / 'none.sock')!r}])\n"
        "heavy = sorted(m for m in ('numpy', 'can', 'cantools', 'sim_bus', 'ssmp_tools.cli')"
        " if m in sys.modules)\n"
        "print(status, heavy)\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, timeout=60, check=True
    )
    assert done.stdout.strip() == "2 []", done.stdout + done.stderr
    assert "no mission socket" in done.stderr
