"""The baseline's tuning grid and its track calibration on each surface."""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from firmware_py.config import dump
from sim_bus.physical_parameters import SURFACE_PRESETS
from ssmp_tools.evaluate.spec import (
    CONFIG_SNAPSHOT,
    LINKS,
    START_OFFSET,
    START_RAMP_S,
    SURFACE_LEVELS,
    EvaluationError,
    _check_choice,
    matched_ground,
)
from ssmp_tools.settings import load_config


@dataclass(frozen=True)
class GridPoint:
    """One run of the baseline's tuning grid (picklable)."""

    kp: float  # N·m·s/rad
    ki: float  # N·m/rad
    cfg_path: str | None
    duration_s: float
    link: str
    surface: str  # the ideal plant's ground is this preset's matched lateral law


def tuning_run(point: GridPoint) -> dict[str, Any]:
    """The baseline with (kp, ki) on the IDEAL plant, circle, the evaluation's start."""
    from ssmp_tools.simulation import run_simulation

    overrides = {
        "controller": {"kind": "baseline", "baseline": {"kp": point.kp, "ki": point.ki}},
        "trajectory": {"kind": "circle", "start_ramp_s": START_RAMP_S},
        "platform": {"ground": matched_ground(SURFACE_PRESETS[point.surface])},
        "sim": {
            "plant": "ideal",
            "surface": None,
            "duration_s": point.duration_s,
            "initial_offset": list(START_OFFSET),
            "link": point.link,
        },
    }
    report = run_simulation(load_config(point.cfg_path, overrides), link=point.link).report
    return {
        "kp": point.kp,
        "ki": point.ki,
        "rms_position_error_m": report.get("rms_position_error_m"),
        "max_position_error_m": report.get("max_position_error_m"),
        "saturated_ticks": report.get("saturated_ticks"),
        "rms_torque_nm": report.get("rms_torque_nm"),
        "faults": report.get("faults", []),
    }


def baseline_grid(
    cfg_path: str | Path | None,
    kp_values: Sequence[float],
    ki_values: Sequence[float],
    *,
    duration: float = 100.0,
    link: str = "bus",
    surface: str = "grass",
    workers: int | None = None,
) -> list[dict[str, Any]]:
    """The tuning grid of docs/evaluation.md: every (kp, ki) on the ideal plant, in order."""
    _check_choice("link", (link,), LINKS)
    _check_choice("surface", (surface,), tuple(SURFACE_PRESETS))
    resolved = load_config(None if cfg_path is None else str(cfg_path))
    with tempfile.TemporaryDirectory(prefix="ssmp-tune-") as folder:
        snapshot = Path(folder) / CONFIG_SNAPSHOT
        snapshot.write_text(dump(resolved), encoding="utf-8")
        points = [
            GridPoint(kp, ki, str(snapshot), duration, link, surface)
            for kp in kp_values
            for ki in ki_values
        ]
        with ProcessPoolExecutor(max_workers=workers or os.cpu_count() or 1) as pool:
            return list(pool.map(tuning_run, points))


def choose_gains(rows: Sequence[dict[str, Any]], tolerance: float = 0.02) -> dict[str, Any]:
    """The tuning rule: among the runs without a fault or a saturated tick, those within
    ``tolerance`` (relative) of the lowest RMS position error; of these the one with the
    lowest RMS torque (the same tracking for less effort)."""
    clean = [
        r
        for r in rows
        if not r["faults"] and r["saturated_ticks"] == 0 and r["rms_position_error_m"] is not None
    ]
    if not clean:
        raise EvaluationError("baseline grid: every point faulted or saturated the torque")
    best = min(r["rms_position_error_m"] for r in clean)
    near = [r for r in clean if r["rms_position_error_m"] <= best * (1.0 + tolerance)]
    return min(near, key=lambda r: r["rms_torque_nm"])


@dataclass(frozen=True)
class TrackCalibration:
    """The baseline's skid-steer calibration on one surface (picklable); times in s."""

    cfg_path: str | None
    surface_level: str
    ramp_s: float = START_RAMP_S  # linear ramp of the set-points from rest
    settle_s: float = 30.0  # then held this long before averaging
    average_s: float = 10.0  # the yaw rate is averaged over this window


def calibrate_track_scale(job: TrackCalibration) -> float:
    """track_scale = ω_cmd/ω_measured in a steady turn at the circle's (v, ω) on the surface.

    The experiment a differential-drive integrator runs on the vehicle: the baseline's own
    wheel-speed loops hold the geometric set-points θ̇1,4 = (v ∓ b·ω)/r of the configured circle
    (after its start ramp) on the physical plant, and the measured yaw rate is averaged once it
    settled.  A skid-steer platform turns slower than the geometry says; the ratio is the
    multiplier of b that makes the kinematics match.  Measured on the plant's true wheel rates
    and yaw rate (what a calibration drive with a good reference system gives).
    """
    from firmware_py.config import settings_of
    from firmware_py.control.baseline import WheelSpeedPI
    from firmware_py.control.factory import baseline_gains
    from firmware_py.trajectory import make_trajectory
    from ssmp_tools.simulation import build_plant

    preset = SURFACE_LEVELS[job.surface_level]
    settings = settings_of(
        load_config(
            job.cfg_path,
            {"sim": {"plant": "physical", "physical": {"surface": preset}}},
        )
    )
    circle = make_trajectory(replace(settings.trajectory, kind="circle", start_ramp_s=0.0))
    nominal = circle.sample(job.ramp_s + job.settle_s)
    v, omega = nominal.v, nominal.omega
    platform = settings.platform
    r, b = platform.wheel_radius, platform.half_width
    dt = 1.0 / settings.controller.rate_hz
    gains = baseline_gains(settings.controller.baseline, platform.torque_limit)
    loops = WheelSpeedPI(gains, platform.torque_limit, dt)
    plant = build_plant(settings)
    plant.reset(0.0, 0.0, 0.0)
    target = np.array(((v - b * omega) / r, (v + b * omega) / r))
    integral = np.zeros(2)
    ticks = round((job.ramp_s + job.settle_s + job.average_s) / dt)
    first_averaged = round((job.ramp_s + job.settle_s) / dt)
    yaw_rates = []
    for k in range(ticks):
        truth = plant.truth()
        if k >= first_averaged:
            yaw_rates.append(truth.omega)
        setpoint = target * min(1.0, k * dt / job.ramp_s)
        measured = np.array((truth.wheel_rate[0], truth.wheel_rate[3]))
        out = loops.step(setpoint, measured, integral)
        integral = out.next_integral
        plant.step(float(out.torque[0]), float(out.torque[1]), dt)
    measured_yaw = float(np.mean(yaw_rates))
    if not (math.isfinite(measured_yaw) and measured_yaw * omega > 0.0):
        raise EvaluationError(
            f"track calibration on {preset}: the platform did not turn (yaw rate "
            f"{measured_yaw!r} rad/s for {omega!r} rad/s commanded)"
        )
    return omega / measured_yaw
