"""The closed loop on the embedded plant: firmware controller and ``sim_bus`` ideal plant.

Until the CAN stack carries it, the link is direct and in-process: the controller is told the
plant's pose and body velocity each tick (what the localisation and encoder frames will carry)
and its torques are held for one control period (zero-order hold, as a motor driver does).
Time advances in lockstep: tick k is at t = k / rate_hz, deterministic and as fast as the CPU.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from firmware_py.config import (
    controller_settings,
    plant_surface,
    platform_parameters,
    trajectory_section,
)
from firmware_py.control.samson import Pose
from firmware_py.control.tracking import ControllerState, Measurement, TrackingController
from firmware_py.runtime.metrics import RunRecord, summarize
from firmware_py.trajectory import Trajectory, make_trajectory
from sim_bus.parameters import PlantParameters
from sim_bus.physical_parameters import PhysicalParameters
from sim_bus.plant.ideal import IdealPlant
from sim_bus.plant.physical import PhysicalPlant

Plant = IdealPlant | PhysicalPlant

Progress = Callable[[float], None]


@dataclass
class SimulationOutcome:
    record: RunRecord
    report: dict[str, Any]


def initial_pose(
    trajectory: Trajectory, offset: tuple[float, float, float]
) -> tuple[float, float, float]:
    """Start pose: the desired pose at t = 0 moved by (forward m, lateral m, heading rad)."""
    d = trajectory.sample(0.0)
    fwd, lat, dphi = offset
    c, s = math.cos(d.phi), math.sin(d.phi)
    return d.x + c * fwd - s * lat, d.y + s * fwd + c * lat, d.phi + dphi


def build_plant(cfg: Mapping[str, Any]) -> Plant:
    """The plant ``sim.plant`` names, on the platform of the config."""
    params = PlantParameters.from_config(cfg["platform"], plant_surface(cfg))
    if cfg["sim"]["plant"] == "physical":
        physical = PhysicalParameters.from_config(cfg["sim"]["physical"])
        return PhysicalPlant(params, physical, max_step_s=cfg["sim"]["max_step_s"])
    return IdealPlant(
        params, cfg["controller"]["constraint_set"], max_step_s=cfg["sim"]["max_step_s"]
    )


def run_simulation(
    cfg: Mapping[str, Any],
    *,
    trajectory: Trajectory | None = None,
    plant: Plant | None = None,
    progress: Progress | None = None,
) -> SimulationOutcome:
    """Run ``sim.duration_s`` seconds in lockstep and return the per-tick record and the report."""
    params = platform_parameters(cfg)
    settings = controller_settings(cfg)
    controller = TrackingController(params, settings)
    trajectory = trajectory if trajectory is not None else make_trajectory(trajectory_section(cfg))
    plant = plant if plant is not None else build_plant(cfg)
    offset = cfg["sim"]["initial_offset"]
    x0, y0, phi0 = initial_pose(trajectory, (offset[0], offset[1], offset[2]))
    plant.reset(x0, y0, phi0)

    dt = controller.dt
    ticks = round(cfg["sim"]["duration_s"] * settings.rate_hz)
    m = controller.model.m
    time = np.arange(ticks) * dt
    pose = np.empty((ticks, 3))
    desired = np.empty((ticks, 3))
    errors = np.empty((ticks, 3))
    torque = np.empty((ticks, 2))
    factitious = np.empty((ticks, m - 2))
    eta_error = np.empty((ticks, m))
    saturated = np.zeros(ticks, dtype=bool)
    slip_est = np.empty(ticks)
    slip_true = np.empty(ticks)
    faults: list[str] = []
    state = ControllerState()
    report_every = max(1, ticks // 200)
    executed = ticks
    for k in range(ticks):
        truth = plant.truth()
        sample = trajectory.sample(float(time[k]))
        nu = np.array([truth.vx, truth.vy, truth.omega, *truth.wheel_rate])
        measurement = Measurement(Pose(truth.x, truth.y, truth.phi), nu)
        state, out = controller.step(state, measurement, sample)
        if not (np.all(np.isfinite(out.torque)) and np.all(np.isfinite(out.factitious))):
            faults.append(f"non-finite controller output at t = {time[k]:.3f} s: zero torque")
            executed = k
            break
        pose[k] = (truth.x, truth.y, truth.phi)
        desired[k] = (sample.x, sample.y, sample.phi)
        errors[k] = (out.kinematic.ex, out.kinematic.ey, out.kinematic.ephi)
        torque[k] = out.torque
        factitious[k] = out.factitious
        eta_error[k] = out.eta_error
        saturated[k] = out.saturated
        slip_est[k] = out.lateral_slip_estimate
        slip_true[k] = truth.vy
        plant.step(float(out.torque[0]), float(out.torque[1]), dt)
        if progress is not None and k % report_every == 0:
            progress(k / ticks)
    if progress is not None:
        progress(1.0)
    n = max(executed, 1)
    record = RunRecord(
        time=time[:n],
        pose=pose[:n],
        desired=desired[:n],
        errors=errors[:n],
        torque=torque[:n],
        factitious=factitious[:n],
        eta_error=eta_error[:n],
        saturated=saturated[:n],
        lateral_slip_estimate=slip_est[:n],
        lateral_slip_true=slip_true[:n],
        faults=faults,
    )
    meta = {
        "constraint_set": settings.constraint_set.label,
        "trajectory": trajectory.name,
        "plant": cfg["sim"]["plant"],
        "duration_s": float(n * dt),
        "control_rate_hz": settings.rate_hz,
        "slip_compensation": settings.slip_compensation,
        "link": "direct",
        "deadline_misses": 0,
    }
    return SimulationOutcome(record, summarize(record, meta))
