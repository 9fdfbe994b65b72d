"""The study: every run in a process pool, the best set and the answer."""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Executor, as_completed
from pathlib import Path
from typing import Any

from firmware_py.config import dump, settings_of
from sim_bus.physical_parameters import SURFACE_PRESETS
from ssmp_tools.console import ProgressBar
from ssmp_tools.evaluate.cluster import job_executor
from ssmp_tools.evaluate.render import _bar_chart, render_markdown
from ssmp_tools.evaluate.spec import (
    CONFIG_SNAPSHOT,
    CONTROLLERS,
    GROUNDS,
    LINKS,
    QUICK_DURATION_S,
    QUICK_SURFACES,
    START_OFFSET,
    START_RAMP_S,
    SURFACE_LEVELS,
    TRAJECTORIES,
    Configuration,
    EvaluationError,
    EvaluationTable,
    RunSpec,
    _check_choice,
    _check_sets,
    answer,
    best_set,
    matched_ground,
    run_one,
)
from ssmp_tools.evaluate.tuning import TrackCalibration, calibrate_track_scale
from ssmp_tools.settings import load_config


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
    scheduler: str | None = None,
    plots: bool = True,
    controllers: Sequence[str] | None = None,
    ground: str = "matched",
) -> EvaluationTable:
    """Run the study and write ``out_dir/evaluation.md``, ``evaluation.json`` and the figures.

    ``sets``: constraint sets of the factitious law (default: every solvable paper set);
    ``surfaces``: levels among ``high``, ``medium``, ``low`` (default: all three);
    ``duration``: s per run (default: the config's ``sim.duration_s``); ``workers``: processes
    (default ``os.cpu_count()``); ``quick``: defaults of :data:`QUICK_DURATION_S` and
    :data:`QUICK_SURFACES` instead (a smoke test); ``progress``: called with the fraction done
    (default: a progress bar on a terminal); ``plots``: False writes the tables only (the
    tables are written before the figure, so a figure that fails loses no result);
    ``scheduler``: the address of a Dask scheduler to run the jobs on instead of the process pool
    (:mod:`ssmp_tools.evaluate.cluster`).
    The slip-compensated variant runs on the set with the fewest faulted runs and then the
    lowest mean RMS position error; the calibrated baseline uses, per surface, the track_scale
    of :func:`calibrate_track_scale`.
    ``controllers``: names among :data:`CONTROLLERS` (default: ``factitious``, ``sets`` and
    whichever of ``baseline``, ``baseline_calibrated``, ``slip_compensated`` the three flags
    leave on); ``ground``: ``matched`` (the controller's ``platform.ground`` from each surface,
    :func:`matched_ground`) or ``unmatched`` (the config's ground on every surface; the online
    ground estimation, if enabled, is the only way the controller learns it).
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
    _check_choice("ground", (ground,), GROUNDS)
    if controllers is None:
        flags = (baseline, calibrated_baseline, slip_compensation)
        names = ("baseline", "baseline_calibrated", "slip_compensated")
        controllers = ["factitious", "sets", *(n for n, on in zip(names, flags, strict=True) if on)]
    _check_choice("controllers", controllers, CONTROLLERS)
    baseline = "baseline" in controllers
    calibrated_baseline = "baseline_calibrated" in controllers
    slip_compensation = "slip_compensated" in controllers
    if slip_compensation and "sets" not in controllers:
        raise EvaluationError("controllers: slip_compensated needs sets (it runs on the best set)")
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
                ground,
            )
            for c in configurations
            for trajectory in trajectories
            for level in surfaces
        ]

    default_set = settings_of(resolved).controller.constraint_set
    first = []
    if "factitious" in controllers:
        first.append(Configuration("factitious", default_set, recommended=True))
    if "sets" in controllers:
        first += [Configuration("factitious", label) for label in set_labels]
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
    with job_executor(workers, scheduler) as pool:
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
        "ground": ground,
        "controllers": list(controllers),
        "controller_ground": {
            SURFACE_LEVELS[level]: matched_ground(SURFACE_PRESETS[SURFACE_LEVELS[level]])
            if ground == "matched"
            else dict(resolved["platform"]["ground"])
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
    figure_path = out / "rms_position_error.png"
    figure = figure_path.name if plots and runs else None
    markdown = render_markdown(runs, settings, timing, figure)
    (out / "evaluation.md").write_text(markdown, encoding="utf-8")
    payload = {"settings": settings, "runs": runs, "answer": answer(runs), "timing": timing}
    (out / "evaluation.json").write_text(
        json.dumps(payload, indent=2, allow_nan=False) + "\n", encoding="utf-8"
    )
    if figure is not None:  # last: the tables are already safe
        _bar_chart(runs, figure_path, trajectories, surfaces)
    return EvaluationTable(runs, markdown, wall, settings)


def _run_all(
    pool: Executor,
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
