"""Per-tick record of a simulated run: the firmware's outputs beside the plant's truth."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from firmware_py.control.samson import Pose, tracking_errors
from firmware_py.control.tracking import ControlOutput
from firmware_py.trajectory import TrajectorySample
from ssmp_tools.metrics import RunRecord, wheel_slip_ratio


class RunRecorder:
    """Collects one row per controlled tick; errors are the TRUE pose against the desired one.

    ``wheel_radius`` (m): needed for the driven wheels' slip ratio from the plant's truth
    (contact speed = longitudinal slip + r·θ̇); None: no wheel-slip column.
    """

    def __init__(self, wheel_radius: float | None = None) -> None:
        self._wheel_radius = wheel_radius
        self._rows: dict[str, list[Any]] = {
            k: []
            for k in (
                "time",
                "pose",
                "desired",
                "errors",
                "torque",
                "factitious",
                "eta_error",
                "saturated",
                "slip_est",
                "slip_true",
                "path_time",
                "wheel_slip",
            )
        }

    def add(self, t: float, truth: Any, desired: TrajectorySample, out: ControlOutput) -> None:
        rows = self._rows
        rows["time"].append(t)
        rows["pose"].append((truth.x, truth.y, truth.phi))
        rows["desired"].append((desired.x, desired.y, desired.phi))
        rows["errors"].append(tracking_errors(Pose(truth.x, truth.y, truth.phi), desired))
        rows["torque"].append(tuple(out.torque))
        rows["factitious"].append(tuple(out.factitious))
        rows["eta_error"].append(tuple(out.eta_error))
        rows["saturated"].append(out.saturated)
        rows["slip_est"].append(out.lateral_slip_estimate)
        rows["slip_true"].append(truth.vy)
        rows["path_time"].append(desired.t)
        rows["wheel_slip"].append(self._wheel_slip(truth))

    def _wheel_slip(self, truth: Any) -> float:
        """Largest slip ratio of the driven wheels 1 and 4 (plant truth); NaN if not known."""
        slip = getattr(truth, "longitudinal_slip", None)
        if self._wheel_radius is None or slip is None:
            return math.nan
        rates = truth.wheel_rate
        driven_slip = np.array((slip[0], slip[3]))
        contact = driven_slip + self._wheel_radius * np.array((rates[0], rates[3]))
        return float(wheel_slip_ratio(driven_slip, contact).max())

    def __len__(self) -> int:
        return len(self._rows["time"])

    def record(self, faults: list[str], extra_dim: int) -> RunRecord:
        r = self._rows
        n = len(self)

        def arr(key: str, width: int) -> np.ndarray:
            return np.asarray(r[key], dtype=float).reshape(n, width)

        return RunRecord(
            time=np.asarray(r["time"], dtype=float),
            pose=arr("pose", 3),
            desired=arr("desired", 3),
            errors=arr("errors", 3),
            torque=arr("torque", 2),
            factitious=arr("factitious", extra_dim),
            eta_error=arr("eta_error", extra_dim + 2),
            saturated=np.asarray(r["saturated"], dtype=bool),
            lateral_slip_estimate=np.asarray(r["slip_est"], dtype=float),
            lateral_slip_true=np.asarray(r["slip_true"], dtype=float),
            faults=list(faults),
            path_time=np.asarray(r["path_time"], dtype=float),
            wheel_slip=np.asarray(r["wheel_slip"], dtype=float),
        )
