"""A second sender on the daemon's own ids is noticed (item 5 of issue 12)."""

from __future__ import annotations

from firmware_py.runtime.foreign_sender import ForeignFrameCounter, own_frame_ids
from firmware_py.safety.supervisor import FaultReason, Health, State, Supervisor, SupervisorLimits
from hal.codec import Codec


def test_own_ids_are_the_controllers_frames_of_the_dbc_plus_extras():
    codec = Codec.default()
    ids = own_frame_ids(codec.frames, {0x205: "RPDO1 node 5"})
    expected = {0x020: "TorqueCommandL", 0x021: "TorqueCommandR", 0x060: "ControllerHeartbeat"}
    assert ids.items() >= (expected | {0x080: "Sync", 0x205: "RPDO1 node 5"}).items()
    assert 0x030 not in ids and 0x040 not in ids  # encoders and drive status are not ours
    for frame_id, name in ids.items():
        if frame_id != 0x205:
            assert "Controller" in codec.frame(name).senders


def test_a_spoofed_torque_command_ends_running_with_foreign_sender():
    codec = Codec.default()
    counter = ForeignFrameCounter(own_frame_ids(codec.frames))
    spoof = Codec.default().encode(
        "TorqueCommandL",
        {"Enable": 1, "FaultReset": 0, "TorqueSetpoint": 300.0, "CommandTimeout": 0},
    )
    status = Codec.default().encode(
        "EStop", {"Active": 0, "Source": 0}
    )  # someone else's frame: fine
    assert not counter.observe_id(status.arbitration_id)
    assert counter.observe_id(spoof.arbitration_id)
    assert (counter.count, counter.latest) == (1, "TorqueCommandL (0x020)")

    sup = Supervisor(SupervisorLimits())
    sup.start()
    base = {
        "encoder_age": (0.001,) * 4,
        "encoder_valid": (True,) * 4,
        "localization_age": 0.001,
        "driver_age": (0.002, 0.002),
        "driver_fault": (False, False),
        "driver_enabled": (True, True),
        "rejected_frames": 0,
        "consecutive_misses": 0,
    }
    sup.update(Health(now=0.0, **base))
    assert sup.update(Health(now=0.002, **base)) is State.RUNNING
    health = Health(now=0.004, foreign_frames=counter.count, foreign_frame=counter.latest, **base)
    assert sup.update(health) is State.FAULT
    assert sup.reason is FaultReason.FOREIGN_SENDER
    assert "TorqueCommandL (0x020)" in sup.detail
