"""The recommended configuration in closed loop on the physical plant, one default ground model
for every surface: no fault, no spin-out, u_v at round-off, the governor within 0 ≤ ṡ ≤ 1."""

from __future__ import annotations

import pytest

from firmware_py.config import load_config
from ssmp_tools.simulation import run_simulation

SURFACES = ("asphalt", "grass", "ice")
BETWEEN_PRESETS = {"preset": "grass", "mu": 0.25, "lateral_stiffness": 10.0}


def _report(surface, trajectory: str, duration: float, **controller) -> dict:
    cfg = load_config(
        None,
        {
            "trajectory": {"kind": trajectory},
            "controller": controller,
            "sim": {
                "plant": "physical",
                "physical": {"surface": surface},
                "duration_s": duration,
                "initial_offset": [0.0, 0.0, 0.0],
            },
        },
    )
    return run_simulation(cfg).report


SPIN_OUT = 1.5
"""max_wheel_slip above this is a spin-out. The issue's target is 0.5, which the recommended
configuration meets in all nine 60 s cells (docs/evaluation.md, "Robust control"); the short
safety tests hold this looser bound and the grass tests the target."""


def _assert_safe(report: dict) -> None:
    assert report["faults"] == []
    assert report["max_wheel_slip"] <= SPIN_OUT
    assert report["max_abs_factitious_input"] < 1e-9
    assert 0.0 <= report["path_speed_ratio_min"] <= report["path_speed_ratio_mean"] <= 1.0


@pytest.mark.parametrize("surface", SURFACES)
def test_circle_start_runs_without_fault_or_spin_on_every_surface(surface):
    report = _report(surface, "circle", 10.0)
    _assert_safe(report)
    assert report["rms_contour_error_m"] < 0.4


def test_grass_circle_keeps_the_wheel_slip_under_half_and_tracks_to_2_cm():
    report = _report("grass", "circle", 20.0)
    _assert_safe(report)
    assert report["max_wheel_slip"] <= 0.5
    assert report["rms_position_error_m"] <= 0.02


@pytest.mark.parametrize("surface", ["grass", "ice"])
def test_the_square_corner_is_taken_on_the_path_not_round_a_loop(surface):
    """The look-ahead brakes for the first heading jump (10 m + the start ramp), the heading
    shaper turns the jump through and the heading term holds the reference while the platform
    turns; before, it overshot by 3-4 m. On ice the jump's torque step slipped a wheel to 0.74
    before the shaper and the slower traction recovery (docs/control-core.md, traction)."""
    report = _report(surface, "square", 30.0)
    _assert_safe(report)
    assert report["max_wheel_slip"] <= 0.5
    assert report["max_contour_error_m"] < 0.5
    assert report["path_speed_ratio_min"] < 0.1


def test_a_surface_between_the_presets_runs():
    _assert_safe(_report(BETWEEN_PRESETS, "figure8", 10.0))


def test_the_governor_slows_the_asphalt_circle_and_the_traction_limit_acts():
    """On asphalt 0.1 rad/s is more than the front wheels can hold (ssmp feasibility)."""
    report = _report("asphalt", "circle", 12.0)
    _assert_safe(report)
    assert report["path_speed_ratio_min"] < 0.95


@pytest.mark.slow
@pytest.mark.parametrize("surface", SURFACES)
@pytest.mark.parametrize("trajectory", ["square", "figure8"])
def test_square_and_figure8_run_30_s_on_every_surface(surface, trajectory):
    _assert_safe(_report(surface, trajectory, 30.0))


@pytest.mark.slow
def test_without_the_additions_the_asphalt_circle_spins_a_wheel():
    """The finding the additions answer: the plain law on asphalt spins a driven wheel out."""
    report = _report(
        "asphalt",
        "circle",
        30.0,
        traction={"enabled": False},
        governor={"enabled": False},
        ground_estimation={"enabled": False},
        clip_feedback=False,
    )
    assert report["faults"] or report["max_wheel_slip"] > 0.5
