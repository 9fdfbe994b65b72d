"""Frames on the daemon's own ids that it did not send: a second sender (pure).

SocketCAN does not deliver a socket's own transmissions back to it unless asked
(``receive_own_messages`` false, the daemon's setting), so any frame the daemon *receives* on
an id it transmits itself came from another node: a spoofer, a second controller or a
misconfigured tool. The daemon's own ids are the DBC frames whose sender is ``Controller``
(Sync, TorqueCommandL/R, ControllerHeartbeat) plus, with CiA 402 drives, the CANopen ids it
produces (NMT 0x000, the RPDOs and SDO requests of its drives), passed as ``extra_ids``.
:class:`ForeignFrameCounter` counts them for ``Health.foreign_frames`` /
``Health.foreign_frame``; the supervisor ends RUNNING with ``ForeignSender`` on any new one.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

from hal.frames import FrameSpec

CONTROLLER_NODE = "Controller"


def own_frame_ids(
    frames: Iterable[FrameSpec], extra_ids: Mapping[int, str] | None = None
) -> dict[int, str]:
    """11-bit id -> name of every frame the daemon sends (DBC sender ``Controller``)."""
    ids = {spec.frame_id: spec.name for spec in frames if CONTROLLER_NODE in spec.senders}
    ids.update(extra_ids or {})
    return ids


@dataclass
class ForeignFrameCounter:
    """Counts received frames on ``own_ids`` (11-bit id -> name), as FirmwareIO routes them."""

    own_ids: Mapping[int, str]
    count: int = 0
    latest: str = ""
    by_id: dict[int, int] = field(default_factory=dict)

    def observe_id(self, frame_id: int) -> bool:
        """Note one received standard frame by its 11-bit id; True if it is one of ours."""
        name = self.own_ids.get(frame_id)
        if name is None:
            return False
        self.count += 1
        self.by_id[frame_id] = self.by_id.get(frame_id, 0) + 1
        self.latest = f"{name} (0x{frame_id:03X})"
        return True
