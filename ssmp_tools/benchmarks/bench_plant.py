"""Benchmark: plant step cost and the lockstep real-time factor with the firmware in the loop.

* µs per plant step (one control period of the ideal and of the physical plant, RK4 substeps
  included, median of repeated runs);
* the lockstep real-time factor of a circle at the control rate with the firmware in the loop
  over the in-process link, every frame encoded, E2E-protected and decoded for real (compact
  ``(id, bytes)`` frames on a :class:`hal.lockstep_bus.FrameChannel`, ``ssmp sim``'s link);
* where the time goes: a profile of the same run, grouped by component.

* the plant-period stage: one physical-plant period (2 ms: RK4 substeps + ``truth()``) on the
  reference path (``integrator="reference"``: list derivative, numpy truth) and on the scalar
  path (the default: generated straight-line RK4, light truth), CPU-time medians with the two
  interleaved sample by sample in one run, old, new and their ratio (target <= 30 µs).

Run: ``ssmp bench plant`` (or ``python -m ssmp_tools.benchmarks.bench_plant``; ``--stage plant``
runs the plant-period stage alone, in seconds).
"""

from __future__ import annotations

import argparse
import cProfile
import json
import math
import pstats
import statistics
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from firmware_py.config import settings_of
from ssmp_tools.settings import load_config

TARGET_RTF = 20.0
PLANT_PERIOD_TARGET_US = 30.0
COMPONENTS: tuple[tuple[str, str], ...] = (
    ("plant physics", "sim_bus/plant/"),
    ("simulator devices + node", "sim_bus/"),
    ("codec + E2E", "hal/codec.py|hal/e2e.py|hal/frames.py|hal/packed.py|<ssmp packed codec"),
    (
        "bus (frame channel, python-can)",
        "site-packages/can/|hal/lockstep_bus.py|hal/bus.py|hal/frame_port.py",
    ),
    ("encoder port + M/T", "firmware_py/estimation/encoder_port.py|firmware_py/estimation/"),
    ("controller", "firmware_py/control/|firmware_py/model/|firmware_py/trajectory/"),
    ("loop, supervisor, IO", "firmware_py/runtime/"),
    ("drivers", "hal/drivers/"),
    ("numpy", "numpy"),
)


def plant_step_us(kind: str, repeats: int = 5, steps: int = 2000) -> float:
    """Median µs of one ``step(τ1, τ4, 2 ms)`` (+ ``truth()``) of the ``kind`` plant."""
    from ssmp_tools.simulation import build_plant

    cfg = load_config(None, {"sim": {"plant": kind}})
    samples = []
    for _ in range(repeats):
        plant = build_plant(cfg)
        plant.reset(0.0, 0.0, 0.0, vx=1.0, omega=0.1)
        start = time.perf_counter()
        for _ in range(steps):
            plant.step(3.0, 4.0, 0.002)
            plant.truth()
        samples.append((time.perf_counter() - start) / steps * 1e6)
    return statistics.median(samples)


def _period_cpu_us(plant: Any, periods: int, with_truth: bool) -> float:
    """CPU µs per 2 ms period of ``plant`` (step, and truth if ``with_truth``)."""
    plant.reset(0.0, 0.0, 0.0, vx=1.0, omega=0.1)
    step, truth = plant.step, plant.truth
    start = time.process_time()
    if with_truth:
        for k in range(periods):
            step(3.0 + 1e-3 * k, 4.0, 0.002)
            truth()
    else:
        for k in range(periods):
            step(3.0 + 1e-3 * k, 4.0, 0.002)
    return (time.process_time() - start) / periods * 1e6


def plant_period_us(repeats: int = 9, periods: int = 1000) -> dict[str, Any]:
    """CPU µs of one 2 ms physical-plant period (step + truth), reference vs scalar path,
    interleaved; median of ``repeats`` samples of ``periods`` periods each. ``ideal``: the same
    for the ideal plant of the default config (reference vs scalar, step + truth and step)."""
    import gc

    from sim_bus.plant.ideal import IdealPlant
    from sim_bus.plant.physical import PhysicalPlant

    cfg = load_config(None, {"sim": {"plant": "physical"}})
    from sim_bus.plant.physical_jit import jit_available
    from ssmp_tools.simulation import build_plant

    template = build_plant(cfg)
    ideal_template = build_plant(load_config(None, {"sim": {"plant": "ideal"}}))
    ideal_samples: dict[str, list[float]] = {
        key: [] for key in ("reference", "scalar", "reference_step", "scalar_step")
    }
    paths: tuple[str, ...] = (
        ("reference", "scalar", "jit") if jit_available() else ("reference", "scalar")
    )
    samples: dict[str, list[float]] = {path: [] for path in (*paths, "scalar_step_only")}
    if "jit" in paths:  # compile (or load from numba's cache) outside the timed samples
        PhysicalPlant(template.params, template.physical, integrator="jit").step(0.0, 0.0, 0.002)
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        for _ in range(repeats):
            for path in paths:
                plant = PhysicalPlant(
                    template.params,
                    template.physical,
                    max_step_s=template.max_step_s,
                    integrator=path,
                )
                plant.reset(0.0, 0.0, 0.0, vx=1.0, omega=0.1)
                step, truth = plant.step, plant.truth
                start = time.process_time()
                for k in range(periods):
                    step(3.0 + 1e-3 * k, 4.0, 0.002)
                    truth()
                samples[path].append((time.process_time() - start) / periods * 1e6)
                if path == "scalar":
                    start = time.process_time()
                    for k in range(periods):
                        step(3.0 + 1e-3 * k, 4.0, 0.002)
                    elapsed = time.process_time() - start
                    samples["scalar_step_only"].append(elapsed / periods * 1e6)
            for path in ("reference", "scalar"):
                ideal = IdealPlant(
                    ideal_template.params,
                    ideal_template.constraint_set,
                    max_step_s=ideal_template.max_step_s,
                    integrator=path,
                )
                ideal_samples[path].append(_period_cpu_us(ideal, periods, True))
                ideal_samples[f"{path}_step"].append(_period_cpu_us(ideal, periods, False))
    finally:
        if was_enabled:
            gc.enable()
    old, new = statistics.median(samples["reference"]), statistics.median(samples["scalar"])
    jit = statistics.median(samples["jit"]) if samples.get("jit") else None
    ideal = {f"{key}_us": statistics.median(v) for key, v in ideal_samples.items()}
    ideal["ratio"] = ideal["reference_us"] / ideal["scalar_us"]
    return {
        "ideal": ideal,
        "jit_us": jit,
        "reference_us": old,
        "scalar_us": new,
        "scalar_step_only_us": statistics.median(samples["scalar_step_only"]),
        "ratio": old / new,
        "substeps": max(1, math.ceil(0.002 / template.max_step_s - 1e-9)),
        "target_us": PLANT_PERIOD_TARGET_US,
        "meets_target": new <= PLANT_PERIOD_TARGET_US,
    }


def format_plant_period(stage: dict[str, Any]) -> str:
    """The plant-period stage as text."""
    jit = stage.get("jit_us")
    extra = "" if jit is None else f"; jit (numba) {jit:.1f}"
    ideal = stage["ideal"]
    physical = (
        f"physical plant period (2 ms, {stage['substeps']} RK4 substeps + truth), CPU µs, "
        f"median, interleaved: old (reference) {stage['reference_us']:.1f}, new (scalar) "
        f"{stage['scalar_us']:.1f} (of which step {stage['scalar_step_only_us']:.1f}), ratio "
        f"{stage['ratio']:.2f}{extra}; target "
        f"{stage['target_us']:.0f} µs: {'met' if stage['meets_target'] else 'MISSED'}"
    )
    return physical + (
        f"\nideal plant period (2 ms + truth), CPU µs, median, interleaved: old (reference) "
        f"{ideal['reference_us']:.1f} (step {ideal['reference_step_us']:.1f}), new (scalar) "
        f"{ideal['scalar_us']:.1f} (step {ideal['scalar_step_us']:.1f}), ratio "
        f"{ideal['ratio']:.2f}"
    )


def lockstep_run(duration_s: float, plant: str = "physical") -> dict[str, Any]:
    """Wall and CPU time of a lockstep circle with the firmware in the loop, on the bus link
    with ``plant`` (the target's: physical, 500 Hz).

    The per-tick figures and the real-time factors are of the tick loop
    (:meth:`FirmwareLoop.run`, start-up ticks included); building the firmware and the
    simulator (DBC, generated code) and summarising the record are one-time costs, reported
    apart as ``setup_and_report_s`` (``whole_run_*``: the same run with them). The
    simulator's share is the time spent in :meth:`SimulatorNode.handle` (the node answers
    inside the firmware's ``send``); the firmware's is the rest of the tick loop.

    Each ``handle`` is timed with ``time.perf_counter`` only (0.1 µs a call here); the CPU
    time (``time.process_time``, ~1.9 µs a call on this VM: a system call, not the vDSO) is
    read around the whole tick loop and split in the proportion of the wall time. Timing each
    of the ~3 calls per tick with both clocks cost ~13 µs per tick of the figures it reported
    (before 2026-12-17).
    """
    from firmware_py.runtime.loop import FirmwareLoop
    from sim_bus.node import SimulatorNode
    from ssmp_tools import simulation

    cfg = load_config(None, {"sim": {"duration_s": duration_s, "plant": plant}})
    simulator_s = [0.0]  # wall
    loop_s = [0.0, 0.0]
    original_handle, original_run = SimulatorNode.handle, FirmwareLoop.run

    clock = time.perf_counter

    def timed_handle(node: SimulatorNode, msg: Any) -> None:
        start = clock()
        try:
            original_handle(node, msg)
        finally:
            simulator_s[0] += clock() - start

    def timed_run(loop: FirmwareLoop, *args: Any, **kwargs: Any) -> Any:
        start, start_cpu = time.perf_counter(), time.process_time()
        try:
            return original_run(loop, *args, **kwargs)
        finally:
            loop_s[0] += time.perf_counter() - start
            loop_s[1] += time.process_time() - start_cpu

    SimulatorNode.handle = timed_handle  # type: ignore[method-assign]
    FirmwareLoop.run = timed_run  # type: ignore[method-assign]
    try:
        wall0, cpu0 = time.perf_counter(), time.process_time()
        outcome = simulation.run_simulation(cfg)
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    finally:
        SimulatorNode.handle = original_handle  # type: ignore[method-assign]
        FirmwareLoop.run = original_run  # type: ignore[method-assign]
    rate = settings_of(cfg).controller.rate_hz
    ticks = duration_s * rate
    simulator_us = simulator_s[0] / ticks * 1e6
    firmware_us = loop_s[0] / ticks * 1e6 - simulator_us
    simulator_cpu_us = simulator_us * (loop_s[1] / loop_s[0])  # the wall-time share of the CPU
    return {
        # CPU time: what the code costs on a machine shared with other jobs (wall time includes
        # the time they took); split in the proportion of the wall-time split below
        "simulator_side_cpu_us_per_tick": simulator_cpu_us,
        "firmware_side_cpu_us_per_tick": loop_s[1] / ticks * 1e6 - simulator_cpu_us,
        "real_time_factor_cpu": duration_s / loop_s[1],
        "simulator_side_us_per_tick": simulator_us,
        "firmware_side_us_per_tick": firmware_us,
        "rtf_bound_with_a_free_simulator": 1e6 / rate / firmware_us,
        "interface": "frame channel",
        "plant": plant,
        "simulated_s": duration_s,
        "wall_s": loop_s[0],
        "cpu_s": loop_s[1],
        "real_time_factor": duration_s / loop_s[0],
        "us_per_tick_wall": loop_s[0] / ticks * 1e6,
        "setup_and_report_s": wall - loop_s[0],
        "whole_run_wall_s": wall,
        "whole_run_real_time_factor_cpu": duration_s / cpu,
        "final_position_error_m": outcome.report["final_position_error_m"],
        "faults": outcome.report["faults"],
    }


TICK_FRAMES: tuple[tuple[str, dict[str, float]], ...] = (
    ("Sync", {"SyncCounter": 1, "ControllerTime": 0, "CyclePeriod": 2000}),
    *(
        (
            f"WheelEncoder{w}",
            {
                "NodeReset": 0,
                "EdgeDirection": 1,
                "SensorFault": 0,
                "EdgeCount": 7,
                "EdgeTime": 1000,
                "SinceEdge": 0,
            },
        )
        for w in (1, 2, 3, 4)
    ),
    ("TorqueCommandL", {"Enable": 1, "FaultReset": 0, "TorqueSetpoint": 3.0, "CommandTimeout": 20}),
    ("TorqueCommandR", {"Enable": 1, "FaultReset": 0, "TorqueSetpoint": 3.0, "CommandTimeout": 20}),
)


def frame_path_floor_us(ticks: int = 5000, repeats: int = 5) -> dict[str, float]:
    """µs per 2 ms tick of only moving a tick's frames: encode (E2E) → in-process link → decode.

    A lockstep tick at 500 Hz moves about 12 frames (Sync, 4 encoders, 2 localisation, 2 driver
    statuses, 2 torque commands, a heartbeat every fifth tick, a status on its own 10 ms period
    every fifth); this measures the seven above, with every payload signal, and scales to 12:
    the least any firmware + simulator over this link spends per tick before a model runs.
    ``us_per_frame``: the packed codec over a :class:`FrameChannel` (``ssmp sim``'s link);
    ``python_can_us_per_frame``: the dict codec over the python-can ``lockstep`` bus (the link
    before issue 16's frame port), samples of the two interleaved.
    """
    import can

    from hal.codec import Codec
    from hal.lockstep_bus import FrameChannel
    from hal.packed import PackedCodec

    tx_codec, rx_codec = Codec.default(), Codec.default()
    tx_packed, rx_packed = PackedCodec.default(), PackedCodec.default()
    frames = []
    for name, signals in TICK_FRAMES:
        payload = {
            sig.name: signals.get(sig.name, 0)
            for sig in tx_codec.catalog.message(name).signals
            if sig.name not in ("CRC", "AliveCounter")
        }
        values = tuple(payload[n] for n in tx_packed.frame(name).payload_signals)
        frames.append((name, payload, tx_packed.encoder(name), values))
    channel = f"bench-floor-{time.monotonic_ns()}"
    link = FrameChannel(channel)
    sender, receiver = link.connect(), link.connect()
    decode = rx_packed.decode
    samples: dict[str, list[float]] = {"packed": [], "python_can": []}
    with (
        can.Bus(interface="lockstep", channel=channel) as tx,
        can.Bus(interface="lockstep", channel=channel) as rx,
    ):
        for _ in range(repeats):
            start = time.perf_counter()
            for _ in range(ticks):
                for _, _, encode, values in frames:
                    sender.send(encode(*values))
                    decode(*receiver.recv())  # type: ignore[misc]
            samples["packed"].append((time.perf_counter() - start) / ticks * 1e6)
            start = time.perf_counter()
            for _ in range(ticks):
                for name, payload, _, _ in frames:
                    tx.send(tx_codec.encode(name, payload))
                    rx_codec.decode(rx.recv(timeout=0.0))
            samples["python_can"].append((time.perf_counter() - start) / ticks * 1e6)
    per_frame = statistics.median(samples["packed"]) / len(frames)
    old_per_frame = statistics.median(samples["python_can"]) / len(frames)
    if rx_packed.rejections or rx_codec.rejections:
        raise RuntimeError(f"frames rejected: {rx_packed.rejections} {rx_codec.rejections}")
    return {
        "us_per_frame": per_frame,
        "us_per_tick_12_frames": 12 * per_frame,
        "python_can_us_per_frame": old_per_frame,
    }


def profile_breakdown(duration_s: float) -> dict[str, float]:
    """Share of the profiled run's own time per component (profiling slows every call)."""
    from ssmp_tools.simulation import run_simulation

    cfg = load_config(None, {"sim": {"duration_s": duration_s}})
    profiler = cProfile.Profile()
    profiler.enable()
    run_simulation(cfg)
    profiler.disable()
    stats = pstats.Stats(profiler)
    totals = dict.fromkeys([name for name, _ in COMPONENTS] + ["other"], 0.0)
    for (filename, _, _), (_, _, tottime, _, _) in stats.stats.items():  # type: ignore[attr-defined]
        for name, patterns in COMPONENTS:
            if any(p in filename for p in patterns.split("|")):
                totals[name] += tottime
                break
        else:
            totals["other"] += tottime
    whole = sum(totals.values()) or 1.0
    return {name: value / whole for name, value in totals.items()}


def run(duration_s: float = 100.0, profile_s: float = 5.0) -> dict[str, Any]:
    ideal = plant_step_us("ideal")
    physical = plant_step_us("physical")
    lockstep = lockstep_run(duration_s)
    floor = frame_path_floor_us()
    period = plant_period_us()
    budget_us = 1e6 / 500.0 / TARGET_RTF  # µs of wall time per 2 ms tick at the target
    return {
        "plant_step_us": {"ideal": ideal, "physical": physical},
        "plant_period": period,
        "frame_path_floor": floor,
        "tick_budget_at_target_us": budget_us,
        "lockstep": lockstep,
        "profile_share": profile_breakdown(profile_s),
        "target_real_time_factor": TARGET_RTF,
        "meets_target": lockstep["real_time_factor"] >= TARGET_RTF,
    }


def format_table(result: dict[str, Any]) -> str:
    ls = result["lockstep"]
    lines = [
        "plant step (one 2 ms control period incl. RK4 substeps and truth), median:",
        f"  ideal    {result['plant_step_us']['ideal']:8.1f} µs",
        f"  physical {result['plant_step_us']['physical']:8.1f} µs",
        format_plant_period(result["plant_period"]),
        "",
        f"lockstep circle at 500 Hz, {ls['plant']} plant, firmware in the loop, frames "
        "encoded/decoded for real:",
        f"  {'bus':<10} {'simulated':>9} {'wall':>8} {'µs/tick':>8} {'RTF':>6}",
    ]
    lines.append(
        f"  {ls['interface']:<10} {ls['simulated_s']:8.0f}s {ls['wall_s']:7.2f}s "
        f"{ls['us_per_tick_wall']:8.0f} {ls['real_time_factor']:6.1f}"
    )
    lines.append(
        f"  target RTF >= {result['target_real_time_factor']:g}: "
        f"{'met' if result['meets_target'] else 'NOT met'}"
    )
    floor = result["frame_path_floor"]
    step = result["plant_step_us"]["ideal"]
    lines += [
        "",
        f"budget per 2 ms tick at RTF {result['target_real_time_factor']:g}: "
        f"{result['tick_budget_at_target_us']:.0f} µs; spent before any estimator, controller "
        "or device model runs:",
        f"  frames only (encode + frame channel + decode): {floor['us_per_frame']:.1f} µs/frame "
        f"(python-can lockstep bus + dict codec: {floor['python_can_us_per_frame']:.1f}), "
        f"{floor['us_per_tick_12_frames']:.0f} µs for a tick's 12 frames",
        f"  + one ideal-plant period: {step:.0f} µs  ->  "
        f"{floor['us_per_tick_12_frames'] + step:.0f} µs",
    ]
    lines += [
        "",
        "the lockstep tick split (same run as the RTF above):",
        f"  simulator side (SimulatorNode.handle: commands decoded, plant stepped, devices "
        f"sampled, answers encoded): {ls['simulator_side_us_per_tick']:.0f} µs",
        f"  firmware side (the rest: Sync, decode, M/T, supervisor, controller, commands; "
        f"the run recorder included): {ls['firmware_side_us_per_tick']:.0f} µs",
        f"  -> even with a simulator that cost nothing, RTF <= "
        f"{ls['rtf_bound_with_a_free_simulator']:.1f}",
        f"  in CPU time ({ls['plant']} plant; other jobs' time left out): simulator "
        f"{ls['simulator_side_cpu_us_per_tick']:.0f} µs, firmware "
        f"{ls['firmware_side_cpu_us_per_tick']:.0f} µs per tick, RTF "
        f"{ls['real_time_factor_cpu']:.1f} (targets: 60 µs, 60 µs, 15)",
        f"  not in the figures above: building the firmware and simulator and summarising the "
        f"record, {ls['setup_and_report_s']:.2f} s once per run (whole run: RTF "
        f"{ls['whole_run_real_time_factor_cpu']:.1f} in CPU time)",
    ]
    lines += ["", "where the time goes (share of profiled self time):"]
    for name, share in sorted(result["profile_share"].items(), key=lambda kv: -kv[1]):
        lines.append(f"  {name:<28} {share * 100:5.1f} %")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="bench_plant", description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=100.0, help="simulated seconds")
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument(
        "--stage", choices=("all", "plant"), default="all", help="plant: the plant period only"
    )
    args = parser.parse_args(argv)
    if args.stage == "plant":
        result = {"plant_period": plant_period_us()}
        print(format_plant_period(result["plant_period"]))
    else:
        result = run(args.duration)
        print(format_table(result))
    if args.json is not None:
        args.json.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
