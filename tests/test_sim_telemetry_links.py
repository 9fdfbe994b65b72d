"""The lockstep run's telemetry counts the firmware codec's E2E rejections per tick on the bus
link (the IO's packed codec) and writes zeros on the direct link, which has no frames."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from ssmp_tools.settings import load_config
from ssmp_tools.simulation import run_simulation

CORRUPT = [{"kind": "corrupt", "frames": ["WheelEncoder1"], "probability": 0.5}]


def _rejected_column(path: Path) -> list[float]:
    with path.open() as handle:
        rows = list(csv.DictReader(line for line in handle if not line.startswith("#")))
    return [float(row["rejected"]) for row in rows]


@pytest.mark.parametrize(("link", "faults"), [("direct", []), ("bus", CORRUPT)])
def test_telemetry_rejections_per_tick(tmp_path: Path, link: str, faults: list) -> None:
    path = tmp_path / "telemetry.csv"
    cfg = load_config(None, {"sim": {"duration_s": 0.5, "faults": faults}})
    outcome = run_simulation(cfg, link=link, telemetry=path)
    rejected = _rejected_column(path)
    assert rejected  # one row per tick
    if link == "direct":
        assert set(rejected) == {0.0}
    else:
        assert sum(rejected) == sum(outcome.report["rejected_frames"].values()) > 0
