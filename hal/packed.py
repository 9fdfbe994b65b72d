"""The in-process fast path of the SSMP codec: compact frames ``(frame_id, payload bytes)``.

:class:`PackedCodec` speaks exactly the protocol of :class:`hal.codec.Codec` (same DBC
catalogue, same E2E profile of :mod:`hal.e2e`, same conversions, range checks, alive-counter
rules and rejection statistics) but on plain values: a frame is a :data:`Frame` tuple
``(frame_id, data)`` with ``data`` an 8-byte ``bytes``, signal values go in and come out as
tuples in DBC order, and nothing builds a ``can.Message`` or a dict per frame. Convert at the
real-bus edge with :func:`to_message` / :func:`from_message`.

At construction every frame of the catalogue is compiled into two straight-line functions:

* a layout: the 8 payload bytes split into little-endian cells (``struct`` codes B/H/I/Q) such
  that no signal crosses a cell boundary; one precompiled ``struct.Struct`` packs or unpacks
  all cells at once, and each signal is a shift and a mask inside its cell;
* the CRC-8/SAE-J1850 over the Data ID and bytes 1..7, unrolled over the cells with the
  256-entry table of :mod:`hal.e2e` from the frame's constant Data ID register.

Encoding: ``codec.encoder(name)`` returns a function of the payload values (positional, in the
order of :attr:`FrameSpec.payload_signals`) that fills AliveCounter (this codec's counter per
frame) and CRC and returns the :data:`Frame`; bad values raise :class:`EncodeError` naming frame,
signal and value, as ``Codec.encode`` does. Decoding: :meth:`PackedCodec.decode` returns the
physical value of every signal of the frame (CRC and AliveCounter included) as a tuple in
``FrameSpec.signals`` order, or None for a rejected frame (reason counted); it never raises.
Not thread-safe: one instance per sender/receiver thread.
"""

from __future__ import annotations

import dataclasses
import functools
import struct
from collections import Counter
from collections.abc import Callable, Collection, Mapping, Sequence
from typing import Any

import can

from hal.codec import RejectReason
from hal.e2e import (
    ALIVE_COUNTER_MAX,
    ALIVE_COUNTER_MODULUS,
    CRC8_TABLE,
    CRC8_XOROUT,
    DEFAULT_MAX_LOST,
    NEXT_ALIVE_COUNTER,
    CounterStatus,
    classify_counter,
    crc8_pair_table,
    data_id_seed,
    validate_max_lost,
)
from hal.errors import EncodeError
from hal.frames import (
    E2E_SIGNALS,
    FRAME_LENGTH,
    Catalog,
    FrameSpec,
    SignalSpec,
    decode_signal_lines,
    default_catalog,
    general_raw,
    range_tolerance,
)

Frame = tuple[int, bytes]  # (11-bit frame id, 8 payload bytes): the in-process frame
EXTENDED_FLAG = 0x8000_0000  # received ids in SocketCAN's can_id convention: CAN_EFF_FLAG
REMOTE_FLAG = 0x4000_0000  # CAN_RTR_FLAG
ERROR_FLAG = 0x2000_0000  # CAN_ERR_FLAG (error class bits below it)
ID_MASK = 0x1FFF_FFFF  # the id (or error class) without the flags
FrameEncoder = Callable[..., Frame]
Values = tuple[int | float, ...]

_STRUCT_CODES = {1: "B", 2: "H", 4: "I"}
_CELL_SIZES = tuple(_STRUCT_CODES)

__all__ = [
    "ERROR_FLAG",
    "EXTENDED_FLAG",
    "ID_MASK",
    "REMOTE_FLAG",
    "Frame",
    "FrameEncoder",
    "PackedCodec",
    "cell_layout",
    "from_message",
    "to_message",
]


def to_message(frame: Frame, timestamp: float = 0.0) -> can.Message:
    """The python-can message of ``frame`` (for a real bus only: it costs ~1 µs)."""
    frame_id, data = frame
    return can.Message(
        arbitration_id=frame_id,
        is_extended_id=False,
        dlc=len(data),
        data=data,
        timestamp=timestamp,
    )


def from_message(msg: can.Message) -> Frame | None:
    """``msg`` as a :data:`Frame`; None for an extended, remote or error frame."""
    if msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame:
        return None
    return msg.arbitration_id, bytes(msg.data)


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
    cells: Sequence[tuple[int, int]], sig: SignalSpec, raw: str
) -> list[tuple[int, str]]:
    """``(cell index, source of its bits)`` of the raw value ``raw`` of ``sig``: each piece
    shifted into place, masked where other bits of the value would spill over (a signed value's
    sign bits, an unsigned value's bits above a lower piece)."""
    parts = []
    for cell, shift, offset, count in _pieces(cells, sig):
        bits = f"{raw} >> {offset}" if offset else raw
        if sig.is_signed or offset + count < sig.length:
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


def _crc_lines(seed: int, groups: Sequence[tuple[str | None, int]]) -> list[str]:
    """Source of ``crc = E2E CRC`` from the Data ID register ``seed`` and the CRC groups of
    payload bytes 1..7 (:func:`_crc_groups`): ``_T2`` is the pair table of
    :func:`hal.e2e.crc8_pair_table`, ``_T`` the byte table. Lookups of a constant register
    (leading zero bytes) are done here, not at run time."""
    tables = {1: CRC8_TABLE, 2: crc8_pair_table()}
    lines = []
    register: int | str = seed
    for position, (term, count) in enumerate(groups):
        table = "_T2" if count == 2 else "_T"
        if term is None and isinstance(register, int):
            register = tables[count][register]
            looked_up = str(register)
        elif term is None:
            looked_up = f"{table}[{register}]"
        else:
            looked_up = f"{table}[{register} ^ {term}]"
        if position == len(groups) - 1:
            lines.append(f"    crc = {looked_up} ^ {CRC8_XOROUT}")
        elif not isinstance(register, int) or term is not None:
            lines.append(f"    r = {looked_up}")
            register = "r"
    return lines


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
    spec: FrameSpec, cells: Sequence[tuple[int, int]], padded: Sequence[bool], general: bool
) -> list[str]:
    """Source of the body of an encoder of ``spec`` (``general``: see :func:`_raw_lines`) from
    the alive ``counter`` and the payload values ``v0``, ``v1`` …: the raw values, the cells,
    the CRC over them and ``frame = (frame id, payload)``."""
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
        for cell, bits in _encoded_parts(cells, sig, raw):
            parts[cell].append(bits)
    for index, terms in enumerate(parts):
        if terms:  # cell 0's CRC bits are filled below
            lines.append(f"    c{index} = {' | '.join(terms)}")
    zero = [not terms for terms in parts]
    lines += _crc_lines(data_id_seed(spec.frame_id), _crc_groups(cells, zero))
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


def encoder_source(
    spec: FrameSpec, cells: Sequence[tuple[int, int]], padded: Sequence[bool]
) -> tuple[str, str]:
    """(general, fast) source of the encoder of ``spec``.

    The general form ``encode_general(counter, v0, …)`` converts every value by
    :func:`hal.frames.general_raw`. The fast form is the factory's state ``counter`` (this
    encoder's alive counter) and ``encode(v0, …)``: the plain-number conversion of
    :func:`_raw_lines` inside ``try``; on any exception the general form builds the frame or
    raises the error, outside the handler. The counter advances once a frame is built.
    """
    args = ", ".join(f"v{i}" for i in range(len(spec.payload_signals)))
    general = [
        f"def encode_general(counter, {args}):",
        *_encoder_lines(spec, cells, padded, general=True),
        "    return frame",
    ]
    fast = [
        "counter = 0",
        f"def encode({args}):",
        "    nonlocal counter",
        "    try:",
        *("    " + line for line in _encoder_lines(spec, cells, padded, general=False)),
        "    except Exception:  # not plain numbers, or a value to refuse",
        "        frame = None",
        "    if frame is None:",
        f"        frame = _GENERAL(counter, {args})",
        "    counter = _NEXT[counter]",
        "    return frame",
    ]
    return "\n".join(general), "\n".join(fast)


TABLE_BITS = 14  # scaled signals up to this width decode by one lookup (16 384 entries at most)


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
    half, size = 1 << (length - 1), 1 << length
    table: list[int | float | None] = []
    for bits in range(size):
        raw = bits - size if signed and bits >= half else bits
        if not raw_low <= raw <= raw_high:
            table.append(None)
        else:
            table.append(raw * scale if offset == 0 else raw * scale + offset)
    return tuple(table)


def _table_decoded(sig: SignalSpec) -> bool:
    """Whether a decoder reads ``sig`` from :func:`physical_table` (a narrow scaled signal)."""
    return not sig.is_identity and sig.length <= TABLE_BITS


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


def _compile(source: str, name: str, namespace: dict[str, Any]) -> Any:
    """The function ``name`` defined by ``source`` (or a tuple: ``name`` = ``"f, g"``), its free
    names bound from ``namespace``; top-level statements of ``source`` before the functions
    are their state (``nonlocal`` in them).

    The function is built inside a factory whose parameters are the namespace entries, so every
    table, constant and statistics dict is a closure cell (a fast load), not a global. The
    factory is compiled once per source text in a process (:func:`_factory`): codecs of one
    DBC share the code and differ only in the state their closures hold.
    """
    return _factory(source, name, tuple(sorted(namespace)))(**namespace)


@functools.lru_cache(maxsize=1024)
def _factory(source: str, name: str, bound: tuple[str, ...]) -> Callable[..., Any]:
    body = "\n".join("    " + line for line in source.splitlines())
    factory = f"def _factory({', '.join(bound)}):\n{body}\n    return {name}"
    code = compile(factory, f"<ssmp packed codec: {name}>", "exec")
    scope: dict[str, Any] = {}
    exec(code, scope)  # source built only from validated DBC numbers and repr() of names
    return scope["_factory"]


class PackedCodec:
    """Encode/decode SSMP frames as ``(frame_id, bytes)`` with E2E protection (module doc).

    Same statistics as :class:`hal.codec.Codec`: :attr:`rejections`,
    :attr:`rejections_by_frame`, :attr:`accepted`, :attr:`lost_frames`; plus
    :attr:`lost_before` (frame id -> frames lost just before the latest accepted frame of that
    id, E2E OK_LOST).
    """

    def __init__(self, catalog: Catalog, *, max_lost_frames: int = DEFAULT_MAX_LOST) -> None:
        self.catalog = catalog
        self.max_lost_frames = validate_max_lost(max_lost_frames)
        self.rejections: Counter[RejectReason] = Counter()
        self.rejections_by_frame: Counter[tuple[str, RejectReason]] = Counter()
        self.lost_before: dict[int, int] = {}
        self.lost_frames: Counter[str] = Counter()  # only touched when frames were lost
        # frame name -> state(forget_counter, zero_accepted) -> accepted of its decoder
        self._decoder_state: dict[str, Callable[[bool, bool], int]] = {}
        self._by_name: dict[str, FrameSpec] = {f.name: f for f in catalog.frames}
        self._encoders: dict[str, FrameEncoder] = {}
        self._payload_names = {f.name: f.payload_signals for f in catalog.frames}
        self._decoders: dict[int, Callable[[bytes], Values | None]] = {}
        for spec in catalog.frames:
            cells = cell_layout(spec)
            used = _used_bytes(spec)
            padded = tuple(size == 1 and not used[first] for first, size in cells)
            tx_layout = struct.Struct(
                "<"
                + "".join(
                    "x" if pad else _STRUCT_CODES[size]
                    for (_, size), pad in zip(cells, padded, strict=True)
                )
            )
            signed = _signed_cells(spec, cells)
            rx_layout = struct.Struct(
                "<"
                + "".join(
                    _STRUCT_CODES[size].lower() if negative else _STRUCT_CODES[size]
                    for (_, size), negative in zip(cells, signed, strict=True)
                )
            )
            self._encoders[spec.name] = self._compile_encoder(spec, cells, padded, tx_layout)
            decoder, state = self._compile_decoder(spec, cells, signed, rx_layout)
            self._decoders[spec.frame_id], self._decoder_state[spec.name] = decoder, state

    @property
    def accepted(self) -> Counter[str]:
        """Frame name -> frames accepted (a snapshot; names with none left out)."""
        counts = {name: state(False, False) for name, state in self._decoder_state.items()}
        return Counter({name: count for name, count in counts.items() if count})

    @classmethod
    def default(cls, *, max_lost_frames: int = DEFAULT_MAX_LOST) -> PackedCodec:
        """A packed codec for the project's ``config/ssmp.dbc`` (parsed once per process)."""
        return cls(default_catalog(), max_lost_frames=max_lost_frames)

    # ------------------------------------------------------------------------------ catalogue
    @property
    def frames(self) -> tuple[FrameSpec, ...]:
        """Every frame of the DBC, in DBC order."""
        return self.catalog.frames

    def frame(self, name: str) -> FrameSpec:
        """The frame called ``name``; :class:`EncodeError` if the DBC has none."""
        spec = self._by_name.get(name)
        if spec is None:
            raise EncodeError(f"unknown frame {name!r} (not in the DBC)")
        return spec

    def signal_positions(self, name: str) -> dict[str, int]:
        """Signal name -> its index in the tuple :meth:`decode` returns for frame ``name``
        (resolve once at start-up, then index the tuples on the hot path)."""
        return {signal.name: index for index, signal in enumerate(self.frame(name).signals)}

    def receive_ids(self, own_nodes: Collection[str] = ()) -> frozenset[int]:
        """The DBC's frame ids less those sent by the DBC nodes in ``own_nodes`` (as
        :meth:`hal.codec.Codec.can_filters`)."""
        nodes = set(own_nodes)
        unknown = nodes - self.catalog.nodes
        if unknown:
            raise ValueError(
                f"own_nodes: {', '.join(sorted(unknown))} not a DBC node "
                f"(known: {', '.join(sorted(self.catalog.nodes))})"
            )
        return frozenset(f.frame_id for f in self.frames if not nodes.intersection(f.senders))

    # ---------------------------------------------------------------------------------- encode
    def encoder(self, name: str) -> FrameEncoder:
        """The encoder of frame ``name``: ``encoder(*payload values) -> Frame``.

        Values go in :attr:`FrameSpec.payload_signals` order, in physical units. A wrong value
        raises :class:`EncodeError`; a wrong number of values raises ``TypeError``.
        """
        encoder = self._encoders.get(name)
        if encoder is None:
            raise EncodeError(f"unknown frame {name!r} (not in the DBC)")
        return encoder

    def encode(self, name: str, values: Sequence[int | float]) -> Frame:
        """Frame ``name`` from payload ``values`` (the checked form of :meth:`encoder`)."""
        spec = self.frame(name)
        expected = len(spec.payload_signals)
        if len(values) != expected:
            raise EncodeError(
                f"{name}: {len(values)} values given, the frame has {expected} payload signals "
                f"({', '.join(spec.payload_signals)})"
            )
        return self._encoders[name](*values)

    def encode_signals(self, name: str, signals: Mapping[str, float | int]) -> Frame:
        """Frame ``name`` from a mapping of its payload signals (as :meth:`hal.codec.Codec.encode`:
        :class:`EncodeError` naming the E2E, unknown or missing signals, or a bad value)."""
        names = self._payload_names.get(name)
        if names is None:
            raise EncodeError(f"unknown frame {name!r} (not in the DBC)")
        if len(signals) == len(names):
            try:
                values = [signals[n] for n in names]
            except KeyError:
                pass
            else:
                return self._encoders[name](*values)
        given = set(signals)
        e2e = sorted(given.intersection(E2E_SIGNALS))
        if e2e:
            raise EncodeError(f"{name}: {', '.join(e2e)} are set by the codec, do not pass them")
        unknown = sorted(given - set(names))
        if unknown:
            raise EncodeError(f"{name}: unknown signal(s) {', '.join(unknown)}")
        missing = sorted(set(names) - given)
        raise EncodeError(f"{name}: missing signal(s) {', '.join(missing)}")

    def ordered_encoder(self, name: str, fields: Sequence[str]) -> FrameEncoder:
        """The encoder of frame ``name`` taking its payload values in ``fields`` order (the
        frame's payload signals, each once); :class:`EncodeError` if ``fields`` differs."""
        spec = self.frame(name)
        payload = spec.payload_signals
        if sorted(fields) != sorted(payload) or len(set(fields)) != len(fields):
            raise EncodeError(
                f"{name}: fields {', '.join(fields)} are not its payload signals "
                f"({', '.join(payload)})"
            )
        encoder = self._encoders[name]
        if tuple(fields) == tuple(payload):
            return encoder
        args = ", ".join(f"v{i}" for i in range(len(fields)))
        ordered = ", ".join(f"v{list(fields).index(n)}" for n in payload)
        source = f"def reordered({args}):\n    return _ENCODE({ordered})"
        return _compile(source, "reordered", {"_ENCODE": encoder})

    def reject_unknown(self, frame_id: int) -> None:
        """Count a received frame no decoder takes: REMOTE_OR_ERROR_FRAME for a remote or
        error frame (:data:`REMOTE_FLAG`, :data:`ERROR_FLAG`), else UNKNOWN_ID; returns None."""
        where = f"0x{frame_id & ID_MASK:03X}"
        if frame_id & (REMOTE_FLAG | ERROR_FLAG):
            return self._reject(RejectReason.REMOTE_OR_ERROR_FRAME, where)
        return self._reject(RejectReason.UNKNOWN_ID, where)

    def _compile_encoder(
        self,
        spec: FrameSpec,
        cells: Sequence[tuple[int, int]],
        padded: Sequence[bool],
        layout: struct.Struct,
    ) -> FrameEncoder:
        payload = [s for s in spec.signals if s.name not in E2E_SIGNALS]
        namespace: dict[str, Any] = {
            "_round": float.__round__,  # round() of a float, without round()'s method lookup
            "_T": CRC8_TABLE,
            "_T2": crc8_pair_table(),
            "_PACK": layout.pack,
        }
        for index, sig in enumerate(payload):
            namespace[f"slow{index}"] = lambda value, _s=sig: general_raw(spec, _s, value)
        general, fast = encoder_source(spec, cells, padded)
        namespace["_GENERAL"] = _compile(general, "encode_general", namespace)
        namespace["_NEXT"] = NEXT_ALIVE_COUNTER
        return _compile(fast, "encode", namespace)

    # ---------------------------------------------------------------------------------- decode
    def decode(self, frame_id: int, data: bytes) -> Values | None:
        """Every signal of the accepted frame, physical, in DBC order; None if rejected.

        Checks, in order (as :meth:`hal.codec.Codec.decode`): id, length, CRC, alive counter,
        value ranges. Never raises.
        """
        decoder = self._decoders.get(frame_id)
        try:
            if decoder is None:
                return self.reject_unknown(frame_id)
            return decoder(data)
        except Exception:  # a malformed object must not take the receive loop down
            return self._reject(RejectReason.MALFORMED, "?")

    def decoder(self, frame_id: int) -> Callable[[bytes], Values | None]:
        """The decoder of one frame id (``decoder(data)``, as :meth:`decode` for that id).

        It may raise for a ``data`` that is not bytes-like; :meth:`decode` never does.
        """
        decoder = self._decoders.get(frame_id)
        if decoder is None:
            raise EncodeError(f"no frame with id 0x{frame_id:03X} in the DBC")
        return decoder

    def _reject(self, reason: RejectReason, frame: str) -> None:
        self.rejections[reason] += 1
        self.rejections_by_frame[(frame, reason)] += 1

    def _unreadable(self, name: str, data: Any, error: Exception) -> None:
        """Count a payload the decoder of ``name`` could not unpack: WRONG_DLC if it does not have
        8 bytes, else raise the unpacking ``error`` (:meth:`decode` counts it MALFORMED) — the
        verdicts of a length test before unpacking, without its cost on a good frame."""
        if len(data) != FRAME_LENGTH:
            return self._reject(RejectReason.WRONG_DLC, name)
        raise error

    def _counter_rejected(self, name: str, last: int, counter: int) -> int:
        """Count the rejection of a frame whose alive ``counter`` :func:`counter_gaps` refuses
        after ``last`` (the rare path of a decoder): OUT_OF_RANGE for 15, REPEATED, or SKIPPED
        (its lost frames counted). Returns the decoder's new last counter: ``counter`` after a
        skip (the receiver resynchronises), else ``last``."""
        if counter > ALIVE_COUNTER_MAX:
            self._reject(RejectReason.OUT_OF_RANGE, name)
            return last
        check = classify_counter(counter, last, self.max_lost_frames)
        if check.status is CounterStatus.REPEATED:
            self._reject(RejectReason.REPEATED_COUNTER, name)
            return last
        self.lost_frames[name] += check.lost
        self._reject(RejectReason.SKIPPED_COUNTER, name)
        return counter

    def _compile_decoder(
        self,
        spec: FrameSpec,
        cells: Sequence[tuple[int, int]],
        signed: Sequence[bool],
        layout: struct.Struct,
    ) -> tuple[Callable[[bytes], Values | None], Callable[[bool, bool], int]]:
        """(decoder, its state accessor ``state(forget_counter, zero_accepted) -> accepted``)."""
        namespace: dict[str, Any] = {
            "_T": CRC8_TABLE,
            "_UNPACK": layout.unpack,
            "_T2": crc8_pair_table(),
            "_GAPS": counter_gaps(self.max_lost_frames),
            "_LOST_BEFORE": self.lost_before,
            "_LOST_FRAMES": self.lost_frames,
            "_reject": self._reject,
            "_unreadable": self._unreadable,
            "_counter_rejected": self._counter_rejected,
            "_BAD_CRC": RejectReason.BAD_CRC,
            "_OUT_OF_RANGE": RejectReason.OUT_OF_RANGE,
        }
        name, fid = repr(spec.name), spec.frame_id
        cell_names = ", ".join(f"c{i}" for i in range(len(cells)))
        counter_cell, counter_shift = _cell_of(cells, spec.signal("AliveCounter"))
        counter_bits = (
            f"c{counter_cell} >> {counter_shift}" if counter_shift else f"c{counter_cell}"
        )
        lines = [
            f"last = {NO_COUNTER}  # the alive counter of the last accepted frame",
            "accepted = 0  # frames accepted",
            "def decode(data):",
            "    nonlocal last, accepted",
            "    try:",
            f"        {cell_names}, = _UNPACK(data)",
            "    except Exception as error:",
            f"        return _unreadable({name}, data, error)",
            *_crc_lines(data_id_seed(fid), _crc_groups(cells, [False] * len(cells))),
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
            namespace[f"_G{group_index}"] = _flag_table(members)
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
            if not _table_decoded(sig):
                values[sig.name] = decode_signal_lines(
                    lines, index, sig, bits, reject, sign_extended=extended
                )
                continue
            # a sign-extended index is negative for a negative value: Python's negative index
            # then reads entry bits = index + len(table), the same field
            table = namespace[f"_V{index}"] = physical_table(sig)
            if None in table:
                lines += [
                    f"    value{index} = _V{index}[{bits}]",
                    f"    if value{index} is None:",
                    f"        {reject}",
                ]
                values[sig.name] = f"value{index}"
            else:
                values[sig.name] = f"_V{index}[{bits}]"
        lines += [
            f"    _LOST_BEFORE[{fid}] = lost",
            "    accepted += 1",
            f"    return ({', '.join(values[sig.name] for sig in spec.signals)},)",
            "def state(forget_counter, zero_accepted):",
            "    nonlocal last, accepted",
            "    if forget_counter:",
            f"        last = {NO_COUNTER}",
            "    if zero_accepted:",
            "        accepted = 0",
            "    return accepted",
        ]
        return _compile("\n".join(lines), "decode, state", namespace)

    # ------------------------------------------------------------------------------ state
    def reset_receive_counters(self, name: str | None = None) -> None:
        """Forget the last received alive counter (of one frame, or all): the next is INITIAL."""
        names = list(self._decoder_state) if name is None else [self.frame(name).name]
        for frame_name in names:
            self._decoder_state[frame_name](True, False)

    def reset_statistics(self) -> None:
        """Zero the rejection, acceptance and lost-frame statistics."""
        self.rejections.clear()
        self.rejections_by_frame.clear()
        for state in self._decoder_state.values():
            state(False, True)
        self.lost_frames.clear()
        self.lost_before.clear()
