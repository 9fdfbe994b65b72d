"""Benchmark: the real-time firmware loop on this machine.

The firmware loop runs on :class:`RealClock` in the main thread; the simulator node answers
every SYNC with the encoder, localisation and driver frames, either

* ``thread``: from its own thread in the same process, over python-can's ``virtual`` bus (the
  two share one GIL, so the plant's work and the firmware's add up on one core), or
* ``process``: as an ``ssmp plant`` process over the project's ``udp_loopback`` bus
  (:mod:`hal.loopback_bus`: SocketCAN's 16-byte frames as unicast UDP datagrams on loopback,
  kernel timestamps, no echo to the sender — the nearest thing to two CAN nodes on a machine
  without SocketCAN: each side has its own interpreter and core), or
* ``multicast``: the same over python-can's ``udp_multicast`` (msgpack datagrams, each one
  looped back to its sender, so every process reads every frame of the bus).

For each transport, control rate and variant (plain; GC frozen and no collection in the loop;
GC control and SCHED_FIFO where permitted, applied to the plant process too; and that last
one with ``runtime.measurement: previous_cycle``, which takes the plant's answer out of the
tick) it reports tick lateness p50/p99/p99.9/max, compute time p50/p99 (tick start to the
tick's last frame sent: with ``current_cycle`` the plant's answer included), deadline misses,
the latency from the last encoder frame's arrival (kernel timestamp) to the torque commands'
send (p50/p99), the CPU time the firmware process and the plant process used (share of
one core over the run, start-up included), and the CPU time the hypervisor stole from this VM
during the run (/proc/stat; figures from runs with steal are the host's, not the code's).

Right after each run, in its own process and for as long, the machine's own wake-up limit is
measured (:mod:`ssmp_tools.benchmarks.wakeup`: cyclictest when installed, else a sleep-only
Python probe, with the run's SCHED_FIFO choice); the loop's lateness is reported as ratios to
it and its misses beside the machine's wake-ups that came a period or more late. With the
``process`` and ``multicast`` transports it also measures that transport's floor
(:func:`transport_floor`): the CPU time a tick's frames alone cost each process, with no
firmware and no plant.

Run: ``ssmp bench loop [--duration S]`` (default 5 s per run; or ``python -m
ssmp_tools.benchmarks.bench_loop --duration 5 [--transport thread|process|multicast] [--rate HZ]``).
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import re
import resource
import shutil
import statistics
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from firmware_py.runtime.io import ENCODER_FRAMES
from firmware_py.runtime.realtime import NoGcInLoop, freeze_gc, set_sched_fifo, thaw_gc
from ssmp_tools.benchmarks import wakeup
from ssmp_tools.settings import load_config

TARGETS = {  # judged against the machine's own wake-ups measured beside the loop (same run)
    1000.0: {"p99_compute_us": 200.0, "p999_lateness_ratio": 2.0, "misses_over_machine": 0},
    500.0: {"misses_over_machine": 0},
}
DEFAULT_DURATION_S = 5.0  # per run and probe: 16 runs (2 transports x 2 rates x 4 variants) ~3 min
FIFO_PRIORITY = 50
PLANT_FIFO_PRIORITY = 49  # the plant process (transport process) just below the loop
TRANSPORTS = ("thread", "process", "multicast")
DEFAULT_TRANSPORTS = ("thread", "process")
PROCESS_INTERFACES = {"process": "udp_loopback", "multicast": "udp_multicast"}
UDP_GROUP = "239.74.163.2"  # python-can's default IPv4 group
UDP_PORT_BASE = 43200


def _percentiles(values: np.ndarray) -> dict[str, float]:
    values = values[np.isfinite(values)]
    if values.size == 0:
        return {
            "p50_us": float("nan"),
            "p99_us": float("nan"),
            "p999_us": float("nan"),
            "max_us": float("nan"),
        }
    p50, p99, p999 = np.percentile(values, [50, 99, 99.9])
    return {
        "p50_us": p50 * 1e6,
        "p99_us": p99 * 1e6,
        "p999_us": p999 * 1e6,
        "max_us": float(values.max()) * 1e6,
    }


VARIANTS = (  # (GC control, SCHED_FIFO, runtime.measurement)
    (False, False, "current_cycle"),
    (True, False, "current_cycle"),
    (True, True, "current_cycle"),
    (True, True, "previous_cycle"),
)


def _cpu_s(usage: resource.struct_rusage) -> float:
    return usage.ru_utime + usage.ru_stime


def steal_s(stat: Path = Path("/proc/stat")) -> float | None:
    """CPU time (s, all CPUs) the hypervisor gave to others while this VM wanted it (the
    ``steal`` field of /proc/stat); None where the kernel does not report it."""
    try:
        fields = stat.read_text(encoding="ascii").splitlines()[0].split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def loop_run(
    rate_hz: float,
    duration_s: float,
    *,
    gc_control: bool,
    fifo: bool,
    transport: str = "thread",
    measurement: str = "current_cycle",
) -> dict[str, Any]:
    """One real-time run of the loop (see the module's docstring for what is measured)."""
    if transport not in TRANSPORTS:
        raise ValueError(f"transport must be one of {', '.join(TRANSPORTS)}, got {transport!r}")
    ticks = int(rate_hz * (duration_s + 5.0))
    overrides: dict[str, Any] = {
        "controller": {"rate_hz": rate_hz},
        "sim": {
            "duration_s": duration_s,
            "realtime": {
                "gc_freeze": gc_control,
                "sched_fifo_priority": PLANT_FIFO_PRIORITY if fifo else None,
            },
        },
        # The benchmark measures misses; it must not stop at the first burst of them.
        "runtime": {
            "tick_history": ticks,
            "max_consecutive_misses": 1_000_000,
            "measurement": measurement,
        },
    }
    bus_spec = None
    channel_dir = None
    if transport == "multicast":
        port = UDP_PORT_BASE + os.getpid() % 1000
        overrides["bus"] = {"interface": "udp_multicast", "channel": UDP_GROUP, "port": port}
        bus_spec = f"udp_multicast:{UDP_GROUP}"
    elif transport == "process":
        channel_dir = tempfile.mkdtemp(prefix="ssmp-bench-can-")
        overrides["bus"] = {"interface": "udp_loopback", "channel": channel_dir}
        bus_spec = f"udp_loopback:{channel_dir}"
    try:
        return _timed_run(
            rate_hz,
            duration_s,
            gc_control,
            fifo,
            transport,
            measurement,
            load_config(None, overrides),
            bus_spec,
        )
    finally:
        if channel_dir is not None:
            shutil.rmtree(channel_dir, ignore_errors=True)


def _timed_run(
    rate_hz: float,
    duration_s: float,
    gc_control: bool,
    fifo: bool,
    transport: str,
    measurement: str,
    cfg: Any,
    bus_spec: str | None,
) -> dict[str, Any]:
    from ssmp_tools.simulation import run_realtime_simulation

    notes: list[str] = []
    previous_policy = os.sched_getscheduler(0)
    previous_param = os.sched_getparam(0)
    if fifo:
        result = set_sched_fifo(FIFO_PRIORITY)
        notes.append(result.message)
        if not result.applied:
            return {
                "transport": transport,
                "rate_hz": rate_hz,
                "gc_control": gc_control,
                "measurement": measurement,
                "sched_fifo": False,
                "skipped": True,
                "notes": notes,
            }
    guard = NoGcInLoop() if gc_control else None
    if gc_control:
        notes.append(freeze_gc().message)
        guard.start()  # type: ignore[union-attr]
    steal_before = steal_s()
    own_before = resource.getrusage(resource.RUSAGE_SELF)
    plant_before = resource.getrusage(resource.RUSAGE_CHILDREN)
    wall_before = time.monotonic()
    try:
        outcome = run_realtime_simulation(cfg, bus_spec=bus_spec)
    finally:
        wall = time.monotonic() - wall_before
        own_cpu = _cpu_s(resource.getrusage(resource.RUSAGE_SELF)) - _cpu_s(own_before)
        plant_cpu = _cpu_s(resource.getrusage(resource.RUSAGE_CHILDREN)) - _cpu_s(plant_before)
        steal_after = steal_s()
        if guard is not None:
            guard.stop()
            thaw_gc()
        if fifo:
            os.sched_setscheduler(0, previous_policy, previous_param)
        gc.collect()
    # the machine's own limit right after, for as long, with the run's scheduling (its own
    # process: started beside the loop it would take a core from the loop's start-up)
    machine = wakeup.collect(
        wakeup.start_beside(rate_hz, duration_s, FIFO_PRIORITY if fifo else None),
        duration_s * 3 + 15.0,
    )
    stats = outcome.loop.stats  # type: ignore[union-attr]
    data = stats.recent()
    running = data[:, stats.FIELDS.index("state")] == 2.0  # RUNNING ticks only
    lateness = data[running, stats.FIELDS.index("lateness")]
    compute = data[running, stats.FIELDS.index("compute")]
    latency = data[running, stats.FIELDS.index("io_latency")]
    return {
        "transport": transport,
        "rate_hz": rate_hz,
        "gc_control": gc_control,
        "sched_fifo": fifo,
        "ticks": int(running.sum()),
        "deadline_misses": stats.misses,
        "lateness": (lateness_figures := _percentiles(lateness)),
        "compute": _percentiles(compute),
        "encoder_to_torque": _percentiles(latency),
        "measurement": measurement,
        "steal_s": (
            None if steal_before is None or steal_after is None else steal_after - steal_before
        ),
        "cpu_share": {
            "firmware": own_cpu / wall,
            "plant": plant_cpu / wall if transport in PROCESS_INTERFACES else None,
        },
        "gc_collections_in_loop": guard.collections if guard is not None else None,
        "faults": outcome.report["faults"],
        "notes": notes,
        "machine": None if machine is None else machine.as_dict(),
        "vs_machine": _against_machine(lateness_figures, stats.misses, machine),
    }


FIRMWARE_FRAMES_OUT = ("Sync", "TorqueCommandL", "TorqueCommandR", "ControllerHeartbeat")
FIRMWARE_FRAMES_IN = (*ENCODER_FRAMES, "LocalizationPose", "LocalizationTwist", "DriverStatusL")


def transport_floor(
    ticks: int = 2000,
    port: int | None = None,
    *,
    transport: str = "process",
    socketcan: str | None = None,
) -> dict[str, Any]:
    """CPU µs per tick that only moving a tick's frames costs the firmware process on a
    process transport (``process``: ``udp_loopback``; ``multicast``: python-can's
    ``udp_multicast``; with the project's receive filters and drain rule, no codec, no
    firmware): send :data:`FIRMWARE_FRAMES_OUT`, then drain until :data:`FIRMWARE_FRAMES_IN`
    have arrived from a peer bus; the peer's side (send the firmware's inputs, drain its
    outputs) is timed apart. On ``udp_multicast`` every frame a bus sends comes back to it as
    an echo its filters drop, so each side reads every frame of the tick. The floor under the
    loop's compute time on this machine. Means over ``ticks`` ticks (total thread CPU time /
    ticks: a mean stays right where the thread clock is coarse, as in the UML guest);
    ``{"skipped": reason}`` where the transport cannot be opened. ``socketcan``: the same on
    that SocketCAN interface instead (e.g. ``vcan0`` inside ``tools/vcan-run``); ``port``:
    the UDP port of ``multicast``."""
    import can

    from hal.bus import recv_queued
    from hal.codec import Codec
    from sim_bus.node import SIMULATED_NODES

    codec = Codec.default()
    port = port if port is not None else UDP_PORT_BASE + 500 + os.getpid() % 400

    def frames(names: Sequence[str]) -> list[can.Message]:
        return [
            can.Message(arbitration_id=codec.frame(n).frame_id, data=bytes(8), is_extended_id=False)
            for n in names
        ]

    channel_dir = tempfile.mkdtemp(prefix="ssmp-floor-can-")
    if socketcan is not None:
        where = f"socketcan {socketcan}"
    else:
        where = f"{transport} ({PROCESS_INTERFACES[transport]})"

    def open_side(own: Sequence[str]) -> can.BusABC:
        filters = codec.can_filters(own)
        if socketcan is not None:
            return can.Bus(interface="socketcan", channel=socketcan, can_filters=filters)
        if transport == "process":
            return can.Bus(interface="udp_loopback", channel=channel_dir, can_filters=filters)
        return can.Bus(
            interface="udp_multicast", channel=UDP_GROUP, port=port, fd=False, can_filters=filters
        )

    try:
        firmware, peer = open_side(("Controller",)), open_side(SIMULATED_NODES)
    except (can.CanInitializationError, OSError) as exc:
        shutil.rmtree(channel_dir, ignore_errors=True)
        return {"skipped": f"{where} unavailable here: {exc}"}
    out, inputs = frames(FIRMWARE_FRAMES_OUT), frames(FIRMWARE_FRAMES_IN)

    def send_all(bus: can.BusABC, sent: list[can.Message]) -> float:
        start = time.thread_time()
        for msg in sent:
            bus.send(msg)
        return time.thread_time() - start

    def drain(bus: can.BusABC, count: int) -> float:
        start = time.thread_time()
        got = 0
        deadline = time.monotonic() + 0.5
        while got < count and time.monotonic() < deadline:
            if recv_queued(bus, 0.01) is not None:
                got += 1
        while recv_queued(bus, 0.0) is not None:  # stray frames (none expected)
            pass
        return time.thread_time() - start

    firmware_s: list[float] = []
    peer_s: list[float] = []
    try:
        for _ in range(ticks):
            fw = send_all(firmware, out)
            pe = send_all(peer, inputs)
            fw += drain(firmware, len(inputs))
            pe += drain(peer, len(out))
            firmware_s.append(fw)
            peer_s.append(pe)
    finally:
        firmware.shutdown()
        peer.shutdown()
        shutil.rmtree(channel_dir, ignore_errors=True)
    return {
        "transport": where,
        "frames_out": len(out),
        "frames_in": len(inputs),
        "firmware_us_per_tick": statistics.fmean(firmware_s) * 1e6,
        "plant_us_per_tick": statistics.fmean(peer_s) * 1e6,
        "ticks": ticks,
    }


def _against_machine(
    lateness: dict[str, float], misses: int, machine: wakeup.WakeupProfile | None
) -> dict[str, float] | None:
    """The loop's lateness as ratios to the machine's own wake-up lateness (same bench run), and its
    misses beside the machine's wake-ups that came a period or more late."""
    if machine is None:
        return None

    def ratio(loop_us: float, machine_us: float) -> float:
        return loop_us / machine_us if machine_us > 0 else math.inf

    return {
        "p99_ratio": ratio(lateness["p99_us"], machine.p99_us),
        "p999_ratio": ratio(lateness["p999_us"], machine.p999_us),
        "misses": float(misses),
        "machine_late_by_a_period": float(machine.late_by_a_period),
    }


def run(
    duration_s: float = DEFAULT_DURATION_S,
    rates: Sequence[float] = (500.0, 1000.0),
    transports: Sequence[str] = DEFAULT_TRANSPORTS,
) -> dict[str, Any]:
    runs = []
    for transport in transports:
        for rate in rates:
            for gc_control, fifo, measurement in VARIANTS:
                runs.append(
                    loop_run(
                        rate,
                        duration_s,
                        gc_control=gc_control,
                        fifo=fifo,
                        transport=transport,
                        measurement=measurement,
                    )
                )
    return {
        "duration_s": duration_s,
        "runs": runs,
        "targets": {str(k): v for k, v in TARGETS.items()},
        "transport_floors": [
            transport_floor(transport=transport)
            for transport in transports
            if transport in PROCESS_INTERFACES
        ],
    }


def _ended_by(faults: Sequence[str]) -> str:
    """'duration' for a run that lasted, else the first fault, short ('encoder_silent at 33 s')."""
    if not faults:
        return "duration"
    match = re.match(r"FAULT at t = ([0-9.]+) s: (\w+)", faults[0])
    return f"{match.group(2)} at {float(match.group(1)):.0f} s" if match else faults[0]


def format_table(result: dict[str, Any]) -> str:
    lines = [
        f"real-time loop, {result['duration_s']:g} s per run "
        "(thread: plant thread, virtual bus; process: ssmp plant, udp_loopback; "
        "multicast: ssmp plant, udp_multicast)",
        "| plant | rate Hz | GC control | SCHED_FIFO | measurement "
        "| lateness p50/p99/p99.9/max µs | compute p50/p99 µs | misses / ticks "
        "| enc→torque p50/p99 µs | CPU firmware/plant | steal s "
        "| machine p99/p99.9 µs, late | ×machine p99/p99.9 | ended by |",
        "|---|---:|---|---|---|---|---|---:|---|---|---:|---|---|---|",
    ]
    for r in result["runs"]:
        head = f"| {r['transport']} | {r['rate_hz']:g} | {'yes' if r['gc_control'] else 'no'} | "
        measurement = r.get("measurement", "current_cycle")
        if r.get("skipped"):
            lines.append(f"{head}not permitted | {measurement} | - | - | - | - | - | - | - |")
            continue
        lat, cmp, enc = r["lateness"], r["compute"], r["encoder_to_torque"]
        cpu = r["cpu_share"]
        plant_cpu = "-" if cpu["plant"] is None else f"{cpu['plant']:.0%}"
        lines.append(
            f"{head}{'yes' if r['sched_fifo'] else 'no'} | {measurement} | "
            f"{lat['p50_us']:.0f}/{lat['p99_us']:.0f}/{lat['p999_us']:.0f}/{lat['max_us']:.0f} "
            f"| {cmp['p50_us']:.0f}/{cmp['p99_us']:.0f} | {r['deadline_misses']} / {r['ticks']} "
            f"| {enc['p50_us']:.0f}/{enc['p99_us']:.0f} | {cpu['firmware']:.0%}/{plant_cpu} "
            f"| {'-' if r.get('steal_s') is None else format(r['steal_s'], '.2f')} "
            f"| {_machine_cells(r)} | {_ended_by(r['faults'])} |"
        )
    lines.append(
        "targets at 1000 Hz, plant as a process: compute p99 <= 200 µs, lateness p99.9 <= 2x "
        "the machine's p99.9, misses <= the machine's wake-ups a period late (same run); "
        "500 Hz: misses <= the machine's"
    )
    for floor in result.get("transport_floors", ()):
        if floor.get("skipped"):
            lines.append(f"transport floor: {floor['skipped']}")
            continue
        lines.append(
            f"floor of {floor['transport']} (frames only, {floor['frames_out']} out + "
            f"{floor['frames_in']} in per tick, no firmware): firmware "
            f"{floor['firmware_us_per_tick']:.0f} µs, plant {floor['plant_us_per_tick']:.0f} µs "
            "CPU per tick (mean); the compute figures above include it"
        )
    return "\n".join(lines)


def _machine_cells(r: dict[str, Any]) -> str:
    """'p99/p99.9, late (source) | ratio/ratio' of a run, '- | -' without a machine profile."""
    machine, versus = r.get("machine"), r.get("vs_machine")
    if machine is None or versus is None:
        return "- | -"
    tool = "cyclictest" if machine["source"] == "cyclictest" else "probe"
    return (
        f"{machine['p99_us']:.0f}/{machine['p999_us']:.0f}, {machine['late_by_a_period']} "
        f"({tool}) | {versus['p99_ratio']:.1f}/{versus['p999_ratio']:.1f}"
    )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="bench_loop", description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=DEFAULT_DURATION_S, help="s per run")
    parser.add_argument("--rate", type=float, action="append", default=None)
    parser.add_argument("--transport", choices=TRANSPORTS, action="append", default=None)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    result = run(
        args.duration,
        tuple(args.rate) if args.rate else (500.0, 1000.0),
        tuple(args.transport) if args.transport else DEFAULT_TRANSPORTS,
    )
    print(format_table(result))
    if args.json is not None:
        args.json.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
