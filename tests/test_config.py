"""Configuration: every bad input is one clear line naming the key; defaults resolve."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from firmware_py.config import (
    DEFAULT_CONFIG,
    ConfigError,
    platform_parameters,
    reference_markdown,
)
from firmware_py.model import PlatformParameters
from ssmp_tools.settings import load_config

REPO = Path(__file__).resolve().parents[1]


def _write(tmp_path: Path, data: dict, name: str = "c.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


def test_default_config_resolves_to_the_paper_platform():
    cfg = load_config(DEFAULT_CONFIG)
    paper = PlatformParameters.paper()
    params = platform_parameters(cfg)
    assert params.wheel_inertia == pytest.approx(paper.wheel_inertia)
    assert params.yaw_inertia == pytest.approx(paper.yaw_inertia)
    assert params.com_offset == pytest.approx(paper.com_offset)
    assert cfg["controller"]["constraint_set"] == "1234"


@pytest.mark.parametrize(
    ("data", "pattern"),
    [
        ({"platform": {"chassis_mas": 30}}, r"platform\.chassis_mas: unknown key"),
        ({"bogus": {}}, r"bogus: unknown section"),
        ({"platform": {"chassis_mass": "heavy"}}, r"platform\.chassis_mass: must be a number"),
        ({"platform": {"chassis_mass": -3}}, r"platform\.chassis_mass: must be > 0, got -3"),
        ({"platform": {"wheel_radius": 0}}, r"platform\.wheel_radius: must be > 0"),
        ({"controller": {"constraint_set": ""}}, r"controller\.constraint_set: .*empty"),
        ({"controller": {"constraint_set": "23"}}, r"controller\.constraint_set: .*23.*not usable"),
        ({"controller": {"constraint_set": "125"}}, r"controller\.constraint_set: .*wheel 5"),
        ({"controller": {"rate_hz": 0}}, r"controller\.rate_hz: must be > 0"),
        ({"controller": {"rate_hz": -500}}, r"controller\.rate_hz: must be > 0"),
        ({"controller": {"kd": [20]}}, r"controller\.kd: must have 2 numbers"),
        ({"controller": {"kd": [20, -1]}}, r"controller\.kd: gains must be > 0"),
        (
            {"controller": {"slip_compensation": "yes"}},
            r"controller\.slip_compensation: must be true",
        ),
        ({"controller": {"k1": True}}, r"controller\.k1: must be a number"),
        ({"platform": {"com_offset": [5.0, 0.0]}}, r"platform\.com_offset: .*over the wheel base"),
        ({"platform": {"yaw_inertia": 0.1}}, r"platform\.yaw_inertia: .*centre of mass"),
        ({"sim": {"plant": "quantum"}}, r"sim\.plant: must be one of ideal"),
        ({"sim": {"surface": {"mu": 1}}}, r"sim\.surface\.mu: unknown key"),
        ({"sim": {"max_step_s": 0.01}}, r"sim\.max_step_s: .*longer than the control period"),
        ({"trajectory": {"circle": {"radius": -1}}}, r"trajectory\.circle\.radius"),
        ({"trajectory": {"kind": "spiral"}}, r"trajectory\.kind: must be one of"),
        ({"drivers": {"protocol": "can-fd-magic"}}, r"drivers\.protocol: must be one of"),
        ({"runtime": {"anything": 1}}, r"runtime\.anything: unknown key"),
    ],
)
def test_bad_config_is_one_line_naming_the_key(tmp_path, data, pattern):
    path = _write(tmp_path, data)
    with pytest.raises(ConfigError, match=pattern) as info:
        load_config(path)
    message = str(info.value)
    assert "\n" not in message
    assert str(path) in message


def test_extends_overrides_only_what_differs(tmp_path):
    child = _write(tmp_path, {"extends": str(DEFAULT_CONFIG), "controller": {"constraint_set": 14}})
    cfg = load_config(child)
    assert cfg["controller"]["constraint_set"] == "14"
    assert cfg["trajectory"]["kind"] == "circle"  # inherited


def test_extends_loop_and_missing_file_are_clear(tmp_path):
    a = tmp_path / "a.yaml"
    a.write_text("extends: a.yaml\n", encoding="utf-8")
    with pytest.raises(ConfigError, match="loops back"):
        load_config(a)
    with pytest.raises(ConfigError, match="no such config file"):
        load_config(tmp_path / "missing.yaml")


def test_yaml_syntax_error_names_the_line(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("platform:\n  chassis_mass: [1, 2\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"bad\.yaml: line \d+"):
        load_config(bad)


def test_relative_trajectory_file_resolves_against_the_config(tmp_path):
    (tmp_path / "lap.csv").write_text("t,x,y\n0,0,0\n10,10,1\n20,20,0\n", encoding="utf-8")
    path = _write(tmp_path, {"trajectory": {"kind": "file", "file": "lap.csv"}})
    cfg = load_config(path)
    assert Path(cfg["trajectory"]["file"]) == (tmp_path / "lap.csv").resolve()


def test_configuration_doc_lists_every_key():
    doc = (REPO / "docs" / "configuration.md").read_text(encoding="utf-8")
    assert reference_markdown() in doc, "docs/configuration.md is out of date: regenerate the table"
