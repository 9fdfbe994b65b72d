"""The generated Sync answers (sim_bus.sync_answers): each frame as SimulatorNode._emit sends it."""

from __future__ import annotations

from collections import defaultdict
from typing import Any

from hal.errors import BusSendError, EncodeError
from hal.packed import Frame, PackedCodec
from sim_bus.devices.localization import POSE_FRAME, TWIST_FRAME
from sim_bus.sync_answers import DriveAnswer, SampledFrame, build_sync_answers

CODEC = PackedCodec.default()
SYNC: Frame = (CODEC.frame("Sync").frame_id, b"\x00" * 8)
POSE = CODEC.frame(POSE_FRAME).frame_id
TWIST = CODEC.frame(TWIST_FRAME).frame_id


class FakeInjector:
    """The injector's face the answers use: nothing touched unless told."""

    def __init__(self) -> None:
        self.deaf: frozenset[str] = frozenset()
        self.touched_tx: frozenset[object] = frozenset()
        self.heard_by: set[str] = set()
        self.routed: list[tuple[Frame, str]] = []

    def hears(self, node: str, message: Frame) -> bool:
        return node in self.heard_by

    def outgoing(self, message: Frame, sender: str | None) -> list[Frame]:
        self.routed.append((message, str(sender)))
        return [message, message]  # as a duplicate fault would


class FakeLocalization:
    name = "localization"

    def sample(self, truth: float) -> tuple[tuple[float, ...], tuple[float, ...]]:
        return (1, 0, truth, -truth), (0.5, truth, 0.0, 0.1)


class FakeDrive:
    def __init__(self) -> None:
        self.synced: list[int] = []

    def on_sync(self, now_us: int) -> None:
        self.synced.append(now_us)

    def status_values(self) -> tuple[int, ...]:
        return (len(self.synced),)


def encoder_of(frame_id: int) -> Any:
    def encode(*values: int | float) -> Frame:
        if any(v < 0 for v in values):
            raise EncodeError(f"0x{frame_id:03X}: negative")
        return (frame_id, bytes(int(v) for v in values))

    return encode


def rig(readings: dict[str, tuple[int, ...]], port_fails: bool = False) -> dict[str, Any]:
    injector = FakeInjector()
    wire: list[Frame] = []
    sent: defaultdict[int, int] = defaultdict(int)
    errors: list[str] = []
    flushed: list[object] = []
    drive = FakeDrive()

    def port_send(frame: Frame) -> None:
        if port_fails:
            raise BusSendError("bus down")
        wire.append(frame)

    def send_one(frame: Frame) -> None:
        wire.append(frame)
        sent[frame[0]] += 1

    encoders = [
        SampledFrame(lambda n=name: readings[n], encoder_of(0x7F0 + i), 0x7F0 + i, name)
        for i, name in enumerate(("encoder1", "encoder2"))
    ]
    answer = build_sync_answers(
        encoders=encoders,
        codec=CODEC,
        localization=FakeLocalization(),
        drives=[
            DriveAnswer(
                drive,
                "driverL",
                True,
                SampledFrame(drive.status_values, encoder_of(0x7F8), 0x7F8, "driverL"),
            )
        ],
        injector=injector,
        port_send=port_send,
        sent=sent,
        send_one=send_one,
        flush=flushed.append,
        encode_failed=lambda exc: errors.append(f"encode: {exc}"),
        send_failed=lambda exc: errors.append(f"send: {exc}"),
    )
    return {
        "answer": answer,
        "injector": injector,
        "wire": wire,
        "sent": sent,
        "errors": errors,
        "flushed": flushed,
        "drive": drive,
    }


def test_every_device_answers_in_order_and_each_frame_is_counted() -> None:
    r = rig({"encoder1": (1, 2), "encoder2": (3, 4)})
    r["answer"](SYNC, 1500, 2)
    assert [f[0] for f in r["wire"]] == [0x7F0, 0x7F1, POSE, TWIST, 0x7F8]
    assert r["wire"][0] == (0x7F0, b"\x01\x02")
    assert r["wire"][1] == (0x7F1, b"\x03\x04")
    assert r["wire"][4] == (0x7F8, b"\x01")  # the drive's status after its on_sync
    receiver = PackedCodec.default()
    pose = receiver.decode(POSE, r["wire"][2][1])
    assert pose is not None
    x_at = receiver.signal_positions(POSE_FRAME)["PositionX"]
    assert pose[x_at] == 2  # the localisation sampled the truth it was handed
    assert dict(r["sent"]) == {0x7F0: 1, 0x7F1: 1, POSE: 1, TWIST: 1, 0x7F8: 1}
    assert r["drive"].synced == [1500]
    assert r["flushed"] == [r["drive"]]  # a drive with raw frames has them sent
    assert r["errors"] == []


def test_no_truth_no_localisation_frames() -> None:
    r = rig({"encoder1": (1,), "encoder2": (2,)})
    r["answer"](SYNC, 0, None)
    assert [f[0] for f in r["wire"]] == [0x7F0, 0x7F1, 0x7F8]


def test_an_encode_error_is_counted_and_the_next_frames_still_go_out() -> None:
    r = rig({"encoder1": (-1,), "encoder2": (2,)})
    r["answer"](SYNC, 0, 2)
    assert r["errors"] == ["encode: 0x7F0: negative"]
    assert [f[0] for f in r["wire"]] == [0x7F1, POSE, TWIST, 0x7F8]
    assert 0x7F0 not in r["sent"]


def test_a_bus_error_is_counted_not_raised_and_nothing_counts_as_sent() -> None:
    r = rig({"encoder1": (1,), "encoder2": (2,)}, port_fails=True)
    r["answer"](SYNC, 0, 2)
    assert r["errors"] == ["send: bus down"] * 5
    assert not r["sent"]


def test_a_touched_frame_or_sender_takes_the_injector_path() -> None:
    r = rig({"encoder1": (1,), "encoder2": (2,)})
    r["injector"].touched_tx = frozenset({0x7F1, "localization"})
    r["answer"](SYNC, 0, 2)
    routed = [(f[0], sender) for f, sender in r["injector"].routed]
    assert routed == [(0x7F1, "encoder2"), (POSE, "localization"), (TWIST, "localization")]
    # what the injector hands back is sent and counted: twice each here
    assert dict(r["sent"]) == {0x7F0: 1, 0x7F1: 2, POSE: 2, TWIST: 2, 0x7F8: 1}


def test_a_bus_off_device_that_does_not_hear_the_sync_sends_nothing() -> None:
    r = rig({"encoder1": (1,), "encoder2": (2,)})
    r["injector"].deaf = frozenset({"encoder1", "driverL", "encoder2"})
    r["injector"].heard_by = {"encoder2"}  # bus-off, but this Sync reaches it
    r["answer"](SYNC, 0, 2)
    assert [f[0] for f in r["wire"]] == [0x7F1, POSE, TWIST]
    assert r["drive"].synced == []  # the deaf drive neither syncs nor answers
    assert r["flushed"] == []
