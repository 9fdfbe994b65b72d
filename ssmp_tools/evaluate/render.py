"""The study's Markdown tables and bar chart."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from sim_bus.physical_parameters import SURFACE_PRESETS
from ssmp_tools.evaluate.spec import SURFACE_LEVELS, _rms, answer

# --- output ----------------------------------------------------------------------------------

_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("duration_s", "ran [s]", ".1f"),
    ("rms_position_error_m", "RMS pos. [m]", ".4f"),
    ("rms_contour_error_m", "RMS contour [m]", ".4f"),
    ("max_wheel_slip", "max wheel slip", ".3f"),
    ("path_speed_ratio_mean", "ṡ mean", ".2f"),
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
        "start ramp; "
        + (
            "the controller's ground model matched to each surface "
            "(μ = surface μ, v_s = μ/κy, no viscous term, c_rr = surface c_rr)."
            if s.get("ground", "matched") == "matched"
            else "the config's ground model on every surface (unmatched; only the online ground "
            "estimation, where enabled, learns the surface)."
        ),
        "Rows with the feasible-speed governor (the reference re-timed, ṡ ≤ 1): "
        + (", ".join(sorted({r["configuration"] for r in runs if r.get("governor")})) or "none")
        + "; the baseline rows run on the clock.",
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
                heights.append(value)
                hatches.append("//" if r is not None and r["faulted"] else "")
            bars = ax.bar(xs, heights, width, color=f"C{j}")
            for patch, hatch in zip(bars, hatches, strict=True):
                patch.set_hatch(hatch)
        ax.set_ylim(bottom=0.0)  # linear from zero: bar heights compare as ratios
        ax.set_xticks(range(len(names)))
        ax.set_xticklabels(names, rotation=35, ha="right", fontsize=8)
        ax.set_title(trajectory)
        ax.set_ylabel("RMS position error [m]")
        ax.grid(axis="y", alpha=0.3)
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
