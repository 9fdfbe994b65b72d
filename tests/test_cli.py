"""The ssmp command line: the main job, its outputs, and one-line errors with exit code 2."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from firmware_py.config import DEFAULT_CONFIG
from ssmp_tools.cli import main

REPORT_KEYS = {
    "constraint_set",
    "trajectory",
    "plant",
    "duration_s",
    "control_rate_hz",
    "rms_position_error_m",
    "max_position_error_m",
    "final_position_error_m",
    "rms_heading_error_rad",
    "max_abs_torque_nm",
    "max_abs_factitious_input",
    "deadline_misses",
    "faults",
}


def test_sim_writes_report_and_plot(tmp_path, capsys):
    report, plot = tmp_path / "r.json", tmp_path / "p.png"
    rc = main(
        [
            "sim",
            "--duration",
            "2",
            "--constraint-set",
            "14",
            "--report",
            str(report),
            "--plot",
            str(plot),
        ]
    )
    assert rc == 0
    data = json.loads(report.read_text())
    assert data.keys() >= REPORT_KEYS
    assert data["constraint_set"] == "14"
    assert data["duration_s"] == pytest.approx(2.0)
    assert data["control_rate_hz"] == 500.0
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    out = capsys.readouterr().out
    assert "set 14" in out and "RMS position error" in out


@pytest.mark.parametrize(
    ("argv", "pattern"),
    [
        (["sim", "--duration", "-1"], "--duration"),
        (["sim", "--duration", "abc"], "--duration"),
        (["sim", "--constraint-set", "23"], "constraint_set: constraint set 23 is not usable"),
        (["sim", "--constraint-set", ""], "constraint_set"),
        (["sim", "--trajectory", "/no/such/file.csv"], "--trajectory"),
        (["sim", "--plant", "quantum"], "--plant"),
        (["sim", "--config", "/no/such.yaml"], "no such config file"),
        (["frobnicate"], "invalid choice"),
        (["check-config", "/no/such.yaml"], "no such config file"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, argv, pattern):
    report = tmp_path / "r.json"
    rc = main([*argv, "--report", str(report)] if argv[0] == "sim" else argv)
    err = capsys.readouterr().err
    assert rc == 2
    assert pattern in err
    assert len(err.strip().splitlines()) == 1
    assert "Traceback" not in err
    assert not report.exists()  # nothing ran


def test_check_config_prints_the_resolved_config(capsys):
    assert main(["check-config", str(DEFAULT_CONFIG)]) == 0
    out = capsys.readouterr().out
    assert "yaw_inertia: 11.33" in out  # derived from the paper's formula


def test_check_config_bad_file_names_the_key(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("platform:\n  chassis_mass: -30\n", encoding="utf-8")
    assert main(["check-config", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith("platform.chassis_mass: must be > 0, got -30.0")


def test_feasibility_table_lists_all_fifteen_sets(capsys):
    assert main(["feasibility", "--markdown"]) == 0
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| ")]
    assert len(rows) == 1 + 15
    assert sum("| solvable |" in row for row in rows) == 4


@pytest.mark.slow
def test_reproduce_paper_writes_table_and_figures(tmp_path, capsys):
    assert main(["reproduce-paper", "--out", str(tmp_path), "--duration", "1"]) == 0
    table = (tmp_path / "results.md").read_text()
    for label in ("1234", "124", "134", "14"):
        for trajectory in ("circle", "square"):
            assert f"| {label} | {trajectory} |" in table
            assert (tmp_path / f"set{label}-{trajectory}.png").stat().st_size > 10_000
    assert "| 23 | refused |" in table
    assert len(json.loads((tmp_path / "results.json").read_text())) == 8


def test_module_entry_point_runs(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "ssmp_tools", "check-config", str(DEFAULT_CONFIG)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
        cwd=tmp_path,  # an installed ssmp finds its package data from anywhere
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("platform:")
