"""Every fault kind injected between the simulator's devices and the bus, observed from the
firmware side of a virtual bus (a fake firmware with its own codec)."""

from __future__ import annotations

import pytest

from firmware_py.config import ConfigError
from hal.frames import default_catalog
from sim_bus.faults import DEVICE_NODES, DRIVER_FAULTS, Fault, FaultError, FaultInjector, FaultKind
from sim_bus.settings import SimSettings
from ssmp_tools.settings import load_config, sim_settings
from tests.test_sim_node import FakeFirmware, by_name, lockstep

ENCODERS = ["WheelEncoder1", "WheelEncoder2", "WheelEncoder3", "WheelEncoder4"]
ANSWER = [*ENCODERS, "LocalizationPose", "LocalizationTwist", "DriverStatusL", "DriverStatusR"]


def run(fw: FakeFirmware, syncs: int, *, torque: float = 2.0) -> list[list[str]]:
    """``syncs`` lockstep ticks with torque commands; the names of the frames on the bus after
    each Sync (raw: including those the firmware's E2E check then refuses)."""
    seen = []
    for _ in range(syncs):
        before = len(fw.raw)
        fw.sync()
        seen.append([frame_name(m.arbitration_id) for m in fw.raw[before:]])
        fw.commands(torque, torque)
    return seen


def frame_name(frame_id: int) -> str:
    names = {f.frame_id: f.name for f in default_catalog().frames}
    return names.get(frame_id, f"0x{frame_id:03X}")


def window_times(fw: FakeFirmware, kind: FaultKind) -> list[float]:
    return [entry.time_s for entry in fw.node.injector.log if entry.kind is kind]


# ------------------------------------------------------------------------------ config
def parsed_faults(*entries: dict) -> tuple[Fault, ...]:
    """``sim.faults`` entries through the config's load: the schema walk, then the records."""
    return sim_settings(load_config(None, {"sim": {"faults": list(entries)}})).faults


def test_faults_parse_from_yaml_mappings_and_name_bad_keys():
    (fault,) = parsed_faults(
        {"kind": "drop", "frames": ["WheelEncoder2"], "probability": 0.1, "start_s": 5, "end_s": 10}
    )
    assert fault == Fault(FaultKind.DROP, ("WheelEncoder2",), 0.1, 5.0, 10.0)
    (babble,) = parsed_faults({"kind": "babble", "start_s": 1})
    assert babble == Fault(FaultKind.BABBLE, start_s=1.0)  # the kind's defaults filled in
    cases = [
        ({"kind": "explode"}, r"sim.faults\[1\].kind: must be one of"),
        ({"frames": ["Sync"]}, r"sim.faults\[1\].kind: missing"),
        ({"kind": "drop"}, r"sim.faults\[1\].frames: missing"),
        ({"kind": "drop", "frames": []}, r"sim.faults\[1\].frames: must be a non-empty list"),
        ({"kind": "drop", "frames": ["Sync"], "node": "encoder1"}, "node: not used by kind drop"),
        ({"kind": "drop", "frames": ["Sync"], "probability": 2}, r"probability: must be in"),
        ({"kind": "delay", "frames": ["Sync"]}, "exactly one of cycles"),
        ({"kind": "silence", "node": "encoder9"}, r"sim.faults\[1\].node: must be one of"),
        ({"kind": "driver_fault", "node": "driverL", "fault": "smoke"}, "fault: must be one of"),
        ({"kind": "babble", "frame_id": 0x800}, "11-bit"),
        ({"kind": "bus_off", "start_s": 2, "end_s": 1}, r"sim.faults\[1\].end_s"),
        ({"kind": "drop", "frames": ["Sync"], "when": 3}, r"sim.faults\[1\].when: unknown key"),
        ({"kind": "drop", "frames": ["WheelEncoder9"]}, "'WheelEncoder9' is not a frame"),
        ("drop", r"sim.faults\[1\]: must be a mapping"),
    ]
    good = {"kind": "silence", "node": "encoder1"}
    for entry, message in cases:
        with pytest.raises(ConfigError, match=message) as info:
            parsed_faults(good, entry)
        assert "\n" not in str(info.value)
    injector = FaultInjector(default_catalog())
    with pytest.raises(FaultError, match="'WheelEncoder9' is not a frame"):
        injector.add(Fault("drop", frames=("WheelEncoder9",)))


def test_the_schema_knows_the_injectors_nodes_causes_and_babble_defaults():
    from ssmp_config import schema

    assert tuple(DEVICE_NODES) == schema.SIM_DEVICE_NODES
    assert schema.DRIVER_FAULT_CAUSES == DRIVER_FAULTS
    assert set(schema.FAULT_KINDS) == {kind.value for kind in FaultKind}
    assert (schema.BabbleFault().frame_id, schema.BabbleFault().frames_per_cycle) == (
        Fault(FaultKind.BABBLE).frame_id,
        Fault(FaultKind.BABBLE).frames_per_cycle,
    )


def test_settings_carry_faults_into_the_node():
    sim = {"faults": [{"kind": "silence", "node": "localization", "start_s": 0.004}]}
    with lockstep(sim_settings(load_config(None, {"sim": sim}))) as fw:
        seen = run(fw, 4)
    assert "LocalizationPose" in seen[1] and "LocalizationPose" not in seen[2]


# ------------------------------------------------------------------------------ frame faults
def test_drop_removes_the_frames_inside_the_window_only():
    fault = Fault("drop", frames=("WheelEncoder2",), start_s=0.01, end_s=0.02)
    with lockstep(faults=[fault]) as fw:
        seen = run(fw, 15)
        missing = [k for k, names in enumerate(seen) if "WheelEncoder2" not in names]
        assert missing == [5, 6, 7, 8, 9]  # Syncs at 10..18 ms
        assert all(len(names) == len(ANSWER) for k, names in enumerate(seen) if k not in missing)
        assert window_times(fw, FaultKind.DROP) == pytest.approx([0.01, 0.012, 0.014, 0.016, 0.018])
        # the firmware's E2E check sees the gap: 5 lost > max_lost 2, the next frame resyncs
        assert fw.codec.lost_frames["WheelEncoder2"] == 5
        assert fw.codec.rejections_by_frame[("WheelEncoder2", "SKIPPED_COUNTER")] == 1


def test_drop_probability_is_seeded():
    def dropped(seed: int) -> list[int]:
        fault = Fault("drop", frames=("WheelEncoder3",), probability=0.3)
        with lockstep(SimSettings(seed=seed, faults=(fault,))) as fw:
            seen = run(fw, 400)
        return [k for k, names in enumerate(seen) if "WheelEncoder3" not in names]

    first = dropped(5)
    assert first == dropped(5) and first != dropped(6)
    assert 0.24 < len(first) / 400 < 0.36


def test_delay_by_cycles_releases_the_frame_before_a_later_syncs_answer():
    with lockstep(faults=[Fault("delay", frames=("LocalizationPose",), cycles=2)]) as fw:
        fw.sync()
        fw.sync()
        frames = fw.sync()
        names = [f.name for f in frames]
        assert names[0] == "LocalizationPose" and names.count("LocalizationPose") == 1
        # it is the pose of the first Sync: alive counter 0, released two Syncs later
        assert frames[0].signals["AliveCounter"] == 0
        assert len(fw.node.injector.log) == 3 and fw.node.injector.pending == 2


def test_delay_by_seconds_on_the_receive_path_holds_a_command_back():
    fault = Fault("delay", frames=("TorqueCommandL",), delay_s=0.006, start_s=0.001, end_s=0.003)
    with lockstep(faults=[fault]) as fw:
        fw.sync()
        fw.commands(3.0, 3.0)
        fw.sync()  # 2 ms: both commands arrive, at t = 0 (before the window)
        fw.commands(7.0, 7.0)  # handled at t = 2 ms: TorqueCommandL is delayed to 8 ms
        taus = []
        for _ in range(5):
            fw.sync()
            taus.append(fw.node.drivers.left.setpoint_nm)
            fw.command("R", 7.0)
        assert taus == [3.0, 3.0, 7.0, 7.0, 7.0]  # released at the Sync of 8 ms
        assert fw.node.drivers.right.setpoint_nm == 7.0


def test_duplicate_shows_as_a_repeated_counter_on_the_firmware():
    with lockstep(faults=[Fault("duplicate", frames=("DriverStatusR",), end_s=0.01)]) as fw:
        seen = run(fw, 8)
        assert [names.count("DriverStatusR") for names in seen] == [2] * 5 + [1] * 3
        assert fw.codec.rejections_by_frame[("DriverStatusR", "REPEATED_COUNTER")] == 5
        assert fw.codec.accepted["DriverStatusR"] == 8


def test_reorder_swaps_a_frame_with_the_next_one():
    with lockstep(faults=[Fault("reorder", frames=("WheelEncoder1",), end_s=0.003)]) as fw:
        seen = run(fw, 3)
        assert seen[0][:3] == ["WheelEncoder2", "WheelEncoder1", "WheelEncoder3"]
        assert seen[1][:3] == ["WheelEncoder2", "WheelEncoder1", "WheelEncoder3"]
        assert seen[2] == ANSWER  # window over


def test_corrupt_fails_the_firmware_crc_check():
    with lockstep(faults=[Fault("corrupt", frames=("LocalizationTwist",), probability=0.5)]) as fw:
        seen = run(fw, 200)
        corrupted = len(window_times(fw, FaultKind.CORRUPT))
        assert 60 < corrupted < 140
        assert fw.codec.rejections_by_frame[("LocalizationTwist", "BAD_CRC")] == corrupted
        skipped = fw.codec.rejections_by_frame[("LocalizationTwist", "SKIPPED_COUNTER")]
        assert fw.codec.accepted["LocalizationTwist"] + corrupted + skipped == 200
        assert all(names == ANSWER for names in seen)  # corrupted, not missing


def test_corrupt_commands_count_as_missing_and_fault_the_driver():
    fault = Fault("corrupt", frames=("TorqueCommandL",), start_s=0.004)
    with lockstep(faults=[fault]) as fw:
        for _ in range(16):
            frames = fw.sync()
            fw.commands(4.0, 4.0)
        status = by_name(frames, "DriverStatusL")[0].signals
        assert status["State"] == 2 and status["FaultCommandTimeout"] == 1
        assert status["FaultCommandRejected"] == 1
        assert by_name(frames, "DriverStatusR")[0].signals["State"] == 1
        assert fw.node.drivers.left.commands_rejected > 0


# ------------------------------------------------------------------------------ node faults
def test_silence_stops_one_node_for_its_window():
    fault = Fault("silence", node="encoder3", start_s=0.004, end_s=0.01)
    with lockstep(faults=[fault]) as fw:
        seen = run(fw, 8)
        assert ["WheelEncoder3" in names for names in seen] == [1, 1, 0, 0, 0, 1, 1, 1]
        assert all("WheelEncoder4" in names for names in seen)


def test_driver_fault_latches_at_its_time_and_outlasts_a_reset_until_the_cause_ends():
    fault = Fault(
        "driver_fault", node="driverR", fault="over_temperature", start_s=0.01, end_s=0.02
    )
    with lockstep(faults=[fault]) as fw:
        states = []
        for k in range(16):
            status = by_name(fw.sync(), "DriverStatusR")[0].signals
            states.append((status["State"], status["FaultOverTemperature"], status["Temperature"]))
            reset = int(k >= 7)
            fw.commands(3.0, 3.0, enable=1 - reset, reset=reset)
        assert states[4] == (1, 0, 35) and states[5] == (2, 1, 110)  # at 10 ms
        assert states[9] == (2, 1, 110)  # resets refused while hot (18 ms)
        assert states[11] == (0, 0, 35)  # the reset after 20 ms clears it
        assert [e.frame for e in fw.node.injector.log] == ["driverR"]


def test_babble_floods_the_bus_with_a_high_priority_id():
    fault = Fault("babble", frame_id=0x001, frames_per_cycle=25, start_s=0.002, end_s=0.006)
    with lockstep(faults=[fault]) as fw:
        run(fw, 5)
        babble = [m for m in fw.raw if m.arbitration_id == 0x001]
        assert len(babble) == 2 * 25
        assert fw.codec.rejections_by_frame[("0x001", "UNKNOWN_ID")] == 50
        assert window_times(fw, FaultKind.BABBLE) == pytest.approx([0.002, 0.004])


def test_bus_off_silences_the_node_and_the_drivers_miss_their_commands():
    with lockstep(faults=[Fault("bus_off", start_s=0.004, end_s=0.04)]) as fw:
        seen = run(fw, 24)
        # 4..38 ms bus-off; the Sync of 40 ms fails the devices' E2E check (counter gap: the
        # codec resynchronises), the devices answer again from 42 ms
        assert [bool(names) for names in seen] == [True] * 2 + [False] * 19 + [True] * 3
        assert fw.node.time == pytest.approx(0.046)  # physics ran on
        status = by_name(fw.sync(), "DriverStatusL")[0].signals
        assert (status["State"], status["FaultCommandTimeout"]) == (2, 1)


def test_bus_off_of_one_driver_keeps_the_other_running():
    with lockstep(faults=[Fault("bus_off", node="driverL", start_s=0.004, end_s=0.04)]) as fw:
        seen = run(fw, 24)
        assert sum("DriverStatusL" in names for names in seen) == 6
        assert all("DriverStatusR" in names for names in seen)
        assert fw.node.drivers.left.faults.name == "COMMAND_TIMEOUT"
        assert fw.node.drivers.right.state.name == "ENABLED"
        assert fw.codec.rejections_by_frame[("DriverStatusL", "SKIPPED_COUNTER")] == 0


def test_injector_log_records_time_kind_frame_and_path():
    faults = [
        Fault("drop", frames=("Sync",), start_s=0.002, end_s=0.004),
        Fault("corrupt", frames=("WheelEncoder4",), start_s=0.004, end_s=0.006),
    ]
    with lockstep(faults=faults) as fw:
        seen = run(fw, 4)
        log = fw.node.injector.log
        assert [(e.time_s, e.kind.value, e.frame, e.path) for e in log] == [
            (0.002, "drop", "Sync", "rx"),
            (0.004, "corrupt", "WheelEncoder4", "tx"),
        ]
        assert seen[1] == [] and fw.node.time == pytest.approx(0.006)  # the clock ran on
