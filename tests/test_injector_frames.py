"""The fault injector's frame path on compact (id, bytes) frames, unit by unit: what each frame
fault does to the tuples, and how the firmware's packed codec then judges them."""

from __future__ import annotations

from hal.frame_port import EXTENDED_FLAG
from hal.frames import default_catalog
from hal.packed import PackedCodec
from sim_bus.faults import DEVICE_NODES, Fault, FaultInjector, FaultKind

ENCODER = "WheelEncoder1"


def _encoder_frames(count: int) -> list[tuple[int, bytes]]:
    codec = PackedCodec.default()
    return [codec.encode(ENCODER, [0, 1, 0, 100 + k, 1000 * k, 0]) for k in range(count)]


def _injector(*faults: Fault) -> FaultInjector:
    injector = FaultInjector(default_catalog(), faults, seed=3)
    injector.on_sync(0)
    return injector


def test_without_faults_the_frame_passes_as_it_is() -> None:
    [frame] = _encoder_frames(1)
    injector = FaultInjector(default_catalog())
    assert injector.outgoing(frame, "encoder1")[0] is frame
    assert injector.incoming(frame)[0] is frame


def test_duplicate_is_the_same_tuple_twice_and_the_receiver_refuses_the_repeat() -> None:
    [frame] = _encoder_frames(1)
    out = _injector(Fault("duplicate", frames=(ENCODER,))).outgoing(frame, "encoder1")
    assert out == [frame, frame]
    receiver = PackedCodec.default()
    assert receiver.decode(*out[0]) is not None and receiver.decode(*out[1]) is None
    assert receiver.rejections == {"REPEATED_COUNTER": 1}


def test_corrupt_inverts_one_byte_and_fails_the_crc() -> None:
    [frame] = _encoder_frames(1)
    injector = _injector(Fault("corrupt", frames=(ENCODER,)))
    [out] = injector.outgoing(frame, "encoder1")
    assert out[0] == frame[0] and isinstance(out[1], bytes)
    changed = [i for i in range(8) if out[1][i] != frame[1][i]]
    assert len(changed) == 1 and out[1][changed[0]] == frame[1][changed[0]] ^ 0xFF
    assert injector.log[-1].detail == f"byte {changed[0]} inverted"
    receiver = PackedCodec.default()
    assert receiver.decode(*out) is None and receiver.rejections == {"BAD_CRC": 1}


def test_drop_delay_and_reorder_hold_and_release_the_tuples() -> None:
    first, second, third = _encoder_frames(3)
    dropping = _injector(Fault("drop", frames=(ENCODER,)))
    assert dropping.outgoing(first, "encoder1") == []
    delaying = _injector(Fault("delay", frames=(ENCODER,), cycles=1))
    assert delaying.outgoing(first, "encoder1") == [] and delaying.pending == 1
    delaying.on_sync(2000)
    assert delaying.due("tx") == [first] and delaying.pending == 0
    reordering = _injector(Fault("reorder", frames=(ENCODER,), end_s=1e-3))
    assert reordering.outgoing(first, "encoder1") == []
    reordering.on_sync(2000)  # the window is over: the next frame passes, the held one after
    assert reordering.outgoing(second, "encoder1") == [second, first]
    assert reordering.outgoing(third, "encoder1") == [third]


def test_babble_frames_are_tuples_on_the_foreign_id() -> None:
    injector = _injector(Fault("babble", frame_id=0x7F3, frames_per_cycle=3))
    frames = injector.babble()
    assert len(frames) == 3
    assert all(frame_id == 0x7F3 and len(data) == 8 for frame_id, data in frames)
    assert all(isinstance(data, bytes) for _, data in frames)


def test_names_and_senders_come_from_the_id_and_flags_never_match_a_dbc_id() -> None:
    injector = FaultInjector(default_catalog())
    [frame] = _encoder_frames(1)
    assert injector.frame_name(frame) == ENCODER and injector.sender_of(frame) == "encoder1"
    extended = (EXTENDED_FLAG | frame[0], frame[1])
    assert injector.frame_name(extended) == "0x030" and injector.sender_of(extended) is None


def test_gates_stop_tuples_of_a_silent_or_bus_off_node() -> None:
    [frame] = _encoder_frames(1)
    silent = _injector(Fault("silence", node="encoder1"))
    assert silent.outgoing(frame, "encoder1") == []
    assert silent.log[-1].kind is FaultKind.SILENCE
    bus_off = _injector(Fault("bus_off", node="driverL"))
    assert not bus_off.hears("driverL", frame) and bus_off.hears("driverR", frame)


def _state(injector: FaultInjector) -> tuple[int, object]:
    return len(injector.log), injector._rng.bit_generator.state  # the generator: no draw


def test_a_frame_outside_the_touched_sets_passes_both_paths_unchanged_without_a_draw() -> None:
    """What the node relies on to skip incoming/outgoing: every frame id (and sender) outside
    touched_rx / touched_tx passes as it is, with no log entry and no random draw, at every
    Sync of a run through opening and closing windows of every frame and gate kind."""
    codec = PackedCodec.default()
    frames = {  # the payload does not matter to these faults
        name: (codec.frame(name).frame_id, bytes(8))
        for name in ("WheelEncoder1", "WheelEncoder3", "DriverStatusL", "Sync", "EStop")
    }
    senders = ("encoder1", "encoder3", "driverL", "localization")
    injector = FaultInjector(
        default_catalog(),
        (
            Fault("drop", frames=("WheelEncoder1",), probability=0.5, start_s=0.002, end_s=0.006),
            Fault("corrupt", frames=("Sync",), probability=0.5, start_s=0.004),
            Fault("delay", frames=("DriverStatusL",), cycles=1, start_s=0.008, end_s=0.010),
            Fault("silence", node="encoder3", start_s=0.006, end_s=0.008),
            Fault("bus_off", node="driverL", start_s=0.010, end_s=0.012),
            Fault("bus_off", start_s=0.014, end_s=0.016),
        ),
        seed=5,
    )
    skipped = looked_at = 0
    for sync in range(10):
        injector.on_sync(2000 * sync)
        for frame in frames.values():
            if frame[0] not in injector.touched_rx:
                before = _state(injector)
                assert injector.incoming(frame) == [frame] and _state(injector) == before
                skipped += 1
            for sender in senders:
                if frame[0] in injector.touched_tx or sender in injector.touched_tx:
                    looked_at += 1
                    continue
                before = _state(injector)
                assert injector.outgoing(frame, sender) == [frame]
                assert _state(injector) == before
                skipped += 1
        injector.due("rx"), injector.due("tx")
    assert skipped > 100 and looked_at > 20  # both kinds of frame were there


def test_touched_sets_follow_the_windows_a_held_frame_and_bus_off() -> None:
    codec = PackedCodec.default()
    encoder1 = codec.frame("WheelEncoder1").frame_id
    injector = FaultInjector(
        default_catalog(),
        (
            Fault("drop", frames=("WheelEncoder1",), start_s=0.002, end_s=0.004),
            Fault("reorder", frames=("WheelEncoder3",), start_s=0.006, end_s=0.008),
            Fault("bus_off", node="encoder2", start_s=0.010, end_s=0.012),
            Fault("bus_off", start_s=0.014, end_s=0.016),
        ),
    )
    injector.on_sync(0)
    assert not injector.touched_rx and not injector.touched_tx and not injector.deaf
    injector.on_sync(2000)  # the drop window: its frame on both paths, nothing else
    assert encoder1 in injector.touched_rx and encoder1 in injector.touched_tx
    assert codec.frame("WheelEncoder2").frame_id not in injector.touched_tx
    injector.on_sync(6000)  # a reordered frame is held: the next frame on the path releases it
    third = codec.encode("WheelEncoder3", [0, 1, 0, 0, 0, 0])
    assert injector.outgoing(third, "encoder3") == []
    assert codec.frame("Sync").frame_id in injector.touched_tx  # every frame, while held
    assert codec.frame("Sync").frame_id not in injector.touched_rx  # the other path is free
    other = codec.encode("WheelEncoder4", [0, 1, 0, 0, 0, 0])
    assert injector.outgoing(other, "encoder4") == [other, third]
    assert codec.frame("Sync").frame_id not in injector.touched_tx
    injector.on_sync(10_000)  # one device bus-off: deaf and gated, the others free
    assert injector.deaf == {"encoder2"} and "encoder2" in injector.touched_tx
    assert "encoder1" not in injector.touched_tx
    injector.on_sync(14_000)  # the whole node bus-off: every device deaf, every frame looked at
    assert injector.deaf == set(DEVICE_NODES)
    assert 0x7AB in injector.touched_rx and 0x7AB in injector.touched_tx and injector.touched_rx
    injector.on_sync(16_000)
    assert not injector.touched_rx and not injector.touched_tx and not injector.deaf
