"""The truth log streaming to its CSV: the same file as a log that kept every row, bounded
memory, every row written by close / write_csv."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from sim_bus.truth_log import CHUNK_ROWS, TruthLog

TAU1 = TruthLog.columns.index("tau1_nm")


def _truth(k: int) -> SimpleNamespace:
    return SimpleNamespace(
        x=k / 3.0,
        y=2.0 - k * 1e-3,
        phi=0.1 * k,
        vx=0.5,
        vy=-0.01,
        omega=0.05,
        wheel_angle=(1.0, 2.0, 3.0, 4.0 + k),
        wheel_rate=(2.0, 2.0, 2.2, 2.2),
        longitudinal_slip=(0.0, -0.1, 0.0, k * 1e-4),
        lateral_velocity=(0.01, 0.02, 0.03, 0.04),
        lateral_force=(-1.0, -2.0, -3.0, -4.0),
    )


def _record(log: TruthLog, rows: range) -> None:
    for k in rows:
        log.record(k * 0.002, k % 256, _truth(k), (float(k), -1.5), (1, 1), (0, k % 3))


@pytest.mark.parametrize("rows", [0, 5, CHUNK_ROWS, 3 * CHUNK_ROWS + 17])
def test_streamed_csv_is_byte_identical_to_a_full_write(tmp_path, rows: int) -> None:
    full = TruthLog(wheel_radius_m=0.25)
    _record(full, range(rows))
    reference = full.write_csv(tmp_path / "full.csv").read_bytes()
    streamed = TruthLog(wheel_radius_m=0.25)
    head = min(rows, 3)  # rows held before streaming starts are written first
    _record(streamed, range(head))
    streamed.stream_to(tmp_path / "sub" / "streamed.csv", tail_rows=CHUNK_ROWS)
    _record(streamed, range(head, rows))
    assert streamed.streaming_path == tmp_path / "sub" / "streamed.csv"
    path = streamed.write_csv(tmp_path / "sub" / "streamed.csv")  # finishes the stream
    assert streamed.streaming_path is None
    assert path.read_bytes() == reference


def test_streaming_keeps_only_a_bounded_tail_in_memory(tmp_path) -> None:
    log = TruthLog(wheel_radius_m=0.25)
    log.stream_to(tmp_path / "t.csv", tail_rows=CHUNK_ROWS)
    rows = 10 * CHUNK_ROWS + 5
    _record(log, range(rows))
    assert len(log) <= 2 * CHUNK_ROWS
    assert log.column("tau1_nm")[-1] == rows - 1
    assert log.dropped_rows == rows - len(log)
    log.close()
    log.close()  # idempotent
    lines = (tmp_path / "t.csv").read_text().splitlines()
    assert len(lines) == rows + 1
    assert float(lines[-1].split(",")[TAU1]) == rows - 1


def test_flush_makes_every_row_so_far_readable(tmp_path) -> None:
    log = TruthLog(wheel_radius_m=0.25)
    log.stream_to(tmp_path / "t.csv")
    _record(log, range(7))
    log.flush()
    assert len((tmp_path / "t.csv").read_text().splitlines()) == 8
    _record(log, range(7, 9))
    log.close()
    assert len((tmp_path / "t.csv").read_text().splitlines()) == 10


def test_stream_errors_name_the_problem(tmp_path) -> None:
    log = TruthLog(wheel_radius_m=0.25)
    with pytest.raises(ValueError, match="max_rows"):
        log.stream_to(tmp_path / "t.csv", tail_rows=0)
    log.stream_to(tmp_path / "t.csv")
    with pytest.raises(ValueError, match="already streams to"):
        log.stream_to(tmp_path / "u.csv")
    log.close()


def test_write_csv_to_another_path_while_streaming_writes_the_held_rows(tmp_path) -> None:
    log = TruthLog(wheel_radius_m=0.25)
    log.stream_to(tmp_path / "t.csv")
    _record(log, range(4))
    other = log.write_csv(tmp_path / "copy.csv")
    assert len(other.read_text().splitlines()) == 5
    assert log.streaming_path == tmp_path / "t.csv"
    log.close()


def test_slip_ratio_columns_are_slip_ratio_of_each_wheel() -> None:
    import random

    from sim_bus.truth_log import slip_ratio

    rng = random.Random(3)
    log = TruthLog(wheel_radius_m=0.127)
    cases = []
    for k in range(200):
        slips = tuple(
            rng.choice([0.0, rng.uniform(-2, 2), rng.uniform(-1e-3, 1e-3)]) for _ in "1234"
        )
        rates = tuple(rng.choice([0.0, rng.uniform(-20, 20)]) for _ in "1234")
        truth = _truth(k)
        truth.longitudinal_slip, truth.wheel_rate = slips, rates
        log.record(k * 0.002, k % 256, truth, (0.0, 0.0), (1, 1), (0, 0))
        cases.append((slips, rates))
    for wheel in range(4):
        column = log.column(f"slip_ratio{wheel + 1}").tolist()
        expected = [slip_ratio(s[wheel], w[wheel], 0.127) for s, w in cases]
        assert column == expected
    assert any(value != 0.0 for value in log.column("slip_ratio2"))
