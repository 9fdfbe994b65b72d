"""The study's specification and one run: configurations, run specs, the matched ground model."""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from firmware_py.config import platform_parameters, settings_of
from firmware_py.model.constraint_set import PAPER_SETS, ConstraintSet, ConstraintSetError
from firmware_py.model.feasibility import analyse
from sim_bus.physical_parameters import SURFACE_PRESETS, TyreSurface
from ssmp_tools.settings import load_config

SURFACE_LEVELS: dict[str, str] = {"high": "asphalt", "medium": "grass", "low": "ice"}
TRAJECTORIES: tuple[str, ...] = ("circle", "square", "figure8")
LINKS: tuple[str, ...] = ("bus", "direct")
# --controllers: the recommended law (the config's controller section as `ssmp sim` runs it), the
# baseline with the geometric and with the calibrated track (governor off), every --sets set of the
# plain law, and the slip-compensated law on the best of those sets.
CONTROLLERS: tuple[str, ...] = (
    "factitious",
    "baseline",
    "baseline_calibrated",
    "sets",
    "slip_compensated",
)
GROUNDS: tuple[str, ...] = ("matched", "unmatched")  # the controller's platform.ground per surface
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
    recommended: bool = False  # factitious only: the config's controller section unchanged

    @property
    def controller(self) -> str:
        """The record's ``controller``: factitious | baseline | baseline_calibrated | set |
        set_slip_compensated."""
        if self.kind == "baseline":
            return "baseline_calibrated" if self.calibrated_track else "baseline"
        if self.recommended:
            return "factitious"
        return "set_slip_compensated" if self.slip_compensation else "set"

    @property
    def name(self) -> str:
        if self.recommended:
            return "factitious (recommended)"
        if self.kind == "baseline":
            return "baseline (PI, calibrated track)" if self.calibrated_track else "baseline (PI)"
        return f"set {self.constraint_set}" + (" + slip comp." if self.slip_compensation else "")

    @property
    def slug(self) -> str:
        if self.recommended:
            return "factitious"
        if self.kind == "baseline":
            return "baseline-cal" if self.calibrated_track else "baseline"
        return f"set{self.constraint_set}" + ("-slipcomp" if self.slip_compensation else "")

    def controller_overrides(self, track_scale: float = 1.0) -> dict[str, Any]:
        """The run's ``controller`` overrides; the baseline rows run without the governor (the
        reference on the clock, as the calibrated baseline was measured)."""
        if self.recommended:
            return {"kind": "factitious"}
        section: dict[str, Any] = {"kind": self.kind, "slip_compensation": self.slip_compensation}
        if self.kind == "factitious":
            section["constraint_set"] = self.constraint_set
        else:
            section["baseline"] = {"track_scale": track_scale if self.calibrated_track else 1.0}
            section["governor"] = {"enabled": False}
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
    ground: str = "matched"  # matched: platform.ground from the surface; unmatched: the config's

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
    overrides: dict[str, Any] = {
        "controller": spec.configuration.controller_overrides(spec.track_scale),
        "trajectory": {"kind": spec.trajectory, "start_ramp_s": START_RAMP_S},
        "sim": sim,
    }
    if spec.ground == "matched":
        overrides["platform"] = {"ground": matched_ground(SURFACE_PRESETS[preset])}
    return overrides


def run_one(spec: RunSpec) -> dict[str, Any]:
    """Run one configuration × trajectory × surface; its report with the study's labels."""
    from ssmp_tools.simulation import run_simulation

    cfg = load_config(spec.cfg_path, run_overrides(spec))
    started = time.perf_counter()
    outcome = run_simulation(cfg, link=spec.link)
    wall = time.perf_counter() - started
    report = _finite(outcome.report)
    settings = settings_of(cfg)
    requested = settings.sim.duration_s
    period = 1.0 / settings.controller.rate_hz
    figure = None
    if spec.plot_path is not None and len(outcome.record.time):
        from ssmp_tools.plotting import plot_run

        preset = SURFACE_LEVELS[spec.surface_level]
        title = f"{spec.configuration.name}, {spec.trajectory}, {preset}"
        figure = plot_run(outcome.record, spec.plot_path, title).name
    controller = settings.controller
    metrics = {k: v for k, v in report.items() if isinstance(v, int | float | bool | None)}
    row = {
        **metrics,  # every scalar report metric, flat
        "run": spec.run_id,
        "controller": spec.configuration.controller,
        "constraint_set": report.get("constraint_set", controller.constraint_set),
        "configuration": spec.configuration.name,
        "controller_kind": spec.configuration.kind,
        "ground": spec.ground,
        "governor": bool(controller.governor.enabled),
        "slip_compensation": bool(controller.slip_compensation),
        "calibrated_track": spec.configuration.calibrated_track,
        "track_scale": controller.baseline.track_scale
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


def best_set(rows: Sequence[dict[str, Any]], set_labels: Sequence[str]) -> str:
    """The set with the fewest faulted runs, then the lowest mean RMS position error of its runs
    that did not fault (a run that faulted early covers less of the path: its RMS is not
    comparable)."""
    if not set_labels:
        raise EvaluationError("sets: the slip-compensated variant needs at least one set")

    def score(label: str) -> tuple[int, float]:
        mine = [
            r
            for r in rows
            if r.get("controller", "set") == "set"
            and r["controller_kind"] == "factitious"
            and not r["slip_compensation"]
            and r["report"].get("constraint_set") == label
        ]
        errors = [_rms(r) for r in mine if not r["faulted"]]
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


def solvable_paper_sets(cfg_path: str | Path | None) -> tuple[str, ...]:
    """The paper's constraint sets that the model accepts for the config's platform."""
    params = platform_parameters(load_config(cfg_path))
    return tuple(
        label for label in PAPER_SETS if analyse(params, ConstraintSet.parse(label)).solvable
    )
