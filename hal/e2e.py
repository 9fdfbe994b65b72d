"""End-to-end protection of SSMP frames, in the manner of AUTOSAR E2E profile 1.

Every frame carries, in byte 0, a CRC-8/SAE-J1850 (polynomial 0x1D, initial value 0xFF, final
XOR 0xFF; check value of ``b"123456789"`` is 0x4B) computed over the 2-byte Data ID (the 11-bit
frame id, low byte first) followed by payload bytes 1..7, and in the low nibble of byte 1 an
alive counter that counts 0..14 and wraps 14 -> 0 (15 is never sent, as in profile 1).

A receiver compares each counter with the last accepted one: +1 is OK; +2 .. +(max_lost+1) is
OK_LOST (accepted, with the number of lost frames); 0 is REPEATED; anything larger is SKIPPED.
"""

from __future__ import annotations

import enum
import functools
from collections.abc import Iterable
from dataclasses import dataclass

CRC8_POLY = 0x1D
CRC8_INIT = 0xFF
CRC8_XOROUT = 0xFF
CRC8_CHECK = 0x4B  # CRC of b"123456789"

ALIVE_COUNTER_MODULUS = 15  # counter values 0..14
ALIVE_COUNTER_MAX = ALIVE_COUNTER_MODULUS - 1
DEFAULT_MAX_LOST = 2  # frames that may be lost between two accepted ones


def _build_table(poly: int) -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


CRC8_TABLE: tuple[int, ...] = _build_table(CRC8_POLY)


@functools.cache
def crc8_pair_table() -> tuple[int, ...]:
    """The CRC register after two bytes at once: entry ``register ^ (a | b << 8)`` is the register
    after byte ``a`` then byte ``b``, for any register value 0..255.

    A register is one byte, so XOR-ing it into the 16-bit word ``a | b << 8`` changes only the
    low byte: ``table[register ^ word] == CRC8_TABLE[CRC8_TABLE[register ^ a] ^ b]``. Two bytes
    of a payload thus cost one lookup instead of two (65 536 entries, 512 kB, built once per
    process in a few ms; every entry is a cached small int).
    """
    table = CRC8_TABLE
    return tuple([table[after_low ^ high] for high in range(256) for after_low in table])


def crc8_register(data: Iterable[int], register: int = CRC8_INIT) -> int:
    """Run the CRC-8/SAE-J1850 register over ``data`` starting from ``register`` (no final XOR)."""
    table = CRC8_TABLE
    for byte in data:
        register = table[register ^ byte]
    return register


def payload_crc(seed: int, payload: bytes | bytearray) -> int:
    """E2E CRC of an 8-byte payload from the Data ID register ``seed``: over bytes 1..7.

    The hot-path form of :func:`frame_crc` (unrolled; ``seed`` from :func:`data_id_seed`).
    """
    table = CRC8_TABLE
    register = table[seed ^ payload[1]]
    register = table[register ^ payload[2]]
    register = table[register ^ payload[3]]
    register = table[register ^ payload[4]]
    register = table[register ^ payload[5]]
    register = table[register ^ payload[6]]
    return table[register ^ payload[7]] ^ CRC8_XOROUT


def crc8_sae_j1850(data: Iterable[int]) -> int:
    """CRC-8/SAE-J1850 of ``data`` (init 0xFF, final XOR 0xFF)."""
    return crc8_register(data) ^ CRC8_XOROUT


def data_id_bytes(frame_id: int) -> bytes:
    """The 2-byte Data ID of an 11-bit frame id, low byte first."""
    if isinstance(frame_id, bool) or not isinstance(frame_id, int) or not 0 <= frame_id <= 0x7FF:
        shown = f"0x{frame_id:X}" if isinstance(frame_id, int) else repr(frame_id)
        raise ValueError(f"frame id {shown} is not an 11-bit CAN id (0x000..0x7FF)")
    return frame_id.to_bytes(2, "little")


def data_id_seed(frame_id: int) -> int:
    """CRC register after the Data ID of ``frame_id``: the start value for bytes 1..7."""
    return crc8_register(data_id_bytes(frame_id))


def frame_crc(frame_id: int, payload: bytes | bytearray) -> int:
    """E2E CRC of an 8-byte payload: over the Data ID and ``payload[1:8]`` (byte 0 ignored)."""
    if len(payload) != 8:
        raise ValueError(f"frame 0x{frame_id:03X}: payload has {len(payload)} bytes, expected 8")
    return crc8_register(payload[1:8], data_id_seed(frame_id)) ^ CRC8_XOROUT


def _check_counter(name: str, counter: int) -> None:
    if not 0 <= counter <= ALIVE_COUNTER_MAX:
        raise ValueError(f"{name} {counter!r} outside 0..{ALIVE_COUNTER_MAX}")


NEXT_ALIVE_COUNTER: tuple[int, ...] = (*range(1, ALIVE_COUNTER_MODULUS), 0)  # by counter value


def next_alive_counter(counter: int) -> int:
    """The counter value after ``counter`` (0..14, wrapping 14 -> 0)."""
    _check_counter("alive counter", counter)
    return 0 if counter == ALIVE_COUNTER_MAX else counter + 1


class CounterStatus(enum.Enum):
    """How a received alive counter relates to the last accepted one."""

    INITIAL = "initial"  # nothing accepted before: the frame is accepted and sets the reference
    OK = "ok"  # exactly +1
    OK_LOST = "ok_lost"  # +2 .. +(max_lost + 1): accepted, ``lost`` frames went missing
    REPEATED = "repeated"  # same counter again: reject
    SKIPPED = "skipped"  # more than max_lost frames missing: reject and resynchronise

    @property
    def accepted(self) -> bool:
        """True for the statuses whose frame is used."""
        return self in (CounterStatus.INITIAL, CounterStatus.OK, CounterStatus.OK_LOST)


@dataclass(frozen=True)
class CounterCheck:
    """Result of :func:`classify_counter`: the status and how many frames were lost before."""

    status: CounterStatus
    lost: int = 0


def validate_max_lost(max_lost: int) -> int:
    """Check a lost-frame tolerance (0..13: with 15 counter values a gap of 14 is the largest)."""
    if isinstance(max_lost, bool) or not isinstance(max_lost, int):
        raise ValueError(f"max_lost must be an int in 0..13, got {max_lost!r}")
    if not 0 <= max_lost <= ALIVE_COUNTER_MODULUS - 2:
        raise ValueError(f"max_lost must be in 0..{ALIVE_COUNTER_MODULUS - 2}, got {max_lost}")
    return max_lost


def classify_counter(
    received: int, last: int | None, max_lost: int = DEFAULT_MAX_LOST
) -> CounterCheck:
    """Classify ``received`` against the last accepted counter ``last`` (None: none yet).

    ``max_lost`` is how many consecutive frames may go missing and the next one still count as
    OK_LOST (default 2; 0 means no loss is tolerated).
    """
    _check_counter("received alive counter", received)
    validate_max_lost(max_lost)
    if last is None:
        return CounterCheck(CounterStatus.INITIAL)
    _check_counter("last alive counter", last)
    delta = (received - last) % ALIVE_COUNTER_MODULUS
    if delta == 0:
        return CounterCheck(CounterStatus.REPEATED)
    if delta == 1:
        return CounterCheck(CounterStatus.OK)
    if delta <= max_lost + 1:
        return CounterCheck(CounterStatus.OK_LOST, lost=delta - 1)
    return CounterCheck(CounterStatus.SKIPPED, lost=delta - 1)
