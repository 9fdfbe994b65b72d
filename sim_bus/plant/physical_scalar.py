"""The physical plant's RK4 period as one generated function on unpacked floats.

:func:`compile_advance` turns a :class:`~sim_bus.plant.physical_dynamics.PhysicalDynamics` into
straight-line Python: the state is unpacked into local floats, the four wheels of the
derivative are unrolled with every parameter as a literal, the four RK4 stages are inlined
(no list, no call per stage) and only the state components the derivative reads are formed at
the intermediate stages. Every expression keeps the operation order of
``PhysicalDynamics.derivative`` and ``PhysicalPlant.step`` (the reference path), so the
trajectory is the same float for float; ``tests/test_physical_scalar.py`` checks it.

The generated function is

    advance(state, applied1, applied4, command1, command4, decay_half, decay_full, h, substeps)
        -> (new state list, applied1, applied4)

with torques in N*m, ``h`` the substep (s) and the motor-lag decays exp(-h/2/T_m), exp(-h/T_m)
(0 for an instant motor), exactly as ``PhysicalPlant.step`` prepares them.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from sim_bus.plant.physical_dynamics import (
    BASE_STATE_SIZE,
    FILTERED_ACCELERATION,
    TWIST,
    WHEEL_RATE,
    PhysicalDynamics,
)
from sim_bus.plant.tyre import SERIES_LIMIT

Advance = Callable[..., tuple[list[float], float, float]]

_READ = (2, TWIST, TWIST + 1, TWIST + 2, *range(WHEEL_RATE, BASE_STATE_SIZE))


def _lit(value: float) -> str:
    """Source text of exactly ``value`` (repr of a float round-trips)."""
    if not math.isfinite(value):
        raise ValueError(f"physical plant parameter {value!r} is not finite")
    return f"({float(value)!r})"


def _derivative_lines(
    dynamics: PhysicalDynamics, inputs: list[str], out: str, tau1: str, tau4: str
) -> list[str]:
    """Source computing ``{out}{i}`` = d(state)/dt component i from the names ``inputs``."""
    (mc, r, inv_iw, dx, dy, kx, ky, cx2, cy2, viscous, r_over_vs) = dynamics._hot_constants
    p, phys = dynamics.params, dynamics.physical
    phi, vx, vy, om = inputs[2], inputs[TWIST], inputs[TWIST + 1], inputs[TWIST + 2]
    rates = inputs[WHEEL_RATE:BASE_STATE_SIZE]
    lines: list[str] = []
    if dynamics.load_transfer:
        afx, afy = inputs[FILTERED_ACCELERATION], inputs[FILTERED_ACCELERATION + 1]
        shift = dynamics._shift_per_acceleration
        rear, front = min(p.wheel_x), max(p.wheel_x)
        weight = p.chassis_mass * p.gravity
        lines += [
            f"    com_x = {_lit(dx)} - {_lit(shift)} * {afx}",
            f"    com_y = {_lit(dy)} - {_lit(shift)} * {afy}",
            f"    fs = _min(1.0, _max(0.0, (com_x - {_lit(rear)}) / {_lit(front - rear)}))",
            f"    ls = _min(1.0, _max(0.0, (com_y + {_lit(p.half_width)}) / "
            f"{_lit(2.0 * p.half_width)}))",
            f"    n0 = {_lit(weight)} * fs * ls",
            f"    n1 = {_lit(weight)} * (1.0 - fs) * ls",
            f"    n2 = {_lit(weight)} * (1.0 - fs) * (1.0 - ls)",
            f"    n3 = {_lit(weight)} * fs * (1.0 - ls)",
        ]
        base, bearing = dynamics._rolling_per_load, phys.bearing_coulomb
        lines += [f"    q{i} = {_lit(base)} * n{i} + {_lit(bearing)}" for i in range(4)]
        loads, coulombs = [f"n{i}" for i in range(4)], [f"q{i}" for i in range(4)]
    else:
        loads = [_lit(n) for n in dynamics.static_loads]
        coulombs = [_lit(c) for c in dynamics._static_spin_coulomb]
    limit2 = SERIES_LIMIT * SERIES_LIMIT
    for i, ((yi, xi), n, coulomb, w) in enumerate(
        zip(dynamics._geometry, loads, coulombs, rates, strict=True)
    ):
        first = i == 0
        lines += [
            f"    sx = {vx} - {om} * {_lit(yi)} - {_lit(r)} * {w}",
            f"    sy = {vy} + {om} * {_lit(xi)}",
            f"    m2 = {_lit(cx2)} * sx * sx + {_lit(cy2)} * sy * sy",
            f"    if m2 < {_lit(limit2)}:",
            f"        gain = {n} * (1.0 - m2 * (1.0 / 3.0 - m2 * (2.0 / 15.0)))",
            "    else:",
            "        u = _sqrt(m2)",
            f"        gain = {n} * _tanh(u) / u",
            f"    fx = -gain * {_lit(kx)} * sx",
            f"    fy = -gain * {_lit(ky)} * sy",
            f"    fxt = {'0.0' if first else 'fxt'} + fx",
            f"    fyt = {'0.0' if first else 'fyt'} + fy",
            f"    mom = {'0.0' if first else 'mom'} + ({_lit(xi)} * fy - {_lit(yi)} * fx)",
            f"    {out}{WHEEL_RATE + i} = (-{_lit(r)} * fx - {coulomb} * _tanh({w} * "
            f"{_lit(r_over_vs)}) - {_lit(viscous)} * {w}) * {_lit(inv_iw)}",
        ]
    m = dynamics._inverse
    lines += [
        f"    {out}{WHEEL_RATE} = {out}{WHEEL_RATE} + {tau1} * {_lit(inv_iw)}",
        f"    {out}{WHEEL_RATE + 3} = {out}{WHEEL_RATE + 3} + {tau4} * {_lit(inv_iw)}",
        f"    mc_om = {_lit(mc)} * {om}",
        f"    rx = fxt + mc_om * ({vy} + {om} * {_lit(dx)})",
        f"    ry = fyt - mc_om * ({vx} - {om} * {_lit(dy)})",
        f"    rw = mom - mc_om * ({_lit(dx)} * {vx} + {_lit(dy)} * {vy})",
        f"    c = _cos({phi})",
        f"    s = _sin({phi})",
        f"    {out}0 = {vx} * c - {vy} * s",
        f"    {out}1 = {vx} * s + {vy} * c",
        f"    {out}{TWIST} = {_lit(m[0])} * rx + {_lit(m[1])} * ry + {_lit(m[2])} * rw",
        f"    {out}{TWIST + 1} = {_lit(m[3])} * rx + {_lit(m[4])} * ry + {_lit(m[5])} * rw",
        f"    {out}{TWIST + 2} = {_lit(m[6])} * rx + {_lit(m[7])} * ry + {_lit(m[8])} * rw",
    ]
    if dynamics.load_transfer:
        inv_tau = dynamics._inv_tau_n
        lines += [
            f"    {out}{FILTERED_ACCELERATION} = (fxt / {_lit(mc)} - {afx}) * {_lit(inv_tau)}",
            f"    {out}{FILTERED_ACCELERATION + 1} = (fyt / {_lit(mc)} - {afy}) * {_lit(inv_tau)}",
        ]
    return lines


def _rate_name(out: str, inputs: list[str], index: int) -> str:
    """Derivative component ``index``: a computed ``{out}{index}`` or an input passed through
    (d phi/dt = omega, d theta_i/dt = w_i)."""
    if index == 2:
        return inputs[TWIST + 2]
    if 3 <= index < TWIST:
        return inputs[WHEEL_RATE + index - 3]
    return f"{out}{index}"


def advance_source(dynamics: PhysicalDynamics, *, tuple_state: bool = False) -> str:
    """The source of ``advance`` for ``dynamics`` (see the module doc).

    ``tuple_state``: the new state is returned as a tuple instead of a list (the form numba
    compiles, :mod:`sim_bus.plant.physical_jit`).
    """
    size = dynamics.state_size
    read = [*_READ, *range(BASE_STATE_SIZE, size)]
    state = [f"s{i}" for i in range(size)]
    lines = [
        "def advance(state, applied1, applied4, command1, command4, decay_half, decay_full, h, "
        "substeps):",
        "    half = 0.5 * h",
        "    sixth = h / 6.0",
        f"    {', '.join(state)}, = state",
        "    for _ in range(substeps):",
    ]
    body = [
        "    gap1 = applied1 - command1",
        "    gap4 = applied4 - command4",
        "    mid1 = command1 + gap1 * decay_half",
        "    mid4 = command4 + gap4 * decay_half",
        "    end1 = command1 + gap1 * decay_full",
        "    end4 = command4 + gap4 * decay_full",
    ]
    stages = (("a", "applied1", "applied4"), ("b", "mid1", "mid4"), ("c", "mid1", "mid4"))
    stages += (("d", "end1", "end4"),)
    inputs = state
    for number, (out, tau1, tau4) in enumerate(stages):
        body += _derivative_lines(dynamics, inputs, out, tau1, tau4)
        if number == 3:
            break
        step = "h" if number == 2 else "half"
        stage = [f"t{out}{i}" for i in range(size)]
        for i in read:
            body.append(f"    {stage[i]} = s{i} + {step} * {_rate_name(out, inputs, i)}")
        inputs = stage
    stage_inputs = {
        "a": state,
        "b": [f"ta{i}" for i in range(size)],
        "c": [f"tb{i}" for i in range(size)],
        "d": [f"tc{i}" for i in range(size)],
    }
    for i in range(size):
        a, b, c, d = (_rate_name(k, stage_inputs[k], i) for k in "abcd")
        body.append(f"    s{i} = s{i} + sixth * ({a} + 2.0 * ({b} + {c}) + {d})")
    body += ["    applied1 = end1", "    applied4 = end4"]
    lines += ["    " + line for line in body]
    new_state = f"({', '.join(state)},)" if tuple_state else f"[{', '.join(state)}]"
    lines.append(f"    return {new_state}, applied1, applied4")
    return "\n".join(lines)


def compile_advance(dynamics: PhysicalDynamics) -> Advance:
    """The generated ``advance`` of ``dynamics`` (module doc)."""
    namespace: dict[str, Any] = {
        "_tanh": math.tanh,
        "_sqrt": math.sqrt,
        "_cos": math.cos,
        "_sin": math.sin,
        "_min": min,
        "_max": max,
    }
    code = compile(advance_source(dynamics), "<ssmp physical plant: advance>", "exec")
    exec(code, namespace)  # source built only from validated parameter floats
    return namespace["advance"]
