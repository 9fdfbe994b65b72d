"""The lockstep run over the compact-frame channel gives, to the last digit, the report of the
same run over the python-can lockstep bus (every frame a can.Message, the path before issue 16's
frame port), with and without faults on the frames."""

from __future__ import annotations

import json

import pytest

from ssmp_tools import simulation
from ssmp_tools.settings import load_config

FAULTS = [
    {"kind": "corrupt", "frames": ["WheelEncoder2", "TorqueCommandL"], "probability": 0.2},
    {"kind": "duplicate", "frames": ["LocalizationPose"], "probability": 0.3},
    {"kind": "delay", "frames": ["DriverStatusR"], "cycles": 2, "start_s": 0.4, "end_s": 0.6},
    {"kind": "drop", "frames": ["Sync"], "probability": 0.05},
    {"kind": "babble", "frame_id": 0x7F0, "frames_per_cycle": 2, "start_s": 0.5, "end_s": 0.7},
]


def _report(sim: dict, monkeypatch: pytest.MonkeyPatch, *, python_can: bool) -> str:
    with monkeypatch.context() as patch:
        if python_can:
            patch.setattr(
                simulation,
                "_lockstep_link",
                lambda conf, channel, links, *, tap: simulation.python_can_link(
                    conf, channel, links, tap=tap
                ),
            )
        outcome = simulation.run_simulation(load_config(None, {"sim": {"duration_s": 1.0, **sim}}))
    return json.dumps(outcome.report, sort_keys=True)


@pytest.mark.parametrize(
    "sim",
    [{"plant": "physical"}, {"plant": "ideal", "faults": FAULTS}],
    ids=["physical", "ideal-with-frame-faults"],
)
def test_frame_channel_and_python_can_bus_give_the_same_report(
    sim: dict, monkeypatch: pytest.MonkeyPatch
) -> None:
    channel = _report(sim, monkeypatch, python_can=False)
    reference = _report(sim, monkeypatch, python_can=True)
    assert channel == reference
    if "faults" in sim:  # the faults were really on the frames: the firmware refused some
        assert json.loads(channel)["rejected_frames"]
