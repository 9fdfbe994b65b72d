"""Hypothesis strategies shared by the model and controller tests."""

from __future__ import annotations

from hypothesis import strategies as st

from firmware_py.model.constraint_set import all_constraint_sets
from firmware_py.model.parameters import GroundModel, PlatformParameters

CONSTRAINT_SETS = [s.label for s in all_constraint_sets()]


@st.composite
def platforms(draw: st.DrawFn) -> PlatformParameters:
    """Random but physical platforms (positive masses, CoM over the wheel base)."""
    mc = draw(st.floats(5.0, 200.0))
    mw = draw(st.floats(0.2, 10.0))
    a = draw(st.floats(0.2, 2.0))
    b = draw(st.floats(0.1, 1.0))
    r = draw(st.floats(0.05, 0.5))
    dx = draw(st.floats(-0.45, 0.45)) * a
    dy = draw(st.floats(-0.9, 0.9)) * b
    icw = mc * (dx * dx + dy * dy) + draw(st.floats(0.05, 3.0)) * mc * (a * a + b * b) / 12.0
    ground = GroundModel(
        lateral_friction_coefficient=draw(st.floats(0.0, 1.0)),
        lateral_viscous=draw(st.floats(0.0, 500.0)),
        smoothing_velocity=draw(st.floats(0.01, 0.5)),
        rolling_resistance=draw(st.floats(0.0, 0.05)),
    )
    return PlatformParameters(
        chassis_mass=mc,
        wheel_mass=mw,
        axle_distance=a,
        half_width=b,
        wheel_radius=r,
        wheel_inertia=0.5 * mw * r * r * draw(st.floats(0.5, 2.0)),
        yaw_inertia=icw,
        com_offset=(dx, dy),
        wheel_x=(a / 2, -a / 2, -a / 2, a / 2),
        torque_limit=50.0,
        ground=ground,
    )


finite = st.floats(-3.0, 3.0, allow_nan=False)
