"""CAN bus load of the SSMP frame set, computed from the DBC (``python -m hal.busload``).

Bit counts of a classical CAN 2.0A data frame (11-bit id) with ``n`` payload bytes:

- nominal (no stuff bits): SOF 1 + id 11 + RTR 1 + IDE 1 + r0 1 + DLC 4 + data 8n + CRC 15 +
  CRC delimiter 1 + ACK slot 1 + ACK delimiter 1 + EOF 7 + intermission (IFS) 3 = 47 + 8n bits;
- worst case: plus the stuff-bit bound floor((34 + 8n - 1) / 4) over the 34 + 8n stuffable bits
  (SOF through CRC), the standard bound of Tindell/Davis et al.; 135 bits for n = 8.

Frame rates come from the DBC: frames whose ``SsmpTxMode`` is ControlCycle or OnSync are sent once
per control cycle, Cyclic and EventAndCyclic frames every ``GenMsgCycleTime`` ms (events of an
EventAndCyclic frame, e.g. an E-stop press, are rare and not counted).
"""

from __future__ import annotations

import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from hal.frames import DEFAULT_DBC_PATH, FrameSpec, load_catalog

CLASSICAL_OVERHEAD_BITS = 47  # 11-bit id data frame, including the 3-bit intermission
STUFFABLE_OVERHEAD_BITS = 34  # SOF, id, RTR, IDE, r0, DLC, CRC sequence
PER_CYCLE_MODES = ("ControlCycle", "OnSync")
DEFAULT_RATES_HZ = (100.0, 500.0, 1000.0)


def nominal_frame_bits(payload_bytes: int) -> int:
    """Bits on the wire of an 11-bit-id data frame without stuff bits (IFS included)."""
    _check_payload(payload_bytes)
    return CLASSICAL_OVERHEAD_BITS + 8 * payload_bytes


def worst_case_stuff_bits(payload_bytes: int) -> int:
    """Upper bound on stuff bits of an 11-bit-id data frame: floor((34 + 8n - 1) / 4)."""
    _check_payload(payload_bytes)
    return (STUFFABLE_OVERHEAD_BITS + 8 * payload_bytes - 1) // 4


def worst_case_frame_bits(payload_bytes: int) -> int:
    """Bits on the wire of an 11-bit-id data frame with the maximum number of stuff bits."""
    return nominal_frame_bits(payload_bytes) + worst_case_stuff_bits(payload_bytes)


def _check_payload(payload_bytes: int) -> None:
    if not 0 <= payload_bytes <= 8:
        raise ValueError(f"classical CAN payload is 0..8 bytes, got {payload_bytes}")


def frame_rate_hz(frame: FrameSpec, control_rate_hz: float) -> float:
    """How many times per second ``frame`` is sent at ``control_rate_hz``."""
    if frame.tx_mode in PER_CYCLE_MODES:
        return control_rate_hz
    if not frame.cycle_time_ms:
        raise ValueError(f"frame {frame.name}: {frame.tx_mode} without a GenMsgCycleTime")
    return 1000.0 / frame.cycle_time_ms


@dataclass(frozen=True)
class BusLoad:
    """Bus load of the frame set at one control rate."""

    control_rate_hz: float
    bitrate: int  # bit/s
    frames_per_cycle: int  # ControlCycle + OnSync frames
    frames_per_s: float
    nominal_bits_per_s: float
    worst_bits_per_s: float

    @property
    def nominal_load(self) -> float:
        """Fraction of the bit rate used without stuff bits."""
        return self.nominal_bits_per_s / self.bitrate

    @property
    def worst_load(self) -> float:
        """Fraction of the bit rate used with worst-case stuffing of every frame."""
        return self.worst_bits_per_s / self.bitrate


def bus_load(frames: Iterable[FrameSpec], control_rate_hz: float, bitrate: int) -> BusLoad:
    """Load of ``frames`` on a ``bitrate`` bit/s bus at ``control_rate_hz``."""
    if not control_rate_hz > 0 or not bitrate > 0:
        raise ValueError(f"rate and bitrate must be positive, got {control_rate_hz}, {bitrate}")
    per_cycle = 0
    frames_per_s = nominal = worst = 0.0
    for frame in frames:
        rate = frame_rate_hz(frame, control_rate_hz)
        per_cycle += frame.tx_mode in PER_CYCLE_MODES
        frames_per_s += rate
        nominal += rate * nominal_frame_bits(8)
        worst += rate * worst_case_frame_bits(8)
    return BusLoad(control_rate_hz, bitrate, per_cycle, frames_per_s, nominal, worst)


def max_control_rate_hz(
    frames: Iterable[FrameSpec], bitrate: int, utilisation: float = 1.0, worst_case: bool = True
) -> float:
    """Highest control rate whose load stays within ``utilisation`` of the bit rate."""
    if not 0 < utilisation <= 1:
        raise ValueError(f"utilisation must be in (0, 1], got {utilisation}")
    bits = worst_case_frame_bits(8) if worst_case else nominal_frame_bits(8)
    frames = list(frames)
    per_cycle = sum(f.tx_mode in PER_CYCLE_MODES for f in frames)
    fixed = sum(frame_rate_hz(f, 1.0) for f in frames if f.tx_mode not in PER_CYCLE_MODES)
    if per_cycle == 0:
        raise ValueError("no frame is sent per control cycle")
    return (utilisation * bitrate / bits - fixed) / per_cycle


def load_table(
    dbc_path: str | Path | None = None,
    rates_hz: Sequence[float] = DEFAULT_RATES_HZ,
    bitrate: int | None = None,
) -> list[BusLoad]:
    """Bus load of the DBC's frames at each control rate (bit rate: the DBC's Baudrate)."""
    catalog = load_catalog(DEFAULT_DBC_PATH if dbc_path is None else dbc_path)
    rate = catalog.bitrate if bitrate is None else bitrate
    return [bus_load(catalog.frames, hz, rate) for hz in rates_hz]


def format_markdown(rows: Sequence[BusLoad]) -> str:
    """The load table as Markdown (the table in docs/can-protocol.md)."""
    lines = [
        f"Frame bits (11-bit id, 8 data bytes): {nominal_frame_bits(8)} nominal, "
        f"{worst_case_frame_bits(8)} with worst-case stuffing.",
        "",
        "| control rate | frames/cycle | frames/s | bit/s nominal | load nominal "
        "| bit/s worst case | load worst case |",
        "|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for row in rows:
        lines.append(
            f"| {row.control_rate_hz:g} Hz | {row.frames_per_cycle} | {row.frames_per_s:,.0f} "
            f"| {row.nominal_bits_per_s:,.0f} | {100 * row.nominal_load:.1f} % "
            f"| {row.worst_bits_per_s:,.0f} | {100 * row.worst_load:.1f} % |"
        )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Print the load table for the control rates given as arguments (default 100 500 1000)."""
    args = list(sys.argv[1:] if argv is None else argv)
    try:
        rates = [float(a) for a in args] if args else list(DEFAULT_RATES_HZ)
        rows = load_table(rates_hz=rates)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    bitrate = rows[0].bitrate
    print(f"SSMP bus load at {bitrate / 1e6:g} Mbit/s (from config/ssmp.dbc)\n")
    print(format_markdown(rows))
    frames = load_catalog(DEFAULT_DBC_PATH).frames
    print()
    for utilisation in (1.0, 0.7):
        limit = max_control_rate_hz(frames, bitrate, utilisation)
        print(
            f"Highest control rate with worst-case load <= {100 * utilisation:.0f} %: "
            f"{limit:.0f} Hz"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
