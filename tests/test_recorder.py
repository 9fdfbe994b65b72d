"""Columnar run recorder: rows in preallocated float64 chunks, the record as the rows were."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from firmware_py.control.samson import Pose, tracking_errors
from ssmp_tools.metrics import wheel_slip_ratio
from ssmp_tools.recorder import RunRecorder

WHEEL_RADIUS = 0.15  # m


def row(rng: np.random.Generator, extra_dim: int) -> tuple:
    truth = SimpleNamespace(
        x=float(rng.normal()),
        y=float(rng.normal()),
        phi=float(rng.uniform(-3, 3)),
        vy=0.01,
        longitudinal_slip=rng.normal(scale=0.2, size=4),
        wheel_rate=rng.normal(scale=5.0, size=4),
    )
    desired = SimpleNamespace(
        x=float(rng.normal()), y=float(rng.normal()), phi=0.5, t=float(rng.uniform(0, 10))
    )
    out = SimpleNamespace(
        torque=rng.normal(size=2),
        factitious=rng.normal(size=extra_dim),
        eta_error=rng.normal(size=extra_dim + 2),
        saturated=bool(rng.random() < 0.5),
        lateral_slip_estimate=None if rng.random() < 0.2 else float(rng.normal()),
    )
    return truth, desired, out


@pytest.mark.parametrize(("extra_dim", "rows", "chunk"), [(1, 10, 3), (3, 7, 7), (1, 0, 4)])
def test_the_record_holds_every_row_across_chunks(extra_dim: int, rows: int, chunk: int) -> None:
    rng = np.random.default_rng(extra_dim * 100 + rows)
    recorder = RunRecorder(WHEEL_RADIUS, chunk_rows=chunk)
    added = [(0.002 * i, *row(rng, extra_dim)) for i in range(rows)]
    for t, truth, desired, out in added:
        recorder.add(t, truth, desired, out)
    assert len(recorder) == rows
    record = recorder.record(["FAULT at t = 1"], extra_dim)
    assert record.faults == ["FAULT at t = 1"]
    assert record.time.tolist() == [t for t, *_ in added]
    assert record.pose.shape == (rows, 3) and record.factitious.shape == (rows, extra_dim)
    assert record.eta_error.shape == (rows, extra_dim + 2)
    for i, (_, truth, desired, out) in enumerate(added):
        assert record.pose[i].tolist() == [truth.x, truth.y, truth.phi]
        assert record.desired[i].tolist() == [desired.x, desired.y, desired.phi]
        expected = tracking_errors(Pose(truth.x, truth.y, truth.phi), desired)
        assert tuple(record.errors[i]) == expected
        assert record.torque[i].tolist() == out.torque.tolist()
        assert record.factitious[i].tolist() == out.factitious.tolist()
        assert record.eta_error[i].tolist() == out.eta_error.tolist()
        assert record.saturated[i] == out.saturated
        slip = record.lateral_slip_estimate[i]
        if out.lateral_slip_estimate is None:
            assert math.isnan(slip)
        else:
            assert slip == out.lateral_slip_estimate
        assert record.lateral_slip_true[i] == truth.vy
        assert record.path_time[i] == desired.t
        driven = truth.longitudinal_slip[[0, 3]]
        contact = driven + WHEEL_RADIUS * truth.wheel_rate[[0, 3]]
        assert record.wheel_slip[i] == wheel_slip_ratio(driven, contact).max()
    assert record.saturated.dtype == bool


def test_rows_of_another_width_are_refused_naming_the_widths() -> None:
    rng = np.random.default_rng(1)
    recorder = RunRecorder()
    recorder.add(0.0, *row(rng, 1))
    assert math.isnan(recorder.record([], 1).wheel_slip[0])  # no wheel radius: not known
    with pytest.raises(ValueError, match="factitious: 3 values, the first row had 1"):
        recorder.add(0.002, *row(rng, 3))
    with pytest.raises(ValueError, match="extra_dim: 3, the rows have 1"):
        recorder.record([], 3)
