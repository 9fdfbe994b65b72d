"""Ground-estimate convergence: the controller's θ̂ = (θ_lat, c_rr) against each surface's truth.

The controller starts from the config's ``platform.ground`` on every surface and adapts θ̂
online (:mod:`firmware_py.control.ground_estimation`).  The plant's surface is a tyre law
(:class:`sim_bus.physical_parameters.TyreSurface`: μ, slip stiffnesses κ, rolling c_rr); the
controller's ground is μ_m·N·tanh(v/v_s) scaled by θ_lat.  No single θ_lat makes the two laws
equal, so the truth of θ_lat is a band between the two scales that match one end of the law:

* saturation (large slip): θ_lat·μ_m = μ, so θ_sat = μ/μ_m;
* small-slip slope: θ_lat·μ_m/v_s = κy, so θ_slope = κy·v_s/μ_m;

and the truth of c_rr is the surface's c_rr.  :func:`convergence_trace` runs one surface with
the config unchanged but for the plant's surface (``--ground unmatched``) and keeps θ̂ per
tick; ``ssmp evaluate --ground-convergence`` writes the traces (JSON) and one figure per
trajectory (a row per surface) to ``--out``.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from firmware_py.config import settings_of
from firmware_py.model.parameters import GroundModel
from firmware_py.runtime.loop import TickResult
from sim_bus.physical_parameters import SURFACE_PRESETS, TyreSurface
from ssmp_tools.evaluate.spec import START_OFFSET, START_RAMP_S
from ssmp_tools.settings import load_config

DECIMATION = 50  # keep every 50th tick (10 Hz at 500 Hz): a plot, not a log
JSON_NAME = "ground_convergence.json"


@dataclass(frozen=True)
class GroundTruth:
    """The plant's ground in the controller's parameters: θ_lat band (-) and c_rr (-)."""

    lateral_scale_saturation: float
    lateral_scale_slope: float
    rolling_resistance: float


def true_ground(surface: TyreSurface, model: GroundModel) -> GroundTruth:
    """The truth of θ̂ for ``surface`` given the controller's ``model`` ground (module doc)."""
    mu_model = model.lateral_friction_coefficient
    if not mu_model > 0.0:
        raise ValueError("platform.ground.lateral_friction_coefficient: must be > 0 to scale it")
    return GroundTruth(
        lateral_scale_saturation=surface.mu / mu_model,
        lateral_scale_slope=surface.lateral_stiffness * model.smoothing_velocity / mu_model,
        rolling_resistance=surface.rolling_resistance,
    )


@dataclass
class ConvergenceTrace:
    """θ̂ over one run (time s from the first controlled tick) and the truth it aims at."""

    surface: str
    trajectory: str
    time: list[float]
    lateral_scale: list[float]
    rolling_resistance: list[float]
    truth: GroundTruth
    faults: list[str]

    def final(self) -> tuple[float, float]:
        """θ̂ at the end of the run: (θ_lat, c_rr)."""
        return self.lateral_scale[-1], self.rolling_resistance[-1]


def convergence_trace(
    cfg_path: str | None, surface: str, trajectory: str, duration: float, link: str = "bus"
) -> ConvergenceTrace:
    """Run ``trajectory`` on the preset ``surface`` with the config's own ground model; θ̂ per
    :data:`DECIMATION` ticks."""
    from firmware_py.config import platform_parameters
    from ssmp_tools.simulation import run_simulation

    if surface not in SURFACE_PRESETS:
        raise ValueError(f"surface: {surface!r} is not a preset ({', '.join(SURFACE_PRESETS)})")
    overrides: dict[str, Any] = {
        "controller": {"kind": "factitious"},
        "trajectory": {"kind": trajectory, "start_ramp_s": START_RAMP_S},
        "sim": {
            "plant": "physical",
            "physical": {"surface": surface},
            "initial_offset": list(START_OFFSET),
            "duration_s": duration,
            "link": link,
        },
    }
    cfg = load_config(cfg_path, overrides)
    if not settings_of(cfg).controller.ground_estimation.enabled:
        raise ValueError("controller.ground_estimation.enabled: false, there is nothing to trace")
    times: list[float] = []
    lateral: list[float] = []
    rolling: list[float] = []
    ticks = [0]
    origin: list[float] = []

    def keep(result: TickResult) -> None:
        out = result.output
        if out is None or out.ground_estimate is None:
            return
        if not origin:
            origin.append(result.time)
        if ticks[0] % DECIMATION == 0:
            times.append(result.time - origin[0])
            lateral.append(out.ground_estimate[0])
            rolling.append(out.ground_estimate[1])
        ticks[0] += 1

    outcome = run_simulation(cfg, link=link, on_tick=keep)
    if not times:
        raise ValueError(
            f"{surface} {trajectory}: the controller never ran (faults: "
            f"{outcome.report.get('faults')})"
        )
    truth = true_ground(SURFACE_PRESETS[surface], platform_parameters(cfg).ground)
    return ConvergenceTrace(
        surface,
        trajectory,
        times,
        lateral,
        rolling,
        truth,
        list(outcome.report.get("faults") or []),
    )


def plot_convergence(traces: Sequence[ConvergenceTrace], path: Path) -> Path:
    """One figure: a row per trace, θ_lat (with its truth band) and c_rr (with its truth)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(traces), 2, figsize=(11, 2.8 * len(traces)), squeeze=False)
    for row, trace in zip(axes, traces, strict=True):
        t = np.asarray(trace.time)
        truth = trace.truth
        low = min(truth.lateral_scale_saturation, truth.lateral_scale_slope)
        high = max(truth.lateral_scale_saturation, truth.lateral_scale_slope)
        row[0].axhspan(low, high, color="tab:green", alpha=0.15, label="truth band")
        row[0].axhline(
            truth.lateral_scale_saturation,
            color="tab:green",
            ls="--",
            lw=1,
            label="μ/μ_m (saturation)",
        )
        row[0].axhline(
            truth.lateral_scale_slope, color="tab:olive", ls=":", lw=1, label="κy·v_s/μ_m (slope)"
        )
        row[0].plot(t, trace.lateral_scale, color="tab:blue", label="estimate θ_lat")
        row[0].set_ylabel(f"{trace.surface}\nθ_lat [-]")
        row[1].axhline(truth.rolling_resistance, color="tab:green", ls="--", label="true c_rr")
        row[1].plot(t, trace.rolling_resistance, color="tab:blue", label="estimate c_rr")
        row[1].set_ylabel("c_rr [-]")
        for ax in row:
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=7, loc="best")
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    title = f"Ground estimate against the plant's surface, {traces[0].trajectory}"
    fig.suptitle(title + " (controller ground: the config's, on every surface)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def write_convergence(
    cfg_path: str | None,
    out: Path,
    surfaces: Sequence[str],
    trajectories: Sequence[str],
    duration: float,
    link: str = "bus",
    plots: bool = True,
) -> list[Path]:
    """Trace every trajectory × surface; write the JSON and (``plots``) a PNG per trajectory."""
    traces = [
        convergence_trace(cfg_path, surface, trajectory, duration, link)
        for trajectory in trajectories
        for surface in surfaces
    ]
    out.mkdir(parents=True, exist_ok=True)
    written = [out / JSON_NAME]
    records = [asdict(trace) for trace in traces]
    written[0].write_text(json.dumps({"traces": records}, indent=1) + "\n", encoding="utf-8")
    if plots:
        for trajectory in trajectories:
            mine = [trace for trace in traces if trace.trajectory == trajectory]
            written.append(plot_convergence(mine, out / f"ground_convergence_{trajectory}.png"))
    return written
