"""docs/commands.md: generated frame layouts, correct cansend bytes, every config key named."""

from __future__ import annotations

import re
from pathlib import Path

import can

from firmware_py.config import SCHEMA
from firmware_py.trajectory import CommandLimits
from hal.codec import Codec
from hal.dbc_markdown import frame_section
from hal.frames import default_catalog

DOC = Path(__file__).resolve().parents[1] / "docs" / "commands.md"


def test_frame_layouts_are_the_generated_ones() -> None:
    doc = DOC.read_text(encoding="utf-8")
    frames = {f.name: f for f in default_catalog().frames}
    for name in ("MotionCommand", "OdometryPose", "OdometryTwist"):
        assert frame_section(frames[name]) in doc, f"regenerate: python -m hal.dbc_markdown {name}"


def test_every_frame_example_decodes_to_what_the_doc_says() -> None:
    doc = DOC.read_text(encoding="utf-8")
    examples = re.findall(r"\b(0[0-9A-F]{2}|1[0-9A-F]{2})#([0-9A-F]{16})\b", doc)
    assert len(examples) == 5
    decoded = {}
    for can_id, data in examples:
        codec = Codec.default()  # each example on its own: its counter is accepted as the first
        frame = codec.decode(
            can.Message(
                arbitration_id=int(can_id, 16), data=bytes.fromhex(data), is_extended_id=False
            )
        )
        assert frame is not None, f"{can_id}#{data} fails the E2E/range checks"
        decoded.setdefault(frame.name, []).append(frame.signals)
    first, second, stop = decoded["MotionCommand"]
    assert (first["Mode"], first["LinearVelocity"], first["YawRate"]) == (1, 0.5, 0.2)
    assert (first["AliveCounter"], second["AliveCounter"], stop["AliveCounter"]) == (0, 1, 2)
    assert (stop["Mode"], stop["LinearVelocity"]) == (0, 0.0)
    pose, twist = decoded["OdometryPose"][0], decoded["OdometryTwist"][0]
    assert (pose["PositionX"], pose["PositionY"], pose["SlipEstimate"]) == (1.234, -0.5, 0.02)
    assert (twist["State"], twist["VelocityX"], twist["YawRate"]) == (2, 0.5, 0.2)


def test_every_new_config_key_is_documented() -> None:
    doc = DOC.read_text(encoding="utf-8")
    for key in SCHEMA["runtime"]["mission"]:
        assert f"`{key}`" in doc or f"runtime.mission.{key}" in doc, key
    assert "runtime.odometry.period_s" in doc
    for field in CommandLimits.__dataclass_fields__:
        assert f"`{field}`" in doc, field
