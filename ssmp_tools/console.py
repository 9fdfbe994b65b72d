"""Terminal output: a progress bar on a TTY (silent otherwise) and the one-screen summary."""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping
from typing import Any, TextIO

from tqdm import tqdm

#: A bar counts thousandths of the work.
STEPS = 1000


def _shape(stream: TextIO) -> tuple[int, int]:
    """The terminal's (columns, lines), 80 × 24 where it reports none (a fresh pseudo-terminal
    says 0 × 0, and tqdm draws nothing on a 0-line screen)."""
    try:
        columns, lines = os.get_terminal_size(stream.fileno())
    except (OSError, ValueError, AttributeError):
        columns, lines = 0, 0
    return (columns if columns > 0 else 80), (lines if lines > 0 else 24)


class ProgressBar:
    """``bar(fraction)`` with 0 <= fraction <= 1: a tqdm bar (done, rate, time left) on
    ``stream`` (default stderr) when it is a terminal; does nothing otherwise (pipes, files,
    CI logs). Closes itself at 1.0."""

    def __init__(self, label: str, stream: TextIO | None = None) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = bool(getattr(self.stream, "isatty", lambda: False)())
        self.label = label
        self._bar: tqdm | None = None

    def __call__(self, fraction: float) -> None:
        if not self.enabled:
            return
        if self._bar is None:
            self._bar = tqdm(
                total=STEPS,
                desc=self.label,
                file=self.stream,
                bar_format="{desc} {percentage:3.0f}%|{bar}| {elapsed}<{remaining}",
                ncols=_shape(self.stream)[0],
                nrows=_shape(self.stream)[1],
                leave=True,
            )
        done = round(max(0.0, min(1.0, fraction)) * STEPS)
        if done > self._bar.n:
            self._bar.update(done - self._bar.n)
        if fraction >= 1.0:
            self._bar.close()
            self._bar = None
            self.enabled = False  # finished: later calls draw nothing


SUMMARY_ROWS: tuple[tuple[str, str, str], ...] = (
    ("rms_position_error_m", "RMS position error", "m"),
    ("max_position_error_m", "max position error", "m"),
    ("max_position_error_after_30s_m", "max position error after 30 s", "m"),
    ("final_position_error_m", "final position error (last 10 %)", "m"),
    ("rms_heading_error_rad", "RMS heading error", "rad"),
    ("max_abs_torque_nm", "max |torque|", "N·m"),
    ("saturated_ticks", "ticks at the torque limit", ""),
    ("max_abs_factitious_input", "max |u_v| (factitious)", ""),
    ("final_eta_error", "final max |e_eta|", "rad/s"),
    ("rms_slip_estimate_error_m_s", "RMS lateral-slip estimate error", "m/s"),
    ("rms_contour_error_m", "RMS contour error (distance to path)", "m"),
    ("max_wheel_slip", "max driven-wheel slip ratio", ""),
    ("path_speed_ratio_mean", "path-speed ratio, time mean", ""),
    ("path_speed_ratio_min", "path-speed ratio, minimum", ""),
    ("deadline_misses", "deadline misses", ""),
)


def format_summary(report: Mapping[str, Any]) -> str:
    head = (
        f"ssmp sim: set {report['constraint_set']}, trajectory {report['trajectory']}, "
        f"plant {report['plant']}, {report['duration_s']:.1f} s at {report['control_rate_hz']:g} Hz"
        f"{', slip compensation' if report.get('slip_compensation') else ''}"
    )
    lines = [head]
    for key, label, unit in SUMMARY_ROWS:
        value = report.get(key)
        if value is None:
            continue
        text = f"{value:.4g}" if isinstance(value, float) else str(value)
        lines.append(f"  {label:<36} {text} {unit}".rstrip())
    faults = report.get("faults") or []
    lines.append(f"  {'faults':<36} {'; '.join(faults) if faults else 'none'}")
    return "\n".join(lines)
