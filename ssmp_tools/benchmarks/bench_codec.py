"""Codec benchmark: encode + decode time per frame on three paths, interleaved in one run.

Paths: ``packed`` (:class:`hal.packed.PackedCodec`: ``(id, bytes)`` frames, struct cells, the
in-process fast path), ``precompiled`` (:class:`hal.codec.Codec`, generated per-frame functions,
``can.Message`` and dicts) and ``cantools`` (``Codec(precompiled=False)``, the reference); with
``--against REV`` a fourth, ``before``: the packed codec of revision ``REV`` (its ``hal/packed.py``,
``hal/frames.py`` and ``hal/e2e.py``, loaded beside this tree's as
:mod:`ssmp_tools.benchmarks.bench_revision` does).
For every DBC frame a sender encodes ``loops`` frames from typical in-range values and a receiver
decodes them (consecutive alive counters, so every frame is accepted); one such run is a sample.
The packed encoders are called as their users call them, with the values as positional
arguments at the call site (a loop compiled per frame arity), not through ``*values``.
Samples of the paths alternate (packed, precompiled, cantools, [before,] packed, …) so that a
change of machine load hits all of them alike; the median over ``repeats`` samples is reported
per frame type, and "overall" is the mean of the per-frame medians (each frame type weighted
equally). Times are the process's CPU time (``time.process_time``); the garbage collector is off
while a sample runs. Target: <= 2 µs per frame encode + decode on the packed path **for every
frame** (``meets_target``; ``worst`` names the slowest frame). ``floor_us`` is the same loops
around an encoder and a decoder that do nothing: the part of each figure that is the benchmark's
own loop (reported, not subtracted).

The in-process bus is timed beside it (``bus``): one frame sent and received through
:class:`hal.lockstep_bus.FrameChannel` (id set) against the python-can ``lockstep`` bus with the
DBC's receive filters (``BusABC.recv`` and its filter loop), interleaved.

Run: ``python -m ssmp_tools.benchmarks.bench_codec [--against REV]`` (or ``ssmp bench codec``).
"""

from __future__ import annotations

import argparse
import gc
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

from hal.codec import Codec
from hal.frames import SignalSpec
from hal.packed import PackedCodec

TARGET_US = 2.0
PATHS = ("packed", "precompiled", "cantools")


def typical_value(signal: SignalSpec) -> int | float:
    """A deterministic in-range value: about 37 % of the way from min to max, on the grid."""
    raw_low, raw_high = signal.raw_range
    raw = raw_low + (raw_high - raw_low) * 37 // 100
    return raw if signal.is_identity else raw * signal.scale + signal.offset


def typical_signals(codec: Codec) -> dict[str, dict[str, int | float]]:
    """Payload values for every frame of ``codec``'s DBC."""
    return {
        frame.name: {
            s.name: typical_value(s) for s in frame.signals if s.name in frame.payload_signals
        }
        for frame in codec.frames
    }


def _sample(
    sender: Codec, receiver: Codec, name: str, signals: dict, loops: int
) -> tuple[float, float]:
    """(encode, decode) seconds for ``loops`` frames of ``name``."""
    encode, decode = sender.encode, receiver.decode
    start = time.process_time()
    messages = [encode(name, signals) for _ in range(loops)]
    middle = time.process_time()
    decoded = [decode(msg) for msg in messages]
    end = time.process_time()
    if any(frame is None for frame in decoded):
        raise RuntimeError(f"benchmark frames of {name} were rejected: {receiver.rejections}")
    return middle - start, end - middle


def _positional_loops(arity: int) -> Callable[..., tuple[list, list]]:
    """``run(encode, decode, values, loops) -> (encoded frames, decoded values)``, timed: the
    encoder called with ``arity`` positional values, as a caller writes it."""
    names = ", ".join(f"a{i}" for i in range(arity))
    source = (
        "def run(encode, decode, values, loops, clock):\n"
        f"    {names}{',' if arity else ''} = values\n"
        "    start = clock()\n"
        f"    frames = [encode({names}) for _ in range(loops)]\n"
        "    middle = clock()\n"
        "    decoded = [decode(data) for _, data in frames]\n"
        "    return middle - start, clock() - middle, decoded\n"
    )
    scope: dict[str, Any] = {}
    exec(compile(source, f"<bench_codec loop of {arity}>", "exec"), scope)  # our own source
    return scope["run"]


def _packed_sample(
    sender: Any, receiver: Any, name: str, values: tuple, loops: int
) -> tuple[float, float]:
    """(encode, decode) seconds for ``loops`` frames of ``name`` on a packed codec."""
    encode = sender.encoder(name)
    decode = receiver.decoder(sender.frame(name).frame_id)
    encoded, decoded_s, decoded = _positional_loops(len(values))(
        encode, decode, values, loops, time.process_time
    )
    if any(frame is None for frame in decoded):
        raise RuntimeError(f"benchmark frames of {name} were rejected: {receiver.rejections}")
    return encoded, decoded_s


def floor_us(arity: int, repeats: int = 9, loops: int = 2000) -> float:
    """CPU µs per frame of the packed sample's loops around a do-nothing encoder and decoder."""
    frame = (0, bytes(8))
    samples = []
    run_loops = _positional_loops(arity)
    for _ in range(repeats):
        encode_s, decode_s, _ = run_loops(
            lambda *_: frame, lambda _: None, (0,) * arity, loops, time.process_time
        )
        samples.append((encode_s + decode_s) * 1e6 / loops)
    return statistics.median(samples)


def earlier_packed(revision: str) -> Any:
    """The ``PackedCodec`` class of ``revision`` (its packed, frames and e2e modules)."""
    from ssmp_tools.benchmarks.bench_revision import load_module

    tag = revision.replace("-", "_").replace("~", "_").replace("^", "_")
    e2e = f"before_{tag}_e2e"
    load_module(revision, "hal/e2e.py", e2e, {})
    frames = f"before_{tag}_frames"
    load_module(revision, "hal/frames.py", frames, {"hal.e2e": e2e})
    packed = load_module(
        revision, "hal/packed.py", f"before_{tag}_packed", {"hal.e2e": e2e, "hal.frames": frames}
    )
    return packed.PackedCodec


def bus_us(repeats: int = 9, loops: int = 2000) -> dict[str, float]:
    """CPU µs per frame sent and received: python-can lockstep bus with the DBC filters (old)
    versus FrameChannel with the same ids (new), interleaved."""
    import can

    from hal.lockstep_bus import FrameChannel

    codec = Codec.default()
    filters = codec.can_filters()
    ids = {f["can_id"] for f in filters}
    frame_id, data = 0x30, bytes(8)
    message = can.Message(arbitration_id=frame_id, is_extended_id=False, data=data)
    samples: dict[str, list[float]] = {"old": [], "new": []}
    channel = FrameChannel("bench")
    sender, receiver = channel.connect(), channel.connect(ids)
    name = f"bench-codec-{id(channel)}"
    with (
        can.Bus(interface="lockstep", channel=name) as tx,
        can.Bus(interface="lockstep", channel=name, can_filters=filters) as rx,
    ):
        was_enabled = gc.isenabled()
        gc.disable()
        try:
            for _ in range(repeats):
                start = time.process_time()
                for _ in range(loops):
                    tx.send(message)
                    rx.recv(0.0)
                samples["old"].append((time.process_time() - start) / loops * 1e6)
                send, recv, frame = sender.send, receiver.recv, (frame_id, data)
                start = time.process_time()
                for _ in range(loops):
                    send(frame)
                    recv()
                samples["new"].append((time.process_time() - start) / loops * 1e6)
        finally:
            if was_enabled:
                gc.enable()
    old, new = statistics.median(samples["old"]), statistics.median(samples["new"])
    return {"old_us": old, "new_us": new, "ratio": old / new, "filters": len(filters)}


def run(repeats: int = 9, loops: int = 2000, against: str | None = None) -> dict:
    """Measure the codec paths; returns µs per frame (median of ``repeats`` samples).

    Result keys: ``unit``, ``repeats``, ``loops``, ``target_us``, ``frames`` (per frame type:
    ``{path}_encode_us``, ``{path}_decode_us``, ``{path}_us`` for each path, ``ratio`` =
    precompiled / packed, ``cantools_ratio`` = cantools / packed, ``before_ratio`` = before /
    packed with ``against``), ``overall`` (same keys, mean over frame types), ``worst``
    (``(frame, packed µs)`` of the slowest frame), ``meets_target`` (every frame's packed
    encode + decode <= ``target_us``), ``floor_us``, ``against`` and ``bus``.
    """
    if repeats < 1 or loops < 1:
        raise ValueError(f"repeats and loops must be >= 1, got {repeats}, {loops}")
    frames: dict[str, dict[str, float]] = {}
    values = typical_signals(Codec.default())
    codecs = {  # (sender, receiver) per Codec path
        path: (
            Codec.default(precompiled=path == "precompiled"),
            Codec.default(precompiled=path == "precompiled"),
        )
        for path in ("precompiled", "cantools")
    }
    packed: dict[str, tuple[Any, Any]] = {"packed": (PackedCodec.default(), PackedCodec.default())}
    if against is not None:
        before = earlier_packed(against)
        packed["before"] = (before.default(), before.default())
    paths = (*PATHS, *(["before"] if against is not None else []))
    for spec in Codec.default().frames:
        name, signals = spec.name, values[spec.name]
        positional = tuple(signals[s] for s in spec.payload_signals)
        samples: dict[str, tuple[list[float], list[float]]] = {p: ([], []) for p in paths}
        was_enabled = gc.isenabled()
        gc.disable()
        try:
            for _ in range(repeats):
                for path in paths:
                    if path in packed:
                        e, d = _packed_sample(*packed[path], name, positional, loops)
                    else:
                        e, d = _sample(*codecs[path], name, signals, loops)
                    samples[path][0].append(e * 1e6 / loops)
                    samples[path][1].append(d * 1e6 / loops)
        finally:
            if was_enabled:
                gc.enable()
        row = frames.setdefault(name, {})
        for path, (enc, dec) in samples.items():
            row[f"{path}_encode_us"] = statistics.median(enc)
            row[f"{path}_decode_us"] = statistics.median(dec)
            row[f"{path}_us"] = statistics.median(e + d for e, d in zip(enc, dec, strict=True))
    for row in frames.values():
        _ratios(row)
    keys = [k for k in next(iter(frames.values())) if not k.endswith("ratio")]
    overall = {k: statistics.fmean(row[k] for row in frames.values()) for k in keys}
    _ratios(overall)
    worst = max(frames, key=lambda name: frames[name]["packed_us"])
    arity = max(len(spec.payload_signals) for spec in Codec.default().frames)
    return {
        "unit": "us",
        "repeats": repeats,
        "loops": loops,
        "target_us": TARGET_US,
        "frames": frames,
        "overall": overall,
        "worst": (worst, frames[worst]["packed_us"]),
        "meets_target": all(row["packed_us"] <= TARGET_US for row in frames.values()),
        "floor_us": floor_us(arity, repeats, loops),
        "against": against,
        "bus": bus_us(repeats, loops),
    }


def _ratios(row: dict[str, float]) -> None:
    row["ratio"] = row["precompiled_us"] / row["packed_us"]
    row["cantools_ratio"] = row["cantools_us"] / row["packed_us"]
    if "before_us" in row:
        row["before_ratio"] = row["before_us"] / row["packed_us"]


def format_table(result: dict) -> str:
    """The result of :func:`run` as a fixed-width text table."""
    before = result["against"] is not None
    header = (
        f"{'frame':<20} {'new enc':>8} {'new dec':>8} {'new tot':>8} "
        f"{'old enc':>8} {'old dec':>8} {'old tot':>8} {'ratio':>6} {'ct tot':>8} {'ct/new':>6}"
        + (f" {'before':>8} {'bef/new':>7}" if before else "")
    )
    lines = [
        f"codec encode+decode, µs per frame (median of {result['repeats']} x "
        f"{result['loops']} frames, paths interleaved); new = packed (id, bytes), "
        "old = precompiled Codec (can.Message), ct = cantools"
        + (f", before = packed codec of {result['against']}" if before else ""),
        header,
        "-" * len(header),
    ]
    rows = [*result["frames"].items(), ("overall (mean)", result["overall"])]
    for name, row in rows:
        lines.append(
            f"{name:<20} {row['packed_encode_us']:8.2f} {row['packed_decode_us']:8.2f} "
            f"{row['packed_us']:8.2f} {row['precompiled_encode_us']:8.2f} "
            f"{row['precompiled_decode_us']:8.2f} {row['precompiled_us']:8.2f} "
            f"{row['ratio']:6.2f} {row['cantools_us']:8.2f} {row['cantools_ratio']:6.1f}"
            + (f" {row['before_us']:8.2f} {row['before_ratio']:7.2f}" if before else "")
        )
    bus = result["bus"]
    lines.append(
        f"in-process bus, send + receive, µs per frame: old (python-can lockstep, "
        f"{bus['filters']} filters) {bus['old_us']:.2f}, new (FrameChannel) {bus['new_us']:.2f}, "
        f"ratio {bus['ratio']:.1f}"
    )
    lines.append(
        f"benchmark loop alone (do-nothing encoder and decoder): {result['floor_us']:.2f} µs "
        "per frame, included in every figure above"
    )
    worst, worst_us = result["worst"]
    verdict = "meets" if result["meets_target"] else "MISSES"
    overall = result["overall"]["packed_us"]
    lines.append(
        f"packed: slowest frame {worst} {worst_us:.2f} µs, overall {overall:.2f} µs: "
        f"{verdict} the target of {result['target_us']:.1f} µs for every frame"
    )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Print the benchmark table; exit status 0 (the target is reported, not enforced)."""
    parser = argparse.ArgumentParser(prog="bench_codec", description=__doc__.splitlines()[0])
    parser.add_argument("--against", metavar="REV", help="also time the packed codec of REV")
    parser.add_argument("--repeats", type=int, default=9)
    parser.add_argument("--loops", type=int, default=2000)
    args = parser.parse_args(argv)
    from ssmp_tools.benchmarks.bench_revision import RevisionUnavailable

    try:
        result = run(args.repeats, args.loops, args.against)
    except (ValueError, RevisionUnavailable) as exc:
        parser.error(" ".join(str(exc).split()))
    print(format_table(result))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
