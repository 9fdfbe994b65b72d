"""The codec benchmark's harness (not its figures: timing is for `ssmp bench codec`)."""

from __future__ import annotations

import pytest

from ssmp_tools.benchmarks import bench_codec
from tests.test_bench_revision import _in_a_checkout


def test_the_verdict_is_per_frame_and_names_the_slowest() -> None:
    result = bench_codec.run(repeats=1, loops=3)
    frames = result["frames"]
    assert len(frames) == 16
    worst, worst_us = result["worst"]
    assert (
        worst_us == max(row["packed_us"] for row in frames.values()) == frames[worst]["packed_us"]
    )
    assert result["meets_target"] == (worst_us <= bench_codec.TARGET_US)
    assert result["floor_us"] > 0.0 and result["against"] is None
    table = bench_codec.format_table(result)
    assert f"slowest frame {worst}" in table and "benchmark loop alone" in table


@pytest.mark.skipif(not _in_a_checkout(), reason="needs the git checkout")
def test_against_a_revision_times_its_packed_codec_beside_this_one() -> None:
    result = bench_codec.run(repeats=1, loops=3, against="HEAD")
    row = result["frames"]["Sync"]
    assert row["before_us"] > 0.0 and row["before_ratio"] > 0.0
    assert "before = packed codec of HEAD" in bench_codec.format_table(result)


def test_a_bad_revision_is_one_line_not_a_traceback(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        bench_codec.main(["--against", "no-such-revision-0000", "--repeats", "1", "--loops", "1"])
    error = capsys.readouterr().err.strip().splitlines()[-1]
    assert "no-such-revision-0000" in error and "Traceback" not in error
