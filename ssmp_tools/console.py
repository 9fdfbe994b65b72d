"""Terminal output: a progress bar on a TTY (silent otherwise) and the one-screen summary."""

from __future__ import annotations

import sys
from collections.abc import Mapping
from typing import Any, TextIO


class ProgressBar:
    """A single-line bar on ``stream`` when it is a terminal; does nothing otherwise."""

    def __init__(self, label: str, stream: TextIO | None = None, width: int = 40) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = bool(getattr(self.stream, "isatty", lambda: False)())
        self.label = label
        self.width = width
        self._last = -1

    def __call__(self, fraction: float) -> None:
        if not self.enabled:
            return
        filled = round(max(0.0, min(1.0, fraction)) * self.width)
        if filled == self._last:
            return
        self._last = filled
        bar = "#" * filled + "-" * (self.width - filled)
        self.stream.write(f"\r{self.label} [{bar}] {fraction * 100:5.1f}%")
        if fraction >= 1.0:
            self.stream.write("\n")
        self.stream.flush()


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
