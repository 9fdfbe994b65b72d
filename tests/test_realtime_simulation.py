"""The real-time simulation in-process: the firmware loop on the wall clock, the simulator node
on its own thread, both on one python-can ``virtual`` bus, for a short run (no timing asserted:
the machine may be loaded, the outcome may not change). The shipped ``hil.yaml`` is the config
made for a loaded machine that is no real-time system: a 50 Hz loop, loose timeouts."""

from __future__ import annotations

import json
from pathlib import Path

import can

from firmware_py.config import CONFIG_DIR
from firmware_py.safety.supervisor import State
from hal.codec import Codec
from ssmp_tools.settings import load_config
from ssmp_tools.simulation import run_realtime_simulation

DURATION_S = 1.5


def test_a_short_realtime_run_reaches_running_without_a_fault(tmp_path: Path) -> None:
    cfg = load_config(CONFIG_DIR / "hil.yaml", {"sim": {"duration_s": DURATION_S}})
    can_log = tmp_path / "run.asc"
    outcome = run_realtime_simulation(cfg, can_log=can_log)

    report = outcome.report
    assert report["faults"] == [], report["faults"]
    assert report["supervisor"]["state"] == "RUNNING", report["supervisor"]
    reached = [t["to"] for t in report["supervisor"]["transitions"]]
    assert State.RUNNING.name in reached
    assert outcome.loop is not None and outcome.loop.supervisor.state is State.RUNNING
    assert len(outcome.record.time) > 0  # rows are recorded while RUNNING only
    assert report["link"].startswith("realtime virtual:ssmp-rt-")

    written = tmp_path / "report.json"
    written.write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    assert json.loads(written.read_text(encoding="utf-8"))["faults"] == []

    names = {f.frame_id: f.name for f in Codec.default().catalog.frames}
    seen = {names.get(m.arbitration_id) for m in can.LogReader(str(can_log))}
    firmware_sent = {"Sync", "TorqueCommandL", "TorqueCommandR"}
    simulator_sent = {"WheelEncoder1", "WheelEncoder4", "DriverStatusL", "LocalizationPose"}
    assert firmware_sent | simulator_sent <= seen, sorted(n for n in seen if n)
