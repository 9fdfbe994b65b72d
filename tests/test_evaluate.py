"""``ssmp evaluate``: quick mode on the direct link, reproducibility, argument checks."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from sim_bus.physical_parameters import SURFACE_PRESETS
from ssmp_tools.evaluate import (
    QUICK_DURATION_S,
    SURFACE_LEVELS,
    TRAJECTORIES,
    EvaluationError,
    TrackCalibration,
    answer,
    best_set,
    calibrate_track_scale,
    choose_gains,
    evaluate,
    main,
    matched_ground,
    solvable_paper_sets,
)

METRICS = (
    "rms_position_error_m",
    "max_position_error_m",
    "rms_heading_error_rad",
    "rms_torque_nm",
    "max_abs_torque_nm",
    "rms_slip_estimate_error_m_s",
    "saturated_ticks",
    "faults",
)


@pytest.mark.slow
def test_quick_mode_writes_every_row_the_json_and_the_figure(tmp_path: Path) -> None:
    out = tmp_path / "eval"
    assert main(["--out", str(out), "--quick", "--link", "direct", "--workers", "2"]) == 0
    sets = solvable_paper_sets(None)
    assert sets == ("1234", "124", "134", "14")  # the model's verdict, not a list in the code
    payload = json.loads((out / "evaluation.json").read_text(encoding="utf-8"))
    runs = payload["runs"]
    best = payload["settings"]["slip_compensated_set"]
    assert best in sets
    expected = [
        "factitious (recommended)",
        *(f"set {s}" for s in sets),
        "baseline (PI)",
        "baseline (PI, calibrated track)",
        f"set {best} + slip comp.",
    ]
    assert [r["configuration"] for r in runs] == [c for c in expected for _ in TRAJECTORIES]
    assert {r["surface_level"] for r in runs} == {"medium"}
    assert [r["trajectory"] for r in runs] == list(TRAJECTORIES) * len(expected)
    assert runs[0]["controller"] == "factitious" and runs[0]["governor"]
    assert {r["controller"] for r in runs} == {
        "factitious",
        "set",
        "baseline",
        "baseline_calibrated",
        "set_slip_compensated",
    }
    for r in runs:
        report = r["report"]
        assert r["ground"] == "matched" and r["surface"] == "grass"
        assert r["constraint_set"] == report["constraint_set"]
        for key in ("rms_contour_error_m", "max_wheel_slip", "path_speed_ratio_min"):
            assert r[key] == report[key], (r["run"], key)  # every report metric, flat
        assert not (r["controller_kind"] == "baseline" and r["governor"])
        assert report["plant"] == "physical" and report["link"] == "direct"
        assert report["duration_s"] == pytest.approx(QUICK_DURATION_S)
        assert r["completed"]
        for key in METRICS:
            assert key in report, (r["run"], key)
        assert report["rms_position_error_m"] <= report["max_position_error_m"]
    assert payload["settings"]["start_ramp_s"] == 5.0
    assert payload["settings"]["initial_offset"] == [0.0, 0.0, 0.0]
    assert payload["settings"]["controller_ground"]["grass"]["smoothing_velocity"] == 0.09
    assert payload["timing"]["wall_time_s"] > 0.0
    markdown = (out / "evaluation.md").read_text(encoding="utf-8")
    for r in runs:
        assert f"| {r['configuration']} | {r['trajectory']} | " in markdown
    assert "**Medium friction, circle:**" in markdown
    verdict = payload["answer"]
    assert verdict is not None
    assert verdict["baseline_rms_position_error_m"] == next(
        r["report"]["rms_position_error_m"]
        for r in runs
        if r["configuration"] == "baseline (PI)" and r["trajectory"] == "circle"
    )
    scale = payload["settings"]["calibrated_track_scale"]["medium"]
    calibrated = [r for r in runs if r["configuration"] == "baseline (PI, calibrated track)"]
    assert all(r["track_scale"] == scale for r in calibrated)
    assert all(r["track_scale"] == 1.0 for r in runs if r["configuration"] == "baseline (PI)")
    assert (out / "rms_position_error.png").stat().st_size > 10_000


def _metrics(payload: dict[str, Any]) -> list[tuple[Any, ...]]:
    return [(r["run"], *(r["report"][k] for k in METRICS)) for r in payload["runs"]]


@pytest.mark.slow
def test_same_seed_gives_the_same_results_whatever_the_worker_count(tmp_path: Path) -> None:
    kwargs: dict[str, Any] = {
        "sets": ["14"],
        "trajectories": ["circle"],
        "link": "direct",
        "seed": 3,
        "quick": True,
        "controllers": ["sets", "slip_compensated"],
        "progress": lambda fraction: None,
    }
    first = evaluate(None, tmp_path / "a", workers=1, **kwargs)
    second = evaluate(None, tmp_path / "b", workers=2, **kwargs)
    a = json.loads((tmp_path / "a" / "evaluation.json").read_text(encoding="utf-8"))
    b = json.loads((tmp_path / "b" / "evaluation.json").read_text(encoding="utf-8"))
    assert len(a["runs"]) == 2  # set 14 and set 14 + slip compensation
    assert _metrics(a) == _metrics(b)
    assert a["settings"] == b["settings"] and a["settings"]["seed"] == 3
    assert [r["report"] for r in first.runs] == [r["report"] for r in second.runs]


def test_matched_ground_has_the_tyre_law_slope_and_saturation() -> None:
    grass = matched_ground(SURFACE_PRESETS["grass"])
    assert grass["lateral_friction_coefficient"] == 0.45
    assert grass["smoothing_velocity"] == pytest.approx(0.09)
    assert grass["lateral_viscous"] == 0.0
    assert grass["rolling_resistance"] == SURFACE_PRESETS["grass"].rolling_resistance
    assert SURFACE_LEVELS == {"high": "asphalt", "medium": "grass", "low": "ice"}
    ice = matched_ground(SURFACE_PRESETS["ice"])
    assert ice["smoothing_velocity"] == pytest.approx(0.1 / 5.0)


def _row(
    kind: str,
    label: str,
    rms: float,
    faulted: bool = False,
    slip: bool = False,
    calibrated: bool = False,
) -> dict[str, Any]:
    name = "baseline (PI)" if kind == "baseline" else f"set {label}"
    return {
        "configuration": name + (" + slip comp." if slip else ""),
        "controller_kind": kind,
        "slip_compensation": slip,
        "calibrated_track": calibrated,
        "trajectory": "circle",
        "surface_level": "medium",
        "faulted": faulted,
        "report": {"constraint_set": label, "rms_position_error_m": rms},
    }


def test_best_set_prefers_no_faults_then_the_lowest_mean_error() -> None:
    rows = [
        _row("factitious", "1234", 0.05),
        _row("factitious", "1234", 0.07),
        _row("factitious", "14", 0.01, faulted=True),
        _row("factitious", "14", 0.01),
        _row("factitious", "124", 0.04),
        _row("factitious", "124", 0.06),
        _row("factitious", "134", 0.02, slip=True),  # a slip-compensated row does not count
        _row("factitious", "134", 0.07),
    ]
    assert best_set(rows, ["1234", "14", "124", "134"]) == "124"


def test_best_set_does_not_average_in_the_rms_of_a_run_that_faulted_early() -> None:
    rows = [
        _row("factitious", "1234", 0.05),
        _row("factitious", "1234", 0.001, faulted=True),  # stopped early: a small, partial RMS
        _row("factitious", "124", 0.01),
        _row("factitious", "124", 0.09, faulted=True),
    ]
    # one fault each; the unfaulted runs decide: 124 (0.01 m) before 1234 (0.05 m), although
    # 1234's mean with its faulted run would be 0.0255 m against 124's 0.05 m
    assert best_set(rows, ["1234", "124"]) == "124"


def test_unmatched_ground_keeps_the_config_ground_and_baselines_run_on_the_clock() -> None:
    from ssmp_tools.evaluate import RunSpec, run_overrides
    from ssmp_tools.evaluate.spec import Configuration

    recommended = Configuration("factitious", "1234", recommended=True)
    calibrated = Configuration("baseline", "1234", calibrated_track=True)
    spec = RunSpec(recommended, "circle", "low", None, 1.0, "direct", 0, ground="unmatched")
    assert "platform" not in run_overrides(spec)
    assert run_overrides(spec)["controller"] == {"kind": "factitious"}
    matched = RunSpec(calibrated, "circle", "low", None, 1.0, "direct", 0, track_scale=2.5)
    overrides = run_overrides(matched)
    assert overrides["platform"]["ground"] == matched_ground(SURFACE_PRESETS["ice"])
    assert overrides["controller"]["governor"] == {"enabled": False}
    assert overrides["controller"]["baseline"]["track_scale"] == 2.5
    assert (recommended.controller, calibrated.controller) == ("factitious", "baseline_calibrated")


def test_answer_compares_the_best_factitious_run_with_the_baseline() -> None:
    rows = [
        _row("factitious", "1234", 0.06),
        _row("factitious", "14", 0.05),
        _row("factitious", "134", 0.01, faulted=True),  # faulted: never the best
        _row("baseline", "1234", 0.09),
        _row("baseline", "1234", 0.03, calibrated=True),
    ]
    verdict = answer(rows)
    assert verdict is not None
    assert verdict["best_factitious"] == "set 14"
    assert verdict["factitious_lower_than_baseline"] is True
    assert verdict["factitious_lower_than_calibrated_baseline"] is False
    assert verdict["calibrated_baseline_rms_position_error_m"] == 0.03
    rows[3]["report"]["rms_position_error_m"] = 0.04
    verdict = answer(rows)
    assert verdict is not None and verdict["factitious_lower_than_baseline"] is False
    assert answer([r for r in rows if r["controller_kind"] == "factitious"]) is None


def test_track_calibration_finds_that_the_skid_steer_turns_slower_than_its_geometry() -> None:
    scale = calibrate_track_scale(TrackCalibration(None, "medium", settle_s=20.0, average_s=5.0))
    # Front-driven, wheelbase 0.8 m > track 0.6 m: the rear wheels scrub sideways, so the
    # platform yaws at well under the differential-drive rate r·(θ̇4 − θ̇1)/(2b).
    assert 1.5 < scale < 5.0


def test_tuning_rule_skips_saturated_runs_and_prefers_less_effort_when_tracking_ties() -> None:
    def point(kp: float, ki: float, rms: float, sat: int, torque: float) -> dict[str, Any]:
        return {
            "kp": kp,
            "ki": ki,
            "rms_position_error_m": rms,
            "saturated_ticks": sat,
            "rms_torque_nm": torque,
            "faults": [],
        }

    rows = [
        point(10.0, 100.0, 0.0200, 0, 6.0),
        point(10.0, 1000.0, 0.0124, 0, 7.1),
        point(20.0, 1000.0, 0.0123, 0, 6.6),
        point(20.0, 5000.0, 0.0122, 270, 8.3),  # the best RMS, but it chatters at the limit
        point(40.0, 1000.0, 0.0130, 0, 6.5),  # least effort, but 6 % worse tracking
    ]
    assert (choose_gains(rows)["kp"], choose_gains(rows)["ki"]) == (20.0, 1000.0)
    with pytest.raises(EvaluationError, match="every point faulted or saturated"):
        choose_gains([point(1.0, 1.0, 0.01, 5, 1.0)])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"sets": ["23"]}, r"sets: constraint set 23 is not usable: the factitious equations"),
        ({"sets": ["15"]}, r"sets: '15'"),
        ({"surfaces": ["mud"]}, r"surfaces: unknown value 'mud'"),
        ({"trajectories": ["spiral"]}, r"trajectories: unknown value 'spiral'"),
        ({"link": "can"}, r"link: unknown value 'can'"),
        ({"duration": -1.0}, r"duration: must be a number of seconds > 0"),
        ({"seed": -2}, r"seed: must be an integer >= 0"),
        ({"workers": 0}, r"workers: must be >= 1"),
        ({"ground": "wet"}, r"ground: unknown value 'wet'"),
        ({"controllers": ["pid"]}, r"controllers: unknown value 'pid'"),
        ({"controllers": ["slip_compensated"]}, r"controllers: slip_compensated needs sets"),
    ],
)
def test_bad_arguments_are_refused_naming_them(
    tmp_path: Path, kwargs: dict[str, Any], message: str
) -> None:
    with pytest.raises(EvaluationError, match=message):
        evaluate(None, tmp_path, **kwargs)


def test_cli_prints_one_error_line_on_a_bad_set(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["--out", str(tmp_path), "--sets", "23", "--link", "direct"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("ssmp evaluate: error: sets: constraint set 23 is not usable")
    assert "\n" not in err
