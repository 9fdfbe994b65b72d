"""Figures of a run (matplotlib is an optional extra: ``pip install 'ssmp[plot]'``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ssmp_tools.metrics import RunRecord


class PlotUnavailable(RuntimeError):
    """matplotlib is not installed."""


def _pyplot() -> Any:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:
        raise PlotUnavailable("plotting needs matplotlib: pip install 'ssmp[plot]'") from exc
    return plt


def plot_run(record: RunRecord, path: str | Path, title: str) -> Path:
    """Desired vs real path; ex, ey, eφ vs time; torques; lateral slip estimate vs truth."""
    plt = _pyplot()
    fig = plt.figure(figsize=(12, 9), constrained_layout=True)
    grid = fig.add_gridspec(3, 2)
    ax = fig.add_subplot(grid[:2, 0])
    ax.plot(record.desired[:, 0], record.desired[:, 1], "k--", lw=1, label="desired")
    ax.plot(record.pose[:, 0], record.pose[:, 1], "C0", lw=1.2, label="real")
    ax.plot(record.pose[0, 0], record.pose[0, 1], "C0o", ms=4)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(loc="best")
    ax.set_title("path (world frame)")
    t = record.time
    for row, (index, label) in enumerate(((0, "e_x [m]"), (1, "e_y [m]"), (2, "e_phi [rad]"))):
        axe = fig.add_subplot(grid[row, 1])
        axe.plot(t, record.errors[:, index], "C1", lw=1)
        axe.set_ylabel(label)
        axe.grid(alpha=0.3)
        if row == 2:
            axe.set_xlabel("time [s]")
    axt = fig.add_subplot(grid[2, 0])
    axt.plot(t, record.torque[:, 0], lw=0.8, label="tau1 (left)")
    axt.plot(t, record.torque[:, 1], lw=0.8, label="tau4 (right)")
    axt.set_xlabel("time [s]")
    axt.set_ylabel("torque [N m]")
    axt.grid(alpha=0.3)
    axt2 = axt.twinx()
    axt2.plot(t, record.lateral_slip_true, "C3", lw=0.6, alpha=0.6, label="vy true")
    axt2.plot(t, record.lateral_slip_estimate, "C2", lw=0.6, alpha=0.8, label="vy from eta3r")
    axt2.set_ylabel("lateral slip [m/s]")
    lines = axt.get_legend_handles_labels()
    lines2 = axt2.get_legend_handles_labels()
    axt.legend(lines[0] + lines2[0], lines[1] + lines2[1], fontsize=7, loc="upper right")
    fig.suptitle(title)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
