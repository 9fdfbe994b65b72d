"""The firmware's receive pass of an earlier revision against this tree's, in one process.

A short lockstep run (physical plant, 500 Hz) records, before every ``FirmwareIO.receive``,
the tick's ``now`` and the frames it reads (4 s: 2002 ticks, 16 016 frames). Each side then
replays them into a fresh ``FirmwareIO`` per pass — ``begin_cycle(now)``, the frames queued,
``receive(now)``, and in the second figure ``measurement(now)`` and ``health(now, 0, False)``
too — with the garbage collector off; the two sides alternate pass by pass (ABBA), each pass
timed in CPU time (``time.process_time``, so another job taking the CPU is not counted). The
figures are µs per tick: median and best of each side and the median of the pairs' ratios.
Both sides must end with the same ``Health`` and ``Measurement`` and every frame accepted.

The revision's ``hal/packed_source.py``, ``hal/packed.py``, ``firmware_py/estimation/mt.py``,
``firmware_py/estimation/encoder_port.py``, ``hal/drivers/native.py`` and
``firmware_py/runtime/io.py`` are loaded beside this tree's
(:func:`ssmp_tools.benchmarks.bench_revision.load_module`); the rest (supervisor, safety, the
settings) is this tree's for both. Run: ``python -m ssmp_tools.benchmarks.bench_receive REV
[--pairs N]`` inside the repository (REV: a revision with that module layout, e.g. ``fc5c5ad``).
"""

from __future__ import annotations

import argparse
import gc
import statistics
import sys
import time
import types
from collections.abc import Callable, Sequence
from typing import Any

from ssmp_tools.benchmarks.bench_revision import load_module

Tick = tuple[float, list[tuple[int, bytes]]]


class ReplayPort:
    """A frame port that hands over the frames queued for the tick and sends nowhere."""

    bus = None
    timestamp = 0.0

    def __init__(self) -> None:
        self.queue: list[tuple[int, bytes]] = []

    def take(self, limit: int, timeout: float) -> list[tuple[int, bytes]]:
        queued, self.queue = self.queue[:limit], self.queue[limit:]
        return queued

    def unread(self, frames: list[tuple[int, bytes]]) -> None:
        self.queue[:0] = frames

    def recv(self, timeout: float) -> None:
        return None

    def send(self, frame: tuple[int, bytes]) -> None:
        return None


def record(duration_s: float = 4.0) -> list[Tick]:
    """``(now, frames)`` of every ``receive`` of a lockstep run of ``duration_s`` (s)."""
    from firmware_py.runtime.io import FirmwareIO
    from hal.frame_port import ChannelPort
    from ssmp_tools.benchmarks.bench_plant import lockstep_run

    ticks: list[Tick] = []
    receive, take = FirmwareIO.receive, ChannelPort.take

    def recording_receive(io: FirmwareIO, now: float, *args: Any, **kwargs: Any) -> int:
        ticks.append((now, []))
        return receive(io, now, *args, **kwargs)

    def recording_take(port: ChannelPort, limit: int, timeout: float) -> list[Any]:
        batch = take(port, limit, timeout)
        if ticks:
            ticks[-1][1].extend(batch)
        return batch

    FirmwareIO.receive, ChannelPort.take = recording_receive, recording_take  # type: ignore[method-assign]
    try:
        lockstep_run(duration_s)
    finally:
        FirmwareIO.receive, ChannelPort.take = receive, take  # type: ignore[method-assign]
    return ticks


def builders(revision: str) -> dict[str, Callable[[ReplayPort], Any]]:
    """``{"old": ..., "new": ...}``: each builds a ``FirmwareIO`` on a port (module doc)."""
    import firmware_py.estimation as estimation
    from firmware_py.runtime.firmware import firmware_io
    from firmware_py.runtime.tick_safety import tick_safety
    from hal.clock import SimClock
    from hal.packed import PackedCodec
    from ssmp_tools.settings import load_config, settings_of

    load_module(revision, "hal/packed_source.py", "old_packed_source", {})
    packed = load_module(
        revision, "hal/packed.py", "old_packed", {"hal.packed_source": "old_packed_source"}
    )
    mt = load_module(revision, "firmware_py/estimation/mt.py", "old_mt", {})
    old_estimation = types.ModuleType("old_estimation")
    old_estimation.__dict__.update(estimation.__dict__)
    old_estimation.MTEstimator = mt.MTEstimator  # type: ignore[attr-defined]
    sys.modules["old_estimation"] = old_estimation
    rename = {"firmware_py.estimation": "old_estimation"}
    load_module(revision, "firmware_py/estimation/encoder_port.py", "old_encoder_port", rename)
    native = load_module(
        revision, "hal/drivers/native.py", "old_native", {"hal.packed": "old_packed"}
    )
    rename = {"firmware_py.estimation.encoder_port": "old_encoder_port", "hal.packed": "old_packed"}
    io = load_module(revision, "firmware_py/runtime/io.py", "old_io", rename)
    cfg = load_config(None, {"sim": {"plant": "physical"}})
    settings = settings_of(cfg)

    def old(port: ReplayPort) -> Any:
        codec = packed.PackedCodec.default()
        drivers = native.build_drivers(
            settings.drivers,
            port,
            codec,
            torque_limit_nm=settings.platform.torque_limit,
            command_timeout_s=settings.drivers.command_timeout_s,
        )
        safety = tick_safety(settings, codec.frames, drivers.sent_ids)
        estimator = settings.estimator
        return io.FirmwareIO(port, codec, estimator, drivers, safety=safety, clock=SimClock())

    def new(port: ReplayPort) -> Any:
        return firmware_io(cfg, port, PackedCodec.default(), clock=SimClock())

    return {"old": old, "new": new}


def replay(build: Callable[[ReplayPort], Any], ticks: list[Tick], whole: bool) -> tuple[Any, ...]:
    """(CPU µs per tick, last health, last measurement) of one pass (module doc)."""
    port = ReplayPort()
    io = build(port)
    receive, measurement, health = io.receive, io.measurement, io.health
    start = time.process_time()
    for now, frames in ticks:
        io.begin_cycle(now)
        port.queue = list(frames)
        receive(now)
        if whole:
            measurement(now)
            health(now, 0, False)
    spent = (time.process_time() - start) / len(ticks) * 1e6
    if sum(io.codec.rejections.values()) or io.frames_in != sum(len(f) for _, f in ticks):
        raise RuntimeError("the replay's frames were not all accepted")
    last = ticks[-1][0]
    return spent, io.health(last, 0, False), io.measurement(last)


def compare(revision: str, pairs: int, ticks: list[Tick]) -> dict[str, dict[str, float]]:
    """The figures of the module doc, for ``receive`` and ``receive + measurement + health``."""
    build = builders(revision)
    figures = {}
    gc.disable()
    try:
        for name, whole in (("receive", False), ("receive + measurement + health", True)):
            spent: dict[str, list[float]] = {"old": [], "new": []}
            for index in range(pairs):
                order = ("old", "new") if index % 2 == 0 else ("new", "old")
                results = {side: replay(build[side], ticks, whole) for side in order}
                old, new = results["old"], results["new"]
                same_measurement = old[2].pose == new[2].pose and tuple(
                    old[2].body_velocity
                ) == tuple(new[2].body_velocity)
                if old[1] != new[1] or not same_measurement:
                    raise RuntimeError(f"{revision} and this tree disagree on the replay")
                for side in order:
                    spent[side].append(results[side][0])
            ratios = [new / old for old, new in zip(spent["old"], spent["new"], strict=True)]
            figures[name] = {
                "old_median_us": statistics.median(spent["old"]),
                "old_best_us": min(spent["old"]),
                "new_median_us": statistics.median(spent["new"]),
                "new_best_us": min(spent["new"]),
                "median_ratio": statistics.median(ratios),
            }
    finally:
        gc.enable()
    return figures


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("revision", help="the earlier revision, e.g. fc5c5ad")
    parser.add_argument("--pairs", type=int, default=12, help="alternated passes per side")
    args = parser.parse_args(argv)
    if args.pairs < 1:
        parser.error(f"--pairs must be at least 1, got {args.pairs}")
    for name, figure in compare(args.revision, args.pairs, record()).items():
        print(f"{name}: " + ", ".join(f"{key} {value:.3f}" for key, value in figure.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
