"""Markdown tables of DBC frames, as docs/can-protocol.md and docs/commands.md show them.

``python -m hal.dbc_markdown [FRAME ...]`` prints, for each named frame (default: all), a section
with its id, name, DBC comment and the signal table: bits, type, scale, offset, range, unit and
meaning (the signal comment plus its value table). ``--frame-table`` prints the frame overview
table instead. Both read ``config/ssmp.dbc``; the docs' tests compare the docs with this output.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable, Sequence

from hal.frames import DEFAULT_DBC_PATH, FrameSpec, SignalSpec, load_catalog

SCHEDULES = {
    "ControlCycle": "once per control cycle",
    "OnSync": "on every Sync",
    "Cyclic": "cyclic",
    "EventAndCyclic": "on change + cyclic",
}
SIGNAL_HEADER = (
    "| signal | bits | type | scale | offset | range | unit | meaning |\n"
    "|---|---|---|---|---|---|---|---|"
)
FRAME_HEADER = (
    "| id | frame | sender | receivers | schedule | GenMsgCycleTime |\n|---|---|---|---|---|---|"
)


def _number(value: float) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def signal_row(signal: SignalSpec) -> str:
    """One Markdown table row describing ``signal`` (bits are little-endian payload positions)."""
    last = signal.start + signal.length - 1
    bits = str(signal.start) if signal.length == 1 else f"{signal.start}..{last}"
    kind = f"{'int' if signal.is_signed else 'uint'}{signal.length}"
    meaning = signal.comment
    if signal.choices:
        values = ", ".join(f"{raw} = {name}" for raw, name in sorted(signal.choices.items()))
        meaning = f"{meaning} Values: {values}."
    return (
        f"| {signal.name} | {bits} | {kind} | {_number(signal.scale)} | "
        f"{_number(signal.offset)} | {_number(signal.minimum)} .. {_number(signal.maximum)} | "
        f"{signal.unit} | {meaning} |"
    )


def frame_section(frame: FrameSpec) -> str:
    """Heading, DBC comment and signal table of one frame."""
    rows = "\n".join(signal_row(s) for s in frame.signals)
    return f"### 0x{frame.frame_id:03X} {frame.name}\n\n{frame.comment}\n\n{SIGNAL_HEADER}\n{rows}"


def frame_table(frames: Iterable[FrameSpec]) -> str:
    """The overview table: id, name, sender, receivers, schedule and cycle time of each frame."""
    rows = [
        f"| 0x{f.frame_id:03X} | {f.name} | {', '.join(f.senders)} | {', '.join(f.receivers)} "
        f"| {SCHEDULES[f.tx_mode]} | {f.cycle_time_ms} ms |"
        for f in frames
    ]
    return "\n".join([FRAME_HEADER, *rows])


def main(argv: Sequence[str] | None = None) -> int:
    """Print the sections of the frames named in ``argv`` (all frames if none)."""
    args = list(sys.argv[1:] if argv is None else argv)
    frames = {f.name: f for f in load_catalog(DEFAULT_DBC_PATH).frames}
    if args == ["--frame-table"]:
        print(frame_table(frames.values()))
        return 0
    unknown = [name for name in args if name not in frames]
    if unknown:
        print(f"error: unknown frame {unknown[0]!r} (known: {', '.join(frames)})", file=sys.stderr)
        return 2
    print("\n\n".join(frame_section(frames[name]) for name in args or frames))
    return 0


if __name__ == "__main__":
    sys.exit(main())
