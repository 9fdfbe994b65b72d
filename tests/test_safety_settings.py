"""The safety block of the config: defaults, derived values, one-line errors naming the key."""

from __future__ import annotations

import dataclasses

import pytest
import yaml

from firmware_py.config import ConfigError, load_settings
from firmware_py.runtime.safety_settings import (
    SafetySettingsError,
    estop_timeout_from_dbc,
    fault_reset_sequence,
    receive_budget,
    supervisor_limits,
    torque_ramps,
)
from hal.codec import Codec

ESTOP = Codec.default().frame("EStop")


def _load(tmp_path, text: str):
    path = tmp_path / "c.yaml"
    path.write_text(text, encoding="utf-8")
    return load_settings(path)


def test_the_estop_timeout_comes_from_the_dbc_comment_and_cycle():
    assert "for 3 cycles" in ESTOP.comment and ESTOP.cycle_time_ms == 100
    assert estop_timeout_from_dbc(ESTOP) == pytest.approx(0.3)


def test_a_dbc_without_the_sentence_asks_for_the_key():
    with pytest.raises(SafetySettingsError, match=r"set safety\.estop_timeout_s"):
        estop_timeout_from_dbc(dataclasses.replace(ESTOP, comment="Emergency stop state."))


def test_defaults_derive_from_the_dbc_the_drives_and_the_bus():
    cfg = load_settings()
    limits = supervisor_limits(cfg, ESTOP)
    assert limits.estop_timeout_s == pytest.approx(0.3)
    assert limits.loop_stall_s == cfg.drivers.command_timeout_s
    budget = receive_budget(cfg)
    assert budget.max_frames == 43  # 500 Hz on 1 Mbit/s
    assert budget.max_time_s == pytest.approx(0.0005)
    assert fault_reset_sequence(cfg).timeout_s == 1.0
    left, right = torque_ramps(cfg)
    assert left is not right and left.full_nm == cfg.platform.torque_limit


def test_configured_values_win(tmp_path):
    cfg = _load(
        tmp_path,
        yaml.safe_dump(
            {"safety": {"estop_timeout_s": 0.5, "loop_stall_s": 0.05, "receive_max_frames": 9}}
        ),
    )
    limits = supervisor_limits(cfg, ESTOP)
    assert (limits.estop_timeout_s, limits.loop_stall_s) == (0.5, 0.05)
    assert receive_budget(cfg).max_frames == 9


@pytest.mark.parametrize(
    ("safety", "words"),
    [
        ({"flood_ticks": 0}, "safety.flood_ticks"),
        ({"torque_tolerance_nm": -1.0}, "safety.torque_tolerance_nm"),
        ({"fault_reset_timeout_s": 0.01}, "safety.fault_reset_timeout_s"),
        ({"receive_max_time_s": 0.01}, "safety.receive_max_time_s"),
        ({"loop_stall_s": 0.001}, "safety.loop_stall_s"),
        ({"bogus": 1}, "safety.bogus"),
    ],
)
def test_bad_values_are_one_line_naming_the_key(tmp_path, safety, words):
    with pytest.raises(ConfigError) as caught:
        _load(tmp_path, yaml.safe_dump({"safety": safety}))
    message = str(caught.value)
    assert words in message and "\n" not in message
