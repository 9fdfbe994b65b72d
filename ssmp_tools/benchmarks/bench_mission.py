"""Does the mission socket disturb a 500 Hz loop? (``ssmp bench mission``)

A stand-in control loop runs in this process on its own thread at ``rate_hz``: each tick it
waits for its deadline (absolute, ``time.sleep`` then a short spin), polls the mailbox
(``take``), publishes a status snapshot and burns ``work_s`` of CPU as the control law would.
The mission server runs on its thread as in the daemon. Three phases of ``phase_s`` each:

- ``quiet``: no client but one asking ``status`` at 20 Hz (its reply latency is measured);
- ``hostile``: the same status client plus, from a child process (so that their threads do not
  compete for this process's GIL), a client flooding garbage lines, a client flooding valid
  requests, three clients that stall mid-line, and a client that never reads its replies;
- ``quiet again``: as the first, to see that nothing stays degraded.

Reported per phase: tick lateness (tick start after its deadline) median / p99 / max, the
status round-trip latency median / p99 / max, and the CPU time of this process (loop, server,
status client) per wall-clock second. Both threads share the GIL, so this measures what
the server costs the loop in the same process. Figures depend on the machine and its load.
"""

from __future__ import annotations

import json
import multiprocessing
import socket
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from firmware_py.runtime.mission import Mission, MissionMailbox, MissionStatus
from firmware_py.runtime.mission_server import MissionServer, ServerLimits


def _percentile(values: list[float], q: float) -> float:
    if not values:
        return float("nan")
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, round(q * (len(ordered) - 1)))]


class _Loop(threading.Thread):
    def __init__(self, mailbox: MissionMailbox, rate_hz: float, work_s: float) -> None:
        super().__init__(daemon=True, name="bench-loop")
        self.mailbox, self.period, self.work_s = mailbox, 1.0 / rate_hz, work_s
        self.mission = Mission()
        self.lateness: list[tuple[float, float]] = []  # (tick start, lateness s)
        self.stop = threading.Event()

    def run(self) -> None:
        deadline = time.perf_counter() + self.period
        tick = 0
        while not self.stop.is_set():
            remaining = deadline - time.perf_counter()
            if remaining > 0.0002:
                time.sleep(remaining - 0.0002)
            while time.perf_counter() < deadline:
                pass
            start = time.perf_counter()
            self.lateness.append((start, start - deadline))
            for request in self.mailbox.take():
                request.complete(self.mission.apply(request.command, "RUNNING"))
            self.mailbox.publish(
                MissionStatus(
                    start, tick, "RUNNING", "NONE", "idle", "", (0.0, 0.0, 0.0), 0, None, 0
                )
            )
            busy_until = start + self.work_s
            while time.perf_counter() < busy_until:
                pass
            tick += 1
            deadline += self.period


def _status_client(path: Path, stop: threading.Event, out: list[tuple[float, float]]) -> None:
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as sock:
        sock.settimeout(5.0)
        sock.connect(str(path))
        while not stop.is_set():
            sent = time.perf_counter()
            sock.sendall(b'{"verb":"status"}\n')
            reply = b""
            while not reply.endswith(b"\n"):
                reply += sock.recv(65536)
            out.append((sent, time.perf_counter() - sent))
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


def run(phase_s: float = 3.0, rate_hz: float = 500.0, work_s: float = 0.0003) -> dict[str, Any]:
    """Run the three phases; return per-phase lateness and status latency (s)."""
    results: dict[str, Any] = {"rate_hz": rate_hz, "work_s": work_s, "phase_s": phase_s}
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "mission.sock"
        mailbox = MissionMailbox()
        limits = ServerLimits(idle_timeout_s=phase_s * 10)
        with MissionServer(path, mailbox, limits) as server:
            loop = _Loop(mailbox, rate_hz, work_s)
            loop.start()
            status: list[tuple[float, float]] = []
            stop_status = threading.Event()
            status_thread = threading.Thread(
                target=_status_client, args=(path, stop_status, status), daemon=True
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
                    begin, cpu = time.perf_counter(), time.process_time()
                    child.join(timeout=phase_s + 30.0)
                else:
                    begin, cpu = time.perf_counter(), time.process_time()
                    time.sleep(phase_s)
                bounds.append((phase, begin, time.perf_counter(), time.process_time() - cpu))
            stop_status.set()
            status_thread.join(timeout=2.0)
            loop.stop.set()
            loop.join(timeout=2.0)
            results["server"] = {
                "requests": server.requests,
                "errors": server.errors,
                "connections": server.connections,
            }
    for phase, begin, end, cpu_s in bounds:
        late = [value for at, value in loop.lateness if begin <= at < end]
        replies = [value for at, value in status if begin <= at < end]
        results[phase] = {
            "ticks": len(late),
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
        f"Stand-in loop at {results['rate_hz']:g} Hz, {results['work_s'] * 1e6:.0f} us work per "
        f"tick, {results['phase_s']:g} s per phase",
        "",
        "| phase | ticks | lateness median | p99 | max | status replies | status median | p99 "
        "| max | CPU of this process |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for phase in ("quiet", "hostile", "quiet again"):
        r = results[phase]
        lines.append(
            f"| {phase} | {r['ticks']} | {r['lateness_median_s'] * 1e6:.0f} us "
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
