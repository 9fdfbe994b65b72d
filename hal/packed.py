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

import functools
import inspect
import re
import struct
from collections import Counter
from collections.abc import Callable, Collection, Mapping, Sequence
from typing import Any, NamedTuple

import can

from hal.codec import RejectReason
from hal.e2e import (
    ALIVE_COUNTER_MAX,
    CRC8_TABLE,
    DEFAULT_MAX_LOST,
    NEXT_ALIVE_COUNTER,
    CounterStatus,
    classify_counter,
    crc8_pair_table,
    validate_max_lost,
)
from hal.errors import EncodeError
from hal.frames import (
    E2E_SIGNALS,
    FRAME_LENGTH,
    Catalog,
    FrameSpec,
    default_catalog,
    general_raw,
)
from hal.packed_source import (
    FrameGeometry,
    cell_layout,
    counter_gaps,
    decoder_source,
    encoder_source,
    frame_geometry,
)

Frame = tuple[int, bytes]  # (11-bit frame id, 8 payload bytes): the in-process frame
EXTENDED_FLAG = 0x8000_0000  # received ids in SocketCAN's can_id convention: CAN_EFF_FLAG
REMOTE_FLAG = 0x4000_0000  # CAN_RTR_FLAG
ERROR_FLAG = 0x2000_0000  # CAN_ERR_FLAG (error class bits below it)
ID_MASK = 0x1FFF_FFFF  # the id (or error class) without the flags
FrameEncoder = Callable[..., Frame]
Values = tuple[int | float, ...]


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


def _snake_case(name: str) -> str:
    """``AliveCounter`` -> ``alive_counter``, ``CRC`` -> ``crc``, ``YawRate`` -> ``yaw_rate``."""
    return re.sub(r"(?<=[a-z0-9])(?=[A-Z])", "_", name).lower()


def _parameter_names(sink: Callable[..., Any]) -> tuple[str, ...] | None:
    """The names of ``sink``'s positional parameters after ``now`` (and ``self`` of a bound
    method); None when it takes ``*values`` or is not a Python function."""
    function = getattr(sink, "__func__", sink)
    code = getattr(function, "__code__", None)
    if code is None or code.co_flags & inspect.CO_VARARGS:
        return None
    skip = 2 if function is not sink else 1
    return code.co_varnames[skip : code.co_argcount]


class _FrameCode(NamedTuple):
    """The generated source of one frame's functions and the tables they name."""

    geometry: FrameGeometry
    general_encoder: str
    encoder: str
    encoder_tables: dict[str, Any]
    decoder: str
    decoder_tables: dict[str, Any]


def _frame_code(spec: FrameSpec) -> _FrameCode:
    geometry = frame_geometry(spec)
    general, fast, encoder_tables = encoder_source(spec, geometry)
    return _FrameCode(geometry, general, fast, encoder_tables, *decoder_source(spec, geometry))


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
    id, E2E OK_LOST; 0 for every id until frames are lost).
    """

    def __init__(self, catalog: Catalog, *, max_lost_frames: int = DEFAULT_MAX_LOST) -> None:
        self.catalog = catalog
        self.max_lost_frames = validate_max_lost(max_lost_frames)
        self.rejections: Counter[RejectReason] = Counter()
        self.rejections_by_frame: Counter[tuple[str, RejectReason]] = Counter()
        self.lost_before: dict[int, int] = dict.fromkeys((f.frame_id for f in catalog.frames), 0)
        self.lost_frames: Counter[str] = Counter()  # only touched when frames were lost
        # frame name -> state(forget_counter, zero_statistics) -> accepted of its decoder
        self._decoder_state: dict[str, Callable[[bool, bool], int]] = {}
        self._by_name: dict[str, FrameSpec] = {f.name: f for f in catalog.frames}
        self._encoders: dict[str, FrameEncoder] = {}
        self._payload_names = {f.name: f.payload_signals for f in catalog.frames}
        self._decoders: dict[int, Callable[[bytes], Values | None]] = {}
        # frame id -> (into(data, now), bind(sink)) of its decoder: the same state as decode
        self._sink_decoders: dict[int, tuple[Callable[[bytes, float], Any], Callable]] = {}
        for spec in catalog.frames:
            code = catalog.generated(spec, _frame_code)
            self._encoders[spec.name] = self._compile_encoder(spec, code)
            decoder, into, bind, state = self._compile_decoder(code)
            self._decoders[spec.frame_id], self._decoder_state[spec.name] = decoder, state
            self._sink_decoders[spec.frame_id] = (into, bind)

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

    def _compile_encoder(self, spec: FrameSpec, code: _FrameCode) -> FrameEncoder:
        namespace: dict[str, Any] = {
            **code.encoder_tables,
            "_round": float.__round__,  # round() of a float, without round()'s method lookup
            "_T": CRC8_TABLE,
            "_T2": crc8_pair_table(),
            "_PACK": struct.Struct(code.geometry.tx_format).pack,
        }
        payload = [s for s in spec.signals if s.name not in E2E_SIGNALS]
        for index, sig in enumerate(payload):
            namespace[f"slow{index}"] = lambda value, _s=sig: general_raw(spec, _s, value)
        general: list[Callable[..., Frame]] = []  # compiled on first use: the rare path

        def encode_general(counter: int, *values: Any) -> Frame:
            if not general:
                general.append(_compile(code.general_encoder, "encode_general", namespace))
            return general[0](counter, *values)

        fast = {**namespace, "_GENERAL": encode_general, "_NEXT": NEXT_ALIVE_COUNTER}
        return _compile(code.encoder, "encode", fast)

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

    def sink_decoder(
        self, frame_id: int, sink: Callable[..., Any]
    ) -> Callable[[bytes, float], bool | None]:
        """The decoder of one frame id handing what it accepts to ``sink``:
        ``into(data, now)`` checks ``data`` as :meth:`decoder` does (the same alive counter,
        statistics and rejections: one decoder, two ways out), then calls
        ``sink(now, *values)`` — the values of :meth:`decode`, in ``FrameSpec.signals`` order,
        as separate arguments (no tuple per frame) — and returns True; None for a rejected
        frame. A sink with
        named parameters must name them after the signals (``now, crc, alive_counter, ...``:
        each signal's name in snake case; :class:`EncodeError` otherwise), so a sink cannot
        read the values in another order than the DBC's; one taking ``*values`` takes any.
        One sink per frame id and codec: a second call replaces the first's.
        """
        entry = self._sink_decoders.get(frame_id)
        if entry is None:
            raise EncodeError(f"no frame with id 0x{frame_id:03X} in the DBC")
        spec = next(spec for spec in self.frames if spec.frame_id == frame_id)
        parameters = _parameter_names(sink)
        expected = tuple(_snake_case(signal.name) for signal in spec.signals)
        if parameters is not None and parameters != expected:
            raise EncodeError(
                f"{spec.name}: the sink's parameters after now are ({', '.join(parameters)}), "
                f"the frame's signals ({', '.join(expected)})"
            )
        into, bind = entry
        bind(sink)
        return into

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

    def _compile_decoder(self, code: _FrameCode) -> tuple[Callable[..., Any], ...]:
        """(decoder, its sink form ``into``, ``bind(sink)`` of that form, their state accessor
        ``state(forget_counter, zero_statistics) -> accepted``)."""
        namespace: dict[str, Any] = {
            **code.decoder_tables,
            "_T": CRC8_TABLE,
            "_T2": crc8_pair_table(),
            "_UNPACK": struct.Struct(code.geometry.rx_format).unpack,
            "_GAPS": counter_gaps(self.max_lost_frames),
            "_LOST_BEFORE": self.lost_before,
            "_LOST_FRAMES": self.lost_frames,
            "_reject": self._reject,
            "_unreadable": self._unreadable,
            "_counter_rejected": self._counter_rejected,
            "_BAD_CRC": RejectReason.BAD_CRC,
            "_OUT_OF_RANGE": RejectReason.OUT_OF_RANGE,
        }
        return _compile(code.decoder, "decode, into, bind, state", namespace)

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
        self.lost_before.update(dict.fromkeys(self.lost_before, 0))
