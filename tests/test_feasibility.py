"""The feasibility verdict is computed from the model, not looked up."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings

from firmware_py.model import (
    ConstraintSet,
    InfeasibleConstraintSet,
    PlatformParameters,
    analyse,
    feasibility_table,
    require_feasible,
)
from firmware_py.model.feasibility import factitious_jacobian, left_null_space
from firmware_py.model.reduced import ReducedModel
from tests.strategies import platforms


def test_paper_set_23_is_refused_with_both_reasons():
    p = PlatformParameters.paper()
    verdict = analyse(p, ConstraintSet.parse("23"))
    assert not verdict.solvable
    assert verdict.equation_rank == 1 and verdict.factitious_count == 3  # E9
    assert not verdict.chassis_actuated
    with pytest.raises(InfeasibleConstraintSet, match=r"23 is not usable.*rank 1 of 3.*unactuated"):
        require_feasible(p, ConstraintSet.parse("23"))


@pytest.mark.parametrize("label", ["1234", "124", "134", "14"])
def test_paper_sets_other_than_23_are_solvable(label):
    assert analyse(PlatformParameters.paper(), ConstraintSet.parse(label)).solvable


@settings(max_examples=25, deadline=None)
@given(platforms())
def test_solvable_exactly_when_both_driven_wheels_are_constrained(params):
    """The physical reading of the table (a derived fact, not the implementation)."""
    for verdict in feasibility_table(params):
        assert verdict.solvable == ({"1", "4"} <= set(verdict.label)), verdict


def test_verdict_does_not_depend_on_the_factitious_columns():
    """u_v = 0 ⟺ N h = 0 with N the left null space of B*: the rank test agrees with W_v."""
    p = PlatformParameters.paper()
    for verdict in feasibility_table(p):
        model = ReducedModel(p, ConstraintSet.parse(verdict.label))
        n = left_null_space(model.b_star)
        rank_n = np.linalg.matrix_rank(n @ model.q_star[:, 2:], tol=1e-9)
        rank_w = np.linalg.matrix_rank(factitious_jacobian(model), tol=1e-9)
        assert rank_n == rank_w == verdict.equation_rank
