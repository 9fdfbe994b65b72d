"""The receive-pass benchmark runs both sides on one recorded lockstep run and checks they agree
(against HEAD: this tree's own modules loaded a second time)."""

from __future__ import annotations

from ssmp_tools.benchmarks import bench_receive


def test_the_replay_times_both_sides_on_the_same_frames() -> None:
    ticks = bench_receive.record(0.2)
    assert len(ticks) > 50 and sum(len(frames) for _, frames in ticks) > 8 * 50
    figures = bench_receive.compare("HEAD", 1, ticks)
    assert set(figures) == {"receive", "receive + measurement + health"}
    for figure in figures.values():
        assert 0.0 < figure["old_best_us"] <= figure["old_median_us"]
        assert 0.0 < figure["new_best_us"] <= figure["new_median_us"]
        assert figure["median_ratio"] > 0.0
    assert figures["receive + measurement + health"]["new_median_us"] > 0.0
