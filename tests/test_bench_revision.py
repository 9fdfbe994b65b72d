"""Old against new in one process: a revision's plant and glue modules beside this tree's."""

from __future__ import annotations

import shutil
import subprocess

import pytest

from ssmp_tools.benchmarks import bench_revision


def _in_a_checkout() -> bool:
    if shutil.which("git") is None:
        return False
    probe = subprocess.run(
        ["git", "rev-parse", "HEAD"], cwd=bench_revision.REPOSITORY, capture_output=True
    )
    return probe.returncode == 0


@pytest.mark.skipif(not _in_a_checkout(), reason="needs the git checkout")
def test_head_against_this_tree_times_every_stage() -> None:
    result = bench_revision.run("HEAD", repeats=2, loops=2)
    assert result["skipped"] == []
    assert set(result["stages"]) == {
        "plant_period",
        "ideal_period",
        "supervisor",
        "encoder_readings",
        "trajectory",
        "truth_log",
    }
    for figures in result["stages"].values():
        assert figures["old_us"] > 0.0 and figures["new_us"] > 0.0
    assert "plant_period" in bench_revision.format_table(result)


def test_a_revision_that_does_not_exist_skips_every_stage_with_the_reason() -> None:
    result = bench_revision.run("no-such-revision-0000", repeats=1, loops=1)
    assert result["stages"] == {}
    assert len(result["skipped"]) == 6
    assert all("no-such-revision-0000:" in why for why in result["skipped"])
