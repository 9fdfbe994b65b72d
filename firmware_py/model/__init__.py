"""The SSMP model: generalized coordinates, auxiliary velocities, ground resistance, feasibility."""

from firmware_py.model.constraint_set import (
    PAPER_SETS,
    ConstraintSet,
    ConstraintSetError,
    all_constraint_sets,
)
from firmware_py.model.feasibility import (
    Feasibility,
    InfeasibleConstraintSet,
    analyse,
    feasibility_table,
    require_feasible,
)
from firmware_py.model.ground import GroundResistance
from firmware_py.model.parameters import GroundModel, PlatformParameters
from firmware_py.model.reduced import ReducedModel

__all__ = [
    "PAPER_SETS",
    "ConstraintSet",
    "ConstraintSetError",
    "Feasibility",
    "GroundModel",
    "GroundResistance",
    "InfeasibleConstraintSet",
    "PlatformParameters",
    "ReducedModel",
    "all_constraint_sets",
    "analyse",
    "feasibility_table",
    "require_feasible",
]
