"""Python source of the traction limiter for one platform, generated from the general limiter.

The general limiter (:class:`~firmware_py.control.traction.TractionLimiter`) works on numpy
vectors of two entries, where numpy's per-call overhead is all of the cost (about 20 µs a tick).
Here its settings and the platform's constants (wheel radius, the driven wheels' lateral
positions y1, y4, the motor limit) are written as float literals into straight-line scalar code
that transcribes the general code line by line, wheel 1 then wheel 4, with the same operations
in the same order, so the floats are the general limiter's to the last digit.  ``min``/``max``
are written as conditional expressions with the builtins' semantics (:func:`larger`,
:func:`smaller`); numpy's ``maximum``/``minimum``/``clip`` give the same value on every finite
number.

What each block of lines mirrors (change both together; ``tests/test_generated_law.py`` steps
the two on random states for every switch):

* :func:`bound_lines` — :func:`~firmware_py.control.traction.driven_wheel_slip` and
  :meth:`TractionLimiter.bound`: from ``vx, omega`` (m/s, rad/s), the driven wheels' rates
  ``w1, w4`` (rad/s) and the integral bounds ``c1, c4`` (N·m) into the torque bounds
  ``b1, b4`` (N·m), the slip margins ``m1, m4`` = a − |v_s| (m/s) and ``slip_usage`` =
  max |v_s|/a (-);
* :func:`next_caps_lines` — :meth:`TractionLimiter.next_caps`: from ``c1, c4, m1, m4`` and
  the torques t1, t4 applied this tick (N·m, names given) into the integral bounds ``n1, n4``
  one period later;
* :func:`direction_keeping_lines` — the controller's
  :meth:`~firmware_py.control.tracking.TrackingController._direction_keeping_bound`: from the
  torques asked t1, t4 (N·m), ``b1, b4`` and vx (m/s; names given) into ``dk1, dk4``, the
  bounds of the traction bound's second solve (N·m).

The lines use only these names and their own temporaries (one letter and the wheel number).
"""

from __future__ import annotations

from firmware_py.control.tracking import DIRECTION_KEEPING_SPEED
from firmware_py.control.traction import TractionLimiter
from firmware_py.model.parameters import DRIVEN_WHEELS

WHEELS = tuple(str(w) for w in DRIVEN_WHEELS)


def _literal(value: float) -> str:
    return repr(float(value))


def larger(a: str, b: str) -> str:
    """Source of ``max(a, b)`` for two names, as a conditional expression: the builtin's value
    (``b`` only when ``b > a``) without the cost of a call."""
    return f"({b} if {b} > {a} else {a})"


def smaller(a: str, b: str) -> str:
    """Source of ``min(a, b)`` for two names, as a conditional expression (see :func:`larger`)."""
    return f"({b} if {b} < {a} else {a})"


def bound_lines(limiter: TractionLimiter, indent: str = "    ") -> list[str]:
    """Lines that set ``b1, b4, m1, m4, slip_usage`` (see module doc)."""
    cfg = limiter.settings
    params = limiter.params
    r, limit = _literal(params.wheel_radius), _literal(limiter.torque_limit)
    ratio, floor, kp = (
        _literal(v) for v in (cfg.slip_ratio_limit, cfg.speed_floor, cfg.proportional_gain)
    )
    lines: list[str] = []
    for w, wheel in zip(WHEELS, DRIVEN_WHEELS, strict=True):
        lines += [
            f"v{w} = vx - omega * {_literal(params.wheel_y(wheel))}",  # contact speed
            f"s{w} = {r} * w{w} - v{w}",  # rim speed against the ground
            f"q{w} = abs(v{w})",
            f"a{w} = {ratio} * {larger(f'q{w}', floor)}",  # allowed slip
            f"p{w} = abs(s{w})",
            f"m{w} = a{w} - p{w}",
            # excess max(0, −m) > 0 exactly when m < 0; without it c − k_p·0 = c
            f"b{w} = c{w} - {kp} * -m{w} if m{w} < 0.0 else c{w}",
            f"b{w} = {larger(f'b{w}', '0.0')}",
            f"b{w} = {smaller(f'b{w}', limit)}",
            f"o{w} = p{w} / a{w}",
        ]
    lines.append(f"slip_usage = {larger('o1', 'o4')}")
    return [indent + line for line in lines]


def next_caps_lines(
    limiter: TractionLimiter, applied: tuple[str, str], indent: str = "    "
) -> list[str]:
    """Lines that set ``n1, n4`` (see module doc); ``applied``: the names of t1, t4."""
    cfg = limiter.settings
    limit = _literal(limiter.torque_limit)
    integral = _literal(limiter.dt * cfg.integral_gain)
    recovery = _literal(limiter.dt * cfg.recovery_rate)
    lines: list[str] = []
    for w, torque in zip(WHEELS, applied, strict=True):
        lines += [
            f"h{w} = abs({torque}) + {_literal(cfg.headroom)}",
            f"i{w} = c{w} + {integral} * m{w}",
            f"i{w} = {smaller(f'i{w}', f'h{w}')}",
            f"if m{w} >= 0.0:",
            f"    i{w} = i{w} + {recovery}",
            f"    i{w} = {smaller(f'i{w}', f'h{w}')}",
            f"i{w} = {larger(f'i{w}', '0.0')}",
            f"n{w} = {smaller(f'i{w}', limit)}",
        ]
    return [indent + line for line in lines]


def direction_keeping_lines(
    limiter: TractionLimiter, asked: tuple[str, str], speed: str, indent: str = "    "
) -> list[str]:
    """Lines that set ``dk1, dk4`` (see module doc); ``asked``, ``speed``: the names of t1, t4
    and vx.  Its temporaries are ``dk_…`` names (it runs inside the law)."""
    limit = _literal(limiter.torque_limit)
    lines: list[str] = []
    for w, torque in zip(WHEELS, asked, strict=True):
        lines += [
            f"dk_g{w} = abs({torque})",
            f"dk_l{w} = {smaller(f'b{w}', limit)}",
            f"dk_f{w} = dk_l{w} / dk_g{w} if dk_g{w} > dk_l{w} else 1.0",
        ]
    speed2 = _literal(DIRECTION_KEEPING_SPEED**2)
    lines += [
        f"dk_k = {smaller('dk_f1', 'dk_f4')}",
        f"dk_weight = {speed2} / ({speed}**2 + {speed2})",
        "dk_rest = 1.0 - dk_weight",
        "dk1 = dk_weight * (dk_k * dk_g1) + dk_rest * dk_l1",
        "dk4 = dk_weight * (dk_k * dk_g4) + dk_rest * dk_l4",
    ]
    return [indent + line for line in lines]
