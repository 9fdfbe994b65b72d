"""Tracking-quality figures of a closed-loop run, and the report JSON."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

Vector = NDArray[np.float64]

SETTLING_TIME_S = 30.0  # the "after 30 s" of the acceptance criteria


@dataclass
class RunRecord:
    """Per-tick arrays of one run (world frame unless noted)."""

    time: Vector
    pose: Vector  # (N, 3) x, y, φ
    desired: Vector  # (N, 3) xd, yd, φd
    errors: Vector  # (N, 3) ex, ey (body frame, m), eφ (rad)
    torque: Vector  # (N, 2) applied τ1, τ4 N·m
    factitious: Vector  # (N, m−2) u_v
    eta_error: Vector  # (N, m) rad/s
    saturated: NDArray[np.bool_]
    lateral_slip_estimate: Vector  # (N,) m/s from η3r
    lateral_slip_true: Vector  # (N,) m/s plant's body vy
    faults: list[str] = field(default_factory=list)

    @property
    def position_error(self) -> Vector:
        return np.hypot(self.pose[:, 0] - self.desired[:, 0], self.pose[:, 1] - self.desired[:, 1])


def summarize(record: RunRecord, meta: Mapping[str, Any]) -> dict[str, Any]:
    """The report: tracking errors (m, rad), torque figures (N·m), slip and faults, plus a few
    diagnostics."""
    pos = record.position_error
    n = len(pos)
    last = max(1, math.ceil(0.1 * n))
    after = record.time >= SETTLING_TIME_S
    eta_err = np.abs(record.eta_error)
    report: dict[str, Any] = dict(meta)
    report.update(
        {
            "rms_position_error_m": _f(np.sqrt(np.mean(pos**2))),
            "max_position_error_m": _f(pos.max()),
            "final_position_error_m": _f(pos[-last:].mean()),
            "max_position_error_after_30s_m": _f(pos[after].max()) if after.any() else None,
            "rms_heading_error_rad": _f(np.sqrt(np.mean(record.errors[:, 2] ** 2))),
            "max_abs_torque_nm": _f(np.abs(record.torque).max()),
            "rms_torque_nm": _f(np.sqrt(np.mean(record.torque**2))),
            "max_abs_factitious_input": _f(np.abs(record.factitious).max())
            if record.factitious.size
            else 0.0,
            "final_eta_error": _f(eta_err[-last:].max()),
            "saturated_ticks": int(record.saturated.sum()),
            "rms_slip_estimate_error_m_s": _f(
                np.sqrt(np.mean((record.lateral_slip_estimate - record.lateral_slip_true) ** 2))
            ),
            "deadline_misses": int(meta.get("deadline_misses", 0)),
            "faults": list(record.faults),
        }
    )
    return report


def _f(value: Any) -> float:
    return float(value)
