"""The source of :class:`hal.packed.PackedCodec`'s per-frame functions, generated from the DBC.

Everything here is a pure function of a :class:`hal.frames.FrameSpec`: the frame's payload split
into struct cells (:func:`cell_layout`, :func:`frame_geometry`) and the text of its encoders and
decoder (:func:`encoder_source`, :func:`decoder_source`, :func:`frame_sources` for reading),
with the lookup tables they use. Every bit position, mask, scale, offset and limit is taken from
the spec; nothing is written per frame by hand. docs/can-protocol.md ("The packed codec") shows
one frame's functions, and a test keeps that page equal to what this module generates.

What the generated code does, per frame:

* one ``struct.Struct`` packs or unpacks all cells (1, 2 or 4 bytes; a signal is a shift and a
  mask inside its cell, or composed from the pieces of the cells it spans); a decoder unpacks a
  cell signed where a signed signal ends at its top, so that signal needs no sign extension;
* the E2E CRC runs over two payload bytes per lookup of :func:`hal.e2e.crc8_pair_table`;
* the alive counter is checked with one lookup in :func:`counter_gaps` (the verdicts of
  :func:`hal.e2e.classify_counter`) and kept in the function's closure;
* a scaled signal of up to :data:`TABLE_BITS` bits decodes by one lookup of its physical value
  (sign, scale, offset and range check at once, :func:`physical_table`); flags sharing a byte
  decode by one lookup of their tuple;
* an encoder converts plain ints and floats inline (range check, cantools' round-half-even
  division by the scale) and falls back, on any exception, to a general form that converts
  each value as :func:`hal.frames.general_raw` does and raises its errors.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from hal.e2e import (
    ALIVE_COUNTER_MAX,
    ALIVE_COUNTER_MODULUS,
    CRC8_TABLE,
    CRC8_XOROUT,
    classify_counter,
    crc8_pair_table,
    data_id_seed,
)
from hal.frames import (
    E2E_SIGNALS,
    FRAME_LENGTH,
    FrameSpec,
    SignalSpec,
    decode_signal_lines,
    range_tolerance,
)

_STRUCT_CODES = {1: "B", 2: "H", 4: "I"}
_CELL_SIZES = tuple(_STRUCT_CODES)


@dataclass(frozen=True)
class FrameGeometry:
    """How a frame's 8 payload bytes map onto struct cells."""

    cells: tuple[tuple[int, int], ...]  # (first byte, byte count) per cell, covering bytes 0..7
    padded: tuple[bool, ...]  # an encoder packs the cell as a zero pad byte (no signal in it)
    tx_signed: tuple[bool, ...]  # an encoder packs the cell signed (:func:`_signed_cells`)
    rx_cells: tuple[tuple[int, int], ...]  # a decoder's cells: unused bytes joined to cells
    signed: tuple[bool, ...]  # a decoder unpacks the rx cell signed (:func:`_signed_cells`)

    @property
    def tx_format(self) -> str:
        """The encoders' ``struct`` format."""
        return "<" + "".join(
            "x" if pad else _STRUCT_CODES[size].lower() if negative else _STRUCT_CODES[size]
            for (_, size), pad, negative in zip(
                self.cells, self.padded, self.tx_signed, strict=True
            )
        )

    @property
    def rx_format(self) -> str:
        """The decoder's ``struct`` format."""
        return "<" + "".join(
            _STRUCT_CODES[size].lower() if negative else _STRUCT_CODES[size]
            for (_, size), negative in zip(self.rx_cells, self.signed, strict=True)
        )


def frame_geometry(spec: FrameSpec) -> FrameGeometry:
    """The cells of ``spec`` (:func:`cell_layout`) and how each is packed and unpacked."""
    cells = cell_layout(spec)
    used = _used_bytes(spec)
    padded = tuple(size == 1 and not used[first] for first, size in cells)
    rx_cells = _joined_unused(cells, padded)
    return FrameGeometry(
        cells,
        padded,
        tuple(_signed_cells(spec, cells)),
        rx_cells,
        tuple(_signed_cells(spec, rx_cells)),
    )


def _joined_unused(
    cells: Sequence[tuple[int, int]], padded: Sequence[bool]
) -> tuple[tuple[int, int], ...]:
    """``cells`` with each cell after the CRC byte grown over the unused single-byte cells that
    follow it, to the largest struct size they allow: a decoder must read (and CRC) those
    bytes anyway, and fewer, wider cells mean fewer CRC lookups."""
    joined = [cells[0]]
    index = 1
    while index < len(cells):
        first, size = cells[index]
        spare = 0
        while index + 1 + spare < len(cells) and padded[index + 1 + spare]:
            spare += 1
        grown = max(s for s in _CELL_SIZES if s == size or (s > size and s - size <= spare))
        joined.append((first, grown))
        index += 1 + (grown - size)
    return tuple(joined)


def cell_layout(frame: FrameSpec) -> tuple[tuple[int, int], ...]:
    """The frame's payload split into cells ``(first byte, byte count)`` covering bytes 0..7.

    Cell sizes are 1, 2 or 4 (a ``struct`` integer of at most 32 bits: Python's arithmetic on
    them is cheaper than on a 64-bit word). Where it can, no signal crosses a cell boundary: a
    boundary sits only between bytes that no signal spans, and a span of 3 bytes is widened
    over the next bytes until it has a struct size. Where no such split exists (24-bit signals
    side by side, as in the localisation and odometry frames) the cells are chosen greedily,
    each the largest struct size that ends at a free boundary, else the largest that fits,
    and a signal is composed from the pieces it has in the cells it spans (:func:`_pieces`).
    """
    cut_allowed = [True] * (FRAME_LENGTH + 1)  # cut_allowed[b]: a cell may start at byte b
    for sig in frame.signals:
        first, last = sig.start // 8, (sig.start + sig.length - 1) // 8
        for byte in range(first + 1, last + 1):
            cut_allowed[byte] = False
    whole = _whole_signal_cells(cut_allowed)
    if whole is not None:
        return whole
    cells = [(0, 1)]  # the CRC byte alone: compared and returned as it is
    start = 1
    while start < FRAME_LENGTH:
        fitting = [size for size in (4, 2, 1) if start + size <= FRAME_LENGTH]
        free = [size for size in fitting if cut_allowed[start + size]]
        size = free[0] if free else fitting[0]
        cells.append((start, size))
        start += size
    return tuple(cells)


def _whole_signal_cells(cut_allowed: Sequence[bool]) -> tuple[tuple[int, int], ...] | None:
    """Cells of at most 4 bytes that no signal crosses, or None if there are none."""
    cells = []
    start = 0
    while start < FRAME_LENGTH:
        end = start + 1
        while end < FRAME_LENGTH and not cut_allowed[end]:
            end += 1
        while end - start not in _CELL_SIZES or (end < FRAME_LENGTH and not cut_allowed[end]):
            end += 1
            if end - start > max(_CELL_SIZES):
                return None
        cells.append((start, end - start))
        start = end
    return tuple(cells)


def _cell_of(cells: Sequence[tuple[int, int]], sig: SignalSpec) -> tuple[int, int]:
    """(cell index, bit shift inside the cell) of the first bit of ``sig``."""
    for index, (first, size) in enumerate(cells):
        if first * 8 <= sig.start < (first + size) * 8:
            return index, sig.start - first * 8
    raise AssertionError(f"signal {sig.name} outside the payload")  # the DBC check forbids it


def _pieces(cells: Sequence[tuple[int, int]], sig: SignalSpec) -> list[tuple[int, int, int, int]]:
    """The parts of ``sig`` in each cell it spans, lowest bits first: ``(cell index, bit shift
    inside the cell, bit offset inside the signal, bit count)``."""
    pieces = []
    bit, end = sig.start, sig.start + sig.length
    while bit < end:
        for index, (first, size) in enumerate(cells):
            cell_start, cell_end = first * 8, (first + size) * 8
            if cell_start <= bit < cell_end:
                count = min(end, cell_end) - bit
                pieces.append((index, bit - cell_start, bit - sig.start, count))
                bit += count
                break
    return pieces


def _decoded_bits(cells: Sequence[tuple[int, int]], sig: SignalSpec) -> str:
    """Source of the unsigned bit field of ``sig`` from the cell variables ``c0``, ``c1`` …"""
    terms = []
    for cell, shift, offset, count in _pieces(cells, sig):
        bits = f"c{cell}" if shift == 0 else f"(c{cell} >> {shift})"
        if shift + count < 8 * cells[cell][1]:
            bits = f"({bits} & {(1 << count) - 1})"
        terms.append(bits if offset == 0 else f"({bits} << {offset})")
    return terms[0] if len(terms) == 1 else "(" + " | ".join(terms) + ")"


def _top_bit(sig: SignalSpec) -> SignalSpec:
    """A one-bit stand-in for the most significant bit of ``sig`` (to find its cell)."""
    return dataclasses.replace(sig, start=sig.start + sig.length - 1, length=1)


def _signed_cells(spec: FrameSpec, cells: Sequence[tuple[int, int]]) -> list[bool]:
    """signed[i]: a decoder unpacks cell ``i`` as a signed integer, because its top bit is the
    sign bit of a signed signal — whose top piece ``c >> shift`` is then sign-extended already.

    The CRC groups read from such a cell (its top two bytes ``c >> shift``, or the whole cell)
    are then negative for a set top bit; they index the CRC tables correctly all the same: the
    register is below 256, so ``register ^ group`` lies in ``-len(table)..-1`` and Python's
    negative index reads entry ``(register ^ group) + len(table)``, the unsigned group's entry.
    """
    signed = [False] * len(cells)
    for sig in spec.signals:
        top = sig.start + sig.length
        for index, (first, size) in enumerate(cells):
            if sig.is_signed and top == 8 * (first + size):
                signed[index] = True
    return signed


def _flag_groups(
    spec: FrameSpec, cells: Sequence[tuple[int, int]]
) -> list[tuple[str, list[SignalSpec]]]:
    """Signals a decoder reads together from one lookup: per payload byte, the unsigned identity
    signals inside it whose every bit pattern is in range (flags, small states), when there are
    two or more. Returns ``(source of the bit field they span, members)``."""
    by_byte: dict[int, list[SignalSpec]] = {}
    for sig in spec.signals:
        first_byte, last_byte = sig.start // 8, (sig.start + sig.length - 1) // 8
        plain = sig.is_identity and not sig.is_signed and sig.raw_range == sig.bit_range
        if plain and first_byte == last_byte and sig.name not in E2E_SIGNALS:
            by_byte.setdefault(first_byte, []).append(sig)
    groups = []
    for members in by_byte.values():
        if len(members) >= 2:
            low = min(sig.start for sig in members)
            high = max(sig.start + sig.length for sig in members)
            span = dataclasses.replace(members[0], start=low, length=high - low)
            groups.append((_decoded_bits(cells, span), members))
    return groups


def _flag_table(members: Sequence[SignalSpec]) -> tuple[tuple[int, ...], ...]:
    """``table[bits]``: the values of ``members`` in the bit field from their lowest bit."""
    low = min(sig.start for sig in members)
    high = max(sig.start + sig.length for sig in members)
    return tuple(
        tuple((bits >> (sig.start - low)) & ((1 << sig.length) - 1) for sig in members)
        for bits in range(1 << (high - low))
    )


def _encoded_parts(
    cells: Sequence[tuple[int, int]], signed: Sequence[bool], sig: SignalSpec, raw: str
) -> list[tuple[int, str]]:
    """``(cell index, source of its bits)`` of the raw value ``raw`` of ``sig``: each piece
    shifted into place, masked where other bits of the value would spill over (a signed value's
    sign bits, an unsigned value's bits above a lower piece) — except a signed value's top
    piece at the top of a cell packed signed (``signed``), which keeps its sign."""
    parts = []
    for cell, shift, offset, count in _pieces(cells, sig):
        bits = f"{raw} >> {offset}" if offset else raw
        top = offset + count == sig.length and shift + count == 8 * cells[cell][1]
        if (sig.is_signed and not (top and signed[cell])) or offset + count < sig.length:
            bits = f"({bits} & {(1 << count) - 1})"
        parts.append((cell, f"{bits} << {shift}" if shift else bits))
    return parts


def _crc_groups(
    cells: Sequence[tuple[int, int]], zero: Sequence[bool]
) -> list[tuple[str | None, int]]:
    """Payload bytes 1..7 as CRC groups ``(source of their value, byte count)`` read from the cell
    variables ``c0``, ``c1`` …: two consecutive bytes of one cell make a group (one lookup in
    the pair table), a byte a cell leaves over stands alone; ``zero[i]``: cell ``i`` is all
    zero bits (its groups are None)."""
    groups: list[tuple[str | None, int]] = []
    for index, (first, size) in enumerate(cells):
        byte, end = max(first, 1), first + size
        while byte < end:
            count = min(2, end - byte)
            shift = 8 * (byte - first)
            term = f"c{index}" if shift == 0 else f"c{index} >> {shift}"
            if byte + count < end:
                term = f"{term} & {(1 << 8 * count) - 1}"
            groups.append((None if zero[index] else term, count))
            byte += count
    return groups


def _crc_lines(
    seed: int, groups: Sequence[tuple[str | None, int]], tables: dict[str, Any]
) -> list[str]:
    """Source of ``crc = E2E CRC`` from the Data ID register ``seed`` and the CRC groups of
    payload bytes 1..7 (:func:`_crc_groups`): ``_T2`` is the pair table of
    :func:`hal.e2e.crc8_pair_table`, ``_T`` the byte table, ``_Z<n>`` a run of n zero bytes
    (:func:`zero_run_table`); an ``X`` suffix: the table of the last lookup, with the final
    XOR (:func:`final_table`). The tables other than ``_T``/``_T2`` are added to ``tables``.
    Lookups of a constant register (leading zero bytes) are done here, not at run time."""
    runs: list[tuple[str | None, int]] = []
    for term, count in groups:  # consecutive zero groups: one run
        if term is None and runs and runs[-1][0] is None:
            runs[-1] = (None, runs[-1][1] + count)
        else:
            runs.append((term, count))
    lines = []
    register: int | str = seed
    for position, (term, count) in enumerate(runs):
        last = position == len(runs) - 1
        if term is None and isinstance(register, int):
            register = zero_run_table(count, final=last)[register]
            if last:
                lines.append(f"    crc = {register}")
            continue
        if term is None:
            table = f"_Z{count}X" if last else f"_Z{count}"
            tables[table] = zero_run_table(count, final=last)
            looked_up = f"{table}[{register}]"
        elif last:
            table = "_T2X" if count == 2 else "_TX"
            tables[table] = final_table(count)
            looked_up = f"{table}[{register} ^ {term}]"
        else:
            looked_up = f"{'_T2' if count == 2 else '_T'}[{register} ^ {term}]"
        if last:
            lines.append(f"    crc = {looked_up}")
        else:
            lines.append(f"    r = {looked_up}")
            register = "r"
    return lines


@functools.cache
def final_table(count: int) -> tuple[int, ...]:
    """The byte table (``count`` 1) or the pair table (2) with the final XOR applied: the CRC
    after the last group of a frame in one lookup."""
    table = CRC8_TABLE if count == 1 else crc8_pair_table()
    return tuple([entry ^ CRC8_XOROUT for entry in table])


@functools.cache
def zero_run_table(count: int, final: bool) -> tuple[int, ...]:
    """``table[register]``: the CRC register after ``count`` zero bytes (``final``: with the
    final XOR, the CRC itself) — the padding bytes at the end of a frame in one lookup."""
    registers = []
    for register in range(256):
        for _ in range(count):
            register = CRC8_TABLE[register]
        registers.append(register ^ CRC8_XOROUT if final else register)
    return tuple(registers)


def _used_bytes(frame: FrameSpec) -> list[bool]:
    """used[b]: some signal has bits in payload byte b."""
    used = [False] * FRAME_LENGTH
    for sig in frame.signals:
        for byte in range(sig.start // 8, (sig.start + sig.length - 1) // 8 + 1):
            used[byte] = True
    return used


def _literal(value: int | float) -> str:
    return f"({value!r})"


def _raw_lines(index: int, sig: SignalSpec, general: bool) -> list[str]:
    """Source of ``raw{index} = raw value of v{index}``.

    ``general``: by ``slow{index}`` (:func:`hal.frames.general_raw`: any numeric type, every
    error). Otherwise a range check and cantools' conversion written out for a plain int or
    float, ``slow{index}`` for a value outside the range (the value-table rule and the error).
    This fast form checks no type: a value that is not a plain number raises there (a
    comparison, ``float.__round__`` of a non-float such as a numpy float32, a shift of a float,
    ``struct`` packing a non-integer), and the encoder then starts again on the general form,
    which gives the frame or the error of :meth:`hal.codec.Codec.encode`. Nothing is changed
    before that point (the alive counter advances once the frame is built).
    """
    value, raw, slow = f"v{index}", f"raw{index}", f"slow{index}"
    if general or (isinstance(sig.scale, int) and isinstance(sig.offset, int) and sig.scale != 1):
        return [f"    {raw} = {slow}({value})"]  # integer scale > 1: cantools' divmod rule
    low = sig.minimum - range_tolerance(sig.scale)
    high = sig.maximum + range_tolerance(sig.scale)
    if sig.is_identity:
        raw_low, raw_high = sig.raw_range
        test, fast = f"{raw_low} <= {value} <= {raw_high}", value
    elif sig.scale == 1:  # an integer offset (a temperature): raw = value - offset
        test = f"{_literal(sig.minimum)} <= {value} <= {_literal(sig.maximum)}"
        fast = f"{value} - {_literal(sig.offset)}"
    else:  # cantools: round((value - offset) / scale); the quotient is a float
        shifted = value if sig.offset == 0 else f"({value} - {_literal(sig.offset)})"
        test = f"{_literal(low)} <= {value} <= {_literal(high)}"
        fast = f"_round({shifted} / {_literal(sig.scale)})"
    return [
        f"    if {test}:",
        f"        {raw} = {fast}",
        "    else:",
        f"        {raw} = {slow}({value})",
    ]


def _encoder_lines(
    spec: FrameSpec, geometry: FrameGeometry, general: bool, tables: dict[str, Any]
) -> list[str]:
    """Source of the body of an encoder of ``spec`` (``general``: see :func:`_raw_lines`) from
    the alive ``counter`` and the payload values ``v0``, ``v1`` …: the raw values, the cells,
    the CRC over them and ``frame = (frame id, payload)``."""
    cells, padded, signed = geometry.cells, geometry.padded, geometry.tx_signed
    payload = [s for s in spec.signals if s.name not in E2E_SIGNALS]
    lines = []
    parts: list[list[str]] = [[] for _ in cells]
    counter_cell, counter_shift = _cell_of(cells, spec.signal("AliveCounter"))
    parts[counter_cell].append(f"counter << {counter_shift}" if counter_shift else "counter")
    checked_together: set[int] = set()
    if not general:
        for members in _same_width_fields(payload):
            either = " | ".join(f"v{index}" for index in members)
            high = (1 << payload[members[0]].length) - 1
            lines += [
                f"    if not 0 <= ({either}) <= {high}:  # an int outside its bits",
                "        raise ValueError",
            ]
            checked_together.update(members)
    for index, sig in enumerate(payload):
        if index in checked_together:  # the value is its raw value
            raw = f"v{index}"
        else:
            lines += _raw_lines(index, sig, general)
            raw = f"raw{index}"
        for cell, bits in _encoded_parts(cells, signed, sig, raw):
            parts[cell].append(bits)
    for index, terms in enumerate(parts):
        if terms:  # cell 0's CRC bits are filled below
            lines.append(f"    c{index} = {' | '.join(terms)}")
    zero = [not terms for terms in parts]
    lines += _crc_lines(data_id_seed(spec.frame_id), _crc_groups(cells, zero), tables)
    first = "crc | c0" if parts[0] else "crc"
    rest = [f"c{i}" if parts[i] else "0" for i in range(1, len(cells)) if not padded[i]]
    lines.append(f"    frame = ({spec.frame_id}, _PACK({', '.join([first, *rest])}))")
    return lines


def _same_width_fields(payload: Sequence[SignalSpec]) -> list[list[int]]:
    """Indices of payload signals an encoder range-checks with one comparison: unsigned
    identity signals whose range is every pattern of their bits, grouped by width when two or
    more share it. For ints, ``0 <= (a | b | …) <= 2**width - 1`` holds exactly when each of
    them does (a negative one makes the OR negative, a wider one sets a higher bit); any other
    type raises in ``|`` or later in the fast form."""
    by_width: dict[int, list[int]] = {}
    for index, sig in enumerate(payload):
        if sig.is_identity and not sig.is_signed and sig.raw_range == sig.bit_range:
            by_width.setdefault(sig.length, []).append(index)
    return [members for members in by_width.values() if len(members) >= 2]


def encoder_source(spec: FrameSpec, geometry: FrameGeometry) -> tuple[str, str, dict[str, Any]]:
    """(general, fast, tables) source of the encoder of ``spec`` and the tables it names.

    The general form ``encode_general(counter, v0, …)`` converts every value by
    :func:`hal.frames.general_raw`. The fast form is the factory's state ``counter`` (this
    encoder's alive counter) and ``encode(v0, …)``: the plain-number conversion of
    :func:`_raw_lines` inside ``try``; on any exception the general form builds the frame or
    raises the error, outside the handler. The counter advances once a frame is built.
    """
    tables: dict[str, Any] = {}
    args = ", ".join(f"v{i}" for i in range(len(spec.payload_signals)))
    general = [
        f"def encode_general(counter, {args}):",
        *_encoder_lines(spec, geometry, True, tables),
        "    return frame",
    ]
    fast = [
        "counter = 0",
        f"def encode({args}):",
        "    nonlocal counter",
        "    try:",
        *("    " + line for line in _encoder_lines(spec, geometry, False, tables)),
        "    except Exception:  # not plain numbers, or a value to refuse",
        "        frame = None",
        "    if frame is None:",
        f"        frame = _GENERAL(counter, {args})",
        "    counter = _NEXT[counter]",
        "    return frame",
    ]
    return "\n".join(general), "\n".join(fast), tables


TABLE_BITS = 14  # scaled signals up to this width decode by one lookup (16 384 entries at most)
WIDE_TABLE_BITS = 16  # ... and signed ones up to this width whose cell does not extend the sign


def physical_table(sig: SignalSpec) -> tuple[int | float | None, ...]:
    """``table[bits]``: the physical value of the unsigned bit field ``bits`` of ``sig`` (sign
    extended, ``raw * scale + offset`` as cantools computes it), None where the raw value is
    outside the DBC range. Shared by the signals of one geometry and scaling in a process."""
    raw_low, raw_high = sig.raw_range
    return _physical_table(sig.length, sig.is_signed, sig.scale, sig.offset, raw_low, raw_high)


@functools.lru_cache(maxsize=64)
def _physical_table(
    length: int, signed: bool, scale: float, offset: float, raw_low: int, raw_high: int
) -> tuple[int | float | None, ...]:
    size = 1 << length
    low, high = (-(size >> 1), (size >> 1) - 1) if signed else (0, size - 1)

    def physical(first: int, last: int) -> list[int | float | None]:
        """Entries of the raw values first..last: in range, the value; else None."""
        inside = range(max(first, raw_low), min(last, raw_high) + 1)
        if offset == 0:
            values: list[int | float | None] = [raw * scale for raw in inside]
        else:
            values = [raw * scale + offset for raw in inside]
        below = max(0, min(last, raw_low - 1) - first + 1)
        return [None] * below + values + [None] * (last - first + 1 - below - len(values))

    # bit patterns 0..size-1 in order: the non-negative raws, then (signed) the negative ones
    return tuple(physical(0, high) + (physical(low, -1) if signed else []))


def _table_decoded(sig: SignalSpec, sign_extended: bool) -> bool:
    """Whether a decoder reads ``sig`` from :func:`physical_table`: a scaled signal of up to
    :data:`TABLE_BITS` bits, or of up to :data:`WIDE_TABLE_BITS` whose sign its cell does not
    extend (there the table saves a sign extension, a scaling and maybe a range check)."""
    if sig.is_identity:
        return False
    return sig.length <= TABLE_BITS or (
        sig.length <= WIDE_TABLE_BITS and sig.is_signed and not sign_extended
    )


NO_COUNTER = ALIVE_COUNTER_MODULUS  # a receiver's last counter before any frame (15: never sent)


@functools.cache
def counter_gaps(max_lost: int) -> tuple[tuple[int, ...], ...]:
    """``gaps[last][counter]``: the frames lost just before a frame with alive counter
    ``counter`` (0..15) received after one with ``last`` (0..14, or :data:`NO_COUNTER`), or -1 if
    the frame is rejected — the verdicts of :func:`hal.e2e.classify_counter`, tabulated so
    that a decoder checks a counter with two lookups."""

    def gap(last: int, counter: int) -> int:
        if counter > ALIVE_COUNTER_MAX:
            return -1
        check = classify_counter(counter, None if last == NO_COUNTER else last, max_lost)
        return check.lost if check.status.accepted else -1

    return tuple(
        tuple(gap(last, counter) for counter in range(16)) for last in range(NO_COUNTER + 1)
    )


def decoder_source(spec: FrameSpec, geometry: FrameGeometry) -> tuple[str, dict[str, Any]]:
    """(source, tables) of the decoder of ``spec``: its state ``last`` (the alive counter of
    the last accepted frame), ``accepted`` and ``before`` (its entry of the codec's
    ``lost_before``); ``decode(data)``, the checks in the order of
    :meth:`hal.codec.Codec.decode` (length, CRC, counter, ranges) and the values in DBC order;
    ``into(data, now)``, the same checks on the same state, handing the values to
    ``sink(now, *values)`` instead of building a tuple (True, or None if rejected);
    ``bind(sink)``; and ``state(forget_counter, zero_statistics) -> accepted``. ``tables`` are
    the lookup tables the source names (``_G*``: flag groups, ``_V*``: physical values)."""
    cells, signed = geometry.rx_cells, geometry.signed
    tables: dict[str, Any] = {}
    name, fid = repr(spec.name), spec.frame_id
    cell_names = ", ".join(f"c{i}" for i in range(len(cells)))
    counter_cell, counter_shift = _cell_of(cells, spec.signal("AliveCounter"))
    counter_bits = f"c{counter_cell} >> {counter_shift}" if counter_shift else f"c{counter_cell}"
    lines = [
        "    try:",
        f"        {cell_names}, = _UNPACK(data)",
        "    except Exception as error:",
        f"        return _unreadable({name}, data, error)",
        *_crc_lines(data_id_seed(fid), _crc_groups(cells, [False] * len(cells)), tables),
        f"    if crc != {'c0' if cells[0][1] == 1 else 'c0 & 255'}:",
        f"        return _reject(_BAD_CRC, {name})",
        f"    counter = {counter_bits} & 15",
        "    lost = _GAPS[last][counter]",
        "    if lost:",
        "        if lost < 0:",
        f"            last = _counter_rejected({name}, last, counter)",
        "            return None",
        f"        _LOST_FRAMES[{name}] += lost",
        "    last = counter",
    ]
    values = {}
    for group_index, (bits, members) in enumerate(_flag_groups(spec, cells)):
        tables[f"_G{group_index}"] = _flag_table(members)
        names = [f"raw{spec.signals.index(sig)}" for sig in members]
        lines.append(f"    {', '.join(names)} = _G{group_index}[{bits}]")
        values.update(zip((sig.name for sig in members), names, strict=True))
    for index, sig in enumerate(spec.signals):
        if sig.name in values:
            continue
        if sig.name == "AliveCounter":
            values[sig.name] = "counter"
            continue
        bits = _decoded_bits(cells, sig)
        reject = f"return _reject(_OUT_OF_RANGE, {name})"
        top_cell, _ = _cell_of(cells, _top_bit(sig))
        extended = sig.is_signed and signed[top_cell]
        if not _table_decoded(sig, extended):
            values[sig.name] = decode_signal_lines(
                lines, index, sig, bits, reject, sign_extended=extended
            )
            continue
        # a sign-extended index is negative for a negative value: Python's negative index
        # then reads entry bits = index + len(table), the same field
        tables[f"_V{index}"] = physical_table(sig)
        if sig.raw_range != sig.bit_range:  # some patterns are out of range: None
            lines += [
                f"    value{index} = _V{index}[{bits}]",
                f"    if value{index} is None:",
                f"        {reject}",
            ]
            values[sig.name] = f"value{index}"
        else:
            values[sig.name] = f"_V{index}[{bits}]"
    lines += [
        "    if lost or before:",
        f"        _LOST_BEFORE[{fid}] = before = lost",
        "    accepted += 1",
    ]
    decoded = ", ".join(values[sig.name] for sig in spec.signals)
    lines = [
        f"last = {NO_COUNTER}  # the alive counter of the last accepted frame",
        "accepted = 0  # frames accepted",
        "before = 0  # the value of _LOST_BEFORE[frame id] (written only when it changes)",
        "sink = None  # what into() hands an accepted frame's values to (bind())",
        "def decode(data):",
        "    nonlocal last, accepted, before",
        *lines,
        f"    return ({decoded},)",
        "def into(data, now):",
        "    nonlocal last, accepted, before",
        *lines,
        f"    sink(now, {decoded})",
        "    return True",
        "def bind(new_sink):",
        "    nonlocal sink",
        "    sink = new_sink",
        "def state(forget_counter, zero_statistics):",
        "    nonlocal last, accepted, before",
        "    if forget_counter:",
        f"        last = {NO_COUNTER}",
        "    if zero_statistics:  # the codec zeroes _LOST_BEFORE",
        "        accepted = before = 0",
        "    return accepted",
    ]
    return "\n".join(lines), tables


def frame_sources(spec: FrameSpec) -> dict[str, str]:
    """The generated source of the encoders and the decoder of ``spec``, by function name."""
    geometry = frame_geometry(spec)
    general, fast, _ = encoder_source(spec, geometry)
    return {"encode_general": general, "encode": fast, "decode": decoder_source(spec, geometry)[0]}
