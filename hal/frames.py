"""The frame catalogue read from the DBC, and the per-frame packers compiled from it.

:func:`load_catalog` parses the DBC with cantools, checks it against the SSMP protocol rules
(11-bit ids, 8 bytes, little-endian integer signals with explicit ranges, ``CRC`` in bits 0..7 and
``AliveCounter`` in bits 8..11) and returns one :class:`FrameSpec` per frame.

:func:`compile_packer` / :func:`compile_unpacker` turn a :class:`FrameSpec` into straight-line
Python functions (generated source, every bit position, mask, scale, offset and limit taken from
the spec) that convert between physical values and the 64-bit little-endian payload word without
calling cantools. They reproduce cantools' conversions exactly: raw = round((value - offset) /
scale) with Python's round-half-even, physical = raw * scale + offset, and the range check
``minimum - |scale|*1e-6 <= value <= maximum + |scale|*1e-6`` of cantools' strict encoding, under
which a value-table entry is always accepted.
"""

from __future__ import annotations

import functools
import math
import numbers
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import cantools
from cantools.database.can import Database, Message
from cantools.database.errors import EncodeError as CantoolsEncodeError

from hal.e2e import ALIVE_COUNTER_MAX
from hal.errors import DbcError, EncodeError

DEFAULT_DBC_PATH = Path(str(resources.files("ssmp_config") / "ssmp.dbc"))  # package data
CRC_SIGNAL = "CRC"
COUNTER_SIGNAL = "AliveCounter"
E2E_SIGNALS = (CRC_SIGNAL, COUNTER_SIGNAL)
FRAME_LENGTH = 8
STANDARD_ID_MAX = 0x7FF
TX_MODES = ("Cyclic", "ControlCycle", "OnSync", "EventAndCyclic")

PlainNumber = int | float
Packer = Callable[[Mapping[str, Any]], int]
Unpacker = Callable[[bytes | bytearray], "dict[str, PlainNumber] | None"]


def range_tolerance(scale: PlainNumber) -> float:
    """The slack cantools' strict encoder allows beyond a signal's [min, max]: |scale| * 1e-6."""
    return abs(scale) * 1e-6


def to_raw(value: PlainNumber, scale: PlainNumber, offset: PlainNumber) -> int:
    """Physical -> raw integer exactly as cantools converts it (round-half-even)."""
    if scale == 1 and offset == 0:
        return round(value)
    if isinstance(scale, int) and isinstance(offset, int):
        shifted = value - offset
        quotient, remainder = divmod(shifted, scale)
        return round(quotient if remainder == 0 else shifted / scale)
    return round((value - offset) / scale)


@dataclass(frozen=True)
class SignalSpec:
    """One signal as the DBC defines it: physical = raw * scale + offset, in ``unit``."""

    name: str
    start: int  # little-endian start bit: LSB position in the 64-bit payload word
    length: int  # bits
    is_signed: bool
    scale: PlainNumber
    offset: PlainNumber
    minimum: PlainNumber  # physical
    maximum: PlainNumber  # physical
    unit: str
    choices: Mapping[int, str]  # value table (raw -> name), empty if none
    comment: str

    @property
    def raw_modulus(self) -> int:
        """2**length: the wrap-around modulus of a wrapping counter/timer signal (raw units)."""
        return 1 << self.length

    @property
    def bit_range(self) -> tuple[int, int]:
        """Smallest and largest raw value the bits can hold."""
        if self.is_signed:
            return -(1 << (self.length - 1)), (1 << (self.length - 1)) - 1
        return 0, (1 << self.length) - 1

    @property
    def raw_range(self) -> tuple[int, int]:
        """Smallest and largest raw value whose physical value passes the tolerant range check."""
        return (
            _raw_bound(self.minimum, self.scale, self.offset, lower=True),
            _raw_bound(self.maximum, self.scale, self.offset, lower=False),
        )

    @property
    def is_identity(self) -> bool:
        """Scale 1 and offset 0: the physical value is the raw integer."""
        return self.scale == 1 and self.offset == 0


@dataclass(frozen=True)
class FrameSpec:
    """One frame as the DBC defines it."""

    name: str
    frame_id: int
    senders: tuple[str, ...]
    receivers: tuple[str, ...]
    cycle_time_ms: int | None  # GenMsgCycleTime (control-cycle frames: at the default rate)
    tx_mode: str  # SsmpTxMode: Cyclic, ControlCycle, OnSync or EventAndCyclic
    comment: str
    signals: tuple[SignalSpec, ...]  # every signal, CRC and AliveCounter included, DBC order

    @property
    def payload_signals(self) -> tuple[str, ...]:
        """Names a caller passes to ``Codec.encode``: every signal but CRC and AliveCounter."""
        return tuple(s.name for s in self.signals if s.name not in E2E_SIGNALS)

    def signal(self, name: str) -> SignalSpec:
        """The signal called ``name``; :class:`EncodeError` if the frame has none."""
        for spec in self.signals:
            if spec.name == name:
                return spec
        raise EncodeError(f"frame {self.name} has no signal {name!r}")


@dataclass(frozen=True)
class Catalog:
    """The parsed DBC: cantools messages (for the reference path) and their validated specs.

    Treat it as read-only: codecs share it, and it caches the functions compiled from it.
    """

    path: Path
    database: Database
    frames: tuple[FrameSpec, ...]
    bitrate: int  # Baudrate attribute, bit/s
    _compiled: dict[tuple[str, bool], tuple[Packer, Unpacker]] = field(
        default_factory=dict, repr=False, compare=False
    )
    _generated: dict[tuple[str, str, str], Any] = field(
        default_factory=dict, repr=False, compare=False
    )

    def generated(self, frame: FrameSpec, generate: Callable[[FrameSpec], Any]) -> Any:
        """``generate(frame)``, computed once per frame of this catalogue (the packed codec's
        generated source and tables: codecs of one DBC share them)."""
        key = (generate.__module__, generate.__qualname__, frame.name)
        if key not in self._generated:
            self._generated[key] = generate(frame)
        return self._generated[key]

    @property
    def nodes(self) -> frozenset[str]:
        """The DBC's node names (``BU_``)."""
        return frozenset(node.name for node in self.database.nodes)

    def message(self, name: str) -> Message:
        """The cantools message called ``name``."""
        return self.database.get_message_by_name(name)

    def codec_functions(self, frame: FrameSpec, precompiled: bool) -> tuple[Packer, Unpacker]:
        """(packer, unpacker) of ``frame``: compiled, or cantools' reference path (cached)."""
        key = (frame.name, precompiled)
        functions = self._compiled.get(key)
        if functions is None:
            if precompiled:
                functions = compile_packer(frame), compile_unpacker(frame)
            else:
                message = self.message(frame.name)
                functions = cantools_packer(frame, message), cantools_unpacker(frame, message)
            self._compiled[key] = functions
        return functions


def _raw_bound(limit: PlainNumber, scale: PlainNumber, offset: PlainNumber, lower: bool) -> int:
    """Extreme raw value whose physical value ``raw * scale + offset`` is within tolerance.

    Evaluates the same float expression as the physical check, so a raw-domain check with these
    bounds accepts exactly the frames a physical-domain check accepts.
    """
    tol = range_tolerance(scale)
    guess = round((limit - offset) / scale)
    if lower:
        raw = guess - 2
        while raw * scale + offset < limit - tol:
            raw += 1
        return raw
    raw = guess + 2
    while raw * scale + offset > limit + tol:
        raw -= 1
    return raw


def _attribute(owner: Any, name: str) -> Any:
    dbc = getattr(owner, "dbc", None)
    if dbc is None or name not in dbc.attributes:
        return None
    return dbc.attributes[name].value


def _attribute_default(database: Database, name: str) -> Any:
    definitions = database.dbc.attribute_definitions if database.dbc else {}
    definition = definitions.get(name)
    return None if definition is None else definition.default_value


def _tx_mode(message: Message, database: Database) -> str:
    raw = _attribute(message, "SsmpTxMode")
    if raw is None:
        raw = _attribute_default(database, "SsmpTxMode") or "Cyclic"
    mode = TX_MODES[raw] if isinstance(raw, int) and 0 <= raw < len(TX_MODES) else raw
    if mode not in TX_MODES:
        raise DbcError(f"frame {message.name}: SsmpTxMode {raw!r} is not one of {TX_MODES}")
    return str(mode)


def _signal_spec(message: Message, signal: Any) -> SignalSpec:
    where = f"frame {message.name} signal {signal.name}"
    if signal.byte_order != "little_endian":
        raise DbcError(f"{where}: byte order {signal.byte_order}, the protocol is little-endian")
    if signal.conversion.is_float:
        raise DbcError(f"{where}: float signals are not part of the protocol")
    if signal.minimum is None or signal.maximum is None:
        raise DbcError(f"{where}: no [min|max] range in the DBC")
    scale, offset = signal.conversion.scale, signal.conversion.offset
    if not scale > 0:
        raise DbcError(f"{where}: scale {scale!r} must be positive")
    if signal.start + signal.length > 8 * FRAME_LENGTH:
        raise DbcError(f"{where}: bits {signal.start}..{signal.start + signal.length - 1} > 63")
    spec = SignalSpec(
        name=signal.name,
        start=signal.start,
        length=signal.length,
        is_signed=signal.is_signed,
        scale=scale,
        offset=offset,
        minimum=signal.minimum,
        maximum=signal.maximum,
        unit=signal.unit or "",
        choices={int(k): str(v) for k, v in (signal.choices or {}).items()},
        comment=signal.comment or "",
    )
    raw_low, raw_high = spec.raw_range
    bit_low, bit_high = spec.bit_range
    if raw_low < bit_low or raw_high > bit_high:
        raise DbcError(
            f"{where}: range [{spec.minimum}, {spec.maximum}] needs raw {raw_low}..{raw_high}, "
            f"the {spec.length} bits hold {bit_low}..{bit_high}"
        )
    for raw_choice in spec.choices:
        if not raw_low <= raw_choice <= raw_high:
            raise DbcError(f"{where}: value-table entry {raw_choice} is outside the range")
    return spec


def _check_e2e_layout(frame: str, signals: Mapping[str, SignalSpec]) -> None:
    crc = signals.get(CRC_SIGNAL)
    counter = signals.get(COUNTER_SIGNAL)
    if crc is None or (crc.start, crc.length, crc.is_signed) != (0, 8, False):
        raise DbcError(f"frame {frame}: needs signal CRC as unsigned bits 0..7")
    if counter is None or (counter.start, counter.length, counter.is_signed) != (8, 4, False):
        raise DbcError(f"frame {frame}: needs signal AliveCounter as unsigned bits 8..11")
    if not (crc.is_identity and counter.is_identity):
        raise DbcError(f"frame {frame}: CRC and AliveCounter must have scale 1 and offset 0")
    if (counter.minimum, counter.maximum) != (0, ALIVE_COUNTER_MAX):
        raise DbcError(f"frame {frame}: AliveCounter range must be [0|{ALIVE_COUNTER_MAX}]")


def _frame_spec(message: Message, database: Database) -> FrameSpec:
    if message.is_extended_frame or message.frame_id > STANDARD_ID_MAX:
        raise DbcError(f"frame {message.name}: id 0x{message.frame_id:X} is not an 11-bit id")
    if message.length != FRAME_LENGTH:
        raise DbcError(f"frame {message.name}: length {message.length}, the protocol uses 8")
    if message.is_container or message.is_multiplexed():
        raise DbcError(f"frame {message.name}: containers and multiplexing are not supported")
    signals = tuple(_signal_spec(message, signal) for signal in message.signals)
    _check_e2e_layout(message.name, {s.name: s for s in signals})
    receivers = sorted({r for s in message.signals for r in s.receivers})
    return FrameSpec(
        name=message.name,
        frame_id=message.frame_id,
        senders=tuple(message.senders),
        receivers=tuple(receivers),
        cycle_time_ms=message.cycle_time,
        tx_mode=_tx_mode(message, database),
        comment=message.comment or "",
        signals=signals,
    )


def default_catalog() -> Catalog:
    """The project's ``config/ssmp.dbc``, parsed once per process (re-read if it changed)."""
    stat = DEFAULT_DBC_PATH.stat() if DEFAULT_DBC_PATH.exists() else None
    key = None if stat is None else (stat.st_mtime_ns, stat.st_size)
    return _cached_catalog(str(DEFAULT_DBC_PATH), key)


@functools.lru_cache(maxsize=4)
def _cached_catalog(path: str, file_key: tuple[int, int] | None) -> Catalog:
    del file_key  # part of the cache key only
    return load_catalog(path)


def load_catalog(path: str | Path) -> Catalog:
    """Parse and validate the DBC at ``path``; :class:`DbcError` names what is wrong."""
    path = Path(path)
    try:
        database = cantools.database.load_file(path, database_format="dbc", strict=True)
    except FileNotFoundError as exc:
        raise DbcError(f"DBC file {path} not found") from exc
    except Exception as exc:  # cantools raises parser-specific exception types
        reason = " ".join(str(exc).split())  # one line
        raise DbcError(f"DBC file {path} cannot be parsed: {reason}") from exc
    if not isinstance(database, Database) or not database.messages:
        raise DbcError(f"DBC file {path} defines no CAN frames")
    frames = tuple(_frame_spec(m, database) for m in database.messages)
    names = {f.name for f in frames}
    ids = {f.frame_id for f in frames}
    if len(names) != len(frames) or len(ids) != len(frames):
        raise DbcError(f"DBC file {path} defines duplicate frame names or ids")
    bitrate = _attribute(database, "Baudrate") or _attribute_default(database, "Baudrate")
    return Catalog(path=path, database=database, frames=frames, bitrate=int(bitrate or 1_000_000))


# ------------------------------------------------------------------------------ value checks
def plain_number(frame: str, signal: str, value: Any) -> PlainNumber:
    """``value`` as a plain int/float (numpy scalars included); EncodeError for anything else."""
    if isinstance(value, bool):
        return int(value)
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real):
        return float(value)
    raise EncodeError(f"{frame}.{signal} = {value!r}: not a number")


def out_of_range_raw(frame: FrameSpec, signal: SignalSpec, value: PlainNumber) -> int:
    """Raw value for a ``value`` outside the tolerant range that a value table allows, else raise.

    Called only on the error path of a packer, so its cost does not matter.
    """
    if isinstance(value, float) and not math.isfinite(value):
        raise EncodeError(f"{frame.name}.{signal.name} = {value!r}: not a finite number")
    raw = to_raw(value, signal.scale, signal.offset)
    if raw in signal.choices:  # cantools accepts value-table entries without a range check
        return raw
    unit = f" {signal.unit}" if signal.unit else ""
    raise EncodeError(
        f"{frame.name}.{signal.name} = {value!r} out of range "
        f"[{signal.minimum}, {signal.maximum}]{unit}"
    )


# ----------------------------------------------------------------------------- code generation
_PLAIN_CLASSES = (int, float, bool)


def _function(source: str, name: str, namespace: dict[str, Any]) -> Callable[..., Any]:
    code = compile(source, f"<ssmp frame codec: {name}>", "exec")
    exec(code, namespace)  # source built only from validated DBC numbers and repr() of names
    return namespace[name]


def general_raw(frame: FrameSpec, signal: SignalSpec, value: Any) -> int:
    """Raw value of ``value`` for ``signal``, by cantools' rules, for any numeric type.

    The slow path of a compiled packer (numpy scalars, bools, integer-scaled signals, errors).
    """
    if value.__class__ not in _PLAIN_CLASSES:
        value = plain_number(frame.name, signal.name, value)
    tol = range_tolerance(signal.scale)
    if signal.minimum - tol <= value <= signal.maximum + tol:
        return to_raw(value, signal.scale, signal.offset)
    return out_of_range_raw(frame, signal, value)


def _literal(value: PlainNumber) -> str:
    """Source text that evaluates to exactly ``value`` (repr of an int/float round-trips)."""
    if not math.isfinite(value):
        raise DbcError(f"non-finite number {value!r} in the DBC")
    return f"({value!r})"


def _packer_lines(frame: FrameSpec, index: int, sig: SignalSpec) -> list[str]:
    mask = (1 << sig.length) - 1
    slow = f"slow{index}"
    low = sig.minimum - range_tolerance(sig.scale)
    high = sig.maximum + range_tolerance(sig.scale)
    lines = [f"    value = signals[{sig.name!r}]"]
    if sig.is_identity:
        # an int inside [min, max] is its own raw value (cantools: round(int) == int)
        raw_low, raw_high = sig.raw_range
        placed = f"(value & {mask})" if sig.is_signed else "value"
        lines += [
            f"    if value.__class__ is int and {raw_low} <= value <= {raw_high}:",
            f"        word |= {placed} << {sig.start}",
        ]
    elif not (isinstance(sig.scale, int) and isinstance(sig.offset, int)):
        # cantools: round((value - offset) / scale); "- 0" never changes an int or a float
        shifted = "value" if sig.offset == 0 else f"(value - {_literal(sig.offset)})"
        lines += [
            f"    if value.__class__ in _NUMERIC and {_literal(low)} <= value <= {_literal(high)}:",
            f"        word |= (_round({shifted} / {_literal(sig.scale)}) & {mask}) << {sig.start}",
        ]
    elif sig.scale == 1:  # integer offset (e.g. a temperature): raw = value - offset for an int
        lines += [
            f"    if value.__class__ is int and {_literal(sig.minimum)} <= value <= "
            f"{_literal(sig.maximum)}:",
            f"        word |= ((value - {_literal(sig.offset)}) & {mask}) << {sig.start}",
        ]
    else:  # integer scale > 1: cantools' divmod rule, always on the general path
        return [*lines, f"    word |= ({slow}(value) & {mask}) << {sig.start}"]
    return [*lines, "    else:", f"        word |= ({slow}(value) & {mask}) << {sig.start}"]


def compile_packer(frame: FrameSpec) -> Packer:
    """A function ``signals -> payload word`` for the payload signals of ``frame``.

    The word has CRC and AliveCounter bits zero. Missing signals raise ``KeyError`` (the codec
    checks the key set first); bad values raise :class:`EncodeError`.
    """
    namespace: dict[str, Any] = {"_NUMERIC": (float, int), "_round": round}
    lines = ["def pack(signals):", "    word = 0"]
    for index, sig in enumerate(s for s in frame.signals if s.name not in E2E_SIGNALS):
        namespace[f"slow{index}"] = functools.partial(general_raw, frame, sig)
        lines += _packer_lines(frame, index, sig)
    lines.append("    return word")
    return _function("\n".join(lines), "pack", namespace)


def decode_signal_lines(
    lines: list[str],
    index: int,
    sig: SignalSpec,
    bits: str,
    reject: str,
    sign_extended: bool = False,
) -> str:
    """Emit into ``lines`` the decode of signal ``index`` from the unsigned bit field expression
    ``bits`` (``sign_extended``: ``bits`` already gives a signed signal's raw value): sign
    extension and a DBC range check (only where the DBC range is narrower than the bits;
    ``reject`` is the statement run on a value out of range). Returns the expression of the
    physical value — cantools' raw * scale + offset (identity: the raw value itself; "+ 0"
    never changes an int product)."""
    raw_low, raw_high = sig.raw_range
    bit_low, bit_high = sig.bit_range
    conditions = []
    if raw_low > bit_low:
        conditions.append(f"raw{index} < {raw_low}")
    if raw_high < bit_high:
        conditions.append(f"raw{index} > {raw_high}")
    extend = sig.is_signed and not sign_extended
    if extend or conditions:
        lines.append(f"    raw{index} = {bits}")
        if extend and conditions and raw_low < 0 <= raw_high:
            # the bits of the out-of-range values, before sign extension: one interval
            lines += [
                f"    if {raw_high} < raw{index} < {raw_low + (1 << sig.length)}:",
                f"        {reject}",
            ]
            conditions = []
        if extend:
            lines += [
                f"    if raw{index} & {1 << (sig.length - 1)}:",
                f"        raw{index} -= {1 << sig.length}",
            ]
        if conditions:
            lines += [f"    if {' or '.join(conditions)}:", f"        {reject}"]
        raw = f"raw{index}"
    else:
        raw = bits
    if sig.is_identity:
        return raw
    if sig.offset == 0:
        return f"{raw} * {_literal(sig.scale)}"
    return f"{raw} * {_literal(sig.scale)} + {_literal(sig.offset)}"


def compile_unpacker(frame: FrameSpec) -> Unpacker:
    """A function ``payload -> {signal: physical value}``, or None if a value is out of range.

    Covers every signal (CRC and AliveCounter too). Range checks are emitted only for signals
    whose DBC range is narrower than their bits.
    """
    lines = ["def unpack(data):", "    word = _from_bytes(data, 'little')"]
    items = []
    for index, sig in enumerate(frame.signals):
        bits = f"((word >> {sig.start}) & {(1 << sig.length) - 1})"
        value = decode_signal_lines(lines, index, sig, bits, "return None")
        items.append(f"{sig.name!r}: {value}")
    lines.append("    return {" + ", ".join(items) + "}")
    return _function("\n".join(lines), "unpack", {"_from_bytes": int.from_bytes})


# ------------------------------------------------------------------------- cantools reference
def cantools_packer(frame: FrameSpec, message: Message) -> Packer:
    """The reference packer: cantools' strict encoder (CRC and AliveCounter encoded as 0)."""

    def pack(signals: Mapping[str, Any]) -> int:
        values: dict[str, PlainNumber] = {CRC_SIGNAL: 0, COUNTER_SIGNAL: 0}
        for name in frame.payload_signals:
            value = signals[name]
            if value.__class__ not in _PLAIN_CLASSES:
                value = plain_number(frame.name, name, value)
            if isinstance(value, float) and not math.isfinite(value):
                raise EncodeError(f"{frame.name}.{name} = {value!r}: not a finite number")
            values[name] = value
        try:
            data = message.encode(values, scaling=True, strict=True)
        except CantoolsEncodeError as exc:
            raise EncodeError(f"{frame.name}: {exc}") from exc
        return int.from_bytes(data, "little")

    return pack


def cantools_unpacker(frame: FrameSpec, message: Message) -> Unpacker:
    """The reference unpacker: cantools' decoder plus the tolerant physical range check."""
    checks = tuple(
        (s.name, s.minimum - range_tolerance(s.scale), s.maximum + range_tolerance(s.scale))
        for s in frame.signals
    )

    def unpack(data: bytes | bytearray) -> dict[str, PlainNumber] | None:
        decoded = message.decode(bytes(data), decode_choices=False, scaling=True)
        out: dict[str, PlainNumber] = {}
        for name, low, high in checks:
            value = decoded[name]
            if not isinstance(value, (int, float)) or value < low or value > high:
                return None
            out[name] = value
        return out

    return unpack
