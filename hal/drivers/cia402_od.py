"""The CiA 402 drive profile as the host sees it: objects, bit patterns, error codes.

This module is pure data and pure functions (no bus, no clock). It holds

* the object indices the :class:`~hal.drivers.cia402.Cia402Driver` uses (CiA 301 communication
  objects and CiA 402 drive objects),
* the built-in object dictionary the host uses to talk to a drive when no vendor EDS is given
  (:func:`build_host_object_dictionary`) and the check that a vendor EDS has every object the
  adapter needs (:func:`check_required_objects`),
* the controlword commands and the statusword decoding of the CiA 402 power state machine,
* the mapping of CiA 402 / CiA 301 error codes (0x603F, EMCY codes) onto
  :class:`~hal.drivers.base.DriverFault`.

Units on the bus: target torque (0x6071) and torque actual (0x6077) are INTEGER16 in per-mille
(‰) of the motor rated torque; motor rated torque (0x6076) is UNSIGNED32 in mN·m.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from canopen import objectdictionary as od
from canopen.objectdictionary import ObjectDictionary, ODRecord, ODVariable

from hal.drivers.base import DriverFault, DriverState

# --- CiA 301 communication objects -----------------------------------------------------------
DEVICE_TYPE = 0x1000
PRODUCER_HEARTBEAT_TIME = 0x1017  # UNSIGNED16, ms; 0 = no heartbeat
RPDO1_COMMUNICATION = 0x1400
RPDO1_MAPPING = 0x1600
TPDO1_COMMUNICATION = 0x1800
TPDO1_MAPPING = 0x1A00
PDO_COB_ID_SUB = 1
PDO_TRANSMISSION_TYPE_SUB = 2

# --- CiA 402 drive objects -------------------------------------------------------------------
ERROR_CODE = 0x603F  # UNSIGNED16, last error (EMCY code), 0 = none
CONTROLWORD = 0x6040  # UNSIGNED16
STATUSWORD = 0x6041  # UNSIGNED16
MODES_OF_OPERATION = 0x6060  # INTEGER8
MODES_OF_OPERATION_DISPLAY = 0x6061  # INTEGER8
TARGET_TORQUE = 0x6071  # INTEGER16, ‰ of rated torque
MOTOR_RATED_TORQUE = 0x6076  # UNSIGNED32, mN·m
TORQUE_ACTUAL = 0x6077  # INTEGER16, ‰ of rated torque

#: The low 16 bits of 0x1000 name the device profile; 402 is "drives and motion control".
DEVICE_PROFILE_CIA402 = 402
#: Modes of operation (0x6060) value used here (CiA 402-2: 10 = cyclic synchronous torque).
MODE_CYCLIC_SYNC_TORQUE = 10

#: Transmission type "synchronous, every SYNC" (CiA 301, 0x1400/0x1800 sub 2).
TRANSMISSION_SYNC_EVERY_CYCLE = 1

#: Per-mille full scale of an INTEGER16 torque object.
PERMILLE_PER_UNIT = 1000.0
INT16_MIN = -32768
INT16_MAX = 32767

#: What the adapter maps by PDO, in order (index, bit length).
RPDO1_LAYOUT: tuple[tuple[int, int], ...] = ((CONTROLWORD, 16), (TARGET_TORQUE, 16))
TPDO1_LAYOUT: tuple[tuple[int, int], ...] = (
    (STATUSWORD, 16),
    (TORQUE_ACTUAL, 16),
    (ERROR_CODE, 16),
)


class Controlword(enum.IntEnum):
    """CiA 402 controlword commands (bit 0 switch on, 1 enable voltage, 2 quick stop (active
    low), 3 enable operation, 7 fault reset)."""

    DISABLE_VOLTAGE = 0x0000  # any state -> SWITCH ON DISABLED (transitions 7, 9, 10, 12)
    QUICK_STOP = 0x0002  # OPERATION ENABLED -> QUICK STOP ACTIVE (11)
    SHUTDOWN = 0x0006  # SWITCH ON DISABLED -> READY TO SWITCH ON (2; also 6, 8)
    SWITCH_ON = 0x0007  # READY TO SWITCH ON -> SWITCHED ON (3; also 5)
    ENABLE_OPERATION = 0x000F  # SWITCHED ON -> OPERATION ENABLED (4; also 16)
    FAULT_RESET = 0x0080  # rising edge of bit 7: FAULT -> SWITCH ON DISABLED (15)


class Cia402State(enum.Enum):
    """The eight states of the CiA 402 power state machine."""

    NOT_READY_TO_SWITCH_ON = "not ready to switch on"
    SWITCH_ON_DISABLED = "switch on disabled"
    READY_TO_SWITCH_ON = "ready to switch on"
    SWITCHED_ON = "switched on"
    OPERATION_ENABLED = "operation enabled"
    QUICK_STOP_ACTIVE = "quick stop active"
    FAULT_REACTION_ACTIVE = "fault reaction active"
    FAULT = "fault"


#: Statusword (mask, value) pairs, CiA 402-2 table "state coding" (bits 0-3, 5, 6).
_STATE_CODING: tuple[tuple[int, int, Cia402State], ...] = (
    (0x4F, 0x00, Cia402State.NOT_READY_TO_SWITCH_ON),
    (0x4F, 0x40, Cia402State.SWITCH_ON_DISABLED),
    (0x6F, 0x21, Cia402State.READY_TO_SWITCH_ON),
    (0x6F, 0x23, Cia402State.SWITCHED_ON),
    (0x6F, 0x27, Cia402State.OPERATION_ENABLED),
    (0x6F, 0x07, Cia402State.QUICK_STOP_ACTIVE),
    (0x4F, 0x0F, Cia402State.FAULT_REACTION_ACTIVE),
    (0x4F, 0x08, Cia402State.FAULT),
)


class InvalidStatuswordError(ValueError):
    """A statusword whose state bits match none of the CiA 402 states."""


def decode_statusword(statusword: int) -> Cia402State:
    """The power state coded in ``statusword`` (0x6041).

    Raises :class:`InvalidStatuswordError` for a value outside UNSIGNED16 or a bit pattern that
    codes no state.
    """
    if not 0 <= statusword <= 0xFFFF:
        raise InvalidStatuswordError(f"statusword {statusword} is not an UNSIGNED16")
    for mask, value, state in _STATE_CODING:
        if statusword & mask == value:
            return state
    raise InvalidStatuswordError(
        f"statusword 0x{statusword:04X} codes no CiA 402 state (bits 0-3,5,6 = "
        f"0x{statusword & 0x6F:02X})"
    )


def driver_state_of(state: Cia402State) -> DriverState:
    """The firmware's view of a CiA 402 state: only OPERATION ENABLED follows torque commands,
    FAULT and FAULT REACTION ACTIVE are faults, every other state has the power stage off (or
    ramping to zero torque in QUICK STOP ACTIVE)."""
    if state is Cia402State.OPERATION_ENABLED:
        return DriverState.ENABLED
    if state in (Cia402State.FAULT, Cia402State.FAULT_REACTION_ACTIVE):
        return DriverState.FAULT
    return DriverState.DISABLED


@dataclass(frozen=True)
class _ErrorCodeRule:
    """Error codes ``code`` with ``code & mask == value`` map onto ``fault``."""

    mask: int
    value: int
    fault: DriverFault


#: First match wins. Codes are the CiA 301 EMCY / CiA 402-2 error codes (0x603F).
_ERROR_CODE_RULES: tuple[_ErrorCodeRule, ...] = (
    _ErrorCodeRule(0xFFFF, 0x8130, DriverFault.COMMAND_TIMEOUT),  # life guard / heartbeat error
    _ErrorCodeRule(0xFFFF, 0x8250, DriverFault.COMMAND_TIMEOUT),  # RPDO timeout
    _ErrorCodeRule(0xFFFF, 0x8210, DriverFault.COMMAND_REJECTED),  # PDO length error
    _ErrorCodeRule(0xFFFF, 0x8220, DriverFault.COMMAND_REJECTED),  # PDO length exceeded
    _ErrorCodeRule(0xF000, 0x2000, DriverFault.OVER_CURRENT),  # 0x2xxx current
    _ErrorCodeRule(0xF0F0, 0x3010, DriverFault.OVER_VOLTAGE),  # 0x3x1x mains/DC link/output over
    _ErrorCodeRule(0xF0F0, 0x3020, DriverFault.UNDER_VOLTAGE),  # 0x3x2x ... under-voltage
    _ErrorCodeRule(0xF0F0, 0x4010, DriverFault.OVER_TEMPERATURE),  # 0x4x1x excess temperature
    _ErrorCodeRule(0xFF00, 0x4300, DriverFault.OVER_TEMPERATURE),  # 0x43xx drive temperature
)


def fault_of_error_code(error_code: int) -> DriverFault:
    """The :class:`DriverFault` bits an error code (0x603F) stands for.

    0 is no fault; a code no rule names is :attr:`DriverFault.INTERNAL` (the code itself is kept
    in :attr:`DriverStatus.error_code`). Raises ValueError outside UNSIGNED16.
    """
    if not 0 <= error_code <= 0xFFFF:
        raise ValueError(f"error code {error_code} (0x603F) is not an UNSIGNED16")
    if error_code == 0:
        return DriverFault.NONE
    for rule in _ERROR_CODE_RULES:
        if error_code & rule.mask == rule.value:
            return rule.fault
    return DriverFault.INTERNAL


def _variable(
    name: str,
    index: int,
    data_type: int,
    access: str,
    *,
    subindex: int = 0,
    mappable: bool = False,
    default: int | None = None,
) -> ODVariable:
    var = ODVariable(name, index, subindex)
    var.data_type = data_type
    var.access_type = access
    var.pdo_mappable = mappable
    var.default = default
    return var


def _pdo_communication_record(name: str, index: int, subindices: tuple[int, ...]) -> ODRecord:
    record = ODRecord(name, index)
    record.add_member(
        _variable(
            "Highest sub-index supported", index, od.UNSIGNED8, "const", default=max(subindices)
        )
    )
    members = {
        1: ("COB-ID", od.UNSIGNED32),
        2: ("Transmission type", od.UNSIGNED8),
        3: ("Inhibit time", od.UNSIGNED16),
        5: ("Event timer", od.UNSIGNED16),
        6: ("SYNC start value", od.UNSIGNED8),
    }
    for sub in subindices:
        member_name, data_type = members[sub]
        record.add_member(_variable(member_name, index, data_type, "rw", subindex=sub))
    return record


def _pdo_mapping_record(name: str, index: int) -> ODRecord:
    record = ODRecord(name, index)
    record.add_member(_variable("Number of mapped objects", index, od.UNSIGNED8, "rw"))
    for sub in range(1, 9):
        record.add_member(
            _variable(f"Mapped object {sub}", index, od.UNSIGNED32, "rw", subindex=sub)
        )
    return record


def build_host_object_dictionary() -> ObjectDictionary:
    """The objects of a CiA 402 drive the adapter uses, as a canopen ObjectDictionary.

    Used for the host's ``canopen.RemoteNode`` when no vendor EDS is configured; values live in
    the drive and are read and written by SDO, so no defaults are needed here.
    """
    dictionary = ObjectDictionary()
    dictionary.add_object(_variable("Device type", DEVICE_TYPE, od.UNSIGNED32, "ro"))
    dictionary.add_object(
        _variable("Producer heartbeat time", PRODUCER_HEARTBEAT_TIME, od.UNSIGNED16, "rw")
    )
    dictionary.add_object(
        _pdo_communication_record("RPDO 1 communication parameter", RPDO1_COMMUNICATION, (1, 2, 5))
    )
    dictionary.add_object(_pdo_mapping_record("RPDO 1 mapping parameter", RPDO1_MAPPING))
    dictionary.add_object(
        _pdo_communication_record(
            "TPDO 1 communication parameter", TPDO1_COMMUNICATION, (1, 2, 3, 5, 6)
        )
    )
    dictionary.add_object(_pdo_mapping_record("TPDO 1 mapping parameter", TPDO1_MAPPING))
    for name, index, data_type, access in (
        ("Error code", ERROR_CODE, od.UNSIGNED16, "ro"),
        ("Controlword", CONTROLWORD, od.UNSIGNED16, "rw"),
        ("Statusword", STATUSWORD, od.UNSIGNED16, "ro"),
        ("Modes of operation", MODES_OF_OPERATION, od.INTEGER8, "rw"),
        ("Modes of operation display", MODES_OF_OPERATION_DISPLAY, od.INTEGER8, "ro"),
        ("Target torque", TARGET_TORQUE, od.INTEGER16, "rw"),
        ("Motor rated torque", MOTOR_RATED_TORQUE, od.UNSIGNED32, "rw"),
        ("Torque actual value", TORQUE_ACTUAL, od.INTEGER16, "ro"),
    ):
        mappable = index != MOTOR_RATED_TORQUE
        dictionary.add_object(_variable(name, index, data_type, access, mappable=mappable))
    return dictionary


#: Objects (index, subindex) the adapter cannot work without, with the data type it expects.
REQUIRED_OBJECTS: tuple[tuple[int, int, int], ...] = (
    (DEVICE_TYPE, 0, od.UNSIGNED32),
    (PRODUCER_HEARTBEAT_TIME, 0, od.UNSIGNED16),
    (RPDO1_COMMUNICATION, PDO_COB_ID_SUB, od.UNSIGNED32),
    (RPDO1_COMMUNICATION, PDO_TRANSMISSION_TYPE_SUB, od.UNSIGNED8),
    (RPDO1_MAPPING, 0, od.UNSIGNED8),
    (TPDO1_COMMUNICATION, PDO_COB_ID_SUB, od.UNSIGNED32),
    (TPDO1_COMMUNICATION, PDO_TRANSMISSION_TYPE_SUB, od.UNSIGNED8),
    (TPDO1_MAPPING, 0, od.UNSIGNED8),
    (ERROR_CODE, 0, od.UNSIGNED16),
    (CONTROLWORD, 0, od.UNSIGNED16),
    (STATUSWORD, 0, od.UNSIGNED16),
    (MODES_OF_OPERATION, 0, od.INTEGER8),
    (MODES_OF_OPERATION_DISPLAY, 0, od.INTEGER8),
    (TARGET_TORQUE, 0, od.INTEGER16),
    (TORQUE_ACTUAL, 0, od.INTEGER16),
)


class ObjectDictionaryMismatchError(ValueError):
    """An object dictionary lacks an object the adapter needs, or types it differently."""


def check_required_objects(dictionary: ObjectDictionary) -> None:
    """Raise :class:`ObjectDictionaryMismatchError` naming the first object of
    :data:`REQUIRED_OBJECTS` that ``dictionary`` lacks or gives another data type."""
    for index, subindex, data_type in REQUIRED_OBJECTS:
        var = dictionary.get_variable(index, subindex)
        if var is None:
            raise ObjectDictionaryMismatchError(
                f"object dictionary has no object 0x{index:04X}:{subindex:02X}"
            )
        if var.data_type != data_type:
            raise ObjectDictionaryMismatchError(
                f"object 0x{index:04X}:{subindex:02X} ({var.name}) has data type "
                f"0x{var.data_type or 0:04X}, expected 0x{data_type:04X}"
            )
