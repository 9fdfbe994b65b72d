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
    path_time: Vector | None = None  # (N,) s, the path time s of each desired sample
    wheel_slip: Vector | None = None  # (N,) max driven-wheel slip ratio (-), plant truth

    @property
    def position_error(self) -> Vector:
        return np.hypot(self.pose[:, 0] - self.desired[:, 0], self.pose[:, 1] - self.desired[:, 1])


GEOMETRY_SPACING_S = 0.01  # path-time step of the sampled geometry (1 cm at 1 m/s)
WHEEL_SLIP_SPEED_FLOOR = 0.1  # m/s, the denominator floor of the wheel-slip ratio
_CHUNK = 512


def path_geometry(trajectory: Any, duration_s: float, desired: Vector | None = None) -> Vector:
    """(M, 2) world-frame points of the trajectory's path over path times [0, duration_s].

    A reference that runs in real time (``retimable`` False: motion commands, a mission path)
    cannot be sampled again after the run; its geometry is the ``desired`` poses (N, 3) the run
    recorded, tick by tick."""
    if not getattr(trajectory, "retimable", True):
        if desired is None or len(desired) < 2:
            raise ValueError("path_geometry: a real-time reference needs the recorded poses")
        return np.asarray(desired, dtype=float)[:, :2].copy()
    count = max(2, math.ceil(duration_s / GEOMETRY_SPACING_S) + 1)
    times = np.linspace(0.0, max(duration_s, GEOMETRY_SPACING_S), count)
    return np.array([(p.x, p.y) for p in map(trajectory.sample, times)], dtype=float)


def contour_errors(positions: Vector, geometry: Vector) -> Vector:
    """Distance (m) from each position (N, 2) to the polyline ``geometry`` (M, 2), any timing.

    The nearest vertex is found by brute force in chunks, then the two segments meeting there
    are projected on: exact for a polyline, within (spacing)²/(8·radius) of the smooth path.
    """
    geometry = np.asarray(geometry, dtype=float)
    out = np.empty(len(positions))
    for start in range(0, len(positions), _CHUNK):
        chunk = positions[start : start + _CHUNK]
        d2 = ((chunk[:, None, :] - geometry[None, :, :]) ** 2).sum(axis=2)
        nearest = d2.argmin(axis=1)
        best = np.sqrt(d2[np.arange(len(chunk)), nearest])
        for offset in (-1, 0):
            i0 = np.clip(nearest + offset, 0, len(geometry) - 2)
            a, b = geometry[i0], geometry[i0 + 1]
            ab = b - a
            length2 = np.maximum((ab**2).sum(axis=1), 1e-18)
            u = np.clip(((chunk - a) * ab).sum(axis=1) / length2, 0.0, 1.0)
            foot = a + u[:, None] * ab
            best = np.minimum(best, np.hypot(*(chunk - foot).T))
        out[start : start + len(chunk)] = best
    return out


def wheel_slip_ratio(longitudinal_slip: Vector, contact_speed: Vector) -> Vector:
    """|r·θ̇ − v_c| / max(|v_c|, 0.1 m/s) per sample and wheel (both in m/s, plant truth)."""
    return np.abs(longitudinal_slip) / np.maximum(np.abs(contact_speed), WHEEL_SLIP_SPEED_FLOOR)


def path_speed_ratio(time: Vector, path_time: Vector) -> Vector:
    """ṡ per tick interval: Δs/Δt (1 everywhere when the reference runs on the clock)."""
    if len(time) < 2:
        return np.ones(len(time))
    return np.diff(path_time) / np.diff(time)


def summarize(
    record: RunRecord, meta: Mapping[str, Any], geometry: Vector | None = None
) -> dict[str, Any]:
    """The run report: position, heading and contour errors (the TRUE pose against the desired),
    torques, factitious inputs, wheel slip, the path-speed ratio and a few diagnostics.

    ``geometry``: the desired path's points (:func:`path_geometry`) for the contour errors.
    """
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
    if geometry is not None:
        contour = contour_errors(record.pose[:, :2], geometry)
        report["rms_contour_error_m"] = _f(np.sqrt(np.mean(contour**2)))
        report["max_contour_error_m"] = _f(contour.max())
    if record.wheel_slip is not None:
        finite = record.wheel_slip[np.isfinite(record.wheel_slip)]
        report["max_wheel_slip"] = _f(finite.max()) if finite.size else None
    if record.path_time is not None:
        ratio = path_speed_ratio(record.time, record.path_time)
        report["path_speed_ratio_mean"] = _f(ratio.mean()) if ratio.size else 1.0
        report["path_speed_ratio_min"] = _f(ratio.min()) if ratio.size else 1.0
    return report


def _f(value: Any) -> float:
    return float(value)
