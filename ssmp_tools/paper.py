"""``ssmp reproduce-paper``: the paper's section-6 study on the ideal plant.

Every solvable set among the paper's five × {circle, square}, 100 s each (or ``--duration``),
a figure per run like the paper's (path; ex, ey, eφ vs time; torques) and ``results.md``.
Set 23 is reported as refused, with the model's reason.
"""

from __future__ import annotations

import contextlib
import json
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from firmware_py.config import platform_parameters, settings_of
from firmware_py.model.constraint_set import PAPER_SETS, ConstraintSet
from firmware_py.model.feasibility import analyse
from ssmp_tools.console import ProgressBar
from ssmp_tools.settings import load_config

TRAJECTORIES = ("circle", "square")


def _run_one(job: tuple[str | None, str, str, float | None, str | None]) -> dict[str, Any]:
    from ssmp_tools.simulation import run_simulation

    cfg_path, label, trajectory, duration, plot_path = job
    overrides: dict[str, Any] = {
        "controller": {"constraint_set": label},
        "trajectory": {"kind": trajectory},
    }
    if duration is not None:
        overrides["sim"] = {"duration_s": duration}
    cfg = load_config(cfg_path, overrides)
    outcome = run_simulation(cfg, link="direct")
    if plot_path is not None:
        from ssmp_tools.plotting import plot_run

        plot_run(outcome.record, plot_path, f"constraint set {label}, {trajectory}")
        outcome.report["figure"] = Path(plot_path).name
    return outcome.report


def reproduce_paper(
    cfg_path: str | Path | None,
    out_dir: Path,
    *,
    duration: float | None = None,
    plots: bool = True,
    workers: int | None = None,
) -> str:
    """Run the study; write ``out_dir/results.md`` and ``results.json``; return the table."""
    out_dir.mkdir(parents=True, exist_ok=True)
    cfg = load_config(cfg_path)
    params = platform_parameters(cfg)
    verdicts = {label: analyse(params, ConstraintSet.parse(label)) for label in PAPER_SETS}
    if plots:
        from ssmp_tools.plotting import _pyplot

        _pyplot()
    jobs = [
        (
            None if cfg_path is None else str(cfg_path),
            label,
            trajectory,
            duration,
            str(out_dir / f"set{label}-{trajectory}.png") if plots else None,
        )
        for label in PAPER_SETS
        if verdicts[label].solvable
        for trajectory in TRAJECTORIES
    ]
    workers = workers or min(len(jobs), os.cpu_count() or 1)
    bar = ProgressBar("ssmp reproduce-paper")
    reports: list[dict[str, Any]] = []
    with contextlib.ExitStack() as stack:
        if workers > 1:
            pool = stack.enter_context(ProcessPoolExecutor(max_workers=workers))
            done = pool.map(_run_one, jobs)
        else:
            done = map(_run_one, jobs)
        for report in done:  # in job order
            reports.append(report)
            bar(len(reports) / len(jobs))
    table = results_table(reports, verdicts)
    header = (
        "# The paper's section-6 study, reproduced\n\n"
        f"Ideal plant (constrained model of the same set, same wheel–ground resistance), "
        f"direct link (the control core alone, as in the paper), "
        f"{reports[0]['duration_s']:.0f} s per run at {reports[0]['control_rate_hz']:g} Hz, start "
        f"offset {list(settings_of(cfg).sim.initial_offset)} (forward m, lateral m, heading rad).\n"
        "Reproduce: `ssmp reproduce-paper --out DIR`.\n\n"
    )
    (out_dir / "results.md").write_text(header + table + "\n", encoding="utf-8")
    (out_dir / "results.json").write_text(json.dumps(reports, indent=2) + "\n", encoding="utf-8")
    return table


def results_table(reports: list[dict[str, Any]], verdicts: dict[str, Any]) -> str:
    lines = [
        "| set | trajectory | RMS pos. error [m] | final pos. error [m] | max pos. error [m] "
        "| max after 30 s [m] | RMS heading error [rad] | max abs torque [N·m] | max abs u_v "
        "| figure |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in reports:
        after = r["max_position_error_after_30s_m"]
        lines.append(
            f"| {r['constraint_set']} | {r['trajectory']} | {r['rms_position_error_m']:.4f} "
            f"| {r['final_position_error_m']:.4f} | {r['max_position_error_m']:.4f} "
            f"| {'-' if after is None else f'{after:.4f}'} | {r['rms_heading_error_rad']:.4f} "
            f"| {r['max_abs_torque_nm']:.2f} | {r['max_abs_factitious_input']:.2e} "
            f"| {r.get('figure', '-')} |"
        )
    for label, verdict in verdicts.items():
        if not verdict.solvable:
            lines.append(f"| {label} | refused | {verdict.reason} | | | | | | | |")
    return "\n".join(lines)
