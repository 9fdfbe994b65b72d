"""The control core in closed loop with the sim_bus ideal plant (an independent derivation of
the same physics), linked directly: the method itself, without CAN or estimation."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_py.config import load_config
from ssmp_tools.simulation import run_simulation

pytestmark = pytest.mark.slow


def _run(label: str = "1234", trajectory: str = "circle", duration: float = 40.0, **extra):
    overrides = {
        "controller": {
            "constraint_set": label,
            "slip_compensation": False,  # the paper's law; the default config compensates
            **extra.pop("controller", {}),
        },
        "trajectory": {"kind": trajectory},
        "sim": {"duration_s": duration},
    }
    overrides.update(extra)
    return run_simulation(load_config(None, overrides), link="direct")


@pytest.fixture(scope="module")
def circle_runs():
    return {label: _run(label) for label in ("1234", "124", "134", "14")}


@pytest.mark.parametrize("label", ["1234", "124", "134", "14"])
def test_circle_is_tracked_by_every_solvable_paper_set(circle_runs, label):
    """Start 0.5 m / 0.2 rad off the R = 10 m, 0.1 rad/s circle: < 5 cm after 30 s, e_η → 0."""
    report = circle_runs[label].report
    assert report["constraint_set"] == label
    assert report["max_position_error_after_30s_m"] < 0.05
    assert report["final_eta_error"] < 1e-3
    assert report["max_abs_factitious_input"] < 1e-9
    assert report["faults"] == []
    record = circle_runs[label].record
    assert record.position_error[0] == pytest.approx(0.5, abs=1e-9)  # it did start off the path


def test_slip_estimate_follows_the_plant(circle_runs):
    """η3r (through the model's ground resistance) estimates the plant's true lateral velocity."""
    record = circle_runs["1234"].record
    late = record.time > 30.0
    true_vy = record.lateral_slip_true[late]
    assert np.abs(true_vy).mean() > 5e-3  # the platform really slips sideways on the circle
    assert np.abs(record.lateral_slip_estimate[late] - true_vy).max() < 1e-3


def test_slip_compensation_removes_most_of_the_steady_error(circle_runs):
    plain = circle_runs["14"].report
    compensated = _run("14", controller={"slip_compensation": True}).report
    assert compensated["slip_compensation"] is True
    assert compensated["final_position_error_m"] < 0.1 * plain["final_position_error_m"]
    assert compensated["max_position_error_after_30s_m"] < 0.05


def test_square_error_is_bounded_between_corners():
    """The inadmissible square: a transient at each heading jump, then settling before the next.

    The sides are windows of path time: the governor slows the reference at each corner."""
    outcome = _run("124", "square", duration=60.0)
    record = outcome.record
    side = 10.0  # s of path time per side at the default 10 m, 1 m/s
    lag = 0.5 * load_config(None)["trajectory"]["start_ramp_s"]  # the start ramp's delay
    path_time = record.path_time
    assert path_time is not None and path_time[-1] > 3 * side + lag  # three corners passed
    for k in range(1, 3):
        window = (path_time >= k * side + lag) & (path_time < (k + 1) * side + lag)
        errors = record.position_error[window]
        assert errors.max() < 2.0
        assert errors[-1] < 0.1
    assert outcome.report["max_abs_factitious_input"] < 1e-9


def test_frictionless_model_cannot_track_the_circle():
    """With D* = 0 the circle is no motion of the model: e_η → 0, the pose diverges."""
    outcome = _run(
        duration=20.0,
        platform={"ground": {"lateral_friction_coefficient": 0.0, "lateral_viscous": 0.0}},
    )
    record = outcome.record
    assert outcome.report["max_abs_factitious_input"] < 1e-9
    at = {t: record.position_error[record.time <= t][-1] for t in (5.0, 10.0, 19.9)}
    assert at[10.0] > 1.0
    assert at[19.9] > 5.0 * at[10.0] > 0.0  # growing, not settling


def test_lockstep_runs_are_repeatable():
    a = _run("134", duration=3.0)
    b = _run("134", duration=3.0)
    assert np.array_equal(a.record.pose, b.record.pose)
    assert np.array_equal(a.record.torque, b.record.torque)


def test_a_lockstep_run_streams_its_truth_log_to_the_configured_csv(tmp_path):
    path = tmp_path / "logs" / "truth.csv"
    cfg = load_config(None, {"sim": {"duration_s": 0.5, "truth_log": str(path)}})
    outcome = run_simulation(cfg)
    rows = np.loadtxt(path, delimiter=",", skiprows=1)
    assert rows.shape[0] == outcome.node.truth_log.dropped_rows + len(outcome.node.truth_log)
    assert rows.shape[0] >= 0.5 * 500
    assert np.array_equal(rows[-len(outcome.node.truth_log) :], outcome.node.truth_log.as_array())


def test_an_unwritable_truth_log_is_one_config_error_naming_the_key(tmp_path):
    from firmware_py.config import ConfigError

    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    cfg = load_config(None, {"sim": {"duration_s": 0.1, "truth_log": str(blocker / "t.csv")}})
    with pytest.raises(ConfigError, match=r"sim\.truth_log: .*t\.csv.*cannot write"):
        run_simulation(cfg)
