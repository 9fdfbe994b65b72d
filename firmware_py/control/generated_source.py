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
module exists for.  :func:`~firmware_py.control.generated_tick.compile_controller` compiles it
together with the step around it and keeps the source (``ControllerCode.source``).

Two pieces are generated:

* ``auxiliary(nu)`` (:func:`auxiliary_source`) — η (rad/s) from the body quasi-velocities
  ν = (vx, vy, ω, θ̇1..θ̇4) (m/s, rad/s; body frame), a tuple of m floats;
* the law (:func:`law_lines`) — lines of one tick of the kinematic law (Samson's, with the gains
  as literals; on the course φ + β when slip compensation is generated in) and the dynamic law,
  written into the body of ``step`` (no call, no tuple of results built only to be unpacked
  again).  They read the locals ``nu0..nu6`` (ν), ``x, y, phi`` (the world-frame pose, m, rad),
  ``desired`` (the trajectory sample), ``x0..`` (ηx,r, m − 2 floats), ``beta, beta_rate`` (the
  sideslip β, rad, and β̇, rad/s, fed forward), ``th0, th1`` (the ground estimate, when the
  estimator is generated in; else the model's own D*), ``lim1, lim4`` (the torque bounds, N·m,
  the motor limit already applied) and ``b1, b4`` (the traction limiter's bounds, N·m; read only
  when the limiter is generated in).  With the limiter, a torque asked above its bound takes the
  general controller's second solve: the same ue (nothing before the clip depends on the bounds,
  so the general law's second solve recomputes the same floats), clipped by the
  direction-keeping bounds.  They set the locals :func:`law_names` lists (the output's vectors
  entry by entry), the kinematic law's :func:`kinematic_inputs` (see
  :func:`_kinematic_lines`), ``clipped`` (bool), ``limited`` (the traction bound took the
  second solve) and, with the ground estimator, ``nt0, nt1`` (θ̂ one period later).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from firmware_py.control.factitious import FactitiousForceController
from firmware_py.control.generated_traction import direction_keeping_lines, larger, smaller
from firmware_py.control.ground_estimation import GroundEstimator
from firmware_py.control.samson import SINC_SERIES_BELOW, SamsonGains
from firmware_py.control.traction import TractionLimiter
from firmware_py.model.reduced import N_KINEMATIC
from firmware_py.trajectory.base import TWO_PI

Matrix = NDArray[np.float64]


def law_names(m: int) -> dict[str, list[str]]:
    """The locals the law sets for each vector of the output, for m auxiliary velocities: torque
    (τ1, τ4) and its unclipped value (N·m), the factitious inputs u_v, ηr (rad/s), η̇r (rad/s²),
    eη = η − ηr (rad/s), ηx,r one period later (rad/s) and η (rad/s)."""
    k = m - N_KINEMATIC
    return {
        "torque": ["tau1", "tau4"],
        "torque_unclipped": ["u0", "u1"],
        "factitious": _names("u", m)[N_KINEMATIC:],
        "eta_ref": ["vr", "wr", *_names("x", k)],
        "eta_ref_dot": ["vr_dot", "wr_dot", *_names("xd", k)],
        "eta_error": _names("er", m),
        "next_extra": _names("nx", k),
        "eta": _names("e", m),
    }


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


def tuple_literal(names: Sequence[str]) -> str:
    """Source of a tuple of the names (a one-name tuple has its comma)."""
    return "(" + ", ".join(names) + ("," if len(names) == 1 else "") + ")"


def _resistance_lines(
    dynamic: FactitiousForceController, with_regressor: bool, zeros: set[str]
) -> list[str]:
    """Lines that set ``d0..`` = D*(η) (and ``yl0.., yr0..``, the regressor, if asked); the
    names of regressor entries that are exactly 0.0 are added to ``zeros``."""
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
    # Contacts with the same velocity expression share it and its tanh (the same floats).
    shared: dict[str, str] = {}
    if has_lateral:
        for i in range(lateral.shape[0]):
            velocity = _dot(lateral[i], eta)
            first = shared.setdefault(f"vl:{velocity}", str(i))
            if first == str(i):
                lines.append(f"    vl{i} = {velocity}")
                lines.append(f"    tl{i} = tanh(vl{i} * {_literal(inv_vs)})")
            force = f"{_literal(resistance._mu_n[i])} * tl{first}"
            if c_v != 0.0:
                force += f" + {_literal(c_v)} * vl{first}"
            lines.append(f"    fl{i} = {force}")
        forces = _names("fl", lateral.shape[0])
        lateral_t = resistance._lateral_t
        entries = [_dot(lateral_t[j], forces) for j in range(m)]
    else:
        entries = ["0.0"] * m
    for j, entry in enumerate(entries):
        lines.append(f"    yl{j} = {entry}")
        if entry == "0.0":
            zeros.add(f"yl{j}")
    if has_rolling:
        scale = resistance._load_arm if with_regressor else resistance._rolling
        for i in range(spin.shape[0]):
            velocity = _dot(spin[i], eta)
            first = shared.setdefault(f"sp:{velocity}", str(i))
            if first == str(i):
                lines.append(f"    sp{i} = {velocity}")
                lines.append(f"    ts{i} = tanh({_literal(r * inv_vs)} * sp{i})")
            lines.append(f"    fr{i} = {_literal(scale[i])} * ts{first}")
        spins = _names("fr", spin.shape[0])
        for j in range(m):
            entry = _dot(resistance._spin_t[j], spins)
            lines.append(f"    yr{j} = {entry}")
            if entry == "0.0":
                zeros.add(f"yr{j}")
    if with_regressor:
        # D* = Y·θ with Y = [yl | yr] (numpy's regressor @ theta: yl·θ0 + yr·θ1).  An entry of
        # Y that is exactly 0.0 gives the product +0.0 (θ ≥ 0 by the projection), so
        # "0.0·θ0 + p" is written as the same float "p + 0.0".
        for j in range(m):
            terms = [
                f"{column}{j} * th{k}"
                for k, column in enumerate(("yl", "yr"))
                if f"{column}{j}" not in zeros
            ]
            if len(terms) < 2:
                terms.append("0.0")
            lines.append(f"    d{j} = {' + '.join(terms)}")
    elif has_rolling:
        lines += [f"    d{j} = yl{j} + yr{j}" for j in range(m)]
    else:
        lines += [f"    d{j} = yl{j}" for j in range(m)]
    return lines


def _offset_lines(heading: str, out: str, offsets: bool = True) -> list[str]:
    """(ex, ey) of :func:`~firmware_py.control.samson.tracking_errors` for the heading variable
    ``heading``, into ``{out}ex, {out}ey`` (the same expressions); ``offsets``: compute the
    world-frame offsets ``dx, dy`` (False: already computed)."""
    return [
        f"    c = cos({heading})",
        f"    s = sin({heading})",
        *(["    dx, dy = desired.x - x, desired.y - y"] if offsets else []),
        f"    {out}ex = c * dx + s * dy",
        f"    {out}ey = -s * dx + c * dy",
    ]


def _heading_error_lines(heading: str, out: str) -> list[str]:
    """eφ of :func:`~firmware_py.control.samson.tracking_errors` for the heading variable
    ``heading``, into ``{out}ephi`` (the same expressions)."""
    return [
        # wrap_angle inlined: the same IEEE remainder and fix-up; a non-finite angle still
        # goes to wrap_angle, which raises
        f"    {out}ephi = desired.phi - {heading}",
        f"    if {out}ephi - {out}ephi != 0.0:",
        f"        wrap_angle({out}ephi)",
        f"    {out}ephi = remainder({out}ephi, {_literal(TWO_PI)})",
        f"    if {out}ephi <= {_literal(-math.pi)}:",
        f"        {out}ephi += {_literal(TWO_PI)}",
    ]


def _tracking_error_lines(heading: str, out: str) -> list[str]:
    """(ex, ey, eφ) of :func:`~firmware_py.control.samson.tracking_errors` for the heading
    variable ``heading``, into ``{out}ex, {out}ey, {out}ephi``, and the offsets ``dx, dy``."""
    return [*_offset_lines(heading, out), *_heading_error_lines(heading, out)]


def kinematic_inputs(slip_compensation: bool) -> list[str]:
    """The locals of the step from which :func:`kinematic_offset_lines` and the
    :class:`~firmware_py.control.samson.UnicycleReference` are made when the output's
    ``kinematic`` is first read."""
    errors = ["dx", "dy", "phi", "kephi"] if slip_compensation else ["kex", "key", "kephi"]
    return ["kv", "kw", "kv_dot", "kw_dot", *errors]


def kinematic_offset_lines(slip_compensation: bool) -> list[str]:
    """Lines that set ``kex, key`` (m, the tracking errors with the heading φ; body frame) from
    :func:`kinematic_inputs`: with slip compensation the law ran on the course φ + β, so they are
    computed here, else they are the law's own."""
    return _offset_lines("phi", "k", offsets=False) if slip_compensation else []


def _kinematic_lines(gains: SamsonGains, slip_compensation: bool) -> list[str]:
    """Samson's law (:func:`~firmware_py.control.samson.samson_law`, or its slip-compensated form
    on the course ψ = φ + β) with the gains as literals, written as the same expressions in the
    same order, so the floats are those of the general law.  Sets ``kv, kw, kv_dot, kw_dot,
    kephi`` (m/s, rad/s, m/s², rad/s², rad) and, without slip compensation, ``kex, key`` (m):
    :func:`kinematic_inputs`."""
    k1, k2, k3 = (_literal(g) for g in (gains.k1, gains.k2, gains.k3))
    # k1·e as e when k1 = 1 (the same float: 1.0·e = e for every e)
    k1_ex, k1_ex_dot = ("ex", "ex_dot") if gains.k1 == 1.0 else (f"{k1} * ex", f"{k1} * ex_dot")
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
        f"    kv = vd * ce + {k1_ex}",
        f"    kw = wd + {k2} * ephi + {k3} * vd * ey * sc",
        "    ex_dot = tw * ey - tvx + vd * ce",
        "    ey_dot = -tw * ex - tvy + vd * se",
        "    ephi_dot = wd - tw",
        f"    kv_dot = vd_dot * ce - vd * se * ephi_dot + {k1_ex_dot}",
        f"    kw_dot = (desired.omega_dot + {k2} * ephi_dot + {k3}",
        "        * (vd_dot * ey * sc + vd * ey_dot * sc + vd * ey * scd * ephi_dot))",
    ]
    if slip_compensation:
        lines += ["    kv, kw, kv_dot = kv * cb, kw - beta_rate, kv_dot * cb"]
        # eφ with the heading φ; ex, ey with φ are made when read (kinematic_offset_lines)
        lines += _heading_error_lines("phi", "k")
    else:
        lines += ["    kex, key, kephi = ex, ey, ephi"]
    return lines


def _ground_update_lines(ground: GroundEstimator, m: int, zeros: set[str]) -> list[str]:
    """θ̂ one period later into ``nt0, nt1``: :meth:`GroundEstimator.excited` and
    :meth:`GroundEstimator.update` transcribed (θ̂ − dt·Γ·Yᵀe projected, unchanged while |vx| is
    below ``min_speed`` or the torque is clipped), dt·Γ as literals."""
    err = _names("er", m)
    lines = [
        f"    if abs(nu0) >= {_literal(ground.settings.min_speed)} and not clipped:",
    ]
    for j, column in enumerate(("yl", "yr")):
        # Yᵀe without the entries of Y that are exactly 0.0: a ±0 term changes no sum that is
        # not zero, and a zero sum leaves θ̂ as it is either way (θ̂ − rate·(±0) = θ̂).
        dot = " + ".join(f"{column}{i} * {err[i]}" for i in range(m) if f"{column}{i}" not in zeros)
        dot = dot or "0.0"
        rate = _literal(ground.dt * ground._gamma[j])
        low, high = _literal(ground._low[j]), _literal(ground._high[j])
        lines += [
            f"        nt{j} = th{j} - {rate} * ({dot})",
            f"        nt{j} = {larger(f'nt{j}', low)}",
            f"        nt{j} = {smaller(f'nt{j}', high)}",
        ]
    lines += ["    else:", "        nt0, nt1 = th0, th1"]
    return lines


def auxiliary_source(dynamic: FactitiousForceController) -> str:
    """The source of ``auxiliary(nu)`` (see module doc) for the general law ``dynamic``."""
    nu = _names("nu", 7)
    etas = [_dot(row, nu) for row in dynamic.model._eta_from_body]
    return "\n".join(
        ["def auxiliary(nu):", f"    {', '.join(nu)} = nu", "    return " + tuple_literal(etas), ""]
    )


def law_lines(
    dynamic: FactitiousForceController,
    gains: SamsonGains,
    slip_compensation: bool,
    ground: GroundEstimator | None,
    traction: TractionLimiter | None = None,
) -> list[str]:
    """The lines of the law for the general law ``dynamic`` (see module doc), indented for the
    body of ``step``.

    ``gains``, ``slip_compensation``: the kinematic law's; ``ground``: the online ground
    estimator (D* = Y(η)·θ with θ = (th0, th1), and θ's update generated in), or None for the
    model's own D*(η); ``traction``: the traction limiter whose second solve is generated in
    (None: no limiter).
    """
    with_ground_estimate = ground is not None
    model = dynamic.model
    m = model.m
    k = m - N_KINEMATIC
    nu = _names("nu", 7)
    eta = _names("e", m)
    ref = ["vr", "wr", *_names("x", k)]
    err = _names("er", m)
    r = _literal(dynamic._r)
    etas = [_dot(row, nu) for row in model._eta_from_body]
    lines = [f"    {eta[i]} = {etas[i]}" for i in range(m)]
    lines += _kinematic_lines(gains, slip_compensation)
    lines += [
        f"    vr, wr = kv / {r}, kw / {r}",
        f"    vr_dot, wr_dot = kv_dot / {r}, kw_dot / {r}",
    ]
    lines += [f"    {err[i]} = {eta[i]} - {ref[i]}" for i in range(m)]
    zeros: set[str] = set()  # regressor entries that are exactly 0.0
    lines += _resistance_lines(dynamic, with_ground_estimate, zeros)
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
    if traction is None:
        lines.append("    limited = False")
    else:
        limit = _literal(traction.torque_limit)
        lines += [
            "    limited = abs(u0) > b1 or abs(u1) > b4",
            "    if limited:  # the second solve: the same ue, the direction-keeping bounds",
            *direction_keeping_lines(traction, ("u0", "u1"), "nu0", indent="        "),
            f"        lim1 = {smaller(limit, 'dk1')}",
            f"        lim4 = {smaller(limit, 'dk4')}",
        ]
    # min(lim, max(-lim, u)) as conditional expressions (the builtins' values, no calls)
    lines += [
        "    low1, low4 = -lim1, -lim4",
        f"    tau1 = {larger('low1', 'u0')}",
        f"    tau1 = {smaller('lim1', 'tau1')}",
        f"    tau4 = {larger('low4', 'u1')}",
        f"    tau4 = {smaller('lim4', 'tau4')}",
        "    clipped = (tau1 != u0) or (tau4 != u1)",
    ]
    if dynamic.clip_feedback:
        # η̇r,eff = Q*⁻¹ (B* τc − h_rest): only its extra rows are used.
        hr = _names("hr", m)
        lines.append("    if clipped:")
        for j in range(k):
            row = N_KINEMATIC + j
            applied = _dot(dynamic._q_inv_b[row], ["tau1", "tau4"])
            rest = _dot(dynamic._q_inv[row], hr)
            lines.append(f"        xd{j} = ({applied}) - ({rest})")
    for j in range(k):
        lines.append(f"    nx{j} = x{j} + ({_dot(dynamic._step_matrix[j], xd)})")
    if ground is not None:
        lines += _ground_update_lines(ground, m, zeros)
    return lines
