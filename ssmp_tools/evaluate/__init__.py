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

from ssmp_tools.evaluate.cli import build_parser, main
from ssmp_tools.evaluate.render import render_markdown
from ssmp_tools.evaluate.spec import (
    CONFIG_SNAPSHOT,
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
    answer,
    best_set,
    matched_ground,
    run_one,
    run_overrides,
    solvable_paper_sets,
)
from ssmp_tools.evaluate.study import evaluate
from ssmp_tools.evaluate.tuning import (
    GridPoint,
    TrackCalibration,
    baseline_grid,
    calibrate_track_scale,
    choose_gains,
    tuning_run,
)

__all__ = [
    "CONFIG_SNAPSHOT",
    "LINKS",
    "QUICK_DURATION_S",
    "QUICK_SURFACES",
    "START_OFFSET",
    "START_RAMP_S",
    "SURFACE_LEVELS",
    "TRAJECTORIES",
    "Configuration",
    "EvaluationError",
    "EvaluationTable",
    "GridPoint",
    "RunSpec",
    "TrackCalibration",
    "answer",
    "baseline_grid",
    "best_set",
    "build_parser",
    "calibrate_track_scale",
    "choose_gains",
    "evaluate",
    "main",
    "matched_ground",
    "render_markdown",
    "run_one",
    "run_overrides",
    "solvable_paper_sets",
    "tuning_run",
]
