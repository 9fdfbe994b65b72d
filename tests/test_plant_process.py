"""``ssmp plant`` as its own process over python-can's udp_multicast and over the project's
udp_loopback (no SocketCAN needed): the ready handshake, answers to a Sync, the
``sim.realtime`` settings it reports, SIGTERM."""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import can
import yaml

from hal.codec import Codec

REPO = Path(__file__).resolve().parents[1]
GROUP = "239.74.163.7"
READY_TIMEOUT_S = 60.0  # Python start-up on a loaded CI machine
ANSWER_TIMEOUT_S = 20.0  # READY -> the four encoder frames answering a Sync
SYNC_RESEND_S = 1.0


def _plant_answers_a_sync(
    tmp_path: Path, bus: dict[str, object], firmware: can.BusABC
) -> tuple[str, str]:
    """Start ``ssmp plant`` on ``bus`` (a config's bus section), send one Sync from
    ``firmware`` and wait for the four encoder frames; (its READY line, its stderr)."""
    config = tmp_path / "plant.yaml"
    config.write_text(
        yaml.safe_dump(
            {
                "extends": str(REPO / "config" / "default.yaml"),
                "bus": bus,
                "sim": {"realtime": {"gc_freeze": True}},
            }
        ),
        encoding="utf-8",
    )
    plant = subprocess.Popen(
        [sys.executable, "-m", "ssmp_tools", "plant", "--config", str(config)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=REPO,
    )
    try:
        assert plant.stdout is not None
        ready, _, _ = select.select([plant.stdout], [], [], READY_TIMEOUT_S)
        assert ready, f"ssmp plant said nothing within {READY_TIMEOUT_S:g} s"
        line = plant.stdout.readline()
        codec = Codec.default()
        names: list[str] = []
        deadline = time.monotonic() + ANSWER_TIMEOUT_S
        counter = 0
        # the plant's DriverStatus keeps coming on its own: wait for the encoders by the clock,
        # and send the Sync again now and then (a node that has just joined may miss the first)
        while "WheelEncoder4" not in names:
            assert time.monotonic() < deadline, f"no answer to {counter} Syncs (heard {names})"
            firmware.send(
                codec.encode(
                    "Sync", {"SyncCounter": counter, "ControllerTime": 0, "CyclePeriod": 2000}
                )
            )
            counter += 1
            names = []
            resend_at = time.monotonic() + SYNC_RESEND_S
            while "WheelEncoder4" not in names and time.monotonic() < resend_at:
                msg = firmware.recv(timeout=0.1)
                frame = codec.decode(msg) if msg is not None else None
                if frame is not None:
                    names.append(frame.name)
        assert {"WheelEncoder1", "WheelEncoder2", "WheelEncoder3"} <= set(names)
    finally:
        plant.send_signal(signal.SIGTERM)
        try:
            _, err = plant.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            plant.kill()  # never leave it running past the test
            _, err = plant.communicate()
            err = f"ssmp plant ignored SIGTERM for 20 s; killed\n{err}"
    assert plant.returncode == 0, err
    return line.strip(), err


def test_plant_process_answers_a_sync_and_reports_its_realtime_settings(
    tmp_path: Path, udp_multicast_bus: Callable[[str, int], can.BusABC]
) -> None:
    port = 43000 + os.getpid() % 2000
    firmware = udp_multicast_bus(GROUP, port)
    bus = {"interface": "udp_multicast", "channel": GROUP, "port": port}
    line, err = _plant_answers_a_sync(tmp_path, bus, firmware)
    assert line == f"READY plant {GROUP}"
    assert "ssmp plant: gc_freeze applied" in err


def test_plant_process_answers_a_sync_over_udp_loopback(tmp_path: Path) -> None:
    directory = tmp_path / "can0"
    with can.Bus(interface="udp_loopback", channel=str(directory)) as firmware:
        bus = {"interface": "udp_loopback", "channel": str(directory)}
        line, _ = _plant_answers_a_sync(tmp_path, bus, firmware)
    assert line == f"READY plant {directory}"
