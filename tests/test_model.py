"""Properties of the reduced SSMP model for general constraint sets (hypothesis)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_py.model import generalized as gen
from firmware_py.model.constraint_set import ConstraintSet, ConstraintSetError
from firmware_py.model.parameters import PlatformParameters
from firmware_py.model.reduced import ReducedModel
from tests.strategies import CONSTRAINT_SETS, finite, platforms

SETTINGS = settings(max_examples=60, deadline=None)


def _state(model: ReducedModel, phi: float, eta: list[float]) -> tuple[np.ndarray, np.ndarray]:
    q = np.array([0.3, -1.2, phi, 0.1, 0.2, 0.3, 0.4])
    qdot = gen.velocity_basis(model.params, model.constraint_set, q) @ np.asarray(eta)
    return q, qdot


@SETTINGS
@given(platforms(), st.sampled_from(CONSTRAINT_SETS))
def test_inertia_matrix_is_symmetric_positive_definite(params, label):
    model = ReducedModel(params, ConstraintSet.parse(label))
    q = model.q_star
    assert np.allclose(q, q.T, atol=1e-12 * np.abs(q).max())
    assert np.linalg.eigvalsh(q).min() > 0.0


@SETTINGS
@given(platforms(), st.sampled_from(CONSTRAINT_SETS), st.floats(-np.pi, np.pi), st.data())
def test_reduced_matrices_match_gt_q_g_at_any_heading(params, label, phi, data):
    """Q* = GᵀQG and C* = Gᵀ(QĠ + CG) evaluated at an arbitrary state equal the model's."""
    s = ConstraintSet.parse(label)
    model = ReducedModel(params, s)
    eta = data.draw(st.lists(finite, min_size=s.dof, max_size=s.dof))
    q, qdot = _state(model, phi, eta)
    g = gen.velocity_basis(params, s, q)
    gdot = gen.velocity_basis_dphi(params, s, q) * qdot[gen.PHI]
    q_star = g.T @ gen.mass_matrix(params, q) @ g
    c_star = g.T @ (gen.mass_matrix(params, q) @ gdot + gen.coriolis_matrix(params, q, qdot) @ g)
    scale = max(1.0, np.abs(q_star).max())
    assert np.allclose(q_star, model.q_star, atol=1e-10 * scale)
    assert np.allclose(c_star, model.coriolis(np.asarray(eta)), atol=1e-10 * scale * 10)


@SETTINGS
@given(platforms(), st.sampled_from(CONSTRAINT_SETS), st.floats(-np.pi, np.pi), st.data())
def test_qstar_dot_minus_two_cstar_is_skew(params, label, phi, data):
    """d/dt Q* − 2C* is skew along any motion (Q̇* by central differences of GᵀQG)."""
    s = ConstraintSet.parse(label)
    model = ReducedModel(params, s)
    eta = np.asarray(data.draw(st.lists(finite, min_size=s.dof, max_size=s.dof)))
    q, qdot = _state(model, phi, list(eta))
    h = 1e-6

    def q_star_at(qq: np.ndarray) -> np.ndarray:
        g = gen.velocity_basis(params, s, qq)
        return g.T @ gen.mass_matrix(params, qq) @ g

    q_star_dot = (q_star_at(q + h * qdot) - q_star_at(q - h * qdot)) / (2 * h)
    n = q_star_dot - 2.0 * model.coriolis(eta)
    scale = max(1.0, np.abs(model.q_star).max() * max(1.0, np.abs(eta).max()))
    assert np.allclose(n, -n.T, atol=1e-6 * scale)


@SETTINGS
@given(platforms(), st.sampled_from(CONSTRAINT_SETS))
def test_extended_input_matrix_is_invertible(params, label):
    model = ReducedModel(params, ConstraintSet.parse(label))
    assert model.b_star_e.shape == (model.m, model.m)
    assert np.linalg.cond(model.b_star_e) < 1e8
    assert np.allclose(model.b_star_e[:, :2], model.b_star)


@SETTINGS
@given(platforms(), st.sampled_from(CONSTRAINT_SETS), st.floats(-np.pi, np.pi), st.data())
def test_reduced_model_equals_full_constrained_model(params, label, phi, data):
    """η̇ of eq. (4) mapped back (q̈ = Gη̇ + Ġη) equals the KKT solution of eq. (2)."""
    s = ConstraintSet.parse(label)
    model = ReducedModel(params, s)
    eta = np.asarray(data.draw(st.lists(finite, min_size=s.dof, max_size=s.dof)))
    u = np.asarray(data.draw(st.lists(st.floats(-40, 40), min_size=2, max_size=2)))
    q, qdot = _state(model, phi, list(eta))
    qddot_full, _ = gen.constrained_acceleration(params, s, model.ground, q, qdot, u)
    eta_dot = model.acceleration(eta, u)
    g = gen.velocity_basis(params, s, q)
    gdot = gen.velocity_basis_dphi(params, s, q) * qdot[gen.PHI]
    qddot_reduced = g @ eta_dot + gdot @ eta
    scale = max(1.0, np.abs(qddot_full).max())
    assert np.allclose(qddot_reduced, qddot_full, atol=1e-8 * scale)
    assert np.allclose(gen.constraint_matrix(params, s, q) @ qdot, 0.0, atol=1e-12)


@SETTINGS
@given(platforms(), st.sampled_from(CONSTRAINT_SETS), st.data())
def test_ground_resistance_only_dissipates(params, label, data):
    s = ConstraintSet.parse(label)
    model = ReducedModel(params, s)
    eta = np.asarray(data.draw(st.lists(finite, min_size=s.dof, max_size=s.dof)))
    assert float(model.resistance(eta) @ eta) >= -1e-12


def test_auxiliary_velocity_inverts_g():
    params = PlatformParameters.paper()
    for label in CONSTRAINT_SETS:
        s = ConstraintSet.parse(label)
        model = ReducedModel(params, s)
        eta = np.linspace(0.3, -0.7, s.dof)
        q = np.array([1.0, 2.0, 0.7, 0, 0, 0, 0])
        qdot = gen.velocity_basis(params, s, q) @ eta
        assert np.allclose(model.auxiliary_velocity(q, qdot), eta)


def test_paper_matrices_after_errata():
    """E1–E3: Q*11 = 4Iw + mc r² (no cos φ), and the printed entries match d = (a/4, −b/4)."""
    p = PlatformParameters.paper()
    mc, r, a, b, iw = p.chassis_mass, p.wheel_radius, p.axle_distance, p.half_width, p.wheel_inertia
    for label in ("1234", "124", "134"):
        q = ReducedModel(p, ConstraintSet.parse(label)).q_star
        assert q[0, 0] == pytest.approx(4 * iw + mc * r**2)
        # −¼ mc r² (α cos φ − β sin φ), α = a sin φ − b cos φ, β = a cos φ + b sin φ → ¼ mc r² b
        assert q[0, 1] == pytest.approx(0.25 * mc * r**2 * b)
        # −¼ mc r² (β cos φ + α sin φ) = −¼ mc r² a
        assert q[1, 2] == pytest.approx(-0.25 * mc * r**2 * a)
        assert q[1, 1] == pytest.approx(4 * b**2 * iw + p.yaw_inertia * r**2)
        assert q[2, 2] == pytest.approx(mc * r**2)
    c1 = ReducedModel(p, ConstraintSet.parse("1234")).c_unit / (mc * r**2)
    dx, dy = p.com_offset
    assert np.allclose(c1, [[0, -dx, 1], [dx, 0, -dy], [-1, dy, 0]])
    q124 = ReducedModel(p, ConstraintSet.parse("124")).q_star
    assert q124[1, 3] == pytest.approx(b * iw)  # wheel 3 is on the right: +b Iw
    q134 = ReducedModel(p, ConstraintSet.parse("134")).q_star
    assert q134[1, 3] == pytest.approx(-b * iw)  # wheel 2 is on the left: −b Iw


def test_paper_extended_input_matrices():
    """E8: the section-6 B*e are Gᵀ[B | Bv]."""
    p = PlatformParameters.paper()
    b, r = p.half_width, p.wheel_radius
    expected = {
        "1234": [[1, 1, 0], [-b, b, 0], [0, 0, r]],
        "124": [[1, 1, 0, 1], [-b, b, 0, b], [0, 0, r, 0], [0, 0, 0, 1]],
        "134": [[1, 1, 0, 1], [-b, b, 0, -b], [0, 0, r, 0], [0, 0, 0, 1]],
    }
    for label, matrix in expected.items():
        assert np.allclose(ReducedModel(p, ConstraintSet.parse(label)).b_star_e, matrix)


@pytest.mark.parametrize("text", ["", "5", "1x", "11", "0"])
def test_bad_constraint_sets_are_refused(text):
    with pytest.raises(ConstraintSetError):
        ConstraintSet.parse(text)
