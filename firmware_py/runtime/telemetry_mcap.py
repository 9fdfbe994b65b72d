"""The MCAP format of the telemetry writer: JSON messages on JSON-schema channels.

:class:`McapSink` is what :class:`~firmware_py.runtime.telemetry.TelemetryWriter` writes through
when its path ends in ``.mcap``. Each recorded tick becomes one message on every channel of
:data:`CHANNELS` that has at least one of the writer's columns; ``/ssmp/faults`` gets a message
on each change of the supervisor state (and the first tick). Messages are JSON objects whose
keys are the column names (units in the schema's descriptions; non-finite values are null),
plus ``state_name`` / ``fault_reason_name`` where the codes have names. Log and publish times
are the wall-clock start of the run plus the loop time since the first tick (ns), so viewers
show the run at the time it happened. The run's metadata (format, start, decimation, config
digest, ...) is an MCAP metadata record named ``ssmp``.

Open a file with any MCAP reader: ``mcap.reader.make_reader`` in Python, the ``mcap`` CLI, or
Foxglove (docs/commands.md, "Looking at a run").
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any, BinaryIO, Protocol

from mcap.writer import CompressionType, Writer

from firmware_py.safety.supervisor import FaultReason, State

MCAP_FORMAT = "ssmp telemetry v1 (mcap)"
CHUNK_BYTES = 256 * 1024  # smaller chunks: less lost when the process dies mid-run


class ColumnInfo(Protocol):
    unit: str
    meaning: str


@dataclass(frozen=True)
class Channel:
    """One MCAP channel: its topic, schema title and the columns its messages carry."""

    topic: str
    title: str
    columns: tuple[str, ...]


CHANNELS: tuple[Channel, ...] = (
    Channel(
        "/ssmp/state",
        "ssmp.State",
        (
            "t_s",
            "state",
            "command_state",
            "command_clipped",
            "lateness_s",
            "compute_s",
            "frames_in",
            "frames_out",
            "rejected",
        ),
    ),
    Channel("/ssmp/pose", "ssmp.Pose", ("t_s", "x_m", "y_m", "phi_rad")),
    Channel(
        "/ssmp/reference",
        "ssmp.Reference",
        (
            "t_s",
            "xd_m",
            "yd_m",
            "phid_rad",
            "vd_m_s",
            "omegad_rad_s",
            "ex_m",
            "ey_m",
            "ephi_rad",
            "path_speed_ratio",
        ),
    ),
    Channel(
        "/ssmp/wheel_velocities",
        "ssmp.WheelVelocities",
        (
            "t_s",
            "omega1_rad_s",
            "omega2_rad_s",
            "omega3_rad_s",
            "omega4_rad_s",
            "eta1",
            "eta2",
            "eta3",
            "eta_err_max",
        ),
    ),
    Channel("/ssmp/torques", "ssmp.Torques", ("t_s", "tau1_nm", "tau4_nm", "saturated")),
    Channel("/ssmp/slip_estimate", "ssmp.SlipEstimate", ("t_s", "slip_estimate_m_s")),
)
FAULT_TOPIC = "/ssmp/faults"
# channel id, message template, (row index, code names or None) per template slot
_ChannelPlan = tuple[int, str, tuple[tuple[int, "dict[float, str] | None"], ...]]
FAULT_COLUMNS = ("t_s", "state", "fault_reason")


STATE_NAMES: dict[float, str] = {float(s.value): s.name for s in State}
FAULT_REASON_NAMES: dict[float, str] = {float(r.value): r.name for r in FaultReason}
NAMED_CODES: dict[str, dict[float, str]] = {
    "state": STATE_NAMES,
    "fault_reason": FAULT_REASON_NAMES,
}


def _json_number(value: float) -> str:
    """A float as a JSON number (shortest round-trip repr), null when not finite."""
    return repr(value) if math.isfinite(value) else "null"


def _schema(title: str, columns: Sequence[str], specs: Mapping[str, ColumnInfo]) -> bytes:
    properties: dict[str, Any] = {}
    for name in columns:
        spec = specs[name]
        described = f"{spec.meaning} [{spec.unit}]" if spec.meaning else f"[{spec.unit}]"
        properties[name] = {"type": ["number", "null"], "description": described}
        if name in NAMED_CODES:
            properties[f"{name}_name"] = {"type": ["string", "null"]}
    schema = {"title": title, "type": "object", "properties": properties}
    return json.dumps(schema).encode()


class McapSink:
    """Writes rows of ``columns`` as MCAP messages; owned by the telemetry writer thread."""

    def __init__(
        self,
        path: Path,
        columns: Sequence[str],
        specs: Mapping[str, ColumnInfo],
        *,
        started: datetime,
        header: Mapping[str, str],
    ) -> None:
        self._stream: BinaryIO = path.open("wb")
        self._writer = Writer(
            self._stream, chunk_size=CHUNK_BYTES, compression=CompressionType.ZSTD
        )
        self._writer.start(profile="", library="ssmp")
        self._writer.add_metadata("ssmp", {"format": MCAP_FORMAT, **header})
        index = {name: i for i, name in enumerate(columns)}
        self._t_index = index.get("t_s")
        self._channels: list[_ChannelPlan] = []
        for channel in CHANNELS:
            present = tuple(name for name in channel.columns if name in index)
            if any(name != "t_s" for name in present):
                self._channels.append(
                    self._register(channel.topic, channel.title, present, index, specs)
                )
        self._with_fault = self._channels  # the plans of a tick on which the state changed
        self._state_index = index.get("state")
        if self._state_index is not None:
            present = tuple(name for name in FAULT_COLUMNS if name in index)
            fault = self._register(FAULT_TOPIC, "ssmp.Fault", present, index, specs)
            self._with_fault = [*self._channels, fault]
        self._start_ns = int(started.timestamp() * 1e9)
        self._t0: float | None = None
        self._last_ns = self._start_ns
        self._last_state: float | None = None
        self._sequence = 0

    def write_rows(self, rows: Sequence[tuple[float, ...]]) -> None:
        add = self._writer.add_message
        for row in rows:
            values = [float(v) for v in row]
            log_ns = self._log_time(values)
            texts = [_json_number(v) for v in values]
            self._sequence += 1
            plans = self._with_fault if self._state_changed(values) else self._channels
            for channel_id, template, picks in plans:
                data = template % tuple([self._text(texts, values, i, named) for i, named in picks])
                add(channel_id, log_ns, data.encode(), log_ns, self._sequence)

    def _state_changed(self, values: Sequence[float]) -> bool:
        """True on the first tick and on each change of the state (NaN after a state is none)."""
        if self._state_index is None:
            return False
        state = values[self._state_index]
        if state == self._last_state or (math.isnan(state) and self._last_state is not None):
            return False
        self._last_state = state
        return True

    @staticmethod
    def _text(
        texts: Sequence[str], values: Sequence[float], index: int, names: dict[float, str] | None
    ) -> str:
        if names is None:
            return texts[index]
        name = names.get(values[index])
        return "null" if name is None else f'"{name}"'

    def _log_time(self, values: Sequence[float]) -> int:
        if self._t_index is None:
            self._last_ns += 1
            return self._last_ns
        t = values[self._t_index]
        if not math.isfinite(t):
            return self._last_ns
        if self._t0 is None:
            self._t0 = t
        self._last_ns = max(self._last_ns, self._start_ns + round((t - self._t0) * 1e9))
        return self._last_ns

    def _register(
        self,
        topic: str,
        title: str,
        present: tuple[str, ...],
        index: Mapping[str, int],
        specs: Mapping[str, ColumnInfo],
    ) -> _ChannelPlan:
        schema_id = self._writer.register_schema(
            title, "jsonschema", _schema(title, present, specs)
        )
        channel_id = self._writer.register_channel(topic, "json", schema_id)
        # the message is a %-format string: {"t_s":%s,"state":%s,"state_name":%s,...}
        slots: list[str] = []
        picks: list[tuple[int, dict[float, str] | None]] = []
        for name in present:
            slots.append(f'"{name}":%s')
            picks.append((index[name], None))
            if name in NAMED_CODES:
                slots.append(f'"{name}_name":%s')
                picks.append((index[name], NAMED_CODES[name]))
        return channel_id, "{" + ",".join(slots) + "}", tuple(picks)

    def flush(self) -> None:
        self._stream.flush()

    def close(self) -> None:
        try:
            self._writer.finish()
        finally:
            self._stream.close()
