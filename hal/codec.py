"""The SSMP frame codec: physical signal values <-> E2E-protected ``can.Message`` objects.

The DBC (``config/ssmp.dbc``) is the only description of the frames. At start-up the codec reads
every frame's signals (bit position, length, signedness, scale, offset, min/max) from the cantools
database and, by default, compiles them (:mod:`hal.frames`) into straight-line per-frame functions
that pack and unpack one 64-bit little-endian word with shifts and masks, so no cantools code runs
per frame.
``precompiled=False`` uses cantools' own encode/decode instead; both give identical results.

Sending: :meth:`Codec.encode` fills ``AliveCounter`` (one counter per frame, kept in the codec)
and ``CRC`` itself. Receiving: :meth:`Codec.decode` checks, in this order, frame kind, id, length,
CRC, alive counter sequence and value ranges, and returns ``None`` for a rejected frame, counting
the reason in :attr:`Codec.rejections`. No exception escapes ``decode``.

A codec is a stateful endpoint (send counters, last received counters, statistics) and is not
thread-safe: give each sender/receiver thread its own instance.
"""

from __future__ import annotations

import enum
from collections import Counter
from collections.abc import Collection, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple, NoReturn

import can

from hal.e2e import (
    ALIVE_COUNTER_MAX,
    ALIVE_COUNTER_MODULUS,
    DEFAULT_MAX_LOST,
    NEXT_ALIVE_COUNTER,
    data_id_seed,
    payload_crc,
    validate_max_lost,
)
from hal.errors import EncodeError
from hal.frames import (
    DEFAULT_DBC_PATH,
    E2E_SIGNALS,
    FRAME_LENGTH,
    STANDARD_ID_MAX,
    Catalog,
    FrameSpec,
    Packer,
    SignalSpec,
    Unpacker,
    default_catalog,
    load_catalog,
)

__all__ = [
    "DEFAULT_DBC_PATH",
    "E2E_SIGNALS",
    "Codec",
    "DecodedFrame",
    "EncodeError",
    "FrameSpec",
    "RejectReason",
    "SignalSpec",
]


class RejectReason(enum.StrEnum):
    """Why :meth:`Codec.decode` dropped a frame (a ``str``: ``rejections["BAD_CRC"]`` works)."""

    UNKNOWN_ID = "UNKNOWN_ID"  # extended id, or an 11-bit id not in the DBC
    WRONG_DLC = "WRONG_DLC"  # payload length is not 8
    BAD_CRC = "BAD_CRC"  # byte 0 does not match the CRC over Data ID + bytes 1..7
    REPEATED_COUNTER = "REPEATED_COUNTER"  # same alive counter as the last accepted frame
    SKIPPED_COUNTER = "SKIPPED_COUNTER"  # more frames lost than the tolerance (resynchronises)
    OUT_OF_RANGE = "OUT_OF_RANGE"  # a decoded value (or the counter, 15) outside DBC min/max
    REMOTE_OR_ERROR_FRAME = "REMOTE_OR_ERROR_FRAME"  # RTR or error frame
    MALFORMED = "MALFORMED"  # not a readable can.Message at all


class DecodedFrame(NamedTuple):
    """One accepted frame (immutable; a NamedTuple because decode builds one per frame on the
    hot path and it costs a third of a frozen dataclass).

    ``signals`` holds every DBC signal of the frame (``CRC`` and ``AliveCounter`` included) in
    physical units; signals with scale 1 and offset 0 are ``int``. ``timestamp`` is the host time
    (s) of reception: ``msg.timestamp``, or the ``received_at`` the caller passed to ``decode``
    (pass the runtime clock's ``now`` so freshness checks compare times of one clock).
    ``lost_before`` is how many frames of this id were lost just before this one (E2E OK_LOST).
    """

    name: str
    frame_id: int
    signals: Mapping[str, int | float]
    timestamp: float
    lost_before: int = 0


@dataclass(frozen=True)
class _Plan:
    """What the hot path needs for one frame."""

    spec: FrameSpec
    name: str
    frame_id: int
    seed: int  # CRC register after the frame's Data ID
    pack: Packer
    unpack: Unpacker
    payload_names: frozenset[str]
    payload_count: int


class Codec:
    """Encode/decode SSMP frames with E2E protection, from one validated DBC catalogue.

    ``max_lost_frames`` is the E2E tolerance: up to this many frames of one id may be lost
    between two accepted frames (they are counted in :attr:`lost_frames`); a larger gap rejects
    the frame as SKIPPED_COUNTER and takes its counter as the new reference.

    Statistics: :attr:`rejections` (reason -> count), :attr:`rejections_by_frame` ((frame name,
    or ``0x...`` for an id not in the DBC, reason) -> count), :attr:`accepted` (frame name ->
    count), :attr:`lost_frames` (frame name -> frames lost in counter gaps).
    """

    def __init__(
        self,
        catalog: Catalog,
        *,
        precompiled: bool = True,
        max_lost_frames: int = DEFAULT_MAX_LOST,
    ) -> None:
        self.catalog = catalog
        self.precompiled = precompiled
        self.max_lost_frames = validate_max_lost(max_lost_frames)
        plans = []
        for spec in catalog.frames:
            pack, unpack = catalog.codec_functions(spec, precompiled)
            plans.append(
                _Plan(
                    spec=spec,
                    name=spec.name,
                    frame_id=spec.frame_id,
                    seed=data_id_seed(spec.frame_id),
                    pack=pack,
                    unpack=unpack,
                    payload_names=frozenset(spec.payload_signals),
                    payload_count=len(spec.payload_signals),
                )
            )
        self._by_name: dict[str, _Plan] = {p.spec.name: p for p in plans}
        self._by_id: dict[int, _Plan] = {p.spec.frame_id: p for p in plans}
        self._tx_counter: dict[str, int] = dict.fromkeys(self._by_name, 0)
        self._rx_last: dict[int, int] = {}
        self.rejections: Counter[RejectReason] = Counter()
        self.rejections_by_frame: Counter[tuple[str, RejectReason]] = Counter()
        self.accepted: Counter[str] = Counter()
        self.lost_frames: Counter[str] = Counter()

    # ----------------------------------------------------------------------------- construction
    @classmethod
    def from_dbc(
        cls,
        path: str | Path,
        *,
        precompiled: bool = True,
        max_lost_frames: int = DEFAULT_MAX_LOST,
    ) -> Codec:
        """A codec for the DBC at ``path`` (:class:`~hal.errors.DbcError` if it is unusable)."""
        return cls(load_catalog(path), precompiled=precompiled, max_lost_frames=max_lost_frames)

    @classmethod
    def default(cls, *, precompiled: bool = True, max_lost_frames: int = DEFAULT_MAX_LOST) -> Codec:
        """A codec for the project's ``config/ssmp.dbc`` (parsed once per process)."""
        return cls(default_catalog(), precompiled=precompiled, max_lost_frames=max_lost_frames)

    # ------------------------------------------------------------------------------ catalogue
    @property
    def frames(self) -> tuple[FrameSpec, ...]:
        """Every frame of the DBC, in DBC order."""
        return self.catalog.frames

    def frame(self, name: str) -> FrameSpec:
        """The frame called ``name``; :class:`EncodeError` if the DBC has none."""
        return self._plan_for(name).spec

    def frame_by_id(self, frame_id: int) -> FrameSpec:
        """The frame with 11-bit id ``frame_id``; :class:`EncodeError` if the DBC has none."""
        plan = self._by_id.get(frame_id)
        if plan is None:
            raise EncodeError(f"no frame with id 0x{frame_id:03X} in the DBC")
        return plan.spec

    def signal(self, frame: str, signal: str) -> SignalSpec:
        """The DBC definition of ``frame``.``signal``."""
        return self._plan_for(frame).spec.signal(signal)

    def choice_value(self, frame: str, signal: str, choice: str) -> int:
        """Raw value of the value-table entry ``choice`` of ``frame``.``signal``."""
        spec = self.signal(frame, signal)
        for raw, name in spec.choices.items():
            if name == choice:
                return raw
        raise EncodeError(
            f"{frame}.{signal} has no value-table entry {choice!r} "
            f"(known: {', '.join(spec.choices.values()) or 'none'})"
        )

    def can_filters(self, own_nodes: Collection[str] = ()) -> list[dict[str, int | bool]]:
        """python-can receive filters that pass exactly the DBC's 11-bit ids, less the frames
        that the DBC nodes in ``own_nodes`` send (a node need not hear itself: on a transport
        that echoes a sender's frames back, such as python-can's ``udp_multicast``, each echo
        would cost a receive and a decode). Unknown node names raise ``ValueError``."""
        nodes = set(own_nodes)
        unknown = nodes - self.catalog.nodes
        if unknown:
            raise ValueError(
                f"own_nodes: {', '.join(sorted(unknown))} not a DBC node "
                f"(known: {', '.join(sorted(self.catalog.nodes))})"
            )
        return [
            {"can_id": frame_id, "can_mask": STANDARD_ID_MAX, "extended": False}
            for frame_id, plan in sorted(self._by_id.items())
            if not nodes.intersection(plan.spec.senders)
        ]

    def _plan_for(self, name: str) -> _Plan:
        plan = self._by_name.get(name)
        if plan is None:
            raise EncodeError(f"unknown frame {name!r} (not in the DBC)")
        return plan

    # ---------------------------------------------------------------------------------- encode
    def encode(self, name: str, signals: Mapping[str, float | int]) -> can.Message:
        """Build the frame ``name`` from physical ``signals``: every payload signal, no E2E ones.

        Fills AliveCounter (this codec's counter for the frame, advanced per call) and CRC.
        Raises :class:`EncodeError`, naming frame, signal and value, for an unknown frame, a
        missing, unknown or non-numeric signal, or a value outside the DBC range. Values are
        rounded to the signal resolution, never clipped.
        """
        plan = self._by_name.get(name)
        if plan is None:
            raise EncodeError(f"unknown frame {name!r} (not in the DBC)")
        try:
            if len(signals) != plan.payload_count:
                self._raise_key_mismatch(plan, signals)
            word = plan.pack(signals)
        except KeyError:
            self._raise_key_mismatch(plan, signals)
        except TypeError as exc:  # not a mapping
            raise EncodeError(
                f"{name}: signals must map signal names to numbers, got {type(signals).__name__}"
            ) from exc
        counter = self._tx_counter[name]
        data = bytearray((word | counter << 8).to_bytes(FRAME_LENGTH, "little"))
        data[0] = payload_crc(plan.seed, data)
        self._tx_counter[name] = NEXT_ALIVE_COUNTER[counter]
        return can.Message(
            arbitration_id=plan.frame_id, is_extended_id=False, dlc=FRAME_LENGTH, data=data
        )

    @staticmethod
    def _raise_key_mismatch(plan: _Plan, signals: Mapping[str, Any]) -> NoReturn:
        name = plan.spec.name
        given = set(signals)
        e2e = sorted(given.intersection(E2E_SIGNALS))
        if e2e:
            raise EncodeError(f"{name}: {', '.join(e2e)} are set by the codec, do not pass them")
        unknown = sorted(given - plan.payload_names)
        if unknown:
            raise EncodeError(f"{name}: unknown signal(s) {', '.join(unknown)}")
        missing = sorted(plan.payload_names - given)
        raise EncodeError(f"{name}: missing signal(s) {', '.join(missing)}")

    # ---------------------------------------------------------------------------------- decode
    def decode(self, msg: can.Message, received_at: float | None = None) -> DecodedFrame | None:
        """The accepted frame in ``msg``, or None (reason counted in :attr:`rejections`).

        Checks, in order: frame kind, id, length, CRC, alive counter, value ranges.
        ``received_at`` (s) overrides ``msg.timestamp`` as the frame's timestamp. Never raises.
        """
        try:
            frame_id = msg.arbitration_id
            if msg.is_error_frame or msg.is_remote_frame:
                return self._reject(RejectReason.REMOTE_OR_ERROR_FRAME, f"0x{frame_id:03X}")
            plan = None if msg.is_extended_id else self._by_id.get(frame_id)
            if plan is None:
                return self._reject(RejectReason.UNKNOWN_ID, f"0x{frame_id:03X}")
            data = msg.data
            if len(data) != FRAME_LENGTH:
                return self._reject(RejectReason.WRONG_DLC, plan.name)
            if payload_crc(plan.seed, data) != data[0]:
                return self._reject(RejectReason.BAD_CRC, plan.name)
            counter = data[1] & 0x0F
            if counter > ALIVE_COUNTER_MAX:
                return self._reject(RejectReason.OUT_OF_RANGE, plan.name)
            # the alive-counter sequence, as hal.e2e.classify_counter(max_lost=max_lost_frames)
            last = self._rx_last.get(frame_id)
            lost = 0
            if last is not None:
                lost = (counter - last) % ALIVE_COUNTER_MODULUS - 1
                if lost < 0:
                    return self._reject(RejectReason.REPEATED_COUNTER, plan.name)
                if lost:
                    self.lost_frames[plan.name] += lost
                    if lost > self.max_lost_frames:
                        self._rx_last[frame_id] = counter  # resynchronise on the new sequence
                        return self._reject(RejectReason.SKIPPED_COUNTER, plan.name)
            self._rx_last[frame_id] = counter
            signals = plan.unpack(data)
            if signals is None:
                return self._reject(RejectReason.OUT_OF_RANGE, plan.name)
            self.accepted[plan.name] += 1
            return DecodedFrame(
                plan.name,
                frame_id,
                signals,
                msg.timestamp if received_at is None else received_at,
                lost,
            )
        except Exception:  # a malformed object must not take the receive loop down
            return self._reject(RejectReason.MALFORMED, "?")

    def _reject(self, reason: RejectReason, frame: str) -> None:
        """Count a rejection of ``frame`` (name, or hex id if unknown); returns None."""
        self.rejections[reason] += 1
        self.rejections_by_frame[(frame, reason)] += 1

    # ------------------------------------------------------------------------------ state
    def reset_receive_counters(self, name: str | None = None) -> None:
        """Forget the last received alive counter (of one frame, or of all): the next is INITIAL.

        Call it when a sender is known to restart (e.g. after a NodeReset), or after a long
        silence, so the first frame of the new sequence is not rejected as SKIPPED.
        """
        if name is None:
            self._rx_last.clear()
        else:
            self._rx_last.pop(self._plan_for(name).spec.frame_id, None)

    def reset_statistics(self) -> None:
        """Zero :attr:`rejections`, :attr:`rejections_by_frame`, :attr:`accepted`, lost frames."""
        self.rejections.clear()
        self.rejections_by_frame.clear()
        self.accepted.clear()
        self.lost_frames.clear()
