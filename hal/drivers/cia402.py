"""A motor driver behind CANopen CiA 402 (cyclic synchronous torque) through ``canopen``.

The adapter uses canopen's SDO client, PDO maps, NMT master and heartbeat consumer, and runs
the CiA 402 power state machine itself (not ``canopen.BaseNode402``, whose state changes poll
the wall clock with their own fixed timeouts).

SDO only at start-up: construction configures the drive by SDO (device type, mode 10, rated
torque, heartbeat producer, PDO mapping; each round trip bounded by ``sdo_timeout_s``), then
starts it by NMT and returns without waiting for a heartbeat. After that the adapter refuses
SDO: everything the control loop does goes by PDO, one frame per call, and never waits.

Cycle (mode 10, CST): the runtime sends SYNC at the start of each control cycle; the drive
applies RPDO 1 (controlword, target torque) received before that SYNC and answers with TPDO 1
(statusword, torque actual, error code). :meth:`Cia402Driver.enable` steps the power state
machine one transition per call, chosen from the latest TPDO statusword (shutdown, switch on,
enable operation: OPERATION ENABLED after three cycles); :meth:`~Cia402Driver.disable` sends
disable voltage; :meth:`~Cia402Driver.reset_fault` is the fault-reset *level* (controlword
bit 7): the drive resets on its rising edge.

Heartbeat: the latest heartbeat the network delivered decides, never a wait. Until the first
OPERATIONAL heartbeat (at most ``heartbeat_timeout_s`` after the adapter first looks) the drive
is *awaited*: no status, enable holds it at disable voltage; afterwards a heartbeat older than
``heartbeat_timeout_s`` or one reporting another NMT state is *lost*: enable raises.

Time: methods take ``now`` (host seconds, the runtime's clock). The adapter never reads a
clock; a TPDO or heartbeat counts as received at the ``now`` of the first call that sees it,
so freshness is exact to one call period (call ``status``/``is_fresh`` every cycle).

Threads: on a real bus canopen's notifier thread feeds the network during the SDO start-up
only; then :func:`hal.drivers.canopen_feed.take_over_feed` stops it and the runtime's own
thread feeds it as it reads the bus (one reader, no thread hand-over per frame); on a lockstep
bus :class:`hal.drivers.canopen_feed.SynchronousFeed` feeds it from the runtime's thread from
the start (:func:`build_drivers` picks).

Units: torque in N·m at the wheel shaft (``gear_ratio`` = wheel torque / motor torque);
on the bus ‰ of the motor rated torque.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import can
import canopen
from canopen.objectdictionary import ObjectDictionary, ObjectDictionaryError, ODVariable
from canopen.pdo import PdoMap, PdoVariable
from canopen.sdo.exceptions import SdoAbortedError, SdoError

from hal.drivers import cia402_od as p
from hal.drivers.base import (
    DriverError,
    DriverFault,
    DriverSide,
    DriverState,
    DriverStatus,
    MotorDriver,
)
from hal.drivers.canopen_feed import (
    NOTIFIER_CYCLE_S,
    NetworkHandOver,
    SynchronousFeed,
    take_over_feed,
)
from hal.drivers.cia402_od import Cia402State, Controlword
from hal.drivers.factory import DriverSet
from hal.frame_port import FramePort, MessagePort
from hal.lockstep_bus import LockstepBus
from ssmp_config.schema import DriversSection

_NMT_OPERATIONAL = 5
_HEARTBEAT_ALIVE = "alive"
_HEARTBEAT_AWAITED = "awaited"
_HEARTBEAT_LOST = "lost"
#: Relative difference allowed between the configured rated torque and 0x6076 × gear ratio.
RATED_TORQUE_TOLERANCE = 0.01
#: SDO abort codes meaning "this drive has no such object" (0x6076 is optional).
_ABORT_NO_OBJECT = (0x06020000, 0x06090011, 0x060A0023)

#: Enable path: the command that leads on from each state (to READY TO SWITCH ON, SWITCHED
#: ON, OPERATION ENABLED; quick stop goes back to SWITCH ON DISABLED first).
_ENABLE_STEPS: dict[Cia402State, Controlword] = {
    Cia402State.SWITCH_ON_DISABLED: Controlword.SHUTDOWN,
    Cia402State.READY_TO_SWITCH_ON: Controlword.SWITCH_ON,
    Cia402State.SWITCHED_ON: Controlword.ENABLE_OPERATION,
    Cia402State.QUICK_STOP_ACTIVE: Controlword.DISABLE_VOLTAGE,
}
_FAULT_STATES = (Cia402State.FAULT, Cia402State.FAULT_REACTION_ACTIVE)

_BUS_ERRORS = (SdoError, can.CanError, ObjectDictionaryError, RuntimeError)


class Cia402ConfigError(DriverError, ValueError):
    """The adapter's settings are invalid or contradict what the drive reports."""


def _positive(name: str, value: float, *, low: float = 0.0, high: float = math.inf) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise Cia402ConfigError(f"{name} must be a number, got {value!r}")
    if not (math.isfinite(value) and value > low and value <= high):
        raise Cia402ConfigError(f"{name} must be in ({low}, {high}], got {value!r}")
    return float(value)


def _load_dictionary(
    source: str | Path | ObjectDictionary | None, node_id: int
) -> ObjectDictionary:
    if source is None:
        dictionary = p.build_host_object_dictionary()
    elif isinstance(source, ObjectDictionary):
        dictionary = source
    else:
        try:
            dictionary = canopen.import_od(str(source), node_id)
        except (OSError, ValueError, ObjectDictionaryError) as exc:
            raise Cia402ConfigError(f"object_dictionary {str(source)!r}: {exc}") from exc
    try:
        p.check_required_objects(dictionary)
    except p.ObjectDictionaryMismatchError as exc:
        raise Cia402ConfigError(f"object_dictionary: {exc}") from exc
    return dictionary


class Cia402Driver(MotorDriver):
    """One CiA 402 drive on a caller-owned, connected ``canopen.Network``.

    Construction runs the start-up (NMT pre-operational, mode 10, PDO mapping, heartbeat
    producer, NMT start) and raises :class:`DriverError` (the drive is absent, refuses, or
    reports otherwise than configured) within a bounded time.

    ``rated_torque_nm``: wheel-shaft torque at 1000 ‰ (0x6076 × ``gear_ratio`` when the drive
    reports 0x6076; it must agree within 1 %). ``torque_limit_nm``: largest |torque| accepted
    by :meth:`set_torque` (default: the rated torque). ``status_timeout_s``: TPDO age after
    which the status is stale. ``heartbeat_timeout_s``: heartbeat silence after which the
    drive counts as lost; 0x1017 is set to a third of it unless already at most half of it.
    ``sdo_timeout_s``: one SDO round trip. ``state_change_polls``: 0x6061 reads allowed to
    confirm the mode at start-up. ``reverse_direction``: the motor turns backwards for
    positive torque.
    ``object_dictionary``: the vendor's EDS/DCF path or an ObjectDictionary (default: the
    built-in one of :mod:`hal.drivers.cia402_od`).
    """

    def __init__(
        self,
        side: DriverSide,
        network: canopen.Network,
        node_id: int,
        *,
        rated_torque_nm: float,
        status_timeout_s: float,
        heartbeat_timeout_s: float,
        sdo_timeout_s: float,
        torque_limit_nm: float | None = None,
        gear_ratio: float = 1.0,
        reverse_direction: bool = False,
        state_change_polls: int = 20,
        object_dictionary: str | Path | ObjectDictionary | None = None,
    ) -> None:
        if not isinstance(side, DriverSide):
            raise Cia402ConfigError(f"side must be a DriverSide, got {side!r}")
        if isinstance(node_id, bool) or not isinstance(node_id, int) or not 1 <= node_id <= 127:
            raise Cia402ConfigError(f"node_id must be an integer 1..127, got {node_id!r}")
        if (
            isinstance(state_change_polls, bool)
            or not isinstance(state_change_polls, int)
            or (not 1 <= state_change_polls <= 1000)
        ):
            raise Cia402ConfigError(
                f"state_change_polls must be an integer 1..1000, got {state_change_polls!r}"
            )
        self.side = side
        self._name = f"CiA 402 drive node {node_id} ({side.value})"
        self._configured_rated_nm = _positive("rated_torque_nm", rated_torque_nm)
        self._status_timeout_s = _positive("status_timeout_s", status_timeout_s)
        self._heartbeat_timeout_s = _positive(
            "heartbeat_timeout_s", heartbeat_timeout_s, low=0.003, high=196.0
        )
        self._sdo_timeout_s = _positive("sdo_timeout_s", sdo_timeout_s, high=10.0)
        self._gear_ratio = _positive("gear_ratio", gear_ratio)
        self._limit_request = (
            None if torque_limit_nm is None else _positive("torque_limit_nm", torque_limit_nm)
        )
        self._sign = -1.0 if reverse_direction else 1.0
        self._polls = state_change_polls
        self._network = network
        if node_id in network:
            raise Cia402ConfigError(f"node_id {node_id} is already a node of this network")
        self._dictionary = _load_dictionary(object_dictionary, node_id)

        self._rated_nm = self._configured_rated_nm
        self._torque_limit_nm = self._limit_request or self._rated_nm
        self._commanded: int = Controlword.DISABLE_VOLTAGE
        self._closed = False
        # Written by the notifier thread (one writer), replaced whole so readers see a
        # consistent tuple: (sequence, statusword, torque actual ‰, error code).
        self._tpdo_sample: tuple[int, int, int, int] | None = None
        self.malformed_status_count = 0
        # (heartbeats received, last NMT state code)
        self._heartbeat_sample: tuple[int, int] = (0, 0)
        # Host-time stamps, touched only by the caller's thread.
        self._seen_tpdo_sequence = 0
        self._tpdo_stamp: float | None = None
        self._seen_heartbeats = 0
        self._heartbeat_stamp: float | None = None
        self._watch_since: float | None = None  # host time of the first look at the drive
        self._operational_seen = False
        self._started = False  # start-up done: no more SDO

        self._node = canopen.RemoteNode(node_id, self._dictionary)
        self._node.sdo.RESPONSE_TIMEOUT = self._sdo_timeout_s
        self._node.sdo.MAX_RETRIES = 1
        network.add_node(self._node)
        self._node.nmt.add_heartbeat_callback(self._on_heartbeat)
        self._rpdo_controlword: PdoVariable | None = None
        self._rpdo_torque: PdoVariable | None = None
        try:
            self._start_up()
        except BaseException:
            self.close()
            raise

    # --- read-only views --------------------------------------------------------------------

    @property
    def node_id(self) -> int:
        return self._node.id

    @property
    def rated_torque_nm(self) -> float:
        """Wheel-shaft torque at 1000 ‰ in use (from 0x6076 when the drive reports it)."""
        return self._rated_nm

    @property
    def torque_limit_nm(self) -> float:
        return self._torque_limit_nm

    @property
    def received_status_count(self) -> int:
        """TPDO 1 frames received and decoded since start-up (diagnostics, test sync)."""
        sample = self._tpdo_sample
        return 0 if sample is None else sample[0]

    @property
    def node(self) -> canopen.RemoteNode:
        """The canopen RemoteNode (for diagnostics; do not reconfigure its PDOs)."""
        return self._node

    def heartbeat_lost(self, now: float) -> bool:
        """True when no heartbeat came for ``heartbeat_timeout_s`` or the last one reports an
        NMT state other than OPERATIONAL (the drive rebooted or was stopped)."""
        self._observe(now)
        return self._heartbeat_condition(now) == _HEARTBEAT_LOST

    def heartbeat_state(self, now: float) -> str:
        """``"alive"``, ``"awaited"`` (start-up, no OPERATIONAL heartbeat yet) or ``"lost"``
        (module doc)."""
        self._observe(now)
        return self._heartbeat_condition(now)

    # --- MotorDriver ------------------------------------------------------------------------

    def enable(self, now: float) -> None:
        """One step towards OPERATION ENABLED, by RPDO 1 (no SDO, never waits).

        The step is chosen from the latest TPDO statusword: SWITCH ON DISABLED -> shutdown,
        READY TO SWITCH ON -> switch on, SWITCHED ON -> enable operation, QUICK STOP ACTIVE ->
        disable voltage; the drive takes it at the next SYNC and reports the new state in that
        SYNC's TPDO, so a drive is enabled three control cycles after the first call (call once
        per cycle until :meth:`status` reports ENABLED). Before the first OPERATIONAL heartbeat
        (start-up) or the first TPDO the drive is held at disable voltage. Raises DriverError in
        FAULT (naming the error code) and when the heartbeat is lost."""
        self._observe(now)
        heartbeat = self._heartbeat_condition(now)
        if heartbeat == _HEARTBEAT_LOST:
            raise DriverError(f"{self._name}: cannot enable, {self._heartbeat_why(now)}")
        state = self._latest_state()
        if heartbeat == _HEARTBEAT_AWAITED or state is None:
            self._step(Controlword.DISABLE_VOLTAGE)
            return
        if state in _FAULT_STATES:
            code = self._latest_error_code()
            raise DriverError(
                f"{self._name}: cannot enable in {state.value.upper()} "
                f"(error code 0x{code:04X}); call reset_fault first"
            )
        if state is Cia402State.OPERATION_ENABLED:
            self._step(Controlword.ENABLE_OPERATION)
        elif state is Cia402State.NOT_READY_TO_SWITCH_ON:
            self._step(Controlword.DISABLE_VOLTAGE)  # self-test: SWITCH ON DISABLED follows
        else:
            self._step(_ENABLE_STEPS[state])

    def disable(self, now: float) -> None:
        """Zero torque and disable voltage by RPDO 1 (SWITCH ON DISABLED at the next SYNC,
        seen in that SYNC's TPDO). No SDO, never waits."""
        self._observe(now)
        self._step(Controlword.DISABLE_VOLTAGE)

    def set_torque(self, torque_nm: float, now: float) -> None:
        """Send ``torque_nm`` (wheel shaft, N·m) by RPDO 1; it acts at the next SYNC.

        Raises DriverError for a non-finite value, |torque| above ``torque_limit_nm``, or a
        non-zero torque while the adapter is not commanding enable operation.
        """
        self._observe(now)
        if (
            isinstance(torque_nm, bool)
            or not isinstance(torque_nm, int | float)
            or (not math.isfinite(torque_nm))
        ):
            raise DriverError(f"{self._name}: torque {torque_nm!r} N·m is not a finite number")
        if abs(torque_nm) > self._torque_limit_nm:
            raise DriverError(
                f"{self._name}: torque {torque_nm:.4g} N·m exceeds torque_limit_nm "
                f"{self._torque_limit_nm:.4g} N·m"
            )
        if torque_nm != 0 and self._commanded != Controlword.ENABLE_OPERATION:
            raise DriverError(
                f"{self._name}: torque {torque_nm:.4g} N·m commanded while not enabled"
            )
        self._set_rpdo(self._commanded, self.torque_to_permille(torque_nm))

    def reset_fault(self, now: float) -> None:
        """Fault-reset level high: controlword bit 7 by RPDO 1, zero torque (no SDO, never
        waits). The drive resets on the *rising edge* at a SYNC (FAULT -> SWITCH ON DISABLED,
        if the cause is gone): the caller sends the level low first (:meth:`disable`), then
        high for a few cycles, then low again, and reads the outcome from :meth:`status`
        (``firmware_py.safety.fault_reset`` does exactly this)."""
        self._observe(now)
        self._step(Controlword.FAULT_RESET)

    def status(self, now: float) -> DriverStatus | None:
        """The latest TPDO decoded, or None when none arrived within ``status_timeout_s``.

        ``faults`` holds the error-code mapping, INTERNAL for a FAULT without a known code or
        an undecodable statusword, and HEARTBEAT_LOST while the heartbeat is lost.
        """
        self._observe(now)
        sample = self._tpdo_sample
        if sample is None or not self._status_fresh(now):
            return None
        heartbeat = self._heartbeat_condition(now)
        if heartbeat == _HEARTBEAT_AWAITED:
            return None  # start-up: the drive is not yet OPERATIONAL on the network
        _, statusword, torque_permille, error_code = sample
        try:
            state = p.driver_state_of(p.decode_statusword(statusword))
            faults = p.fault_of_error_code(error_code)
        except ValueError:
            state, faults = DriverState.UNKNOWN, DriverFault.INTERNAL
        if state is DriverState.FAULT and faults == DriverFault.NONE:
            faults = DriverFault.INTERNAL
        if heartbeat == _HEARTBEAT_LOST:
            faults |= DriverFault.HEARTBEAT_LOST
        assert self._tpdo_stamp is not None
        return DriverStatus(
            side=self.side,
            state=state,
            faults=faults,
            measured_torque_nm=self.permille_to_torque(torque_permille),
            timestamp=self._tpdo_stamp,
            error_code=error_code,
        )

    @property
    def last_heard(self) -> float | None:
        """Host time (s) the latest status TPDO was first seen (None before the first)."""
        return self._tpdo_stamp

    def is_fresh(self, now: float) -> bool:
        """TPDO younger than ``status_timeout_s`` and heartbeat alive in OPERATIONAL."""
        self._observe(now)
        return self._status_fresh(now) and self._heartbeat_condition(now) == _HEARTBEAT_ALIVE

    def close(self) -> None:
        """Leave the network (SDO, heartbeat, EMCY and PDO subscriptions). Idempotent; sends
        nothing (call :meth:`disable` first to stop the drive)."""
        if self._closed:
            return
        self._closed = True
        subscribers = self._network.subscribers
        for pdo_map in (self._node.rpdo[1], self._node.tpdo[1]):
            for can_id, callbacks in list(subscribers.items()):
                if pdo_map.on_message in callbacks:
                    self._network.unsubscribe(can_id, pdo_map.on_message)
        if self._network.nodes.get(self._node.id) is self._node:
            del self._network[self._node.id]

    # --- scaling ----------------------------------------------------------------------------

    def torque_to_permille(self, torque_nm: float) -> int:
        """Wheel torque (N·m) -> target torque 0x6071 (‰ of rated, INTEGER16, rounded)."""
        permille = round(self._sign * torque_nm / self._rated_nm * p.PERMILLE_PER_UNIT)
        if not p.INT16_MIN <= permille <= p.INT16_MAX:
            raise DriverError(
                f"{self._name}: torque {torque_nm} N·m is {permille} ‰, outside INTEGER16"
            )
        return permille

    def permille_to_torque(self, permille: int) -> float:
        """Torque actual 0x6077 (‰ of rated) -> wheel torque (N·m)."""
        return self._sign * permille * self._rated_nm / p.PERMILLE_PER_UNIT

    # --- start-up ---------------------------------------------------------------------------

    def _start_up(self) -> None:
        self._nmt("PRE-OPERATIONAL")
        device_type = self._sdo_read(p.DEVICE_TYPE)
        if device_type & 0xFFFF != p.DEVICE_PROFILE_CIA402:
            raise DriverError(
                f"{self._name}: device type 0x1000 = 0x{device_type:08X}, "
                f"not a CiA {p.DEVICE_PROFILE_CIA402} drive"
            )
        self._sdo_write(p.TARGET_TORQUE, 0)
        self._sdo_write(p.CONTROLWORD, Controlword.DISABLE_VOLTAGE)
        self._sdo_write(p.MODES_OF_OPERATION, p.MODE_CYCLIC_SYNC_TORQUE)
        self._confirm_mode()
        self._rated_nm = self._resolve_rated_torque()
        self._torque_limit_nm = self._resolve_torque_limit()
        self._configure_heartbeat_producer()
        rpdo = self._configure_pdo(self._node.rpdo[1], p.RPDO1_LAYOUT, 0x200 + self.node_id)
        tpdo = self._configure_pdo(self._node.tpdo[1], p.TPDO1_LAYOUT, 0x180 + self.node_id)
        self._rpdo_controlword = rpdo[p.CONTROLWORD]
        self._rpdo_torque = rpdo[p.TARGET_TORQUE]
        tpdo.add_callback(self._on_tpdo)
        self._set_rpdo_data(Controlword.DISABLE_VOLTAGE, 0)
        self._nmt("OPERATIONAL")
        # no wait for the heartbeat here: the next one may only come on a later SYNC/timer
        # (single-threaded lockstep would deadlock); enable() and status() read the latest
        # heartbeat state instead (awaited for heartbeat_timeout_s, then lost)
        self._started = True

    def _confirm_mode(self) -> None:
        for _ in range(self._polls):
            display = self._sdo_read(p.MODES_OF_OPERATION_DISPLAY)
            if display == p.MODE_CYCLIC_SYNC_TORQUE:
                return
        raise DriverError(
            f"{self._name}: modes of operation display 0x6061 = {display} after writing "
            f"0x6060 = {p.MODE_CYCLIC_SYNC_TORQUE} (cyclic synchronous torque)"
        )

    def _resolve_rated_torque(self) -> float:
        reported_mnm = self._sdo_read_optional(p.MOTOR_RATED_TORQUE)
        if not reported_mnm:
            return self._configured_rated_nm
        drive_nm = reported_mnm / 1000.0 * self._gear_ratio
        if abs(drive_nm - self._configured_rated_nm) > (
            RATED_TORQUE_TOLERANCE * self._configured_rated_nm
        ):
            raise Cia402ConfigError(
                f"{self._name}: rated_torque_nm = {self._configured_rated_nm:.4g} N·m but the "
                f"drive reports 0x6076 = {reported_mnm} mN·m × gear_ratio {self._gear_ratio:g}"
                f" = {drive_nm:.4g} N·m"
            )
        return drive_nm

    def _resolve_torque_limit(self) -> float:
        limit = self._limit_request if self._limit_request is not None else self._rated_nm
        full_scale = self._rated_nm * p.INT16_MAX / p.PERMILLE_PER_UNIT
        if limit > full_scale:
            raise Cia402ConfigError(
                f"{self._name}: torque_limit_nm {limit:.4g} N·m is above the INTEGER16 "
                f"full scale {full_scale:.4g} N·m of 0x6071"
            )
        return limit

    def _configure_heartbeat_producer(self) -> None:
        period_ms = self._sdo_read(p.PRODUCER_HEARTBEAT_TIME)
        timeout_ms = self._heartbeat_timeout_s * 1000.0
        if period_ms == 0 or period_ms > timeout_ms / 2.0:
            self._sdo_write(p.PRODUCER_HEARTBEAT_TIME, max(1, int(timeout_ms / 3.0)))

    def _configure_pdo(
        self, pdo_map: PdoMap, layout: tuple[tuple[int, int], ...], cob_id: int
    ) -> PdoMap:
        """Read the PDO by SDO; if it is not ``layout`` at ``cob_id`` synchronous every SYNC,
        write it and read it back."""
        what = f"PDO 0x{pdo_map.com_record.od.index:04X}"
        try:
            pdo_map.read()
            if self._pdo_matches(pdo_map, layout, cob_id):
                return pdo_map
            pdo_map.clear()
            for index, bits in layout:
                if pdo_map.add_variable(index, 0, bits) is None:
                    raise DriverError(f"{self._name}: {what}: 0x{index:04X} not in the OD")
            pdo_map.cob_id = cob_id
            pdo_map.trans_type = p.TRANSMISSION_SYNC_EVERY_CYCLE
            pdo_map.enabled = True
            pdo_map.save()
            pdo_map.read()
        except DriverError:
            raise
        except _BUS_ERRORS as exc:
            raise DriverError(f"{self._name}: {what} configuration failed: {exc}") from exc
        if not self._pdo_matches(pdo_map, layout, cob_id):
            mapped = ", ".join(f"0x{v.index:04X}/{v.length}" for v in pdo_map.map)
            raise DriverError(
                f"{self._name}: {what} reads back as COB-ID 0x{pdo_map.cob_id or 0:X}, "
                f"type {pdo_map.trans_type}, enabled {pdo_map.enabled}, map [{mapped}]"
            )
        return pdo_map

    @staticmethod
    def _pdo_matches(pdo_map: PdoMap, layout: tuple[tuple[int, int], ...], cob_id: int) -> bool:
        mapped = [(var.index, var.subindex, var.length) for var in pdo_map.map]
        return (
            pdo_map.enabled
            and pdo_map.cob_id == cob_id
            and pdo_map.trans_type == p.TRANSMISSION_SYNC_EVERY_CYCLE
            and mapped == [(index, 0, bits) for index, bits in layout]
        )

    # --- bus primitives ---------------------------------------------------------------------

    def _nmt(self, state: str) -> None:
        try:
            self._node.nmt.state = state
        except _BUS_ERRORS as exc:
            raise DriverError(f"{self._name}: NMT {state} not sent: {exc}") from exc

    def _object(self, index: int, subindex: int = 0) -> ODVariable:
        var = self._dictionary.get_variable(index, subindex)
        if var is None:
            raise DriverError(f"{self._name}: object 0x{index:04X}:{subindex:02X} not in OD")
        return var

    def _sdo_read(self, index: int, subindex: int = 0) -> int:
        self._refuse_sdo_after_start(index, subindex)
        var = self._object(index, subindex)
        try:
            return var.decode_raw(self._node.sdo.upload(index, subindex))
        except _BUS_ERRORS as exc:
            raise DriverError(
                f"{self._name}: SDO read 0x{index:04X}:{subindex:02X} ({var.name}) failed: {exc}"
            ) from exc

    def _sdo_read_optional(self, index: int) -> int | None:
        """Like _sdo_read, but None when the drive (or the OD) has no such object."""
        if self._dictionary.get_variable(index, 0) is None:
            return None
        try:
            return self._sdo_read(index)
        except DriverError as exc:
            cause = exc.__cause__
            if isinstance(cause, SdoAbortedError) and cause.code in _ABORT_NO_OBJECT:
                return None
            raise

    def _sdo_write(self, index: int, value: int, subindex: int = 0) -> None:
        self._refuse_sdo_after_start(index, subindex)
        var = self._object(index, subindex)
        try:
            self._node.sdo.download(index, subindex, var.encode_raw(int(value)))
        except _BUS_ERRORS as exc:
            raise DriverError(
                f"{self._name}: SDO write 0x{index:04X}:{subindex:02X} ({var.name}) = "
                f"{int(value)} failed: {exc}"
            ) from exc

    def _set_rpdo_data(self, controlword: int, torque_permille: int) -> None:
        assert self._rpdo_controlword is not None and self._rpdo_torque is not None
        self._rpdo_controlword.raw = controlword
        self._rpdo_torque.raw = torque_permille

    def _set_rpdo(self, controlword: int, torque_permille: int) -> None:
        self._set_rpdo_data(controlword, torque_permille)
        try:
            self._node.rpdo[1].transmit()
        except _BUS_ERRORS as exc:
            raise DriverError(f"{self._name}: RPDO 1 not sent: {exc}") from exc

    def _step(self, controlword: Controlword) -> None:
        """Controlword ``controlword`` with zero torque by RPDO 1 (acts at the next SYNC)."""
        self._commanded = controlword
        self._set_rpdo(controlword, 0)

    def _refuse_sdo_after_start(self, index: int, subindex: int) -> None:
        if self._started:
            raise DriverError(
                f"{self._name}: SDO 0x{index:04X}:{subindex:02X} refused after start-up "
                "(state changes go by RPDO; the control loop never waits on SDO)"
            )

    def _latest_state(self) -> Cia402State | None:
        """The power state of the latest TPDO (None: none yet, or undecodable)."""
        sample = self._tpdo_sample
        if sample is None:
            return None
        try:
            return p.decode_statusword(sample[1])
        except p.InvalidStatuswordError:
            return None

    def _latest_error_code(self) -> int:
        sample = self._tpdo_sample
        return 0 if sample is None else sample[3]

    # --- reception (notifier thread) and freshness (caller's thread) ------------------------

    def _on_tpdo(self, pdo_map: PdoMap) -> None:
        try:
            statusword = pdo_map[p.STATUSWORD].raw
            torque = pdo_map[p.TORQUE_ACTUAL].raw
            error_code = pdo_map[p.ERROR_CODE].raw
        except (ObjectDictionaryError, KeyError, IndexError, ValueError):
            self.malformed_status_count += 1
            return
        previous = self._tpdo_sample[0] if self._tpdo_sample is not None else 0
        self._tpdo_sample = (previous + 1, statusword, torque, error_code)

    def _on_heartbeat(self, nmt_state: int) -> None:
        self._heartbeat_sample = (self._heartbeat_sample[0] + 1, nmt_state)

    def _observe(self, now: float) -> None:
        if isinstance(now, bool) or not isinstance(now, int | float) or not math.isfinite(now):
            raise DriverError(f"{self._name}: now must be a finite number of seconds, got {now!r}")
        if self._watch_since is None:
            self._watch_since = now
        sample = self._tpdo_sample
        if sample is not None and sample[0] != self._seen_tpdo_sequence:
            self._seen_tpdo_sequence = sample[0]
            self._tpdo_stamp = now
        heartbeats, nmt_state = self._heartbeat_sample
        if heartbeats != self._seen_heartbeats:
            self._seen_heartbeats = heartbeats
            self._heartbeat_stamp = now
            if nmt_state == _NMT_OPERATIONAL:
                self._operational_seen = True

    def _status_fresh(self, now: float) -> bool:
        return self._tpdo_stamp is not None and now - self._tpdo_stamp <= self._status_timeout_s

    def _heartbeat_condition(self, now: float) -> str:
        """ALIVE (latest heartbeat OPERATIONAL, within ``heartbeat_timeout_s``), AWAITED
        (start-up: no OPERATIONAL heartbeat yet, for at most ``heartbeat_timeout_s`` since the
        adapter first looked) or LOST."""
        stamp = self._heartbeat_stamp
        operational = self._heartbeat_sample[1] == _NMT_OPERATIONAL
        if operational and stamp is not None and now - stamp <= self._heartbeat_timeout_s:
            return _HEARTBEAT_ALIVE
        since = self._watch_since if self._watch_since is not None else now
        if not self._operational_seen and now - since <= self._heartbeat_timeout_s:
            return _HEARTBEAT_AWAITED
        return _HEARTBEAT_LOST

    def _heartbeat_why(self, now: float) -> str:
        """Why the heartbeat counts as lost, in words."""
        limit = f"heartbeat_timeout_s {self._heartbeat_timeout_s:g} s"
        if not self._operational_seen:
            return f"no OPERATIONAL heartbeat within {limit} after start-up"
        nmt_state = self._heartbeat_sample[1]
        if nmt_state != _NMT_OPERATIONAL:
            return f"heartbeat lost: the drive reports NMT state {nmt_state}, not OPERATIONAL (5)"
        assert self._heartbeat_stamp is not None
        silent_ms = (now - self._heartbeat_stamp) * 1e3
        return f"heartbeat lost: none for {silent_ms:.0f} ms (> {limit})"


def build_drivers(
    section: DriversSection,
    port: FramePort,
    codec: Any,
    *,
    torque_limit_nm: float,
    command_timeout_s: float | None = None,
) -> DriverSet:
    """The ``cia402`` protocol (entry point ``ssmp.drivers``): two drives on a canopen network
    over the python-can bus under ``port`` (DriverError if it has none). On a lockstep bus
    (single-threaded, never blocks) the network is fed from the runtime's thread by a
    :class:`SynchronousFeed`, which is also the runtime's frame source;
    on any other bus canopen's notifier thread reads the bus during the SDO start-up, then the
    runtime's thread takes over through ``port``
    (:func:`~hal.drivers.canopen_feed.take_over_feed`). ``codec`` and ``command_timeout_s`` are
    the native protocol's (CiA 402 drives supervise their RPDO by their own timer)."""
    bus = port.bus
    if bus is None:
        raise DriverError("drivers.protocol cia402: needs a python-can bus (canopen runs on it)")
    node_ids = (section.left_node_id, section.right_node_id)
    consumed = consumed_cob_ids(node_ids)
    network = canopen.Network()
    frames: FramePort = port
    reader: can.BufferedReader | None = None
    hand_over: NetworkHandOver | None = None
    if isinstance(bus, LockstepBus):
        feed = SynchronousFeed(bus, consumed)
        feed.attach(network)
        frames, hand_over = MessagePort(bus, feed), feed
    else:
        network.bus = bus
        network.NOTIFIER_CYCLE = NOTIFIER_CYCLE_S  # so that take_over_feed stops it at once
        reader = can.BufferedReader()
        network.listeners.append(reader)
        network.connect()  # canopen's notifier thread reads the bus for the SDO start-up
    try:
        drivers: dict[DriverSide, MotorDriver] = {
            side: Cia402Driver(
                side,
                network,
                node_id,
                rated_torque_nm=section.rated_torque_nm,
                status_timeout_s=section.status_timeout_s,
                heartbeat_timeout_s=section.heartbeat_timeout_s,
                sdo_timeout_s=section.sdo_timeout_s,
                torque_limit_nm=torque_limit_nm,
            )
            for side, node_id in zip((DriverSide.LEFT, DriverSide.RIGHT), node_ids, strict=True)
        }
        if reader is not None:  # started: the runtime's thread reads the bus from now on
            frames = hand_over = take_over_feed(network, reader, port, consumed)
    except Exception:
        network.disconnect()
        raise
    return DriverSet(
        drivers,
        frames,
        "cia402",
        network,
        consumed_ids=consumed,
        sent_ids=sent_cob_ids(node_ids),
        refusals=hand_over,
    )


def consumed_cob_ids(node_ids: tuple[int, ...]) -> frozenset[int]:
    """The CANopen ids the host receives from drives ``node_ids`` (CiA 301 predefined
    connection set): EMCY 0x080+n, TPDO1-4 0x180/0x280/0x380/0x480+n, SDO answer 0x580+n,
    heartbeat 0x700+n."""
    bases = (0x080, 0x180, 0x280, 0x380, 0x480, 0x580, 0x700)
    return frozenset(base + node for node in node_ids for base in bases)


def sent_cob_ids(node_ids: tuple[int, ...]) -> dict[int, str]:
    """The CANopen ids the host sends to drives ``node_ids`` (id -> name): NMT 0x000, RPDO1-4
    0x200/0x300/0x400/0x500+n, SDO request 0x600+n."""
    ids = {0x000: "NMT"}
    for node in node_ids:
        for number, base in enumerate((0x200, 0x300, 0x400, 0x500), start=1):
            ids[base + node] = f"RPDO{number} node {node}"
        ids[0x600 + node] = f"SDO request node {node}"
    return ids
