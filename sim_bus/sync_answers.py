"""The simulator node's answers to a delivered Sync, as one function generated per node.

What a Sync the devices hear makes them send (``sim_bus.node``, module doc, step 2), in order:
WheelEncoder1..4 (encoders in ``on_sync`` mode), LocalizationPose, LocalizationTwist, then each
drive's Sync handling (its raw frames, e.g. a CiA 402 TPDO 1) and its DBC status frame (native
DriverStatusL/R). The function is written once, at the node's construction, for that node's
devices: each device's sample, encode and send are straight-line code on closure cells (the
devices' bound methods, their frames' encoders and ids), with no per-frame method call of the
node's.

Each frame is exactly what :meth:`sim_bus.node.SimulatorNode._emit` does with it: a device that
is bus-off now (``injector.deaf``) and does not hear the Sync sends nothing; an encode error is
counted, not raised; a frame whose id or sender the fault injector touches now
(``injector.touched_tx``, read again for every frame: a reorder changes it) takes the injector's
send path, any other goes straight to the port and is counted as sent, a bus error counted.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from hal.errors import BusError, EncodeError
from hal.packed import Frame, FrameEncoder, PackedCodec
from sim_bus.devices.emulated_drive import EmulatedDrive
from sim_bus.devices.localization import POSE_FIELDS, POSE_FRAME, TWIST_FIELDS, TWIST_FRAME

SyncAnswers = Callable[[Frame, int, Any], None]
"""``answer(sync_frame, now_us, truth)``: the devices that hear the Sync answer at ``now_us``
(µs on the drives' clock); the localisation samples the plant ``truth`` (None: not yet, it
sends nothing)."""


@dataclass(frozen=True)
class SampledFrame:
    """A device frame built from a sampler: ``encode(*sample())`` is frame ``frame_id``, sent as
    ``sender`` (the device's node name)."""

    sample: Callable[[], Sequence[int | float]]
    encode: FrameEncoder
    frame_id: int
    sender: str

    @classmethod
    def of(
        cls,
        codec: PackedCodec,
        frame: str,
        fields: Sequence[str],
        sample: Callable[[], Sequence[int | float]],
        sender: str,
    ) -> SampledFrame:
        """Frame ``frame`` of ``codec``, ``sample()`` giving its payload in ``fields`` order."""
        return cls(
            sample, codec.ordered_encoder(frame, fields), codec.frame(frame).frame_id, sender
        )


@dataclass(frozen=True)
class DriveAnswer:
    """A drive's answer: ``on_sync(now_us)``, then (``sends_raw``) its raw frames through the
    node's ``flush(drive)``, then its status frame (``status`` None: it has none)."""

    drive: EmulatedDrive
    sender: str
    sends_raw: bool
    status: SampledFrame | None

    @classmethod
    def of(cls, codec: PackedCodec, drive: EmulatedDrive) -> DriveAnswer:
        """``drive``'s answer; its status frame (if any) encoded by ``codec``."""
        frame, name = drive.status_frame, drive.name
        status = None
        if frame is not None:
            status = SampledFrame.of(codec, frame, drive.status_fields, drive.status_values, name)
        return cls(drive, name, drive.sends_raw_frames, status)


def _send_block(frame: str, sender: str, frame_id: str, indent: str) -> list[str]:
    """The lines that encode-and-send ``frame`` (an encode expression) as ``sender``."""
    lines = [
        "try:",
        f"    frame = {frame}",
        "except EncodeError as exc:",
        "    encode_failed(exc)",
        "else:",
        "    touched = injector.touched_tx",
        f"    if touched and ({frame_id} in touched or {sender!r} in touched):",
        f"        for out in outgoing(frame, {sender!r}):",
        "            send_one(out)",
        "    else:",
        "        try:",
        "            port_send(frame)",
        "        except BusError as exc:",
        "            send_failed(exc)",
        "        else:",
        f"            sent[{frame_id}] += 1",
    ]
    return [indent + line for line in lines]


def _hears(sender: str) -> str:
    return f"not deaf or {sender!r} not in deaf or hears({sender!r}, msg)"


def build_sync_answers(
    *,
    encoders: Sequence[SampledFrame],
    codec: PackedCodec,
    localization: Any,
    drives: Sequence[DriveAnswer],
    injector: Any,
    port_send: Callable[[Frame], None],
    sent: dict[int, int],
    send_one: Callable[[Frame], None],
    flush: Callable[[Any], None],
    encode_failed: Callable[[EncodeError], None],
    send_failed: Callable[[BusError], None],
) -> SyncAnswers:
    """The answer function of one node (module doc).

    ``encoders``: the nodes that sample on the Sync, in order (none in cyclic mode);
    ``localization.sample(truth)`` gives the LocalizationPose and LocalizationTwist values,
    encoded by ``codec`` and sent as ``localization.name`` while the answer's truth is not None;
    ``drives`` in order. ``injector`` is the node's fault injector (``deaf``, ``touched_tx``,
    ``hears``, ``outgoing``); ``port_send`` the port's send; ``sent`` counts frames by id;
    ``send_one`` sends (and counts) one frame the injector handed back; ``flush(drive)`` sends a
    drive's raw frames; ``encode_failed`` / ``send_failed`` count an error."""
    namespace: dict[str, Any] = {
        "injector": injector,
        "hears": injector.hears,
        "outgoing": injector.outgoing,
        "port_send": port_send,
        "sent": sent,
        "send_one": send_one,
        "flush": flush,
        "encode_failed": encode_failed,
        "send_failed": send_failed,
        "EncodeError": EncodeError,
        "BusError": BusError,
        "loc_sample": localization.sample,
        "pose_encode": codec.ordered_encoder(POSE_FRAME, POSE_FIELDS),
        "twist_encode": codec.ordered_encoder(TWIST_FRAME, TWIST_FIELDS),
    }
    body = ["deaf = injector.deaf"]
    for index, encoder in enumerate(encoders):
        namespace[f"sample{index}"] = encoder.sample
        namespace[f"encode{index}"] = encoder.encode
        body.append(f"if {_hears(encoder.sender)}:")
        body += _send_block(
            f"encode{index}(*sample{index}())", encoder.sender, str(encoder.frame_id), "    "
        )
    name = localization.name
    body.append(f"if truth is not None and ({_hears(name)}):")
    body.append("    pose, twist = loc_sample(truth)")
    pose_id, twist_id = codec.frame(POSE_FRAME).frame_id, codec.frame(TWIST_FRAME).frame_id
    body += _send_block("pose_encode(*pose)", name, str(pose_id), "    ")
    body += _send_block("twist_encode(*twist)", name, str(twist_id), "    ")
    for index, drive in enumerate(drives):
        namespace[f"drive{index}"] = drive.drive
        namespace[f"drive_sync{index}"] = drive.drive.on_sync
        body += [f"if {_hears(drive.sender)}:", f"    drive_sync{index}(now_us)"]
        if drive.sends_raw:
            body.append(f"    flush(drive{index})")
        status = drive.status
        if status is not None:
            namespace[f"status{index}"] = status.sample
            namespace[f"status_encode{index}"] = status.encode
            frame = f"status_encode{index}(*status{index}())"
            body += _send_block(frame, drive.sender, str(status.frame_id), "    ")
    return _compile(body, namespace)


def _compile(body: list[str], namespace: dict[str, Any]) -> SyncAnswers:
    """``def answer(msg, now_us, truth)`` with ``body``, its free names closure cells of a factory
    whose parameters are ``namespace``'s keys (a cell is a fast load, a global is not)."""
    names = sorted(namespace)
    source = "\n".join(
        [
            f"def factory({', '.join(names)}):",
            "    def answer(msg, now_us, truth):",
            *("        " + line for line in body),
            "    return answer",
        ]
    )
    scope: dict[str, Any] = {}
    exec(compile(source, "<ssmp simulator: sync answers>", "exec"), scope)
    answer: SyncAnswers = scope["factory"](**namespace)
    return answer
