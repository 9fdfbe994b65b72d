"""The data path of the ground-estimate convergence plots (ssmp evaluate --ground-convergence)."""

from __future__ import annotations

import json

import pytest

from firmware_py.model.parameters import GroundModel
from sim_bus.physical_parameters import SURFACE_PRESETS
from ssmp_tools.evaluate.cli import main
from ssmp_tools.evaluate.convergence import DECIMATION, convergence_trace, true_ground

CONFIG_GROUND = GroundModel(0.45, 0.0, 0.09, 0.0)  # the default config's platform.ground


def test_the_truth_of_the_lateral_scale_is_the_band_between_saturation_and_slope():
    grass = true_ground(SURFACE_PRESETS["grass"], CONFIG_GROUND)
    assert grass.lateral_scale_saturation == pytest.approx(1.0)  # the default is grass-like
    assert grass.lateral_scale_slope == pytest.approx(1.0)
    asphalt = true_ground(SURFACE_PRESETS["asphalt"], CONFIG_GROUND)
    assert asphalt.lateral_scale_saturation == pytest.approx(0.9 / 0.45)
    assert asphalt.lateral_scale_slope == pytest.approx(20.0 * 0.09 / 0.45)
    assert asphalt.rolling_resistance == SURFACE_PRESETS["asphalt"].rolling_resistance
    with pytest.raises(ValueError, match="lateral_friction_coefficient"):
        true_ground(SURFACE_PRESETS["ice"], GroundModel.frictionless())


def test_a_trace_holds_the_controllers_estimate_tick_by_tick():
    trace = convergence_trace(None, "ice", "circle", 3.0, link="direct")
    assert trace.faults == []
    assert trace.time[0] == 0.0
    assert all(b > a for a, b in zip(trace.time, trace.time[1:], strict=False))
    assert len(trace.time) == pytest.approx(3.0 * 500 / DECIMATION, abs=2)
    assert trace.lateral_scale[0] == 1.0  # starts from the config's ground
    assert trace.rolling_resistance[0] == 0.0
    assert all(0.2 <= v <= 5.0 for v in trace.lateral_scale)  # the projection's bounds
    assert trace.final() != (1.0, 0.0)  # it moved: the estimate is the controller's, live
    assert trace.truth == true_ground(SURFACE_PRESETS["ice"], CONFIG_GROUND)


def test_the_command_writes_the_traces_and_the_figure(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    args = ["--ground-convergence", "--out", str(tmp_path), "--surfaces", "grass"]
    args += ["--trajectories", "circle", "--duration", "2", "--link", "direct"]
    assert main(args) == 0
    data = json.loads((tmp_path / "ground_convergence.json").read_text(encoding="utf-8"))
    (trace,) = data["traces"]
    assert trace["surface"] == "grass" and trace["trajectory"] == "circle"
    assert trace["truth"]["rolling_resistance"] == SURFACE_PRESETS["grass"].rolling_resistance
    assert (tmp_path / "ground_convergence_circle.png").stat().st_size > 10_000
    assert "wrote" in capsys.readouterr().out


def test_a_bad_trajectory_is_one_line(tmp_path, capsys):
    args = ["--ground-convergence", "--out", str(tmp_path), "--trajectories", "spiral"]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "spiral" in err[0]
