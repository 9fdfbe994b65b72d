"""``ssmp run``: config checked before the bus, signals, structured logs, clean exit."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ssmp_tools.cli import main

REPO = Path(__file__).resolve().parents[1]


def test_bad_config_never_opens_the_bus(tmp_path, capsys, monkeypatch):
    opened: list[object] = []

    def refuse(*args, **kwargs):
        opened.append(args)
        raise OSError("the test's bus cannot be opened")

    monkeypatch.setattr("firmware_py.runtime.buses.open_bus", refuse)  # the name the daemon calls
    good = tmp_path / "good.yaml"
    good.write_text(f"extends: {REPO / 'config' / 'vehicle.yaml'}\n", encoding="utf-8")
    assert main(["run", "--config", str(good)]) == 1  # the patch is what the daemon opens with
    assert len(opened) == 1
    capsys.readouterr()
    opened.clear()
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        f"extends: {REPO / 'config' / 'vehicle.yaml'}\ncontroller: {{rate_hz: -1}}\n",
        encoding="utf-8",
    )
    assert main(["run", "--config", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith("controller.rate_hz: must be > 0, got -1.0")
    assert len(err.splitlines()) == 1
    assert opened == []


def test_missing_interface_is_one_clear_error_and_exit_1(tmp_path, capsys):
    cfg = tmp_path / "c.yaml"
    cfg.write_text(
        f"extends: {REPO / 'config' / 'default.yaml'}\n"
        "bus: {interface: socketcan, channel: vcan9}\n",
        encoding="utf-8",
    )
    rc = main(["run", "--config", str(cfg)])
    err = capsys.readouterr().err
    assert rc == 1
    assert re.search(r"event=bus_error interface=socketcan channel=vcan9", err)
    assert "Traceback" not in err


class Daemon:
    """``python -m ssmp_tools run`` in a subprocess, with its stderr log lines."""

    def __init__(self, config: Path) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "ssmp_tools", "run", "--config", str(config)],
            stderr=subprocess.PIPE,
            text=True,
            cwd=REPO,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        self.lines: list[str] = []

    def wait_for(self, pattern: str, timeout: float = 20.0) -> str:
        deadline = time.monotonic() + timeout
        regex = re.compile(pattern)
        for line in self.lines:
            if regex.search(line):
                return line
        assert self.proc.stderr is not None
        while time.monotonic() < deadline:
            line = self.proc.stderr.readline()
            if not line:
                break
            self.lines.append(line)
            if regex.search(line):
                return line
        raise AssertionError(f"no line matching {pattern!r}; got:\n{''.join(self.lines)}")

    def finish(self, timeout: float = 20.0) -> int:
        try:
            rc = self.proc.wait(timeout)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
        assert self.proc.stderr is not None
        self.lines.extend(self.proc.stderr.readlines())
        return rc


@pytest.fixture
def daemon_config(tmp_path):
    path = tmp_path / "daemon.yaml"
    path.write_text(
        f"extends: {REPO / 'config' / 'default.yaml'}\n"
        f"bus: {{interface: virtual, channel: daemon-{os.getpid()}}}\n"
        "controller: {rate_hz: 100}\n"
        "runtime: {startup_timeout_s: 0.3, realtime: {gc_freeze: false}}\n",
        encoding="utf-8",
    )
    return path


def test_sigterm_ends_in_safe_and_exit_0(daemon_config):
    d = Daemon(daemon_config)
    d.wait_for(r"event=ready interface=virtual")
    d.proc.send_signal(signal.SIGTERM)
    assert d.finish() == 0
    d.wait_for(r"event=state from=\w+ to=SAFE reason=stop_requested")
    d.wait_for(r"event=stopped signal=SIGTERM")
    assert not any("Traceback" in line for line in d.lines)


def test_the_stats_line_counts_the_protocols_refused_frames(daemon_config):
    """Native drives hand every frame to the runtime's decoders: none refused by a stack."""
    d = Daemon(daemon_config)
    line = d.wait_for(r"event=stats ")
    assert re.search(r" rejected=0 protocol_refused=0 ", line), line
    d.proc.send_signal(signal.SIGINT)
    assert d.finish() == 0
    assert not any("protocol_frames_refused" in line for line in d.lines)


def test_startup_timeout_fault_then_explicit_reset(daemon_config):
    """Nothing answers on this bus: INIT times out to FAULT; SIGUSR1 is the explicit reset."""
    d = Daemon(daemon_config)
    d.wait_for(r"event=state from=INIT to=FAULT reason=startup_timeout")
    d.proc.send_signal(signal.SIGUSR1)
    d.wait_for(r"event=reset")
    d.wait_for(r"event=state from=FAULT to=INIT reason=none")
    d.proc.send_signal(signal.SIGINT)
    assert d.finish() == 0


def test_sighup_reloads_gains_only_from_a_valid_file(daemon_config):
    d = Daemon(daemon_config)
    d.wait_for(r"event=ready")
    text = daemon_config.read_text()
    daemon_config.write_text(text + "platform: {chassis_mass: -1}\n")
    d.proc.send_signal(signal.SIGHUP)
    d.wait_for(r"event=reload_refused detail=.*platform.chassis_mass")
    daemon_config.write_text(
        text.replace("controller: {rate_hz: 100}", "controller: {rate_hz: 100, k1: 1.5}")
    )
    d.proc.send_signal(signal.SIGHUP)
    d.wait_for(r"event=reloaded k1=1.5")
    daemon_config.write_text(text.replace("rate_hz: 100", "rate_hz: 200"))
    d.proc.send_signal(signal.SIGHUP)
    d.wait_for(r"event=reload_refused detail=\"?controller.rate_hz cannot change")
    d.proc.send_signal(signal.SIGTERM)
    assert d.finish() == 0
