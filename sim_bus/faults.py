"""The fault injector: sits between the CAN bus and the devices of the simulator node.

Every frame the node sends passes :meth:`FaultInjector.outgoing` before it reaches the bus, and
every frame it receives passes :meth:`FaultInjector.incoming` before a device sees it. Faults
are :class:`Fault` records (from the typed ``sim.faults`` entries via :meth:`Fault.from_entry`, or
built in code and passed to :meth:`FaultInjector.add`); each is active on the simulated-time
window ``start_s <= t < end_s`` (``end_s`` None: forever). Kinds:

- ``drop``: the frame is discarded (with ``probability``).
- ``delay``: the frame is held back ``cycles`` Syncs or ``delay_s`` seconds and released at the
  first Sync at which it is due (a cycle's granularity), before that Sync's own frames.
- ``duplicate``: the frame is passed twice (same bytes: a receiver sees a repeated counter).
- ``reorder``: the frame is held and passed right after the next frame on the same path.
- ``corrupt``: one byte (chosen by the RNG) is inverted, so the E2E CRC check fails.
- ``silence``: a device node (``encoder1..4``, ``driverL``, ``driverR``, ``localization``)
  sends nothing; it still receives.
- ``driver_fault``: at ``start_s`` the driver ``node`` latches ``fault`` (``over_temperature``
  or ``over_current``); the cause lasts until ``end_s`` (None: the fault is latched at once and
  its cause is gone, so a FaultReset clears it).
- ``babble``: a foreign node floods id ``frame_id`` (default 0x001) with ``frames_per_cycle``
  frames of random bytes per Sync.
- ``bus_off``: ``node`` (a device; None: the whole simulator node) neither sends nor receives.

Frames are named by the DBC (``frames``, for drop/delay/duplicate/reorder/corrupt); a fault
applies on whichever path its frames travel (received: Sync, TorqueCommandL/R, EStop,
ControllerHeartbeat; sent: WheelEncoder1..4, DriverStatusL/R, LocalizationPose/Twist).
Order on a path: the bus_off/silence gate, then the frame faults in the order they were added,
then reorder. Frames are the compact :data:`hal.packed.Frame` tuples ``(frame_id, data)`` (ids
in SocketCAN's convention, :mod:`hal.frame_port`); a duplicate is the same tuple twice, a
corrupt one a new tuple. Released (delayed) frames pass the gate only. All randomness comes from one
generator seeded with ``sim.seed``; every injected fault is appended to
:attr:`FaultInjector.log` with its simulated time, kind and frame.

Which frames a fault can touch is known per Sync (a window opens or closes only at the
injector's clock, :meth:`FaultInjector.on_sync`): :attr:`FaultInjector.touched_rx` and
:attr:`FaultInjector.touched_tx` hold the frame ids (and, sent, the sender names) that the
paths must look at now, :attr:`FaultInjector.deaf` the devices that are bus-off. A frame outside
them passes :meth:`~FaultInjector.incoming` / :meth:`~FaultInjector.outgoing` unchanged, with no
draw and no log entry, so a caller may hand it on without the call.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from hal.frames import FRAME_LENGTH, STANDARD_ID_MAX, Catalog, FrameSpec
from hal.packed import ID_MASK, Frame
from ssmp_config.schema import FaultWindow

DEVICE_NODES: dict[str, str] = {
    "encoder1": "EncoderNode1",
    "encoder2": "EncoderNode2",
    "encoder3": "EncoderNode3",
    "encoder4": "EncoderNode4",
    "driverL": "DriverL",
    "driverR": "DriverR",
    "localization": "Localization",
}
"""Simulator device node name -> its DBC node (BU_) name."""

DRIVER_FAULTS = ("over_temperature", "over_current")
DEFAULT_BABBLE_ID = 0x001
DEFAULT_BABBLE_FRAMES = 10
INJECTOR_STREAM = 7  # RNG stream of the injector under sim.seed


class FaultError(ValueError):
    """A fault description is malformed; ``key`` names the offending field."""

    def __init__(self, key: str, reason: str) -> None:
        super().__init__(f"{key}: {reason}")
        self.key = key
        self.reason = reason


class FaultKind(enum.StrEnum):
    """What a fault does (the ``kind`` key of a ``sim.faults`` entry)."""

    DROP = "drop"
    DELAY = "delay"
    DUPLICATE = "duplicate"
    REORDER = "reorder"
    CORRUPT = "corrupt"
    SILENCE = "silence"
    DRIVER_FAULT = "driver_fault"
    BABBLE = "babble"
    BUS_OFF = "bus_off"


FRAME_KINDS = frozenset(
    {FaultKind.DROP, FaultKind.DELAY, FaultKind.DUPLICATE, FaultKind.REORDER, FaultKind.CORRUPT}
)
_COMMON_KEYS = ("kind", "start_s", "end_s")
_KIND_KEYS: dict[FaultKind, tuple[str, ...]] = {
    FaultKind.DROP: ("frames", "probability"),
    FaultKind.DELAY: ("frames", "probability", "cycles", "delay_s"),
    FaultKind.DUPLICATE: ("frames", "probability"),
    FaultKind.REORDER: ("frames", "probability"),
    FaultKind.CORRUPT: ("frames", "probability"),
    FaultKind.SILENCE: ("node",),
    FaultKind.DRIVER_FAULT: ("node", "fault"),
    FaultKind.BABBLE: ("frame_id", "frames_per_cycle"),
    FaultKind.BUS_OFF: ("node",),
}
_ALL_KEYS = (
    "kind",
    "frames",
    "probability",
    "start_s",
    "end_s",
    "cycles",
    "delay_s",
    "node",
    "fault",
    "frame_id",
    "frames_per_cycle",
)
_DEFAULTS: dict[str, Any] = {
    "frames": (),
    "probability": 1.0,
    "start_s": 0.0,
    "end_s": None,
    "cycles": 0,
    "delay_s": 0.0,
    "node": None,
    "fault": None,
    "frame_id": DEFAULT_BABBLE_ID,
    "frames_per_cycle": DEFAULT_BABBLE_FRAMES,
}


def _number(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise FaultError(key, f"must be a number, got {value!r}")
    number = float(value)
    if not math.isfinite(number):
        raise FaultError(key, f"must be finite, got {value!r}")
    return number


def _integer(key: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise FaultError(key, f"must be an integer, got {value!r}")
    return int(value)


@dataclass(frozen=True)
class Fault:
    """One injected fault (see the module doc for the kinds and which fields each uses).

    Times are simulated seconds; ``probability`` in [0, 1] applies per matching frame;
    ``frames`` are DBC frame names; ``node`` a device node name (:data:`DEVICE_NODES`).
    Fields a kind does not use must keep their defaults.
    """

    kind: FaultKind | str
    frames: tuple[str, ...] = ()
    probability: float = 1.0
    start_s: float = 0.0
    end_s: float | None = None
    cycles: int = 0
    delay_s: float = 0.0
    node: str | None = None
    fault: str | None = None
    frame_id: int = DEFAULT_BABBLE_ID
    frames_per_cycle: int = DEFAULT_BABBLE_FRAMES

    def __post_init__(self) -> None:
        try:
            kind = FaultKind(self.kind)
        except ValueError:
            known = ", ".join(k.value for k in FaultKind)
            raise FaultError("kind", f"must be one of {known}; got {self.kind!r}") from None
        object.__setattr__(self, "kind", kind)
        for key in _ALL_KEYS[1:]:
            if key in _KIND_KEYS[kind] or key in _COMMON_KEYS:
                continue
            if getattr(self, key) != _DEFAULTS[key]:
                raise FaultError(key, f"not used by kind {kind.value}")
        self._check_window()
        if kind in FRAME_KINDS:
            self._check_frames()
        if kind is FaultKind.DELAY:
            self._check_delay()
        if kind in (FaultKind.SILENCE, FaultKind.DRIVER_FAULT, FaultKind.BUS_OFF):
            self._check_node(kind)
        if kind is FaultKind.DRIVER_FAULT and self.fault not in DRIVER_FAULTS:
            known = ", ".join(DRIVER_FAULTS)
            raise FaultError("fault", f"must be one of {known}; got {self.fault!r}")
        if kind is FaultKind.BABBLE:
            frame_id = _integer("frame_id", self.frame_id)
            if not 0 <= frame_id <= STANDARD_ID_MAX:
                raise FaultError("frame_id", f"must be an 11-bit id 0..0x7FF, got {frame_id!r}")
            count = _integer("frames_per_cycle", self.frames_per_cycle)
            if count < 1:
                raise FaultError("frames_per_cycle", f"must be >= 1, got {count!r}")
            object.__setattr__(self, "frame_id", frame_id)
            object.__setattr__(self, "frames_per_cycle", count)

    def _check_window(self) -> None:
        start = _number("start_s", self.start_s)
        if start < 0.0:
            raise FaultError("start_s", f"must be >= 0 s, got {self.start_s!r}")
        object.__setattr__(self, "start_s", start)
        if self.end_s is not None:
            end = _number("end_s", self.end_s)
            if end <= start:
                raise FaultError("end_s", f"must be > start_s {start!r} s, got {self.end_s!r}")
            object.__setattr__(self, "end_s", end)
        probability = _number("probability", self.probability)
        if not 0.0 <= probability <= 1.0:
            raise FaultError("probability", f"must be in [0, 1], got {self.probability!r}")
        object.__setattr__(self, "probability", probability)

    def _check_frames(self) -> None:
        frames = self.frames
        if isinstance(frames, str) or not isinstance(frames, Sequence) or not frames:
            raise FaultError("frames", f"must be a non-empty list of frame names, got {frames!r}")
        for index, name in enumerate(frames):
            if not isinstance(name, str) or not name:
                raise FaultError(f"frames[{index}]", f"must be a frame name, got {name!r}")
        object.__setattr__(self, "frames", tuple(frames))

    def _check_delay(self) -> None:
        cycles = _integer("cycles", self.cycles)
        delay = _number("delay_s", self.delay_s)
        if cycles < 0:
            raise FaultError("cycles", f"must be >= 0, got {cycles!r}")
        if delay < 0.0:
            raise FaultError("delay_s", f"must be > 0 s, got {self.delay_s!r}")
        if (cycles > 0) == (delay > 0.0):
            raise FaultError("cycles", "kind delay needs exactly one of cycles (>= 1) or delay_s")
        object.__setattr__(self, "cycles", cycles)
        object.__setattr__(self, "delay_s", delay)

    def _check_node(self, kind: FaultKind) -> None:
        node = self.node
        if node is None and kind is FaultKind.BUS_OFF:
            return
        allowed = ("driverL", "driverR") if kind is FaultKind.DRIVER_FAULT else tuple(DEVICE_NODES)
        if node not in allowed:
            raise FaultError("node", f"must be one of {', '.join(allowed)}; got {node!r}")

    @classmethod
    def from_entry(cls, entry: FaultWindow) -> Fault:
        """One typed ``sim.faults`` entry (a dataclass of :data:`FAULT_KINDS`, validated key by
        key at load); :class:`FaultError` names the key a rule between keys breaks."""
        return cls(**{f.name: getattr(entry, f.name) for f in dataclasses.fields(entry)})

    def active(self, time_s: float) -> bool:
        """True on the window ``start_s <= time_s < end_s``."""
        return self.start_s <= time_s and (self.end_s is None or time_s < self.end_s)


@dataclass(frozen=True)
class InjectedFault:
    """One logged injection: simulated time (s), kind, frame (name, hex id or node) and what
    happened (``path`` is ``rx``, ``tx`` or ``-`` for node-level events)."""

    time_s: float
    kind: FaultKind
    frame: str
    path: str
    detail: str = ""


@dataclass(frozen=True)
class DriverFaultEvent:
    """A driver fault due now: driver ``node``, ``fault`` kind, cause duration (s)."""

    node: str
    fault: str
    duration_s: float


class _Everything(frozenset):  # type: ignore[type-arg]
    """The set that contains everything: a path every frame of which must be looked at."""

    def __contains__(self, item: object) -> bool:
        return True

    def __bool__(self) -> bool:  # not an empty set, though it lists nothing
        return True


EVERYTHING: frozenset[object] = _Everything()
"""A :attr:`FaultInjector.touched_rx` / ``touched_tx`` that touches every frame."""


@dataclass(frozen=True)
class _Delayed:
    due_sync: int  # released at the Sync with this index (0: no cycle condition)
    due_time_us: int  # ... and not before this simulated time (µs)
    path: str
    message: Frame


class FaultInjector:
    """Applies :class:`Fault` records to the node's receive and send paths (see module doc).

    ``catalog`` names frames and tells which DBC node sends or receives each; ``seed`` seeds
    the generator (stream :data:`INJECTOR_STREAM` of ``sim.seed``). The node calls
    :meth:`on_sync` once per Sync (the injector's clock), then :meth:`due`, :meth:`babble`,
    and routes every frame through :meth:`incoming` / :meth:`outgoing`.
    """

    def __init__(self, catalog: Catalog, faults: Sequence[Fault] = (), *, seed: int = 0) -> None:
        self._by_name: dict[str, FrameSpec] = {f.name: f for f in catalog.frames}
        self._by_id: dict[int, FrameSpec] = {f.frame_id: f for f in catalog.frames}
        self._rng = np.random.default_rng([int(seed), INJECTOR_STREAM])
        self._faults: list[Fault] = []
        self._triggered: set[int] = set()
        self._delayed: list[_Delayed] = []
        self._held: dict[str, Frame | None] = {"rx": None, "tx": None}
        self._time_us = 0
        self._sync_index = 0
        self.log: list[InjectedFault] = []
        self.touched_rx: frozenset[object] = frozenset()  # received frame ids to look at now
        self.touched_tx: frozenset[object] = frozenset()  # sent frame ids and senders, now
        self.deaf: frozenset[str] = frozenset()  # device nodes that are bus-off now
        for fault in faults:
            self.add(fault)

    # ------------------------------------------------------------------ configuration
    @property
    def faults(self) -> tuple[Fault, ...]:
        """The faults, in the order they were added."""
        return tuple(self._faults)

    def add(self, fault: Fault) -> None:
        """Add ``fault``; ValueError if it names a frame the DBC does not define."""
        if not isinstance(fault, Fault):
            raise FaultError("fault", f"must be a Fault, got {type(fault).__name__}")
        for name in fault.frames:
            if name not in self._by_name:
                raise FaultError("frames", f"{name!r} is not a frame of the DBC")
        self._faults.append(fault)
        self._refresh()

    @property
    def idle(self) -> bool:
        """True while no fault has been added: nothing is ever delayed, babbled or logged."""
        return not self._faults

    def _refresh(self) -> None:
        """Recompute :attr:`touched_rx`, :attr:`touched_tx` and :attr:`deaf` for the current
        clock and held frames (a superset of what the paths would change is enough)."""
        time_s = self.time_s
        active = [fault for fault in self._faults if fault.active(time_s)]
        bus_off = {fault.node for fault in active if fault.kind is FaultKind.BUS_OFF}
        silent = {fault.node for fault in active if fault.kind is FaultKind.SILENCE}
        frame_ids = {
            self._by_name[name].frame_id
            for fault in active
            if fault.kind in FRAME_KINDS
            for name in fault.frames
        }
        everything = None in bus_off  # the whole node is bus-off
        self.deaf = frozenset(DEVICE_NODES) if everything else frozenset(map(str, bus_off))
        held_rx, held_tx = self._held["rx"] is not None, self._held["tx"] is not None
        self.touched_rx = EVERYTHING if everything or held_rx else frozenset(frame_ids)
        senders = {str(node) for node in bus_off | silent}
        self.touched_tx = EVERYTHING if everything or held_tx else frozenset(frame_ids | senders)

    @property
    def time_s(self) -> float:
        """The injector's clock: simulated time of the latest Sync (s)."""
        return self._time_us / 1e6

    @property
    def pending(self) -> int:
        """Frames currently held back (delayed or waiting to be reordered)."""
        held = sum(1 for m in self._held.values() if m is not None)
        return len(self._delayed) + held

    # ------------------------------------------------------------------ clock
    def on_sync(self, time_us: int) -> list[DriverFaultEvent]:
        """Advance the clock to a Sync at ``time_us`` (simulated µs); the driver faults due."""
        self._time_us = int(time_us)
        self._sync_index += 1
        if not self._faults:
            return []
        events = []
        time_s = self.time_s
        for index, fault in enumerate(self._faults):
            if fault.kind is not FaultKind.DRIVER_FAULT or index in self._triggered:
                continue
            if fault.active(time_s):
                self._triggered.add(index)
                duration = 0.0 if fault.end_s is None else fault.end_s - time_s
                node, kind = str(fault.node), str(fault.fault)
                events.append(DriverFaultEvent(node, kind, duration))
                self._record(fault.kind, node, "-", kind)
        self._refresh()
        return events

    def due(self, path: str) -> list[Frame]:
        """Delayed frames of ``path`` (``rx``/``tx``) due at the current Sync, in order."""
        ready: list[Frame] = []
        waiting: list[_Delayed] = []
        for held in self._delayed:  # kept in the order the frames were delayed
            is_due = held.due_sync <= self._sync_index and held.due_time_us <= self._time_us
            if held.path == path and is_due:
                ready.append(held.message)
            else:
                waiting.append(held)
        self._delayed = waiting
        return ready

    def babble(self) -> list[Frame]:
        """The babbling frames of this cycle (random payloads, DLC 8)."""
        out: list[Frame] = []
        time_s = self.time_s
        for fault in self._faults:
            if fault.kind is not FaultKind.BABBLE or not fault.active(time_s):
                continue
            payload = self._rng.integers(0, 256, size=(fault.frames_per_cycle, FRAME_LENGTH))
            for row in payload:
                out.append((fault.frame_id, bytes(int(b) for b in row)))
            self._record(
                fault.kind, f"0x{fault.frame_id:03X}", "tx", f"{fault.frames_per_cycle} frames"
            )
        return out

    # ------------------------------------------------------------------ gates
    def node_bus_off(self, node: str | None = None) -> bool:
        """True while ``node`` (None: the whole simulator node) is in a bus-off window."""
        time_s = self.time_s
        for fault in self._faults:
            if (
                fault.kind is FaultKind.BUS_OFF
                and fault.active(time_s)
                and (fault.node is None or fault.node == node)
            ):
                return True
        return False

    def hears(self, node: str, message: Frame) -> bool:
        """True if device ``node`` receives ``message`` (False while it is bus-off)."""
        if self._faults and self.node_bus_off(node):
            self._record(FaultKind.BUS_OFF, self.frame_name(message), "rx", f"{node} bus-off")
            return False
        return True

    def _gate(self, message: Frame, path: str, sender: str | None) -> bool:
        """False if the bus_off / silence gate stops ``message`` on ``path``."""
        name = self.frame_name(message)
        if self.node_bus_off(None) or (sender is not None and self.node_bus_off(sender)):
            self._record(FaultKind.BUS_OFF, name, path, "bus-off")
            return False
        if sender is not None:
            time_s = self.time_s
            for fault in self._faults:
                silent = fault.kind is FaultKind.SILENCE and fault.node == sender
                if silent and fault.active(time_s):
                    self._record(FaultKind.SILENCE, name, path, f"{sender} silent")
                    return False
        return True

    # ------------------------------------------------------------------ paths
    def incoming(self, message: Frame) -> list[Frame]:
        """Frames to hand to the devices for one received ``message`` (0, 1 or more)."""
        if not self._faults:
            return [message]
        if not self._gate(message, "rx", None):
            return []
        return self._reorder(self._frame_faults(message, "rx"), "rx")

    def outgoing(self, message: Frame, sender: str | None) -> list[Frame]:
        """Frames to put on the bus for one ``message`` sent by device ``sender``."""
        if not self._faults:
            return [message]
        if not self._gate(message, "tx", sender):
            return []
        return self._reorder(self._frame_faults(message, "tx"), "tx")

    def released(self, message: Frame, path: str, sender: str | None) -> bool:
        """True if a released (delayed) frame still passes the gate."""
        return self._gate(message, path, sender)

    def frame_name(self, message: Frame) -> str:
        """DBC name of ``message``, or its hex id (without the kind flags)."""
        spec = self._by_id.get(message[0])
        return spec.name if spec is not None else f"0x{message[0] & ID_MASK:03X}"

    def sender_of(self, message: Frame) -> str | None:
        """Device node that sends ``message`` according to the DBC, if any."""
        spec = self._by_id.get(message[0])
        if spec is None:
            return None
        for node, dbc_node in DEVICE_NODES.items():
            if dbc_node in spec.senders:
                return node
        return None

    def _hits(self, fault: Fault, name: str) -> bool:
        if fault.kind not in FRAME_KINDS or name not in fault.frames:
            return False
        if not fault.active(self.time_s):
            return False
        return fault.probability >= 1.0 or float(self._rng.random()) < fault.probability

    def _frame_faults(self, message: Frame, path: str) -> list[Frame]:
        name = self.frame_name(message)
        frames = [message]
        for fault in self._faults:
            if not frames:
                break
            if fault.kind is FaultKind.REORDER:
                continue
            result: list[Frame] = []
            for frame in frames:
                if not self._hits(fault, name):
                    result.append(frame)
                    continue
                result.extend(self._apply(fault, frame, name, path))
            frames = result
        return frames

    def _apply(self, fault: Fault, frame: Frame, name: str, path: str) -> list[Frame]:
        kind = fault.kind
        if kind is FaultKind.DROP:
            self._record(kind, name, path)
            return []
        if kind is FaultKind.DUPLICATE:
            self._record(kind, name, path)
            return [frame, frame]  # the same bytes twice: a repeated alive counter
        if kind is FaultKind.CORRUPT:
            index = int(self._rng.integers(0, FRAME_LENGTH))
            data = bytearray(frame[1])
            data[index] ^= 0xFF
            self._record(kind, name, path, f"byte {index} inverted")
            return [(frame[0], bytes(data))]
        # delay
        if fault.cycles > 0:
            due_sync, due_time = self._sync_index + fault.cycles, 0
            detail = f"{fault.cycles} cycles"
        else:
            due_sync, due_time = 0, self._time_us + round(fault.delay_s * 1e6)
            detail = f"{fault.delay_s:g} s"
        self._delayed.append(_Delayed(due_sync, due_time, path, frame))
        self._record(kind, name, path, detail)
        return []

    def _reorder(self, frames: list[Frame], path: str) -> list[Frame]:
        out: list[Frame] = []
        for frame in frames:
            held = self._held[path]
            if held is not None:
                out.extend((frame, held))
                self._held[path] = None
                self._refresh()
                continue
            name = self.frame_name(frame)
            if any(f.kind is FaultKind.REORDER and self._hits(f, name) for f in self._faults):
                self._held[path] = frame
                self._record(FaultKind.REORDER, name, path, "held for the next frame")
                self._refresh()
                continue
            out.append(frame)
        return out

    def _record(self, kind: FaultKind, frame: str, path: str, detail: str = "") -> None:
        self.log.append(InjectedFault(self.time_s, kind, frame, path, detail))
