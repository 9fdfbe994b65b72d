"""The emulated CiA 402 drive as a simulator device (``drivers.protocol: cia402``).

:class:`Cia402DriveDevice` puts one :class:`sim_bus.cia402_drive.EmulatedCia402Drive` behind
the node's drive interface (:mod:`sim_bus.devices.emulated_drive`). The drive's canopen network
has no notifier and no timer thread: its bus is a :class:`DeviceBus`, so

* every frame the node hands over goes to ``network.notify`` at once (NMT, RPDO, SDO request,
  and the Sync as the CANopen SYNC 0x080), in the node's thread;
* every frame the drive sends (boot-up, SDO answer, TPDO at the SYNC, EMCY) is collected and
  sent by the node through its fault injector (:meth:`Cia402DriveDevice.take_outgoing`);
* the heartbeat, which canopen starts as a periodic send, is produced on the node's clock by
  :meth:`Cia402DriveDevice.update` (simulated time in lockstep, wall time in real time), not by
  a python-can timer.

The drive's own supervision (RPDO deadline, E-stop safe torque off) runs on the same clock.
Torque: the drive applies 0x6071 (‰) × 0x6076 in OPERATION ENABLED; the device clips it to
``torque_limit_nm`` (N·m, wheel shaft: the gear ratio is 1) like the native drive does.
"""

from __future__ import annotations

import math

import can
import canopen

from hal.frame_port import frame_of
from hal.packed import Frame, PackedCodec
from sim_bus.cia402_drive import DrivePowerState, EmulatedCia402Drive
from sim_bus.devices.emulated_drive import STATE_DISABLED, STATE_ENABLED, STATE_FAULT
from sim_bus.devices.motor_driver import SIDES, DriveFault, DriverEmulationError

SYNC_COB_ID = 0x080
NMT_COB_ID = 0x000
#: Error codes (0x603F / EMCY, CiA 301) an injected fault latches.
INJECTED_ERROR_CODES = {"over_temperature": 0x4310, "over_current": 0x2310}
#: Error code -> the native fault bit the truth log records (anything else: INTERNAL).
FAULT_BIT_OF_ERROR_CODE = {
    0x8250: DriveFault.COMMAND_TIMEOUT,  # RPDO timeout
    0x4310: DriveFault.OVER_TEMPERATURE,
    0x2310: DriveFault.OVER_CURRENT,
}


class _ClockedTask:
    """A periodic send of :class:`DeviceBus`, fired on the device's clock."""

    def __init__(self, bus: DeviceBus, msg: can.Message, period_s: float) -> None:
        self._bus = bus
        self.msg = msg
        self.period_s = period_s
        self.due_s = bus.now_s  # like python-can's cyclic tasks: the first one at once

    def stop(self) -> None:
        self._bus.forget(self)

    def modify_data(self, msg: can.Message) -> None:
        self.msg = msg


class DeviceBus:
    """The bus of an emulated drive's canopen network: sends are collected for the node,
    periodic sends are fired by :meth:`fire_due` on the device's clock (``now_s``)."""

    channel_info = "emulated drive (frames sent by the simulator node)"

    def __init__(self) -> None:
        self.now_s = 0.0
        self.outbox: list[can.Message] = []
        self._tasks: list[_ClockedTask] = []

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.outbox.append(msg)

    def send_periodic(self, msg: can.Message, period: float, *args: object, **kw: object) -> object:
        task = _ClockedTask(self, msg, float(period))
        self._tasks.append(task)
        return task

    def forget(self, task: _ClockedTask) -> None:
        if task in self._tasks:
            self._tasks.remove(task)

    def fire_due(self, now_s: float) -> None:
        """Send each periodic frame that is due at ``now_s`` (one per task: a late call does
        not burst; the next one is a period after the one sent)."""
        for task in list(self._tasks):
            if task.due_s <= now_s + 1e-9:
                self.outbox.append(
                    can.Message(
                        arbitration_id=task.msg.arbitration_id,
                        data=bytes(task.msg.data),
                        is_extended_id=False,
                    )
                )
                task.due_s += task.period_s
                if task.due_s <= now_s:
                    task.due_s = now_s + task.period_s

    def next_due_s(self) -> float | None:
        return min((t.due_s for t in self._tasks), default=None)

    def shutdown(self) -> None:
        """Nothing to release."""


class Cia402DriveDevice:
    """The CiA 402 drive of side ``"L"`` (wheel 1) or ``"R"`` (wheel 4) at ``node_id``
    (module doc). ``rated_torque_nm`` goes into 0x6076; ``torque_limit_nm`` (N·m) clips the
    applied torque; ``estop_timeout_s`` (s) is the E-stop silence that switches it off."""

    status_frame: str | None = None
    status_fields: tuple[str, ...] = ()
    sends_raw_frames = True  # SDO answers, TPDOs, heartbeats, EMCY

    def __init__(
        self,
        side: str,
        *,
        node_id: int,
        rated_torque_nm: float,
        torque_limit_nm: float,
        estop_timeout_s: float,
    ) -> None:
        if side not in SIDES:
            raise DriverEmulationError(f"side: must be 'L' or 'R', got {side!r}")
        if not (math.isfinite(torque_limit_nm) and torque_limit_nm > 0):
            raise DriverEmulationError(f"torque_limit_nm: must be > 0 N·m, got {torque_limit_nm}")
        self.side = side
        self.wheel = SIDES[side]
        self.torque_limit_nm = float(torque_limit_nm)
        self._bus = DeviceBus()
        self._network = canopen.Network()
        self._network.bus = self._bus
        self.drive = EmulatedCia402Drive(self._network, node_id, rated_torque_nm=rated_torque_nm)
        self.drive.clock = self._clock
        self.drive.estop_timeout_s = estop_timeout_s
        self._ids = frozenset((NMT_COB_ID, 0x200 + node_id, 0x600 + node_id))
        self._rpdo_id = 0x200 + node_id
        self._cause_until_us: int | None = None

    def _clock(self) -> float:
        return self._bus.now_s

    def _at(self, now_us: int) -> float:
        now_s = now_us / 1e6
        self._bus.now_s = now_s
        return now_s

    # --- views ------------------------------------------------------------------------------
    @property
    def name(self) -> str:
        return f"driver{self.side}"

    @property
    def node_id(self) -> int:
        return self.drive.node_id

    @property
    def applied_torque_nm(self) -> float:
        limit = self.torque_limit_nm
        return min(max(self.drive.applied_torque_nm, -limit), limit)

    @property
    def state_code(self) -> int:
        state = self.drive.power_state
        if state is DrivePowerState.OPERATION_ENABLED:
            return STATE_ENABLED
        if state in (DrivePowerState.FAULT, DrivePowerState.FAULT_REACTION_ACTIVE):
            return STATE_FAULT
        return STATE_DISABLED

    @property
    def fault_bits(self) -> int:
        code = self.drive.error_code
        if code == 0:
            return DriveFault.NONE.value
        return FAULT_BIT_OF_ERROR_CODE.get(code, DriveFault.INTERNAL).value

    # --- the node's interface ---------------------------------------------------------------
    def frame_ids(self, codec: PackedCodec) -> frozenset[int]:
        """NMT, its RPDO 1 and its SDO request id."""
        return self._ids

    def on_frame(self, frame: Frame, codec: PackedCodec, now_us: int) -> bool:
        """Into the drive's network; True for an RPDO 1 (a torque command)."""
        now_s = self._at(now_us)
        frame_id, data = frame
        self._network.notify(frame_id, bytearray(data), now_s)
        return frame_id == self._rpdo_id and self.drive.nmt_state == "OPERATIONAL"

    def on_sync(self, now_us: int) -> None:
        """The CANopen SYNC: pending RPDO data applies, TPDO 1 goes out."""
        now_s = self._at(now_us)
        self._network.notify(SYNC_COB_ID, bytearray(), now_s)

    def on_estop(self, active: bool, now_us: int) -> None:
        self._at(now_us)
        self.drive.on_estop(active)

    def on_heartbeat(self, now_us: int) -> None:
        """Nothing: a CiA 402 drive supervises its RPDO (event timer), not the DBC heartbeat."""
        self._at(now_us)

    def status_values(self) -> tuple[int | float, ...]:
        """Nothing: the drive sends its own status (TPDO 1), the node never asks."""
        return ()

    def update(self, now_us: int) -> None:
        """Clear an injected fault's cause that has lasted its time, run the drive's
        supervision, send the heartbeats that are due."""
        now_s = self._at(now_us)
        until = self._cause_until_us
        if until is not None and now_us >= until:
            self._cause_until_us = None
            self.drive.clear_fault_cause()
        self.drive.check_timeouts()
        self._bus.fire_due(now_s)

    def next_deadline_us(self) -> int | None:
        pending = [
            t for t in (self._bus.next_due_s(), self.drive.next_deadline_s()) if t is not None
        ]
        if self._cause_until_us is not None:
            pending.append(self._cause_until_us / 1e6)
        return round(min(pending) * 1e6) + 1 if pending else None

    def inject_fault(self, kind: str, duration_s: float = 0.0) -> None:
        code = INJECTED_ERROR_CODES.get(kind)
        if code is None:
            known = ", ".join(INJECTED_ERROR_CODES)
            raise DriverEmulationError(f"{self.name}: fault must be one of {known}; got {kind!r}")
        if not (math.isfinite(duration_s) and duration_s >= 0):
            raise DriverEmulationError(f"{self.name}: duration_s must be >= 0, got {duration_s!r}")
        persistent = duration_s > 0
        self.drive.inject_fault(code, persistent=persistent)
        now_us = round(self._bus.now_s * 1e6)
        self._cause_until_us = now_us + round(duration_s * 1e6) if persistent else None

    def take_outgoing(self) -> list[Frame]:
        """What the drive's CANopen stack sent since the last call, as compact frames."""
        out, self._bus.outbox = self._bus.outbox, []
        return [frame_of(msg) for msg in out]

    def close(self) -> None:
        self.drive.close()
