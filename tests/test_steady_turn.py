"""The steady-turn solver's scalar residual is the reduced model's law: the same residual to
rounding, and the same turn-limit table to the last digit as the matrix form it replaced."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from firmware_py.control.corner_lookahead import TABLE_SPEEDS
from firmware_py.model import GroundModel, PlatformParameters
from firmware_py.model.steady_turn import SteadyTurnModel, ground_from_surface

GROUNDS = {
    "default config (grass-like)": GroundModel(0.45, 0.0, 0.09, 0.0),
    "model default": GroundModel(),
    "grippy, rolling": GroundModel(0.8, 5.0, 0.02, 0.03),
    "ice surface": ground_from_surface(0.1, 5.0, 0.01),
    "grass surface": ground_from_surface(0.45, 5.0, 0.06),
    "viscous": GroundModel(0.3, 50.0, 0.2, 0.0),
}


class MatrixResidualModel(SteadyTurnModel):
    """The solver as it was: the residual nᵀ(C*η + D*(η)) from the model's numpy terms."""

    def _lateral_residual(self, eta1: float, eta2: float) -> Callable[[float], float]:
        eta = np.array((eta1, eta2, 0.0))

        def residual(eta3: float) -> float:
            eta[2] = eta3
            return float(self._null @ self._generalized_load(eta))

        return residual


def _params(ground: GroundModel) -> PlatformParameters:
    return PlatformParameters.paper().with_ground(ground)


@pytest.mark.parametrize("name", sorted(GROUNDS))
def test_the_scalar_residual_is_the_matrix_residual_to_rounding(name):
    params = _params(GROUNDS[name])
    fast, matrix = SteadyTurnModel(params), MatrixResidualModel(params)
    rng = np.random.default_rng(16)
    for eta1, eta2 in rng.uniform(-10.0, 10.0, (20, 2)):
        scalar, reference = fast._lateral_residual(eta1, eta2), matrix._lateral_residual(eta1, eta2)
        for eta3 in rng.uniform(-20.0, 20.0, 25):
            expected = reference(eta3)
            assert scalar(eta3) == pytest.approx(expected, rel=1e-12, abs=1e-9)


@pytest.mark.parametrize("name", sorted(GROUNDS))
def test_the_turn_limit_table_is_the_matrix_solvers_to_the_last_digit(name):
    params = _params(GROUNDS[name])
    fast, matrix = SteadyTurnModel(params), MatrixResidualModel(params)
    for direction in (1.0, -1.0):
        got = [fast.max_yaw_rate(v, direction) for v in TABLE_SPEEDS]
        assert got == [matrix.max_yaw_rate(v, direction) for v in TABLE_SPEEDS]
        assert all(0.0 < w < 5.0 for w in got)


def test_a_turn_solved_on_plain_floats_balances_the_reduced_model():
    params = _params(GROUNDS["grippy, rolling"])
    model = SteadyTurnModel(params)
    turn = model.turn(1.0, 0.2)
    r = params.wheel_radius
    eta = np.array([1.0 / r, turn.yaw_rate / r, -turn.lateral_velocity / r])
    balance = model.model.b_star @ np.array(turn.torque) - model._generalized_load(eta)
    assert np.abs(balance).max() < 1e-9
    assert turn.lateral_velocity != 0.0
