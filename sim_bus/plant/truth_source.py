"""Source lines shared by the generated ``truth_at`` functions of the ideal and the physical
plant (:mod:`sim_bus.plant.ideal_scalar`, :mod:`sim_bus.plant.physical_scalar`): the
``PlantTruth`` built into its instance dict, pose, twist and wheel states first."""

from __future__ import annotations

from collections.abc import Mapping, Sequence


def truth_lines(
    vx: str, vy: str, om: str, rates: Sequence[str], rest: Mapping[str, str]
) -> list[str]:
    """The lines that build and return ``truth``: time, pose (``s0``..``s2``, world frame), the
    body-frame twist ``vx``/``vy``/``om`` (names of the generated locals, m/s and rad/s), the
    wheel angles (``s3``..``s6``, rad) and ``rates`` (rad/s), then every field of ``rest``
    (field name -> Python expression), in that order."""
    fields = {
        "time": "time",
        "x": "s0",
        "y": "s1",
        "phi": "s2",
        "vx": vx,
        "vy": vy,
        "omega": om,
        "wheel_angle": "(s3, s4, s5, s6)",
        "wheel_rate": f"({', '.join(rates)})",
        **rest,
    }
    return [
        "    truth = _new(_PlantTruth)",
        "    truth.__dict__.update({",
        *(f"        {name!r}: {expression}," for name, expression in fields.items()),
        "    })",
        "    return truth",
    ]
