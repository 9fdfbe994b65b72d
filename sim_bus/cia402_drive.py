"""An emulated CiA 402 torque drive: a ``canopen.LocalNode`` with its own object dictionary.

It stands in for one real CANopen motor drive on the bus. What it does, like a drive would:

* CiA 301: boot-up message, NMT slave (PDOs only in OPERATIONAL), heartbeat producer at the
  period in 0x1017, SDO server, one RPDO and one TPDO whose communication and mapping
  parameters the host may rewrite by SDO (with the CiA 301 "disable PDO, clear count, map,
  set count, enable" discipline enforced), RPDO data applied at the next SYNC for
  transmission types 0-240 or on reception for 254/255, TPDO sent every n-th SYNC
  (types 1-240), on a change seen at SYNC (type 0) or on any change (254/255), EMCY on a fault.
* CiA 402: the power state machine driven by controlword writes (by RPDO or SDO), the
  statusword it reports, modes of operation 4 (profile torque) and 10 (cyclic synchronous
  torque), target torque and torque actual in ‰ of the motor rated torque (0x6076, mN·m), the
  error code 0x603F. The current loop is ideal: torque actual equals the applied torque.

Leaving NMT OPERATIONAL disables the power stage (the CiA 402 abort-connection reaction
"disable voltage").

Like a real drive in a vehicle it also supervises what keeps it safe (:meth:`check_timeouts`,
run at every SYNC, RPDO and E-stop input, and by a simulator that polls it):

* RPDO deadline monitoring (CiA 301, 0x1400 sub 5 "event timer", ms; 0: off): in OPERATION
  ENABLED, no RPDO for longer than the event timer latches FAULT with error code 0x8250
  ("RPDO timeout") and an EMCY; the monitor starts afresh on every entry to OPERATION
  ENABLED. A fault reset (controlword bit 7 rising edge) clears it;
* safe torque off from the E-stop chain (:meth:`on_estop`): an active stop, or no E-stop
  input for ``estop_timeout_s`` once one was heard, switches the power stage off
  (SWITCH ON DISABLED) and keeps it there; once released the host walks the state machine
  again (shutdown, switch on, enable operation) to re-enable.

Time is ``clock()`` seconds (default ``time.monotonic``; a lockstep simulator sets its own).

The power-state encoding here is written from the standard independently of the host adapter
(``hal.drivers``), so each checks the other; this module imports ``canopen`` but never
``firmware_py`` or ``hal``.

Threading: everything the bus triggers runs on the network's notifier thread; the test-facing
methods (``inject_fault`` …) may be called from any thread; one lock guards the state.
"""

from __future__ import annotations

import enum
import math
import struct
import threading
import time
from collections import deque
from collections.abc import Callable

import canopen
from canopen import objectdictionary as od
from canopen.nmt import NMT_STATES
from canopen.objectdictionary import ObjectDictionary, ODRecord, ODVariable
from canopen.pdo import PdoMap
from canopen.sdo import SdoAbortedError

# Object indices (CiA 301 / CiA 402).
_DEVICE_TYPE = 0x1000
_ERROR_REGISTER = 0x1001
_HEARTBEAT_TIME = 0x1017
_RPDO_COMM = 0x1400
_RPDO_MAP = 0x1600
_TPDO_COMM = 0x1800
_TPDO_MAP = 0x1A00
_ERROR_CODE = 0x603F
_RPDO_TIMEOUT_ERROR = 0x8250  # CiA 301 emergency error code "RPDO timeout"
DEFAULT_ESTOP_TIMEOUT_S = 0.3  # 3 x the 100 ms EStop cycle of the DBC
_CONTROLWORD = 0x6040
_STATUSWORD = 0x6041
_MODE = 0x6060
_MODE_DISPLAY = 0x6061
_TARGET_TORQUE = 0x6071
_RATED_TORQUE = 0x6076
_TORQUE_ACTUAL = 0x6077

_SYNC_COB_ID = 0x080
_PDO_INVALID_BIT = 1 << 31
_TORQUE_MODES = (4, 10)  # profile torque, cyclic synchronous torque
_SUPPORTED_MODES = (0, *_TORQUE_MODES)

# SDO abort codes (CiA 301).
_ABORT_VALUE_RANGE = 0x06090030
_ABORT_NOT_MAPPABLE = 0x06040041
_ABORT_PDO_TOO_LONG = 0x06040042
_ABORT_DEVICE_STATE = 0x08000022

#: NMT state name (as canopen reports it) -> the code a heartbeat carries.
_NMT_STATE_CODES: dict[str, int] = {name: code for code, name in NMT_STATES.items()}

# NMT command specifiers.
_NMT_RESET_NODE = 0x81
_NMT_RESET_COMMUNICATION = 0x82

#: Statusword bits outside the state coding that this drive always reports.
_VOLTAGE_ENABLED = 1 << 4
_REMOTE = 1 << 9


class DrivePowerState(enum.Enum):
    """CiA 402 power states; the value is the state coding of statusword bits 0-3, 5, 6."""

    NOT_READY_TO_SWITCH_ON = 0x00
    SWITCH_ON_DISABLED = 0x40
    READY_TO_SWITCH_ON = 0x21
    SWITCHED_ON = 0x23
    OPERATION_ENABLED = 0x27
    QUICK_STOP_ACTIVE = 0x07
    FAULT_REACTION_ACTIVE = 0x0F
    FAULT = 0x08


_S = DrivePowerState
_POWERED = (_S.READY_TO_SWITCH_ON, _S.SWITCHED_ON, _S.OPERATION_ENABLED, _S.QUICK_STOP_ACTIVE)


def next_power_state(state: DrivePowerState, controlword: int) -> DrivePowerState:
    """The state after a device-control command (controlword bit 7 clear), CiA 402-2 6.3.

    Fault reset (bit 7 rising edge) and the automatic transitions are handled by the drive.
    """
    if controlword & 0x80 or state in (
        _S.FAULT,
        _S.FAULT_REACTION_ACTIVE,
        _S.NOT_READY_TO_SWITCH_ON,
    ):
        return state
    low = controlword & 0x0F
    if not low & 0x02:  # disable voltage: 0xxx xx0x
        return _S.SWITCH_ON_DISABLED
    if not low & 0x04:  # quick stop: 0xxx x01x
        return (
            _S.QUICK_STOP_ACTIVE
            if state is _S.OPERATION_ENABLED
            else (state if state is _S.QUICK_STOP_ACTIVE else _S.SWITCH_ON_DISABLED)
        )
    if not low & 0x01:  # shutdown: 0xxx x110
        return state if state is _S.QUICK_STOP_ACTIVE else _S.READY_TO_SWITCH_ON
    if not low & 0x08:  # switch on / disable operation: 0xxx 0111
        if state in (_S.READY_TO_SWITCH_ON, _S.OPERATION_ENABLED):
            return _S.SWITCHED_ON
        return state
    # enable operation (also "switch on + enable operation"): 0xxx 1111
    if state in (_S.READY_TO_SWITCH_ON, _S.SWITCHED_ON, _S.QUICK_STOP_ACTIVE):
        return _S.OPERATION_ENABLED
    return state


def _var(
    name: str,
    index: int,
    data_type: int,
    access: str,
    default: int | None,
    *,
    subindex: int = 0,
    mappable: bool = False,
) -> ODVariable:
    var = ODVariable(name, index, subindex)
    var.data_type = data_type
    var.access_type = access
    var.default = default
    var.pdo_mappable = mappable
    return var


def _comm_record(
    name: str, index: int, cob_id: int, transmission_type: int, subindices: tuple[int, ...]
) -> ODRecord:
    record = ODRecord(name, index)
    record.add_member(
        _var("Highest sub-index supported", index, od.UNSIGNED8, "const", max(subindices))
    )
    layout = {
        1: ("COB-ID", od.UNSIGNED32, cob_id),
        2: ("Transmission type", od.UNSIGNED8, transmission_type),
        3: ("Inhibit time", od.UNSIGNED16, 0),
        5: ("Event timer", od.UNSIGNED16, 0),
        6: ("SYNC start value", od.UNSIGNED8, 0),
    }
    for sub in subindices:
        name_, data_type, default = layout[sub]
        record.add_member(_var(name_, index, data_type, "rw", default, subindex=sub))
    return record


def _map_record(name: str, index: int, entries: tuple[int, ...]) -> ODRecord:
    record = ODRecord(name, index)
    record.add_member(_var("Number of mapped objects", index, od.UNSIGNED8, "rw", len(entries)))
    for sub in range(1, 9):
        default = entries[sub - 1] if sub <= len(entries) else 0
        record.add_member(
            _var(f"Mapped object {sub}", index, od.UNSIGNED32, "rw", default, subindex=sub)
        )
    return record


def build_drive_object_dictionary(
    node_id: int, *, rated_torque_mnm: int, heartbeat_period_ms: int, device_type: int = 0x0002_0192
) -> ObjectDictionary:
    """The emulated drive's object dictionary with its power-on defaults.

    Default PDOs are deliberately not what the host needs (RPDO 1 carries only the controlword,
    TPDO 1 only the statusword, both event driven), so a host has to configure them.
    """
    dictionary = ObjectDictionary()
    dictionary.add_object(_var("Device type", _DEVICE_TYPE, od.UNSIGNED32, "ro", device_type))
    dictionary.add_object(_var("Error register", _ERROR_REGISTER, od.UNSIGNED8, "ro", 0))
    dictionary.add_object(
        _var("Producer heartbeat time", _HEARTBEAT_TIME, od.UNSIGNED16, "rw", heartbeat_period_ms)
    )
    dictionary.add_object(
        _comm_record("RPDO 1 communication parameter", _RPDO_COMM, 0x200 + node_id, 255, (1, 2, 5))
    )
    dictionary.add_object(
        _map_record("RPDO 1 mapping parameter", _RPDO_MAP, (_CONTROLWORD << 16 | 16,))
    )
    dictionary.add_object(
        _comm_record(
            "TPDO 1 communication parameter", _TPDO_COMM, 0x180 + node_id, 255, (1, 2, 3, 5, 6)
        )
    )
    dictionary.add_object(
        _map_record("TPDO 1 mapping parameter", _TPDO_MAP, (_STATUSWORD << 16 | 16,))
    )
    for name, index, data_type, access, default, mappable in (
        ("Error code", _ERROR_CODE, od.UNSIGNED16, "ro", 0, True),
        ("Controlword", _CONTROLWORD, od.UNSIGNED16, "rw", 0, True),
        ("Statusword", _STATUSWORD, od.UNSIGNED16, "ro", 0, True),
        ("Modes of operation", _MODE, od.INTEGER8, "rw", 0, True),
        ("Modes of operation display", _MODE_DISPLAY, od.INTEGER8, "ro", 0, True),
        ("Target torque", _TARGET_TORQUE, od.INTEGER16, "rw", 0, True),
        ("Motor rated torque", _RATED_TORQUE, od.UNSIGNED32, "rw", rated_torque_mnm, False),
        ("Torque actual value", _TORQUE_ACTUAL, od.INTEGER16, "ro", 0, True),
    ):
        dictionary.add_object(_var(name, index, data_type, access, default, mappable=mappable))
    return dictionary


class _DriveNode(canopen.LocalNode):
    """A LocalNode that lets its owner check a write before it is stored and react after."""

    def __init__(
        self,
        node_id: int,
        dictionary: ObjectDictionary,
        before_write: Callable[[int, int, bytes], None],
        after_write: Callable[[int, int], None],
    ) -> None:
        super().__init__(node_id, dictionary)
        self._before_write = before_write
        self._after_write = after_write

    def set_data(
        self, index: int, subindex: int, data: bytes, check_writable: bool = False
    ) -> None:
        self._before_write(index, subindex, bytes(data))
        super().set_data(index, subindex, data, check_writable)
        self._after_write(index, subindex)


class EmulatedCia402Drive:
    """One emulated CiA 402 drive on ``network`` (a connected ``canopen.Network``).

    ``rated_torque_nm`` is the motor rated torque reported in 0x6076 (stored in mN·m);
    ``heartbeat_period_ms`` is the power-on value of 0x1017 (0: no heartbeat until a host
    writes one); ``device_type`` is 0x1000 (default: CiA 402 servo drive). The drive boots
    on construction (boot-up message, PRE-OPERATIONAL).
    """

    def __init__(
        self,
        network: canopen.Network,
        node_id: int,
        *,
        rated_torque_nm: float = 10.0,
        heartbeat_period_ms: int = 0,
        device_type: int = 0x0002_0192,
    ) -> None:
        if not 1 <= node_id <= 127:
            raise ValueError(f"node_id must be 1..127, got {node_id}")
        if not (math.isfinite(rated_torque_nm) and 0.001 <= rated_torque_nm <= 4.0e6):
            raise ValueError(f"rated_torque_nm must be in 0.001..4e6 N·m, got {rated_torque_nm}")
        if not 0 <= heartbeat_period_ms <= 0xFFFF:
            raise ValueError(f"heartbeat_period_ms must be 0..65535, got {heartbeat_period_ms}")
        self._lock = threading.RLock()
        self._network = network
        self._power_state = _S.SWITCH_ON_DISABLED  # NOT READY -> SOD is automatic (transition 1)
        self._last_controlword = 0
        self._fault_cause_active = False
        self._heartbeat_suppressed = False
        self._sync_count = 0
        self._rpdo_pending = False
        self._last_tpdo_payload: bytes | None = None
        self.rejected_rpdo_count = 0
        self.clock: Callable[[], float] = time.monotonic
        self.estop_timeout_s = DEFAULT_ESTOP_TIMEOUT_S
        self._last_rpdo_s: float | None = None
        self._estop_active = False
        self._last_estop_s: float | None = None
        self._state_history: deque[DrivePowerState] = deque([self._power_state], maxlen=64)
        dictionary = build_drive_object_dictionary(
            node_id,
            rated_torque_mnm=round(rated_torque_nm * 1000.0),
            heartbeat_period_ms=heartbeat_period_ms,
            device_type=device_type,
        )
        self._node = _DriveNode(node_id, dictionary, self._check_write, self._on_written)
        network.add_node(self._node)
        network.unsubscribe(0, self._node.nmt.on_command)
        network.subscribe(0, self._on_nmt_command)
        network.subscribe(_SYNC_COB_ID, self._on_sync)
        self._node.rpdo[1].add_callback(self._on_rpdo)
        with self._lock:
            self._reload_pdo_maps()
            self._publish_state()
            self._boot()

    # --- test and simulator facing ----------------------------------------------------------

    @property
    def node(self) -> canopen.LocalNode:
        """The canopen LocalNode (object dictionary values in ``node.sdo``/``data_store``)."""
        return self._node

    @property
    def node_id(self) -> int:
        return self._node.id

    @property
    def power_state(self) -> DrivePowerState:
        with self._lock:
            return self._power_state

    @property
    def state_history(self) -> tuple[DrivePowerState, ...]:
        """Power states entered, oldest first (the last 64)."""
        with self._lock:
            return tuple(self._state_history)

    @property
    def nmt_state(self) -> str:
        """The NMT state name ("PRE-OPERATIONAL", "OPERATIONAL", …)."""
        return self._node.nmt.state

    @property
    def statusword(self) -> int:
        with self._lock:
            return self._value(_STATUSWORD)

    @property
    def target_torque_permille(self) -> int:
        """0x6071 as the drive holds it (‰ of rated torque)."""
        with self._lock:
            return self._value(_TARGET_TORQUE)

    @property
    def rated_torque_nm(self) -> float:
        """0x6076 in N·m (motor shaft)."""
        with self._lock:
            return self._value(_RATED_TORQUE) / 1000.0

    @property
    def applied_torque_nm(self) -> float:
        """Torque the power stage applies at the motor shaft (N·m): target torque scaled by the
        rated torque in OPERATION ENABLED with a torque mode selected, else 0."""
        with self._lock:
            return self._applied_permille() * self._value(_RATED_TORQUE) / 1.0e6

    @property
    def error_code(self) -> int:
        with self._lock:
            return self._value(_ERROR_CODE)

    def inject_fault(self, error_code: int, *, persistent: bool = False) -> None:
        """Latch a fault now: FAULT state, zero torque, 0x603F = ``error_code``, EMCY sent.

        With ``persistent`` the cause stays until :meth:`clear_fault_cause`, so fault resets
        fail meanwhile.
        """
        if not 0x0001 <= error_code <= 0xFFFF:
            raise ValueError(f"error_code must be 0x0001..0xFFFF, got {error_code:#x}")
        with self._lock:
            self._fault_cause_active = persistent
            self._latch(error_code)

    def clear_fault_cause(self) -> None:
        """The cause of a persistent fault has gone; a fault reset may now succeed."""
        with self._lock:
            self._fault_cause_active = False

    @property
    def safe_torque_off(self) -> bool:
        """True while the E-stop chain holds the power stage off (active, or silent too long)."""
        with self._lock:
            return self._sto_active(self.clock())

    def on_estop(self, active: bool) -> None:
        """The E-stop chain's state now (a valid EStop frame's ``Active``)."""
        with self._lock:
            self._estop_active = bool(active)
            self._last_estop_s = self.clock()
            self.check_timeouts()

    def check_timeouts(self) -> None:
        """Apply RPDO deadline monitoring and safe torque off at ``clock()`` (module doc)."""
        with self._lock:
            now = self.clock()
            state = self._power_state
            if state is _S.OPERATION_ENABLED:
                timer_ms = self._value(_RPDO_COMM, 5)
                last = self._last_rpdo_s
                if timer_ms and last is not None and now - last > timer_ms / 1000.0:
                    self._latch(_RPDO_TIMEOUT_ERROR)
                    return
            if self._sto_active(now) and state in _POWERED:
                self._power_state = _S.SWITCH_ON_DISABLED
                self._publish_state()

    def next_deadline_s(self) -> float | None:
        """The earliest ``clock()`` time (s) at which :meth:`check_timeouts` would change the
        state with no new input (RPDO deadline while OPERATION ENABLED, E-stop silence while
        powered); None while nothing is pending."""
        with self._lock:
            pending = []
            state = self._power_state
            timer_ms = self._value(_RPDO_COMM, 5)
            last = self._last_rpdo_s
            if state is _S.OPERATION_ENABLED and timer_ms and last is not None:
                pending.append(last + timer_ms / 1000.0)
            heard = self._last_estop_s
            if state in _POWERED and heard is not None and not self._estop_active:
                pending.append(heard + self.estop_timeout_s)
            return min(pending) if pending else None

    def stop_heartbeat(self) -> None:
        """Stop producing heartbeats (also against later 0x1017 writes or NMT commands)."""
        with self._lock:
            self._heartbeat_suppressed = True
            self._node.nmt.stop_heartbeat()

    def resume_heartbeat(self) -> None:
        """Produce heartbeats again at the period in 0x1017."""
        with self._lock:
            self._heartbeat_suppressed = False
            self._node.nmt.start_heartbeat(self._value(_HEARTBEAT_TIME))

    def send_heartbeat(self) -> None:
        """Send one heartbeat now (for a lockstep simulator that times heartbeats itself after
        :meth:`stop_heartbeat`)."""
        with self._lock:
            state_code = _NMT_STATE_CODES[self._node.nmt.state]
            self._network.send_message(0x700 + self._node.id, bytes([state_code]))

    def close(self) -> None:
        """Stop the heartbeat and leave the network. Idempotent."""
        with self._lock:
            self._node.nmt.stop_heartbeat()
            if self._node.id not in self._network:
                return
            self._network.unsubscribe(_SYNC_COB_ID, self._on_sync)
            self._network.unsubscribe(0, self._on_nmt_command)
            self._network.subscribe(0, self._node.nmt.on_command)  # remove_network drops it
            for pdo_map in (self._node.rpdo[1], self._node.tpdo[1]):
                for can_id, callbacks in list(self._network.subscribers.items()):
                    if pdo_map.on_message in callbacks:
                        self._network.unsubscribe(can_id, pdo_map.on_message)
            del self._network[self._node.id]

    # --- object dictionary helpers ----------------------------------------------------------

    def _od_variable(self, index: int, subindex: int = 0) -> ODVariable:
        var = self._node.object_dictionary.get_variable(index, subindex)
        if var is None:
            raise SdoAbortedError(0x06020000)
        return var

    def _value(self, index: int, subindex: int = 0) -> int:
        var = self._od_variable(index, subindex)
        return var.decode_raw(self._node.get_data(index, subindex))

    def _store(self, index: int, value: int, subindex: int = 0) -> None:
        data = self._od_variable(index, subindex).encode_raw(value)
        self._node.data_store.setdefault(index, {})[subindex] = data

    # --- SDO / internal write hooks ---------------------------------------------------------

    def _check_write(self, index: int, subindex: int, data: bytes) -> None:
        """Refuse writes a drive would refuse (SDO abort)."""
        var = self._node.object_dictionary.get_variable(index, subindex)
        if var is None or (var.fixed_size and len(data) * 8 != len(var)):
            return  # LocalNode.set_data answers with the matching abort code
        with self._lock:
            if index in (_RPDO_MAP, _TPDO_MAP):
                self._check_mapping_write(index, subindex, data)
            elif index in (_RPDO_COMM, _TPDO_COMM) and subindex == 2:
                (transmission_type,) = struct.unpack("<B", data)
                if not (transmission_type <= 240 or transmission_type in (254, 255)):
                    raise SdoAbortedError(_ABORT_VALUE_RANGE)
            elif index == _MODE:
                (mode,) = struct.unpack("<b", data)
                if mode not in _SUPPORTED_MODES:
                    raise SdoAbortedError(_ABORT_VALUE_RANGE)
            elif index == _RATED_TORQUE and struct.unpack("<L", data)[0] == 0:
                raise SdoAbortedError(_ABORT_VALUE_RANGE)

    def _check_mapping_write(self, index: int, subindex: int, data: bytes) -> None:
        comm_index = _RPDO_COMM if index == _RPDO_MAP else _TPDO_COMM
        if not self._value(comm_index, 1) & _PDO_INVALID_BIT:
            raise SdoAbortedError(_ABORT_DEVICE_STATE)  # PDO must be disabled first
        if subindex != 0:
            if self._value(index, 0) != 0:
                raise SdoAbortedError(_ABORT_DEVICE_STATE)  # count must be cleared first
            (entry,) = struct.unpack("<L", data)
            self._check_mappable(index, entry)
            return
        (count,) = struct.unpack("<B", data)
        if count > 8:
            raise SdoAbortedError(_ABORT_VALUE_RANGE)
        total_bits = 0
        for sub in range(1, count + 1):
            entry = self._value(index, sub)
            self._check_mappable(index, entry)
            total_bits += entry & 0xFF
        if total_bits > 64:
            raise SdoAbortedError(_ABORT_PDO_TOO_LONG)

    def _check_mappable(self, map_index: int, entry: int) -> None:
        if entry == 0:
            return
        var = self._node.object_dictionary.get_variable(entry >> 16, (entry >> 8) & 0xFF)
        receive = map_index == _RPDO_MAP
        if (
            var is None
            or not var.pdo_mappable
            or len(var) != entry & 0xFF
            or (receive and not var.writable)
            or (not receive and not var.readable)
        ):
            raise SdoAbortedError(_ABORT_NOT_MAPPABLE)

    def _on_written(self, index: int, subindex: int) -> None:
        with self._lock:
            if index in (_RPDO_COMM, _RPDO_MAP, _TPDO_COMM, _TPDO_MAP):
                self._reload_pdo_maps()
            elif index == _CONTROLWORD:
                self._on_controlword(self._value(_CONTROLWORD))
            elif index == _MODE:
                self._store(_MODE_DISPLAY, self._value(_MODE))
                self._publish_state()
            elif index in (_TARGET_TORQUE, _RATED_TORQUE):
                self._publish_state()
            elif index == _HEARTBEAT_TIME and self._heartbeat_suppressed:
                self._node.nmt.stop_heartbeat()  # canopen restarted it on the write

    # --- CiA 402 power state machine --------------------------------------------------------

    def _latch(self, error_code: int) -> None:
        self._store(_ERROR_CODE, error_code)
        self._store(_ERROR_REGISTER, 0x01)
        self._power_state = _S.FAULT  # fault reaction completes at once in this emulation
        self._publish_state()
        self._node.emcy.send(error_code, 0x01)

    def _sto_active(self, now: float) -> bool:
        last = self._last_estop_s
        return self._estop_active or (last is not None and now - last > self.estop_timeout_s)

    def _on_controlword(self, controlword: int) -> None:
        previous, self._last_controlword = self._last_controlword, controlword
        state = self._power_state
        if state is _S.FAULT:
            if controlword & 0x80 and not previous & 0x80 and not self._fault_cause_active:
                self._store(_ERROR_CODE, 0)
                self._store(_ERROR_REGISTER, 0)
                self._power_state = _S.SWITCH_ON_DISABLED
                self._node.emcy.reset()
        elif self._sto_active(self.clock()):
            self._power_state = _S.SWITCH_ON_DISABLED  # no power stage while the stop lasts
        else:
            self._power_state = next_power_state(state, controlword)
            if self._power_state is _S.OPERATION_ENABLED and state is not _S.OPERATION_ENABLED:
                self._last_rpdo_s = self.clock()  # deadline monitoring starts at enable
        self._publish_state()

    def _applied_permille(self) -> int:
        if self._power_state is not _S.OPERATION_ENABLED:
            return 0
        if self._value(_MODE_DISPLAY) not in _TORQUE_MODES:
            return 0
        return self._value(_TARGET_TORQUE)

    def _publish_state(self) -> None:
        """Refresh statusword and torque actual from the state; send an event-driven TPDO."""
        if self._state_history[-1] is not self._power_state:
            self._state_history.append(self._power_state)
        statusword = self._power_state.value | _VOLTAGE_ENABLED | _REMOTE
        self._store(_STATUSWORD, statusword)
        self._store(_TORQUE_ACTUAL, self._applied_permille())
        tpdo = self._node.tpdo[1]
        if self._operational() and tpdo.enabled and (tpdo.trans_type or 0) >= 254:
            self._transmit_tpdo(only_if_changed=True)

    # --- NMT --------------------------------------------------------------------------------

    def _operational(self) -> bool:
        return self._node.nmt.state == "OPERATIONAL"

    def _boot(self) -> None:
        """Boot-up message, then PRE-OPERATIONAL with the heartbeat of 0x1017 running."""
        self._network.send_message(0x700 + self._node.id, b"\x00")
        self._node.nmt.send_command(0x80)  # INITIALISING -> PRE-OPERATIONAL starts heartbeat
        if self._heartbeat_suppressed:
            self._node.nmt.stop_heartbeat()

    def _on_nmt_command(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if len(data) < 2:
            return
        command, target = data[0], data[1]
        if target not in (0, self._node.id):
            return
        with self._lock:
            was_operational = self._operational()
            self._node.nmt.on_command(can_id, data, timestamp)
            if (
                was_operational
                and not self._operational()
                and self._power_state not in (_S.FAULT, _S.FAULT_REACTION_ACTIVE)
            ):
                self._power_state = _S.SWITCH_ON_DISABLED  # abort connection: disable voltage
            if command in (_NMT_RESET_NODE, _NMT_RESET_COMMUNICATION):
                self._reset(application=command == _NMT_RESET_NODE)
            self._last_tpdo_payload = None
            self._publish_state()

    def _reset(self, *, application: bool) -> None:
        store = self._node.data_store
        for index in list(store):
            if application or 0x1000 <= index <= 0x1FFF:
                del store[index]
        if application:
            self._power_state = _S.SWITCH_ON_DISABLED
            self._last_controlword = 0
            self._fault_cause_active = False
        self._reload_pdo_maps()
        self._boot()

    # --- PDO --------------------------------------------------------------------------------

    def _reload_pdo_maps(self) -> None:
        for pdo_map in (self._node.rpdo[1], self._node.tpdo[1]):
            pdo_map.read()
        self._rpdo_pending = False
        self._last_tpdo_payload = None

    def _on_rpdo(self, pdo_map: PdoMap) -> None:
        with self._lock:
            if not self._operational():
                return
            if len(pdo_map.data) * 8 < pdo_map.length:
                self.rejected_rpdo_count += 1
                return
            self.check_timeouts()  # a late RPDO does not undo an expired deadline
            self._last_rpdo_s = self.clock()
            if (pdo_map.trans_type or 0) <= 240:
                self._rpdo_pending = True  # applied at the next SYNC
            else:
                self._apply_rpdo(pdo_map)

    def _apply_rpdo(self, pdo_map: PdoMap) -> None:
        for var in pdo_map:
            if var.length:
                self._node.set_data(var.index, var.subindex, var.od.encode_raw(var.raw))

    def _on_sync(self, can_id: int, data: bytearray, timestamp: float) -> None:
        with self._lock:
            if not self._operational():
                return
            self.check_timeouts()
            self._sync_count += 1
            rpdo = self._node.rpdo[1]
            if self._rpdo_pending:
                self._rpdo_pending = False
                self._apply_rpdo(rpdo)
            tpdo = self._node.tpdo[1]
            transmission_type = tpdo.trans_type or 0
            if not tpdo.enabled or transmission_type > 240:
                return
            if transmission_type == 0:
                self._transmit_tpdo(only_if_changed=True)
            elif self._sync_count % transmission_type == 0:
                self._transmit_tpdo(only_if_changed=False)

    def _transmit_tpdo(self, *, only_if_changed: bool) -> None:
        tpdo = self._node.tpdo[1]
        for var in tpdo:
            if var.length:
                var.raw = self._value(var.index, var.subindex)
        payload = bytes(tpdo.data)
        if only_if_changed and payload == self._last_tpdo_payload:
            return
        self._last_tpdo_payload = payload
        tpdo.transmit()
