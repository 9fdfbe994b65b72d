"""The shipped drive/turn/stop command file through the daemon's command path: MotionCommand
frames on the in-process bus, the FirmwareIO subscriber, the command reference, the physical
plant (grass) — and the run's MCAP telemetry (the issue's acceptance run)."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import pytest
from mcap.reader import make_reader

from firmware_py.config import load_config
from firmware_py.mission.runtime import MotionState
from sim_bus.command_source import read_command_csv
from ssmp_tools.cli import main
from ssmp_tools.simulation import run_simulation

EXAMPLE = Path(__file__).resolve().parents[1] / "docs" / "examples" / "drive-turn-stop.csv"
DURATION_S = 22.0


@pytest.mark.slow
def test_drive_turn_stop_is_tracked_and_the_timeout_brings_it_to_rest(tmp_path: Path) -> None:
    cfg = load_config(
        None,
        {"sim": {"plant": "physical", "duration_s": DURATION_S}, "trajectory": {"kind": "command"}},
    )
    assert cfg["sim"]["physical"]["surface"] == "grass"
    telemetry = tmp_path / "run.mcap"
    outcome = run_simulation(cfg, commands=read_command_csv(EXAMPLE), telemetry=telemetry)
    report = outcome.report
    assert report["faults"] == [] and report["rejected_frames"] == {}
    assert report["rms_position_error_m"] <= 0.1
    assert report["final_speed_m_s"] < 0.05
    commands = report["commands"]
    assert commands["sent"] == 801 and commands["accepted"] == 801  # 16 s at 50 Hz, all used
    assert commands["timeouts"] == 1
    assert outcome.loop is not None and outcome.loop.motion_state == MotionState.HOLDING
    assert report["telemetry"]["dropped"] == 0
    counts: Counter[str] = Counter()
    with telemetry.open("rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            counts[channel.topic] += 1
            if channel.topic == "/ssmp/state":
                last_state = json.loads(message.data)
    assert counts["/ssmp/state"] >= DURATION_S * cfg["controller"]["rate_hz"]  # one per period
    assert last_state["command_state"] == 0  # holding


def test_bad_command_files_and_telemetry_paths_are_one_line_usage_errors(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("t,v,omega\n0,0.5,0\n1,nine,0\n", encoding="utf-8")
    assert main(["sim", "--commands", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "line 3" in err and "bad.csv" in err
    assert main(["sim", "--commands", str(EXAMPLE), "--telemetry", "run.json"]) == 2
    assert "must end in .mcap or .csv" in capsys.readouterr().err
    assert main(["sim", "--commands", str(EXAMPLE), "--link", "direct"]) == 2
    assert "--commands" in capsys.readouterr().err
