"""Codec benchmark: encode + decode time per frame on three paths, interleaved in one run.

Paths: ``packed`` (:class:`hal.packed.PackedCodec`: ``(id, bytes)`` frames, struct cells, the
in-process fast path), ``precompiled`` (:class:`hal.codec.Codec`, generated per-frame functions,
``can.Message`` and dicts) and ``cantools`` (``Codec(precompiled=False)``, the reference).
For every DBC frame a sender encodes ``loops`` frames from typical in-range values and a receiver
decodes them (consecutive alive counters, so every frame is accepted); one such run is a sample.
Samples of the three paths alternate (packed, precompiled, cantools, packed, …) so that a change
of machine load hits all of them alike; the median over ``repeats`` samples is reported per
frame type, and "overall" is the mean of the per-frame medians (each frame type weighted
equally). Times are the process's CPU time (``time.process_time``); the garbage collector is off
while a sample runs. Target: <= 2 µs per frame encode + decode on the packed path.

The in-process bus is timed beside it (``bus``): one frame sent and received through
:class:`hal.lockstep_bus.FrameChannel` (id set) against the python-can ``lockstep`` bus with the
DBC's receive filters (``BusABC.recv`` and its filter loop), interleaved.

Run: ``python -m ssmp_tools.benchmarks.bench_codec`` (or ``ssmp bench codec``).
"""

from __future__ import annotations

import gc
import statistics
import sys
import time
from collections.abc import Sequence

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


def _packed_sample(
    sender: PackedCodec, receiver: PackedCodec, name: str, values: tuple, loops: int
) -> tuple[float, float]:
    """(encode, decode) seconds for ``loops`` frames of ``name`` on the packed path."""
    encode = sender.encoder(name)
    decode = receiver.decoder(sender.frame(name).frame_id)
    start = time.process_time()
    frames = [encode(*values) for _ in range(loops)]
    middle = time.process_time()
    decoded = [decode(data) for _, data in frames]
    end = time.process_time()
    if any(frame is None for frame in decoded):
        raise RuntimeError(f"benchmark frames of {name} were rejected: {receiver.rejections}")
    return middle - start, end - middle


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


def run(repeats: int = 9, loops: int = 2000) -> dict:
    """Measure the three codec paths; returns µs per frame (median of ``repeats`` samples).

    Result keys: ``unit``, ``repeats``, ``loops``, ``target_us``, ``frames`` (per frame type:
    ``{path}_encode_us``, ``{path}_decode_us``, ``{path}_us`` for each path, ``ratio`` =
    precompiled / packed, ``cantools_ratio`` = cantools / packed), ``overall`` (same keys, mean
    over frame types) and ``meets_target`` (overall packed encode + decode <= ``target_us``).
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
    packed = PackedCodec.default(), PackedCodec.default()
    for spec in Codec.default().frames:
        name, signals = spec.name, values[spec.name]
        positional = tuple(signals[s] for s in spec.payload_signals)
        samples: dict[str, tuple[list[float], list[float]]] = {p: ([], []) for p in PATHS}
        was_enabled = gc.isenabled()
        gc.disable()
        try:
            for _ in range(repeats):
                for path in PATHS:
                    if path == "packed":
                        e, d = _packed_sample(*packed, name, positional, loops)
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
        row["ratio"] = row["precompiled_us"] / row["packed_us"]
        row["cantools_ratio"] = row["cantools_us"] / row["packed_us"]
    keys = [k for k in next(iter(frames.values())) if not k.endswith("ratio")]
    overall = {k: statistics.fmean(row[k] for row in frames.values()) for k in keys}
    overall["ratio"] = overall["precompiled_us"] / overall["packed_us"]
    overall["cantools_ratio"] = overall["cantools_us"] / overall["packed_us"]
    return {
        "unit": "us",
        "repeats": repeats,
        "loops": loops,
        "target_us": TARGET_US,
        "frames": frames,
        "overall": overall,
        "meets_target": overall["packed_us"] <= TARGET_US,
        "bus": bus_us(repeats, loops),
    }


def format_table(result: dict) -> str:
    """The result of :func:`run` as a fixed-width text table."""
    header = (
        f"{'frame':<20} {'new enc':>8} {'new dec':>8} {'new tot':>8} "
        f"{'old enc':>8} {'old dec':>8} {'old tot':>8} {'ratio':>6} {'ct tot':>8} {'ct/new':>6}"
    )
    lines = [
        f"codec encode+decode, µs per frame (median of {result['repeats']} x "
        f"{result['loops']} frames, paths interleaved); new = packed (id, bytes), "
        "old = precompiled Codec (can.Message), ct = cantools",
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
        )
    bus = result["bus"]
    lines.append(
        f"in-process bus, send + receive, µs per frame: old (python-can lockstep, "
        f"{bus['filters']} filters) {bus['old_us']:.2f}, new (FrameChannel) {bus['new_us']:.2f}, "
        f"ratio {bus['ratio']:.1f}"
    )
    verdict = "meets" if result["meets_target"] else "MISSES"
    lines.append(
        f"packed overall {result['overall']['packed_us']:.2f} µs: {verdict} the "
        f"target of {result['target_us']:.1f} µs per frame"
    )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Print the benchmark table; exit status 0 (the target is reported, not enforced)."""
    del argv  # no options
    print(format_table(run()))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
