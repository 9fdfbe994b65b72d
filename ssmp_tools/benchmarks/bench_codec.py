"""Codec benchmark: encode + decode time per frame, precompiled path versus cantools' path.

For every DBC frame a sender codec encodes ``loops`` frames from typical in-range values and a
receiver codec decodes them (consecutive alive counters, so every frame is accepted); one such
run is a sample, the median over ``repeats`` samples is reported per frame type, and "overall" is
the mean of the per-frame medians (each frame type weighted equally). Times are the process's
CPU time (``time.process_time``), so other load on the machine inflates them less than wall time
would; the garbage collector is off while a sample runs. Target: <= 5 µs per frame encode +
decode on the precompiled path.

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

TARGET_US = 5.0
PATHS = ("precompiled", "cantools")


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


def run(repeats: int = 9, loops: int = 2000) -> dict:
    """Measure both codec paths; returns µs per frame (median of ``repeats`` samples).

    Result keys: ``unit``, ``repeats``, ``loops``, ``target_us``, ``frames`` (per frame type:
    ``{path}_encode_us``, ``{path}_decode_us``, ``{path}_us`` for both paths, ``ratio`` =
    cantools / precompiled), ``overall`` (same keys, mean over frame types) and
    ``meets_target`` (overall precompiled encode + decode <= ``target_us``).
    """
    if repeats < 1 or loops < 1:
        raise ValueError(f"repeats and loops must be >= 1, got {repeats}, {loops}")
    frames: dict[str, dict[str, float]] = {}
    values = typical_signals(Codec.default())
    for path in PATHS:
        sender = Codec.default(precompiled=path == "precompiled")
        receiver = Codec.default(precompiled=path == "precompiled")
        for name, signals in values.items():
            enc, dec = [], []
            was_enabled = gc.isenabled()
            gc.disable()
            try:
                for _ in range(repeats):
                    e, d = _sample(sender, receiver, name, signals, loops)
                    enc.append(e * 1e6 / loops)
                    dec.append(d * 1e6 / loops)
            finally:
                if was_enabled:
                    gc.enable()
            row = frames.setdefault(name, {})
            row[f"{path}_encode_us"] = statistics.median(enc)
            row[f"{path}_decode_us"] = statistics.median(dec)
            row[f"{path}_us"] = statistics.median(e + d for e, d in zip(enc, dec, strict=True))
    for row in frames.values():
        row["ratio"] = row["cantools_us"] / row["precompiled_us"]
    keys = [k for k in next(iter(frames.values())) if k != "ratio"]
    overall = {k: statistics.fmean(row[k] for row in frames.values()) for k in keys}
    overall["ratio"] = overall["cantools_us"] / overall["precompiled_us"]
    return {
        "unit": "us",
        "repeats": repeats,
        "loops": loops,
        "target_us": TARGET_US,
        "frames": frames,
        "overall": overall,
        "meets_target": overall["precompiled_us"] <= TARGET_US,
    }


def format_table(result: dict) -> str:
    """The result of :func:`run` as a fixed-width text table."""
    header = (
        f"{'frame':<20} {'pre enc':>8} {'pre dec':>8} {'pre tot':>8} "
        f"{'ct enc':>8} {'ct dec':>8} {'ct tot':>8} {'ratio':>6}"
    )
    lines = [
        f"codec encode+decode, µs per frame (median of {result['repeats']} x "
        f"{result['loops']} frames); pre = precompiled, ct = cantools",
        header,
        "-" * len(header),
    ]
    rows = [*result["frames"].items(), ("overall (mean)", result["overall"])]
    for name, row in rows:
        lines.append(
            f"{name:<20} {row['precompiled_encode_us']:8.2f} {row['precompiled_decode_us']:8.2f} "
            f"{row['precompiled_us']:8.2f} {row['cantools_encode_us']:8.2f} "
            f"{row['cantools_decode_us']:8.2f} {row['cantools_us']:8.2f} {row['ratio']:6.1f}"
        )
    verdict = "meets" if result["meets_target"] else "MISSES"
    lines.append(
        f"precompiled overall {result['overall']['precompiled_us']:.2f} µs: {verdict} the "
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
