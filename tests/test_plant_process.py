"""``ssmp plant`` as its own process over python-can's udp_multicast and over the project's
udp_loopback (no SocketCAN needed): the ready handshake, answers to a Sync, the
``sim.realtime`` settings it reports, SIGTERM."""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import can
import yaml

from hal.codec import Codec

REPO = Path(__file__).resolve().parents[1]
GROUP = "239.74.163.7"
READY_TIMEOUT_S = 60.0  # Python start-up on a loaded CI machine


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
        firmware.send(
            codec.encode("Sync", {"SyncCounter": 0, "ControllerTime": 0, "CyclePeriod": 2000})
        )
        names: list[str] = []
        while "WheelEncoder4" not in names:
            msg = firmware.recv(timeout=5.0)
            assert msg is not None, f"no answer to the Sync (heard {names})"
            frame = codec.decode(msg)
            if frame is not None:
                names.append(frame.name)
        assert {"WheelEncoder1", "WheelEncoder2", "WheelEncoder3"} <= set(names)
    finally:
        plant.send_signal(signal.SIGTERM)
        _, err = plant.communicate(timeout=20)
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
