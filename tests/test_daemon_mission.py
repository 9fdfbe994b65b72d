"""``ssmp run`` serves the mission socket: ``ssmp ctl`` reads its status and resets a fault
through the daemon's explicit reset; the socket file goes away and the MCAP telemetry opens."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

from mcap.reader import make_reader

from tests.test_daemon import REPO, Daemon


def ctl(socket_path: Path, verb: str) -> tuple[int, dict[str, object]]:
    done = subprocess.run(
        [sys.executable, "-m", "ssmp_tools", "ctl", verb, "--socket", str(socket_path)],
        capture_output=True,
        text=True,
        timeout=30,
        check=False,
        cwd=REPO,
    )
    return done.returncode, json.loads(done.stdout)


def test_ctl_status_and_reset_through_the_daemons_socket(tmp_path: Path) -> None:
    socket_path = tmp_path / "mission.sock"
    telemetry = tmp_path / "run.mcap"
    config = tmp_path / "daemon.yaml"
    config.write_text(
        f"extends: {REPO / 'config' / 'default.yaml'}\n"
        f"bus: {{interface: virtual, channel: daemon-mission-{os.getpid()}}}\n"
        "controller: {rate_hz: 100}\n"
        "trajectory: {kind: command}\n"
        "runtime:\n"
        "  startup_timeout_s: 0.3\n"
        "  realtime: {gc_freeze: false}\n"
        f"  mission: {{socket_path: {socket_path}}}\n"
        f"  telemetry: {{path: {telemetry}}}\n",
        encoding="utf-8",
    )
    d = Daemon(config)
    try:
        d.wait_for(r"event=mission_socket path=")
        d.wait_for(r"event=state from=INIT to=FAULT reason=startup_timeout")
        code, status = ctl(socket_path, "status")
        assert code == 0 and status["state"] == "FAULT" and status["mission"] == "idle"
        assert status["fault_reason"] == "STARTUP_TIMEOUT" and status["motion"] == "holding"
        code, refused = ctl(socket_path, "start")
        assert code == 1 and "needs a loaded path" in str(refused["error"])
        code, reset = ctl(socket_path, "reset")
        assert code == 0 and reset["reset"] is True
        d.wait_for(r"event=reset detail=\"explicit reset \(mission socket\)\"")
        d.wait_for(r"event=state from=FAULT to=INIT reason=none")
    finally:
        d.proc.send_signal(signal.SIGTERM)
    assert d.finish() == 0
    assert not socket_path.exists()
    assert not any("Traceback" in line for line in d.lines)
    with telemetry.open("rb") as f:
        topics = {channel.topic for _, channel, _ in make_reader(f).iter_messages()}
    assert {"/ssmp/state", "/ssmp/faults", "/ssmp/reference"} <= topics
