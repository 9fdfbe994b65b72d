"""The one interface the simulator node drives every emulated motor drive through.

Whatever protocol a drive speaks (native DBC frames, CiA 402 over CANopen), the node
(:class:`sim_bus.node.SimulatorNode`) only

* hands it the raw frames (compact ``(frame_id, data)`` tuples) whose ids it names
  (:meth:`EmulatedDrive.frame_ids`) and the frames every drive hears (the Sync, the E-stop, the
  controller heartbeat), each at ``now_us``;
* sends the raw frames it produced (:meth:`EmulatedDrive.take_outgoing`: SDO answers, TPDOs,
  heartbeats, EMCY) and, for a drive with a DBC status frame, that frame's values after a Sync;
* steps the plant with :attr:`EmulatedDrive.applied_torque_nm` and logs
  :attr:`EmulatedDrive.state_code` / :attr:`EmulatedDrive.fault_bits` in the truth log;
* supervises its timeouts (:meth:`EmulatedDrive.update`, woken in real time at
  :meth:`EmulatedDrive.next_deadline_us`) and injects faults (:meth:`EmulatedDrive.inject_fault`).

Times are integer µs on the clock the node gives (simulated time in lockstep, wall time in real
time); torques in N·m at the wheel shaft.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

from hal.packed import Frame, PackedCodec

STATE_DISABLED = 0
STATE_ENABLED = 1
STATE_FAULT = 2
"""Truth-log state codes (the DBC's DriverStatus ``State`` values, for every protocol)."""


class EmulatedDrive(Protocol):
    """One emulated drive as the simulator node sees it (module doc)."""

    @property
    def name(self) -> str:
        """Device node name for the fault injector (``driverL`` / ``driverR``)."""
        ...

    @property
    def status_frame(self) -> str | None:
        """The DBC status frame the node sends for it after each Sync (None: it sends its own
        status frames, e.g. CiA 402 TPDOs)."""
        ...

    @property
    def applied_torque_nm(self) -> float:
        """Torque (N·m, wheel shaft) its power stage applies now."""
        ...

    @property
    def state_code(self) -> int:
        """0 disabled, 1 enabled, 2 fault (truth log)."""
        ...

    @property
    def fault_bits(self) -> int:
        """Latched fault bits in the native DriverStatus order (truth log)."""
        ...

    def frame_ids(self, codec: PackedCodec) -> frozenset[int]:
        """Standard ids of the frames it reads itself (not the Sync, E-stop or heartbeat)."""
        ...

    def on_frame(self, frame: Frame, codec: PackedCodec, now_us: int) -> bool:
        """One of its frames; True when it carried a valid torque command."""
        ...

    def on_sync(self, now_us: int) -> None:
        """The Sync reached it."""
        ...

    def on_estop(self, active: bool, now_us: int) -> None:
        """A valid EStop frame (``Active``)."""
        ...

    def on_heartbeat(self, now_us: int) -> None:
        """A valid ControllerHeartbeat."""
        ...

    @property
    def status_fields(self) -> tuple[str, ...]:
        """The payload signals of :attr:`status_frame` in :meth:`status_values` order."""
        ...

    def status_values(self) -> tuple[int | float, ...]:
        """Payload values of :attr:`status_frame` in :attr:`status_fields` order (only called
        when it is not None)."""
        ...

    def update(self, now_us: int) -> None:
        """Supervise its timeouts and produce what is due at ``now_us``."""
        ...

    def next_deadline_us(self) -> int | None:
        """The earliest time :meth:`update` has something to do with no new input (None:
        nothing pending)."""
        ...

    def inject_fault(self, kind: str, duration_s: float = 0.0) -> None:
        """Latch ``over_temperature`` / ``over_current`` now; the cause lasts ``duration_s``."""
        ...

    @property
    def sends_raw_frames(self) -> bool:
        """True if :meth:`take_outgoing` can return frames (the node asks only then)."""
        ...

    def take_outgoing(self) -> Sequence[Frame]:
        """The raw frames it produced since the last call, oldest first."""
        ...
