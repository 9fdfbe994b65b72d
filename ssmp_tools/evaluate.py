"""``ssmp evaluate``: every controller configuration × trajectory × surface on the physical plant.

Configurations: every solvable paper constraint set with the factitious-force law, the
slip-compensated law on the best of those sets, the baseline (Samson + per-wheel PI,
:mod:`firmware_py.control.baseline`) with the geometric track, and the same baseline with its
track calibrated on each surface (:func:`calibrate_track_scale`, the usual skid-steer practice).
The baseline's tuning grid (:func:`baseline_grid`, :func:`choose_gains`) lives here too.
Trajectories: circle, square, figure-eight.  Surfaces:
``high`` = asphalt, ``medium`` = grass, ``low`` = ice (presets of
:mod:`sim_bus.physical_parameters`) on ``sim.plant: physical``.

Every run starts on the path at rest (``sim.initial_offset: [0, 0, 0]``) with a
:data:`START_RAMP_S` start ramp, and the controller's ground model is matched to the surface
(:func:`matched_ground`).  The link is a parameter: ``bus`` (default) sends every measurement and
command through the DBC frames, so the encoder counts and the localisation frames are quantised
as on the vehicle; ``direct`` hands the controller the plant's truth.  Runs go to a process pool;
results are in job order and the same for the same seed, whatever the number of workers.

Writes ``DIR/evaluation.md`` (tables), ``DIR/evaluation.json`` (every report),
``DIR/rms_position_error.png`` (bar chart), ``DIR/config.resolved.yaml`` (the resolved config
all runs read) and, optionally, ``DIR/runs/<run>.png``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from firmware_py.config import ConfigError, dump, platform_parameters
from firmware_py.model.constraint_set import PAPER_SETS, ConstraintSet, ConstraintSetError
from firmware_py.model.feasibility import analyse
from sim_bus.physical_parameters import SURFACE_PRESETS, TyreSurface
from ssmp_tools.console import ProgressBar
from ssmp_tools.settings import load_config

SURFACE_LEVELS: dict[str, str] = {"high": "asphalt", "medium": "grass", "low": "ice"}
TRAJECTORIES: tuple[str, ...] = ("circle", "square", "figure8")
LINKS: tuple[str, ...] = ("bus", "direct")
START_RAMP_S = 5.0  # s, quintic ramp from standstill (firmware_py.trajectory.ramp)
START_OFFSET: tuple[float, float, float] = (0.0, 0.0, 0.0)  # forward m, lateral m, heading rad
QUICK_DURATION_S = 8.0  # s per run in --quick mode
QUICK_SURFACES: tuple[str, ...] = ("medium",)
CONFIG_SNAPSHOT = "config.resolved.yaml"  # the resolved config every run of a study reads


class EvaluationError(ValueError):
    """A bad argument of the evaluation; the message names it and the value."""


@dataclass(frozen=True)
class Configuration:
    """One controller configuration of the study."""

    kind: str  # factitious | baseline
    constraint_set: str  # the set of the factitious law; the config's set for the baseline
    slip_compensation: bool = False
    calibrated_track: bool = False  # baseline only: track_scale from calibrate_track_scale

    @property
    def name(self) -> str:
        if self.kind == "baseline":
            return "baseline (PI, calibrated track)" if self.calibrated_track else "baseline (PI)"
        return f"set {self.constraint_set}" + (" + slip comp." if self.slip_compensation else "")

    @property
    def slug(self) -> str:
        if self.kind == "baseline":
            return "baseline-cal" if self.calibrated_track else "baseline"
        return f"set{self.constraint_set}" + ("-slipcomp" if self.slip_compensation else "")

    def controller_overrides(self, track_scale: float = 1.0) -> dict[str, Any]:
        section: dict[str, Any] = {"kind": self.kind, "slip_compensation": self.slip_compensation}
        if self.kind == "factitious":
            section["constraint_set"] = self.constraint_set
        else:
            section["baseline"] = {"track_scale": track_scale if self.calibrated_track else 1.0}
        return section


@dataclass(frozen=True)
class RunSpec:
    """Everything a worker needs for one run (picklable)."""

    configuration: Configuration
    trajectory: str
    surface_level: str
    cfg_path: str | None
    duration_s: float | None
    link: str
    seed: int
    plot_path: str | None = None
    track_scale: float = 1.0  # the calibrated baseline's, on this surface

    @property
    def run_id(self) -> str:
        return f"{self.configuration.slug}-{self.trajectory}-{self.surface_level}"


@dataclass
class EvaluationTable:
    """The result: one row per run (in job order), its Markdown, and the wall time (s)."""

    runs: list[dict[str, Any]]
    markdown: str
    wall_time_s: float
    settings: dict[str, Any] = field(default_factory=dict)

    def __str__(self) -> str:
        return self.markdown


def matched_ground(surface: TyreSurface) -> dict[str, float]:
    """The controller's ground model for ``surface``: everything of it the model can express.

    μ_model = μ, v_s = μ/κy (so μN·tanh(v/v_s) has the tyre's small-slip slope κy·N and the same
    saturation), no viscous term, and the surface's rolling-resistance coefficient c_rr.  The
    plant's bearing friction and motor lag are not in the model.
    """
    return {
        "lateral_friction_coefficient": surface.mu,
        "smoothing_velocity": surface.mu / surface.lateral_stiffness,
        "lateral_viscous": 0.0,
        "rolling_resistance": surface.rolling_resistance,
    }


def run_overrides(spec: RunSpec) -> dict[str, Any]:
    """The config overrides of one run (merged over the file at ``spec.cfg_path``)."""
    preset = SURFACE_LEVELS[spec.surface_level]
    sim: dict[str, Any] = {
        "plant": "physical",
        "physical": {"surface": preset},
        "initial_offset": list(START_OFFSET),
        "seed": spec.seed,
        "link": spec.link,
    }
    if spec.duration_s is not None:
        sim["duration_s"] = spec.duration_s
    return {
        "controller": spec.configuration.controller_overrides(spec.track_scale),
        "trajectory": {"kind": spec.trajectory, "start_ramp_s": START_RAMP_S},
        "platform": {"ground": matched_ground(SURFACE_PRESETS[preset])},
        "sim": sim,
    }


def run_one(spec: RunSpec) -> dict[str, Any]:
    """Run one configuration × trajectory × surface; its report with the study's labels."""
    from ssmp_tools.simulation import run_simulation

    cfg = load_config(spec.cfg_path, run_overrides(spec))
    started = time.perf_counter()
    outcome = run_simulation(cfg, link=spec.link)
    wall = time.perf_counter() - started
    report = _finite(outcome.report)
    requested = cfg["sim"]["duration_s"]
    period = 1.0 / cfg["controller"]["rate_hz"]
    figure = None
    if spec.plot_path is not None and len(outcome.record.time):
        from ssmp_tools.plotting import plot_run

        preset = SURFACE_LEVELS[spec.surface_level]
        title = f"{spec.configuration.name}, {spec.trajectory}, {preset}"
        figure = plot_run(outcome.record, spec.plot_path, title).name
    row = {
        "run": spec.run_id,
        "configuration": spec.configuration.name,
        "controller_kind": spec.configuration.kind,
        "slip_compensation": spec.configuration.slip_compensation,
        "calibrated_track": spec.configuration.calibrated_track,
        "track_scale": cfg["controller"]["baseline"]["track_scale"]
        if spec.configuration.kind == "baseline"
        else None,
        "trajectory": spec.trajectory,
        "surface_level": spec.surface_level,
        "surface": SURFACE_LEVELS[spec.surface_level],
        "requested_duration_s": requested,
        "faulted": bool(report.get("faults")),
        "completed": bool(report.get("duration_s", 0.0) >= requested - period),
        "figure": figure,
        "report": report,
    }
    return {"row": row, "wall_s": wall}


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
    from firmware_py.control.baseline import WheelSpeedPI
    from firmware_py.control.factory import baseline_gains
    from firmware_py.trajectory import make_trajectory
    from ssmp_tools.simulation import build_plant

    preset = SURFACE_LEVELS[job.surface_level]
    cfg = load_config(
        job.cfg_path,
        {"sim": {"plant": "physical", "physical": {"surface": preset}}},
    )
    circle = make_trajectory({"kind": "circle", "circle": cfg["trajectory"]["circle"]})
    nominal = circle.sample(job.ramp_s + job.settle_s)
    v, omega = nominal.v, nominal.omega
    platform = cfg["platform"]
    r, b = platform["wheel_radius"], platform["half_width"]
    dt = 1.0 / cfg["controller"]["rate_hz"]
    loops = WheelSpeedPI(baseline_gains(cfg), platform["torque_limit"], dt)
    plant = build_plant(cfg)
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


def solvable_paper_sets(cfg_path: str | Path | None) -> tuple[str, ...]:
    """The paper's constraint sets that the model accepts for the config's platform."""
    params = platform_parameters(load_config(cfg_path))
    return tuple(
        label for label in PAPER_SETS if analyse(params, ConstraintSet.parse(label)).solvable
    )


def evaluate(
    cfg_path: str | Path | None,
    out_dir: str | Path,
    *,
    sets: Sequence[str] | None = None,
    trajectories: Sequence[str] = TRAJECTORIES,
    surfaces: Sequence[str] | None = None,
    duration: float | None = None,
    workers: int | None = None,
    link: str = "bus",
    seed: int = 0,
    slip_compensation: bool = True,
    baseline: bool = True,
    calibrated_baseline: bool = True,
    run_plots: bool = False,
    quick: bool = False,
    progress: Callable[[float], None] | None = None,
) -> EvaluationTable:
    """Run the study and write ``out_dir/evaluation.md``, ``evaluation.json`` and the figures.

    ``sets``: constraint sets of the factitious law (default: every solvable paper set);
    ``surfaces``: levels among ``high``, ``medium``, ``low`` (default: all three);
    ``duration``: s per run (default: the config's ``sim.duration_s``); ``workers``: processes
    (default ``os.cpu_count()``); ``quick``: defaults of :data:`QUICK_DURATION_S` and
    :data:`QUICK_SURFACES` instead (a smoke test); ``progress``: called with the fraction done
    (default: a progress bar on a terminal).
    The slip-compensated variant runs on the set with the fewest faulted runs and then the
    lowest mean RMS position error; the calibrated baseline uses, per surface, the track_scale
    of :func:`calibrate_track_scale`.
    """
    cfg_text = None if cfg_path is None else str(cfg_path)
    if surfaces is None:
        surfaces = QUICK_SURFACES if quick else tuple(SURFACE_LEVELS)
    if duration is None and quick:
        duration = QUICK_DURATION_S
    resolved = load_config(cfg_text)  # a bad file fails here, once, with its own message
    set_labels = _check_sets(cfg_text, sets)
    _check_choice("trajectories", trajectories, TRAJECTORIES)
    _check_choice("surfaces", surfaces, tuple(SURFACE_LEVELS))
    _check_choice("link", (link,), LINKS)
    if duration is not None and not (math.isfinite(duration) and duration > 0.0):
        raise EvaluationError(f"duration: must be a number of seconds > 0, got {duration!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise EvaluationError(f"seed: must be an integer >= 0, got {seed!r}")
    workers = workers if workers is not None else (os.cpu_count() or 1)
    if workers < 1:
        raise EvaluationError(f"workers: must be >= 1, got {workers!r}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    # Every run reads this snapshot: an edit of the file during the study cannot mix settings,
    # and the output records exactly what ran.
    snapshot = out / CONFIG_SNAPSHOT
    snapshot.write_text(dump(resolved), encoding="utf-8")

    track_scales: dict[str, float] = {}

    def specs(configurations: Sequence[Configuration]) -> list[RunSpec]:
        return [
            RunSpec(
                c,
                trajectory,
                level,
                str(snapshot),
                duration,
                link,
                seed,
                str(out / "runs" / f"{c.slug}-{trajectory}-{level}.png") if run_plots else None,
                track_scales.get(level, 1.0) if c.calibrated_track else 1.0,
            )
            for c in configurations
            for trajectory in trajectories
            for level in surfaces
        ]

    default_set = resolved["controller"]["constraint_set"]
    first = [Configuration("factitious", label) for label in set_labels]
    if baseline:
        first.append(Configuration("baseline", default_set))
    if calibrated_baseline:
        first.append(Configuration("baseline", default_set, calibrated_track=True))
    per_configuration = len(trajectories) * len(surfaces)
    calibrations = len(surfaces) if calibrated_baseline else 0
    total = calibrations + per_configuration * (len(first) + int(slip_compensation))
    bar = progress if progress is not None else ProgressBar("ssmp evaluate")
    started = time.perf_counter()
    results: list[dict[str, Any]] = []
    with ProcessPoolExecutor(max_workers=workers) as pool:
        if calibrated_baseline:
            jobs = [TrackCalibration(str(snapshot), level) for level in surfaces]
            track_scales.update(zip(surfaces, pool.map(calibrate_track_scale, jobs), strict=True))
            bar(calibrations / total)
        phase1 = specs(first)
        results += _run_all(pool, phase1, bar, calibrations, total)
        best = None
        if slip_compensation:
            best = best_set([r["row"] for r in results], set_labels)
            phase2 = specs([Configuration("factitious", best, slip_compensation=True)])
            results += _run_all(pool, phase2, bar, calibrations + len(phase1), total)
    wall = time.perf_counter() - started
    bar(1.0)
    runs = [r["row"] for r in results]
    settings = {
        "config": cfg_text or "config/default.yaml",
        "config_snapshot": CONFIG_SNAPSHOT,
        "link": link,
        "seed": seed,
        "duration_s": runs[0]["requested_duration_s"] if runs else duration,
        "start_ramp_s": START_RAMP_S,
        "initial_offset": list(START_OFFSET),
        "plant": "physical",
        "surfaces": {level: SURFACE_LEVELS[level] for level in surfaces},
        "controller_ground": {
            SURFACE_LEVELS[level]: matched_ground(SURFACE_PRESETS[SURFACE_LEVELS[level]])
            for level in surfaces
        },
        "sets": list(set_labels),
        "slip_compensated_set": best,
        "baseline_gains": dict(resolved["controller"]["baseline"]),
        "calibrated_track_scale": track_scales,
        "trajectories": list(trajectories),
    }
    timing = {
        "wall_time_s": wall,
        "workers": workers,
        "run_wall_s": {r["row"]["run"]: r["wall_s"] for r in results},
    }
    figure = _bar_chart(runs, out / "rms_position_error.png", trajectories, surfaces)
    markdown = render_markdown(runs, settings, timing, figure)
    (out / "evaluation.md").write_text(markdown, encoding="utf-8")
    payload = {"settings": settings, "runs": runs, "answer": answer(runs), "timing": timing}
    (out / "evaluation.json").write_text(
        json.dumps(payload, indent=2, allow_nan=False) + "\n", encoding="utf-8"
    )
    return EvaluationTable(runs, markdown, wall, settings)


def _run_all(
    pool: ProcessPoolExecutor,
    specs: Sequence[RunSpec],
    bar: Callable[[float], None],
    done_before: int,
    total: int,
) -> list[dict[str, Any]]:
    futures = {pool.submit(run_one, spec): index for index, spec in enumerate(specs)}
    ordered: list[dict[str, Any] | None] = [None] * len(specs)
    for done, future in enumerate(as_completed(futures), start=1):
        ordered[futures[future]] = future.result()
        bar((done_before + done) / total)
    return [r for r in ordered if r is not None]


def best_set(rows: Sequence[dict[str, Any]], set_labels: Sequence[str]) -> str:
    """The set with the fewest faulted runs, then the lowest mean RMS position error."""
    if not set_labels:
        raise EvaluationError("sets: the slip-compensated variant needs at least one set")

    def score(label: str) -> tuple[int, float]:
        mine = [
            r
            for r in rows
            if r["controller_kind"] == "factitious"
            and not r["slip_compensation"]
            and r["report"].get("constraint_set") == label
        ]
        errors = [_rms(r) for r in mine]
        finite = [e for e in errors if e is not None]
        mean = sum(finite) / len(finite) if finite else math.inf
        return sum(bool(r["faulted"]) for r in mine), mean

    return min(set_labels, key=score)


def answer(runs: Sequence[dict[str, Any]]) -> dict[str, Any] | None:
    """Medium friction, circle: does the best factitious configuration beat each baseline?

    ``None`` without a factitious and a baseline run of that case.  A faulted factitious run
    never counts as lower.
    """
    cases = [r for r in runs if r["surface_level"] == "medium" and r["trajectory"] == "circle"]
    ours = [r for r in cases if r["controller_kind"] == "factitious" and _rms(r) is not None]
    baselines = {
        "baseline": [r for r in cases if _is_baseline(r, calibrated=False)],
        "calibrated_baseline": [r for r in cases if _is_baseline(r, calibrated=True)],
    }
    if not ours or not any(baselines.values()):
        return None
    best = min(ours, key=lambda r: (r["faulted"], _rms(r)))
    best_rms = _rms(best)
    assert best_rms is not None
    verdict: dict[str, Any] = {
        "best_factitious": best["configuration"],
        "best_factitious_rms_position_error_m": best_rms,
        "best_factitious_faulted": best["faulted"],
    }
    for key, rows in baselines.items():
        if not rows or _rms(rows[0]) is None:
            continue
        theirs = _rms(rows[0])
        assert theirs is not None
        verdict[f"{key}_rms_position_error_m"] = theirs
        verdict[f"{key}_faulted"] = rows[0]["faulted"]
        verdict[f"factitious_lower_than_{key}"] = bool(best_rms < theirs and not best["faulted"])
    return verdict


def _is_baseline(row: dict[str, Any], *, calibrated: bool) -> bool:
    return row["controller_kind"] == "baseline" and bool(row.get("calibrated_track")) == calibrated


# --- output ----------------------------------------------------------------------------------

_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("duration_s", "ran [s]", ".1f"),
    ("rms_position_error_m", "RMS pos. [m]", ".4f"),
    ("max_position_error_m", "max pos. [m]", ".4f"),
    ("rms_heading_error_rad", "RMS heading [rad]", ".4f"),
    ("rms_torque_nm", "torque RMS [N·m]", ".2f"),
    ("max_abs_torque_nm", "torque peak [N·m]", ".2f"),
    ("rms_slip_estimate_error_m_s", "slip est. RMS err. [m/s]", ".4f"),
    ("saturated_ticks", "saturated ticks", "d"),
)


def render_markdown(
    runs: Sequence[dict[str, Any]],
    settings: dict[str, Any],
    timing: dict[str, Any],
    figure: str | None,
) -> str:
    """The whole ``evaluation.md``."""
    s = settings
    lines = [
        "# ssmp evaluate: factitious-force law vs baseline on the physical plant",
        "",
        f"Physical plant, link `{s['link']}`, {s['duration_s']:g} s per run, seed {s['seed']}; "
        f"start on the path at rest (offset {s['initial_offset']}) with a {s['start_ramp_s']:g} s "
        "start ramp; the controller's ground model matched to each surface "
        "(μ = surface μ, v_s = μ/κy, no viscous term, c_rr = surface c_rr).",
        f"Configuration file: `{s['config']}`. Slip compensation on set "
        f"{s['slip_compensated_set'] or '-'}. Wall time {timing['wall_time_s']:.1f} s with "
        f"{timing['workers']} worker(s).",
        "",
        "The baseline makes no lateral-slip estimate; 0 m/s is assumed (†), so its slip-estimate "
        "error is the RMS of the true lateral velocity. A faulted run stopped at the fault (the "
        "supervisor commands zero torque); its figures cover the time until then (`ran`).",
        "",
    ]
    if s.get("calibrated_track_scale"):
        scales = ", ".join(
            f"{SURFACE_LEVELS[level]} {value:.3f}"
            for level, value in s["calibrated_track_scale"].items()
        )
        lines += [f"Calibrated baseline track_scale (steady-turn calibration): {scales}.", ""]
    verdict = answer(runs)
    if verdict is not None:
        ours = verdict["best_factitious_rms_position_error_m"]
        head = (
            "**Medium friction, circle:** the best factitious-force configuration "
            f"({verdict['best_factitious']}, RMS {ours:.4f} m"
            f"{', faulted' if verdict['best_factitious_faulted'] else ''}) has"
        )
        clauses = []
        for key, label in (
            ("baseline", "the baseline"),
            ("calibrated_baseline", "the calibrated baseline"),
        ):
            if f"factitious_lower_than_{key}" not in verdict:
                continue
            lower = "a lower" if verdict[f"factitious_lower_than_{key}"] else "NOT a lower"
            faulted = ", faulted" if verdict[f"{key}_faulted"] else ""
            theirs = verdict[f"{key}_rms_position_error_m"]
            clauses.append(f"{lower} RMS position error than {label} ({theirs:.4f} m{faulted})")
        lines += [f"{head} {'; and '.join(clauses)}.", ""]
    lines += _summary_matrix(runs)
    for level, preset in s["surfaces"].items():
        surface = SURFACE_PRESETS[preset]
        lines += [
            "",
            f"## {level.capitalize()} friction: {preset} (μ {surface.mu:g}, "
            f"κx {surface.longitudinal_stiffness:g} s/m, κy {surface.lateral_stiffness:g} s/m)",
            "",
            "| configuration | trajectory | "
            + " | ".join(label for _, label, _ in _COLUMNS)
            + " | faulted |",
            "|---|---|" + "---|" * len(_COLUMNS) + "---|",
        ]
        for r in runs:
            if r["surface_level"] != level:
                continue
            cells = [_cell(r, key, fmt) for key, _, fmt in _COLUMNS]
            fault = "; ".join(r["report"].get("faults") or [])
            faulted = f"yes: {fault}" if fault else "no"
            lines.append(
                f"| {r['configuration']} | {r['trajectory']} | {' | '.join(cells)} | {faulted} |"
            )
    if figure is not None:
        lines += ["", f"![RMS position error per configuration and surface]({figure})"]
    return "\n".join(lines) + "\n"


def _summary_matrix(runs: Sequence[dict[str, Any]]) -> list[str]:
    columns = list(dict.fromkeys((r["trajectory"], r["surface_level"]) for r in runs))
    names = list(dict.fromkeys(r["configuration"] for r in runs))
    index = {(r["configuration"], r["trajectory"], r["surface_level"]): r for r in runs}
    lines = [
        "## RMS position error [m] (* = faulted)",
        "",
        "| configuration | " + " | ".join(f"{t}, {lvl}" for t, lvl in columns) + " |",
        "|---|" + "---|" * len(columns),
    ]
    for name in names:
        cells = []
        for t, lvl in columns:
            r = index.get((name, t, lvl))
            value = None if r is None else _rms(r)
            text = "-" if value is None else f"{value:.4f}"
            cells.append(text + ("*" if r is not None and r["faulted"] else ""))
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return lines


def _cell(row: dict[str, Any], key: str, fmt: str) -> str:
    value = row["report"].get(key)
    if value is None:
        return "-"
    text = format(value, fmt)
    if key == "rms_slip_estimate_error_m_s" and row["controller_kind"] == "baseline":
        text += " †"
    return text


def _bar_chart(
    runs: Sequence[dict[str, Any]],
    path: Path,
    trajectories: Sequence[str],
    surfaces: Sequence[str],
) -> str | None:
    """Grouped bars: RMS position error per configuration and surface, one panel per path."""
    if not runs:
        return None
    from ssmp_tools.plotting import _pyplot

    plt = _pyplot()
    names = list(dict.fromkeys(r["configuration"] for r in runs))
    index = {(r["configuration"], r["trajectory"], r["surface_level"]): r for r in runs}
    fig, axes = plt.subplots(
        1,
        len(trajectories),
        figsize=(4.5 * len(trajectories), 4.8),
        squeeze=False,
        constrained_layout=True,
    )
    width = 0.8 / max(1, len(surfaces))
    for ax, trajectory in zip(axes[0], trajectories, strict=True):
        for j, level in enumerate(surfaces):
            xs, heights, hatches = [], [], []
            for i, name in enumerate(names):
                r = index.get((name, trajectory, level))
                value = None if r is None else _rms(r)
                if value is None:
                    continue
                xs.append(i + (j - (len(surfaces) - 1) / 2) * width)
                heights.append(max(value, 1e-4))
                hatches.append("//" if r is not None and r["faulted"] else "")
            bars = ax.bar(xs, heights, width, color=f"C{j}")
            for patch, hatch in zip(bars, hatches, strict=True):
                patch.set_hatch(hatch)
        ax.set_yscale("log")
        ax.set_xticks(range(len(names)))
        ax.set_xticklabels(names, rotation=35, ha="right", fontsize=8)
        ax.set_title(trajectory)
        ax.set_ylabel("RMS position error [m]")
        ax.grid(axis="y", alpha=0.3, which="both")
    from matplotlib.patches import Patch

    handles = [
        Patch(facecolor=f"C{j}", label=f"{level} ({SURFACE_LEVELS[level]})")
        for j, level in enumerate(surfaces)
    ]
    handles.append(Patch(facecolor="white", edgecolor="black", hatch="//", label="faulted"))
    axes[0][0].legend(handles=handles, fontsize=8)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path.name


# --- helpers ---------------------------------------------------------------------------------


def _rms(row: dict[str, Any]) -> float | None:
    value = row["report"].get("rms_position_error_m")
    return None if value is None else float(value)


def _finite(value: Any) -> Any:
    """The report with non-finite floats as None (strict JSON) and tuples as lists."""
    if isinstance(value, dict):
        return {str(k): _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if hasattr(value, "item") and callable(value.item):  # numpy scalar
        return _finite(value.item())
    return value


def _check_choice(name: str, values: Sequence[str], allowed: Sequence[str]) -> None:
    if isinstance(values, str) or not values:
        raise EvaluationError(f"{name}: must be a non-empty list of {', '.join(allowed)}")
    for value in values:
        if value not in allowed:
            raise EvaluationError(
                f"{name}: unknown value {value!r}; expected one of {', '.join(allowed)}"
            )


def _check_sets(cfg_path: str | None, sets: Sequence[str] | None) -> tuple[str, ...]:
    if sets is None:
        return solvable_paper_sets(cfg_path)
    if isinstance(sets, str):
        raise EvaluationError(f"sets: must be a list of constraint sets, got the string {sets!r}")
    params = platform_parameters(load_config(cfg_path))
    labels = []
    for value in sets:
        try:
            constraint_set = ConstraintSet.parse(value)
        except ConstraintSetError as exc:
            raise EvaluationError(f"sets: {value!r}: {exc}") from None
        verdict = analyse(params, constraint_set)
        if not verdict.solvable:
            raise EvaluationError(
                f"sets: constraint set {constraint_set.label} is not usable: {verdict.reason}"
            )
        labels.append(constraint_set.label)
    return tuple(labels)


class _OneLineParser(argparse.ArgumentParser):
    """Bad arguments: one line on stderr, exit 2 (no usage block)."""

    def error(self, message: str) -> NoReturn:
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    parser = _OneLineParser(
        prog="ssmp evaluate",
        description="Factitious-force law vs baseline on the physical plant (docs/evaluation.md).",
    )
    parser.add_argument("--config", default=None, help="config file (default config/default.yaml)")
    parser.add_argument("--out", required=True, type=Path, help="output directory")
    parser.add_argument(
        "--sets", nargs="+", default=None, help="constraint sets (default: every solvable one)"
    )
    parser.add_argument("--trajectories", nargs="+", default=list(TRAJECTORIES))
    parser.add_argument("--surfaces", nargs="+", default=None, help="high medium low")
    parser.add_argument("--duration", type=float, default=None, help="s per run")
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--link", choices=LINKS, default="bus")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--run-plots", action="store_true", help="a figure per run in DIR/runs")
    parser.add_argument(
        "--quick",
        action="store_true",
        help=f"{QUICK_DURATION_S:g} s per run, medium friction only (a smoke test)",
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """``ssmp evaluate``; exit status 0, or 2 with one error line on bad arguments."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        table = evaluate(
            args.config,
            args.out,
            sets=args.sets,
            trajectories=args.trajectories,
            surfaces=args.surfaces,
            duration=args.duration,
            workers=args.workers,
            link=args.link,
            seed=args.seed,
            run_plots=args.run_plots,
            quick=args.quick,
        )
    except (EvaluationError, ConfigError) as exc:
        print(f"ssmp evaluate: error: {exc}", file=sys.stderr)
        return 2
    print(f"ssmp evaluate: {len(table.runs)} runs in {table.wall_time_s:.1f} s -> {args.out}")
    return 0
