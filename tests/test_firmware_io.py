"""FirmwareIO's command path: an adapter that refuses a command is a driver fault, not a bus
error; the error is latched until an explicit reset clears it."""

from __future__ import annotations

from firmware_py.config import load_config
from firmware_py.runtime.firmware import firmware_io
from firmware_py.safety.supervisor import FaultReason, State, Supervisor, SupervisorLimits
from hal.codec import Codec
from hal.frame_port import MessagePort
from hal.packed import PackedCodec
from tests.test_frame_timestamps import ScriptedBus


def test_a_refused_torque_command_is_a_driver_fault_with_zero_torque() -> None:
    bus = ScriptedBus()
    sent: list = []
    bus.send = lambda msg, timeout=None: sent.append(msg)  # type: ignore[method-assign]
    io = firmware_io(load_config(), MessagePort(bus), PackedCodec.default())
    io.safety = None  # no torque ramp: the adapter itself must refuse
    io.command((19.0, 0.0), now=1.0, enable=True)  # no DriverStatus ever: not enabled
    assert io.driver_error is not None and "commanded while not enabled" in io.driver_error
    assert io.driver_error.startswith("left driver:")
    assert io.bus_error is None
    codec = Codec.default()
    torques = [codec.decode(m) for m in sent if m.arbitration_id == 0x020]
    assert torques and torques[-1].signals["TorqueSetpoint"] == 0.0  # disabled: zero torque
    assert torques[-1].signals["Enable"] == 0
    health = io.health(1.0, misses=0, non_finite=False)
    sup = Supervisor(SupervisorLimits())
    sup.start()
    sup.state = State.RUNNING
    sup.update(health)
    assert sup.state is State.FAULT and sup.reason == FaultReason.DRIVER_FAULT
    io.clear_latched()
    assert io.driver_error is None and io.health(1.0, 0, False).driver_error is None
    bus.shutdown()


def test_with_the_torque_ramp_a_drive_not_reported_enabled_gets_zero_torque() -> None:
    bus = ScriptedBus()
    sent: list = []
    bus.send = lambda msg, timeout=None: sent.append(msg)  # type: ignore[method-assign]
    io = firmware_io(load_config(), MessagePort(bus), PackedCodec.default())
    io.command((19.0, -7.0), now=1.0, enable=True)  # no DriverStatus ever: not enabled
    codec = Codec.default()
    torques = [codec.decode(m).signals["TorqueSetpoint"] for m in sent]
    assert torques == [0.0, 0.0]
    assert io.health(1.0, 0, False).commanded_torque == (0.0, 0.0)
    bus.shutdown()
