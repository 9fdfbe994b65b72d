"""Python source of the factitious-force law for one constraint set, generated from the model.

The general law (:class:`~firmware_py.control.factitious.FactitiousForceController` on
:class:`~firmware_py.model.reduced.ReducedModel`) multiplies small numpy matrices every tick; for
m = 3..7 auxiliary velocities numpy's per-call overhead is most of its cost.  Here the same
constant matrices, taken from a built general law (so the two can never disagree on them), are
written into straight-line scalar Python: every entry becomes a float literal (``repr`` round-trips
exactly), every exact zero entry drops its term, and the loops over rows and columns are
unrolled.  The operations keep the general law's grouping (``(r·η2)·(C₁ ηr) + D* − Kd·eη``, then
``Q*known η̇known + h``, …), so only the summation order inside a dot product can differ from
numpy's: results agree to a few ulp (the tests bound them at 1e-9 relative).

Source compiled once with :func:`compile` rather than closures over folded floats: a closure still
has to loop over its matrices (or index tuples) at run time, while generated source lets CPython
fold the constants into ``LOAD_CONST`` and skip the zero entries altogether — the saving this
module exists for.  The source is kept on the result (``LawCode.source``) for inspection.

Two functions are generated:

* ``auxiliary(nu)`` — η (rad/s) from the body quasi-velocities ν = (vx, vy, ω, θ̇1..θ̇4)
  (m/s, rad/s; body frame), a tuple of m floats;
* ``law(nu, x, y, phi, desired, extra_ref, beta, beta_rate, theta, lim1, lim4)`` — one tick
  of the kinematic law (Samson's, with the gains as literals; on the course φ + β when slip
  compensation is generated in) and the dynamic law: ``nu`` as above, ``x, y, phi`` the
  world-frame pose (m, rad), ``desired`` the trajectory sample, ``extra_ref`` ηx,r (m − 2
  floats), ``beta, beta_rate`` the sideslip β (rad) and β̇ (rad/s) fed forward, ``theta`` the
  ground estimate (θ_lat, c_rr) or None (the model's own D*), ``lim1, lim4`` the torque bounds
  (N·m, the motor limit already applied).  Returns ``(values, kinematic, clipped, regressor)``:
  ``values`` one flat tuple of floats laid out as :func:`value_layout` says, ``kinematic`` the
  :class:`~firmware_py.control.samson.UnicycleReference`, ``clipped`` a bool,
  ``regressor`` the columns (Y_lat, Y_roll) of D* = Y·θ (None when ``theta`` is None).
  One flat tuple lets the caller make all its output vectors from one numpy array.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from firmware_py.control.factitious import FactitiousForceController
from firmware_py.control.samson import SINC_SERIES_BELOW, SamsonGains, UnicycleReference
from firmware_py.model.reduced import N_KINEMATIC
from firmware_py.slot_constructor import slot_constructor
from firmware_py.trajectory.base import wrap_angle

Matrix = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class LawCode:
    """The compiled law of one constraint set and the source it was compiled from."""

    source: str
    auxiliary: Callable[[Sequence[float]], tuple[float, ...]]
    law: Callable[..., tuple[Any, ...]]


def value_layout(m: int) -> dict[str, slice]:
    """Where each vector sits in the flat ``values`` tuple of ``law`` for m auxiliary velocities:
    torque (τ1, τ4) and its unclipped value (N·m), the factitious inputs u_v, ηr (rad/s), η̇r
    (rad/s²), eη = η − ηr (rad/s), ηx,r one period later (rad/s) and η (rad/s)."""
    k = m - N_KINEMATIC
    sizes = (
        ("torque", 2),
        ("torque_unclipped", 2),
        ("factitious", k),
        ("eta_ref", m),
        ("eta_ref_dot", m),
        ("eta_error", m),
        ("next_extra", k),
        ("eta", m),
    )
    layout, start = {}, 0
    for name, size in sizes:
        layout[name] = slice(start, start + size)
        start += size
    return layout


def _literal(value: float) -> str:
    return repr(float(value))


def _dot(row: Sequence[float], names: Sequence[str]) -> str:
    """``c0*n0 + c1*n1 + …`` over the non-zero coefficients; ``0.0`` when all are zero."""
    terms = []
    for coefficient, name in zip(row, names, strict=True):
        c = float(coefficient)
        if c == 0.0:
            continue
        if c == 1.0:
            terms.append(name)
        elif c == -1.0:
            terms.append(f"(-{name})")
        else:
            terms.append(f"{_literal(c)} * {name}")
    return " + ".join(terms) if terms else "0.0"


def _names(prefix: str, count: int) -> list[str]:
    return [f"{prefix}{i}" for i in range(count)]


def _tuple(names: Sequence[str]) -> str:
    return "(" + ", ".join(names) + ("," if len(names) == 1 else "") + ")"


def _resistance_lines(dynamic: FactitiousForceController, with_regressor: bool) -> list[str]:
    """Lines that set ``d0..`` = D*(η) (and ``yl0.., yr0..``, the regressor, if asked)."""
    resistance = dynamic.model._reduced_resistance
    m = dynamic.model.m
    eta = _names("e", m)
    lateral, spin = resistance._lateral, resistance._spin
    inv_vs, c_v, r = resistance._inv_vs, float(resistance._c_v), resistance._r
    lines: list[str] = []
    if not with_regressor and not resistance._active:
        return [f"    d{j} = 0.0" for j in range(m)]
    has_lateral = (not with_regressor) or bool(resistance._mu_n.any() or c_v)
    has_rolling = with_regressor or resistance._has_rolling
    if has_lateral:
        for i in range(lateral.shape[0]):
            lines.append(f"    vl{i} = {_dot(lateral[i], eta)}")
            force = f"{_literal(resistance._mu_n[i])} * tanh(vl{i} * {_literal(inv_vs)})"
            if c_v != 0.0:
                force += f" + {_literal(c_v)} * vl{i}"
            lines.append(f"    fl{i} = {force}")
        forces = _names("fl", lateral.shape[0])
        lateral_t = resistance._lateral_t
        for j in range(m):
            lines.append(f"    yl{j} = {_dot(lateral_t[j], forces)}")
    else:
        lines += [f"    yl{j} = 0.0" for j in range(m)]
    if has_rolling:
        scale = resistance._load_arm if with_regressor else resistance._rolling
        for i in range(spin.shape[0]):
            lines.append(f"    sp{i} = {_dot(spin[i], eta)}")
            lines.append(f"    fr{i} = {_literal(scale[i])} * tanh({_literal(r * inv_vs)} * sp{i})")
        spins = _names("fr", spin.shape[0])
        for j in range(m):
            lines.append(f"    yr{j} = {_dot(resistance._spin_t[j], spins)}")
    if with_regressor:
        # D* = Y·θ with Y = [yl | yr] (numpy's regressor @ theta: yl·θ0 + yr·θ1).
        lines += [f"    d{j} = yl{j} * th0 + yr{j} * th1" for j in range(m)]
    elif has_rolling:
        lines += [f"    d{j} = yl{j} + yr{j}" for j in range(m)]
    else:
        lines += [f"    d{j} = yl{j}" for j in range(m)]
    return lines


def _tracking_error_lines(heading: str, out: str) -> list[str]:
    """(ex, ey, eφ) of :func:`~firmware_py.control.samson.tracking_errors` for the heading
    variable ``heading``, into ``{out}ex, {out}ey, {out}ephi`` (the same expressions)."""
    return [
        f"    c = cos({heading})",
        f"    s = sin({heading})",
        "    dx, dy = desired.x - x, desired.y - y",
        f"    {out}ex = c * dx + s * dy",
        f"    {out}ey = -s * dx + c * dy",
        f"    {out}ephi = wrap_angle(desired.phi - {heading})",
    ]


def _kinematic_lines(gains: SamsonGains, slip_compensation: bool) -> list[str]:
    """Samson's law (:func:`~firmware_py.control.samson.samson_law`, or its slip-compensated form
    on the course ψ = φ + β) with the gains as literals, written as the same expressions in the
    same order, so the floats are those of the general law.  Sets ``kv, kw, kv_dot, kw_dot,
    kex, key, kephi`` (m/s, rad/s, m/s², rad/s², m, m, rad)."""
    k1, k2, k3 = (_literal(g) for g in (gains.k1, gains.k2, gains.k3))
    lines: list[str] = []
    if slip_compensation:
        lines += [
            "    cb, sb = cos(beta), sin(beta)",
            "    heading = phi + beta",
            "    tvx = nu0 * cb + nu1 * sb",
            "    tvy = -nu0 * sb + nu1 * cb",
            "    tw = nu2 + beta_rate",
        ]
        lines += _tracking_error_lines("heading", "")
    else:
        lines += ["    tvx, tvy, tw = nu0, nu1, nu2"]
        lines += _tracking_error_lines("phi", "")
    lines += [
        "    vd, wd = desired.v, desired.omega",
        "    vd_dot = desired.v_dot",
        "    ce, se = cos(ephi), sin(ephi)",
        # sinc(eφ) and its derivative as samson.sinc / sinc_derivative (same branch at 1e-4)
        f"    if abs(ephi) < {_literal(SINC_SERIES_BELOW)}:",
        "        sc = 1.0 - ephi * ephi / 6.0",
        "        scd = -ephi / 3.0",
        "    else:",
        "        sc = se / ephi",
        "        scd = (ephi * ce - se) / (ephi * ephi)",
        f"    kv = vd * ce + {k1} * ex",
        f"    kw = wd + {k2} * ephi + {k3} * vd * ey * sc",
        "    ex_dot = tw * ey - tvx + vd * ce",
        "    ey_dot = -tw * ex - tvy + vd * se",
        "    ephi_dot = wd - tw",
        f"    kv_dot = vd_dot * ce - vd * se * ephi_dot + {k1} * ex_dot",
        f"    kw_dot = (desired.omega_dot + {k2} * ephi_dot + {k3}",
        "        * (vd_dot * ey * sc + vd * ey_dot * sc + vd * ey * scd * ephi_dot))",
    ]
    if slip_compensation:
        lines += ["    kv, kw, kv_dot = kv * cb, kw - beta_rate, kv_dot * cb"]
        lines += _tracking_error_lines("phi", "k")
    else:
        lines += ["    kex, key, kephi = ex, ey, ephi"]
    return lines


def law_source(
    dynamic: FactitiousForceController,
    gains: SamsonGains,
    slip_compensation: bool,
    with_ground_estimate: bool,
) -> str:
    """The source of ``auxiliary`` and ``law`` for the general law ``dynamic`` (see module doc).

    ``gains``, ``slip_compensation``: the kinematic law's; ``with_ground_estimate``: D* = Y(η)·θ
    with θ passed in (online ground estimation), instead of the model's own D*(η).
    """
    model = dynamic.model
    m = model.m
    k = m - N_KINEMATIC
    nu = _names("nu", 7)
    eta = _names("e", m)
    ref = ["vr", "wr", *_names("x", k)]
    err = _names("er", m)
    r = _literal(dynamic._r)
    etas = [_dot(row, nu) for row in model._eta_from_body]
    lines = [
        "def auxiliary(nu):",
        f"    {', '.join(nu)} = nu",
        "    return " + _tuple(etas),
        "",
        "",
        "def law(nu, x, y, phi, desired, extra_ref, beta, beta_rate, theta, lim1, lim4):",
        f"    {', '.join(nu)} = nu",
        *(f"    {eta[i]} = {etas[i]}" for i in range(m)),
        f"    {', '.join(_names('x', k))}, = extra_ref",
    ]
    lines += _kinematic_lines(gains, slip_compensation)
    lines += [
        f"    vr, wr = kv / {r}, kw / {r}",
        f"    vr_dot, wr_dot = kv_dot / {r}, kw_dot / {r}",
    ]
    if with_ground_estimate:
        lines.append("    th0, th1 = theta")
    lines += [f"    {err[i]} = {eta[i]} - {ref[i]}" for i in range(m)]
    lines += _resistance_lines(dynamic, with_ground_estimate)
    lines.append(f"    w = {_literal(dynamic._r)} * e1")
    kd = dynamic.kd
    for i in range(m):
        coriolis = _dot(model.c_unit[i], ref)
        lines.append(f"    hr{i} = w * ({coriolis}) + d{i} - {_literal(kd[i])} * {err[i]}")
    for i in range(m):
        known = _dot(dynamic._q_known[i], ["vr_dot", "wr_dot"])
        lines.append(f"    hk{i} = {known} + hr{i}")
    hk = _names("hk", m)
    xd = _names("xd", k)
    for j in range(k):
        lines.append(f"    xd{j} = {_dot(dynamic._solve_extra[j], hk)}")
    for i in range(m):
        lines.append(f"    g{i} = hk{i} + {_dot(dynamic._q_extra[i], xd)}")
    g = _names("g", m)
    for i in range(m):
        lines.append(f"    u{i} = {_dot(dynamic._b_inv[i], g)}")
    lines += [
        "    c1 = min(lim1, max(-lim1, u0))",
        "    c4 = min(lim4, max(-lim4, u1))",
        "    clipped = (c1 != u0) or (c4 != u1)",
    ]
    if dynamic.clip_feedback:
        # η̇r,eff = Q*⁻¹ (B* τc − h_rest): only its extra rows are used.
        hr = _names("hr", m)
        lines.append("    if clipped:")
        for j in range(k):
            row = N_KINEMATIC + j
            applied = _dot(dynamic._q_inv_b[row], ["c1", "c4"])
            rest = _dot(dynamic._q_inv[row], hr)
            lines.append(f"        xd{j} = ({applied}) - ({rest})")
    for j in range(k):
        lines.append(f"    n{j} = x{j} + ({_dot(dynamic._step_matrix[j], xd)})")
    regressor = "None"
    if with_ground_estimate:
        regressor = f"({_tuple(_names('yl', m))}, {_tuple(_names('yr', m))})"
    values = [
        "c1",
        "c4",
        "u0",
        "u1",
        *_names("u", m)[N_KINEMATIC:],
        *ref,
        "vr_dot",
        "wr_dot",
        *xd,
        *err,
        *_names("n", k),
        *eta,
    ]
    kinematic = "_kinematic(kv, kw, kv_dot, kw_dot, kex, key, kephi)"
    lines.append(f"    return {_tuple(values)}, {kinematic}, clipped, {regressor}")
    return "\n".join(lines) + "\n"


def compile_law(
    dynamic: FactitiousForceController,
    gains: SamsonGains,
    slip_compensation: bool,
    with_ground_estimate: bool,
) -> LawCode:
    """Generate and compile the law of ``dynamic`` (see :func:`law_source`)."""
    source = law_source(dynamic, gains, slip_compensation, with_ground_estimate)
    label = dynamic.model.constraint_set.label
    namespace: dict[str, Any] = {
        "cos": math.cos,
        "sin": math.sin,
        "tanh": math.tanh,
        "abs": abs,
        "_kinematic": slot_constructor(UnicycleReference),
        "wrap_angle": wrap_angle,
    }
    exec(compile(source, f"<factitious law, set {label}>", "exec"), namespace)
    return LawCode(source, namespace["auxiliary"], namespace["law"])
