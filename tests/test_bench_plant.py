"""The plant benchmark's harness (not its figures: timing is for `ssmp bench plant`)."""

from __future__ import annotations

import pytest

from firmware_py.runtime.loop import FirmwareLoop
from sim_bus.node import SimulatorNode
from ssmp_tools.benchmarks import bench_plant


def test_a_short_lockstep_run_splits_the_tick_between_simulator_and_firmware() -> None:
    handle, run = SimulatorNode.handle, FirmwareLoop.run
    result = bench_plant.lockstep_run(0.5)
    assert SimulatorNode.handle is handle and FirmwareLoop.run is run  # the wrappers are gone
    assert result["faults"] == []
    simulator, firmware = result["simulator_side_us_per_tick"], result["firmware_side_us_per_tick"]
    assert simulator > 0.0 and firmware > 0.0
    assert simulator + firmware == pytest.approx(result["us_per_tick_wall"])
    assert result["rtf_bound_with_a_free_simulator"] == pytest.approx(2000.0 / firmware)
    assert result["rtf_bound_with_a_free_simulator"] > result["real_time_factor"]
    cpu_sim, cpu_fw = (
        result["simulator_side_cpu_us_per_tick"],
        result["firmware_side_cpu_us_per_tick"],
    )
    assert result["plant"] == "physical" and cpu_sim > 0.0 and cpu_fw > 0.0
    assert (cpu_sim + cpu_fw) * 250 / 1e6 == pytest.approx(result["cpu_s"])
    assert result["real_time_factor_cpu"] == pytest.approx(0.5 / result["cpu_s"])
    # the one-time build and the report are outside the tick loop's figures, not dropped
    assert result["setup_and_report_s"] > 0.0
    assert result["whole_run_wall_s"] == pytest.approx(
        result["wall_s"] + result["setup_and_report_s"]
    )
    assert result["whole_run_real_time_factor_cpu"] < result["real_time_factor_cpu"]
