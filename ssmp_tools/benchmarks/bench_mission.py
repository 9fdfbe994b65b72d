"""Does the mission socket disturb the real 500 Hz loop? (``ssmp bench mission``)

The vehicle's firmware (:func:`~firmware_py.runtime.firmware.build_firmware`,
``trajectory.kind: command``) runs on :class:`~hal.clock.RealClock` on its own thread, over an
in-process virtual CAN bus to the simulated plant served by its own thread (as ``ssmp sim
--realtime``), with the daemon's mission wiring: :class:`MissionRuntime` as the loop's tick hook
and a :class:`MissionServer` thread on a socket. Three phases of ``phase_s`` each, in one run:

- ``quiet``: no client but one asking ``status`` at 20 Hz (its reply latency is measured);
- ``hostile``: the same status client plus, from a child process (so that their threads do not
  compete for this process's GIL), a client flooding garbage lines, a client flooding valid
  requests, three clients that stall mid-line, and a client that never reads its replies;
- ``quiet again``: as the first, to see that nothing stays degraded.

Reported per phase: tick lateness (tick start after its deadline) median / p99 / max and
deadline misses of the real loop, the status round-trip latency median / p99 / max, and the
CPU time of this process (loop, plant, server, status client) per wall-clock second. Figures
depend on the machine and its load.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import socket
import statistics
import sys
import tempfile
import threading
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import can

from firmware_py.config import load_config, settings_of
from firmware_py.mission.protocol import MissionMailbox
from firmware_py.mission.runtime import MissionRuntime
from firmware_py.mission.server import MissionServer, ServerLimits
from firmware_py.runtime.buses import open_node_bus
from firmware_py.runtime.firmware import build_firmware, mission_runtime_settings, stop_safely
from firmware_py.runtime.io import CONTROLLER_NODE
from firmware_py.runtime.loop import TickResult
from hal.clock import Clock, RealClock
from hal.codec import Codec
from hal.timestamps import KernelTimestamps
from ssmp_tools.simulation import build_plant, initial_pose, simulator_node


def _percentile(values: list[float], q: float) -> float:
    if not values:
        return float("nan")
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, round(q * (len(ordered) - 1)))]


def _status_client(
    path: Path, stop: threading.Event, out: list[tuple[float, float]], clock: Clock
) -> None:
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as sock:
        sock.settimeout(5.0)
        sock.connect(str(path))
        while not stop.is_set():
            sent = clock.now()
            sock.sendall(b'{"verb":"status"}\n')
            reply = b""
            while not reply.endswith(b"\n"):
                reply += sock.recv(65536)
            out.append((sent, clock.now() - sent))
            json.loads(reply)
            stop.wait(0.05)


def _flooder(path: Path, stop: threading.Event, line: bytes) -> None:
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as sock:
        sock.settimeout(0.05)
        try:
            sock.connect(str(path))
        except OSError:
            return
        while not stop.is_set():
            try:
                sock.sendall(line * 64)
                sock.recv(1 << 20)
            except TimeoutError:
                continue
            except OSError:
                return


def _stalled(path: Path, stop: threading.Event, reads: bool) -> None:
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as sock:
        try:
            sock.connect(str(path))
            sock.sendall(b'{"verb": "sta' if reads else b'{"verb":"status"}\n' * 200)
        except OSError:
            return
        stop.wait()


def _hostile_clients(path: str, duration_s: float, ready: Any) -> None:
    """Two floods (garbage, valid requests), three stalled clients and one that never reads,
    for ``duration_s``; runs in a child process."""
    stop = threading.Event()
    targets: list[tuple[Any, tuple[Any, ...]]] = [
        (_flooder, (Path(path), stop, b"\x00garbage{]\n")),
        (_flooder, (Path(path), stop, b'{"verb":"pause"}\n')),
        *[(_stalled, (Path(path), stop, True)) for _ in range(3)],
        (_stalled, (Path(path), stop, False)),
    ]
    threads = [threading.Thread(target=f, args=a, daemon=True) for f, a in targets]
    for thread in threads:
        thread.start()
    ready.set()
    time.sleep(duration_s)
    stop.set()
    for thread in threads:
        thread.join(timeout=2.0)


def run(phase_s: float = 3.0, rate_hz: float = 500.0) -> dict[str, Any]:
    """Run the three phases on the real loop; per-phase lateness, misses, status latency (s)."""
    cfg = load_config(
        None,
        {
            "controller": {"rate_hz": rate_hz},
            "trajectory": {"kind": "command"},
            "sim": {"duration_s": 4 * phase_s},
        },
    )
    results: dict[str, Any] = {"rate_hz": rate_hz, "phase_s": phase_s}
    section = replace(
        settings_of(cfg).bus, interface="virtual", channel=f"ssmp-bench-{os.getpid()}"
    )
    codec = Codec.default()
    clock = RealClock()
    ticks: list[tuple[float, float, int]] = []  # (tick start, lateness s, misses so far)
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "mission.sock"
        mailbox = MissionMailbox()
        limits = ServerLimits(idle_timeout_s=phase_s * 10)
        with open_node_bus(cfg, section, (CONTROLLER_NODE,), codec) as firmware_bus:
            loop = build_firmware(
                cfg, clock, bus=firmware_bus, codec=codec, timestamps=KernelTimestamps(clock.now)
            )
            MissionRuntime(
                loop, mission_runtime_settings(settings_of(cfg).runtime), mailbox=mailbox
            )
            plant = build_plant(cfg)
            plant.reset(*initial_pose(loop.trajectory, (0.0, 0.0, 0.0)))
            sim_can = can.Bus(interface="virtual", channel=section["channel"])
            node = simulator_node(cfg, plant, sim_can, clock)
            stop_plant, stop_loop = threading.Event(), threading.Event()
            plant_ready = threading.Event()
            plant_thread = threading.Thread(
                target=node.run_realtime, args=(stop_plant, plant_ready.set), daemon=True
            )
            plant_thread.start()
            plant_ready.wait(5.0)

            def observe(result: TickResult) -> None:
                stats = loop.stats
                row = stats.data[(stats.count - 1) % stats.capacity]
                ticks.append((result.time, float(row[1]), stats.misses))

            loop.observer = observe
            loop_thread = threading.Thread(
                target=loop.run, kwargs={"stop": stop_loop.is_set}, daemon=True, name="ssmp-loop"
            )
            with MissionServer(path, mailbox, limits) as server:
                loop_thread.start()
                time.sleep(phase_s / 2)  # INIT -> READY -> RUNNING
                status: list[tuple[float, float]] = []
                stop_status = threading.Event()
                status_thread = threading.Thread(
                    target=_status_client, args=(path, stop_status, status, clock), daemon=True
                )
                status_thread.start()
                bounds = []
                for phase in ("quiet", "hostile", "quiet again"):
                    if phase == "hostile":  # in another process: its clients must not take our GIL
                        context = multiprocessing.get_context("spawn")
                        ready = context.Event()
                        child = context.Process(
                            target=_hostile_clients, args=(str(path), phase_s, ready)
                        )
                        child.start()  # its start-up (imports) is not part of the phase
                        ready.wait(timeout=60.0)
                        begin, cpu = clock.now(), time.process_time()
                        child.join(timeout=phase_s + 30.0)
                    else:
                        begin, cpu = clock.now(), time.process_time()
                        time.sleep(phase_s)
                    bounds.append((phase, begin, clock.now(), time.process_time() - cpu))
                stop_status.set()
                status_thread.join(timeout=2.0)
                stop_loop.set()
                loop_thread.join(timeout=5.0)
                results["server"] = {
                    "requests": server.requests,
                    "errors": server.errors,
                    "connections": server.connections,
                }
            stop_safely(loop)
            results["state"] = loop.supervisor.state.name
            stop_plant.set()
            plant_thread.join(2.0)
            sim_can.shutdown()
    for phase, begin, end, cpu_s in bounds:
        window = [(late, misses) for at, late, misses in ticks if begin <= at < end]
        late = [value for value, _ in window]
        replies = [value for at, value in status if begin <= at < end]
        results[phase] = {
            "ticks": len(late),
            "misses": window[-1][1] - window[0][1] if window else 0,
            "process_cpu_share": cpu_s / (end - begin),
            "lateness_median_s": statistics.median(late) if late else float("nan"),
            "lateness_p99_s": _percentile(late, 0.99),
            "lateness_max_s": max(late, default=float("nan")),
            "status_replies": len(replies),
            "status_median_s": statistics.median(replies) if replies else float("nan"),
            "status_p99_s": _percentile(replies, 0.99),
            "status_max_s": max(replies, default=float("nan")),
        }
    return results


def format_table(results: dict[str, Any]) -> str:
    lines = [
        f"Real firmware loop at {results['rate_hz']:g} Hz (simulated plant, virtual bus), "
        f"{results['phase_s']:g} s per phase; loop state at the end {results['state']}",
        "",
        "| phase | ticks | misses | lateness median | p99 | max | status replies | status median "
        "| p99 | max | CPU of this process |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for phase in ("quiet", "hostile", "quiet again"):
        r = results[phase]
        lines.append(
            f"| {phase} | {r['ticks']} | {r['misses']} | {r['lateness_median_s'] * 1e6:.0f} us "
            f"| {r['lateness_p99_s'] * 1e6:.0f} us | {r['lateness_max_s'] * 1e6:.0f} us "
            f"| {r['status_replies']} | {r['status_median_s'] * 1e3:.2f} ms "
            f"| {r['status_p99_s'] * 1e3:.2f} ms | {r['status_max_s'] * 1e3:.2f} ms "
            f"| {100 * r['process_cpu_share']:.0f} % |"
        )
    server = results["server"]
    lines.append("")
    lines.append(
        f"Server: {server['requests']} request lines on {server['connections']} connections, "
        f"{server['errors']} refused with an error reply."
    )
    return "\n".join(lines)


def main() -> int:
    print(format_table(run()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
