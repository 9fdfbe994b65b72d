"""The physical plant's RK4 period as one generated function on unpacked floats.

:func:`compile_advance` turns a :class:`~sim_bus.plant.physical_dynamics.PhysicalDynamics` into
straight-line Python: the state is unpacked into local floats, the four wheels of the
derivative are unrolled with every parameter as a literal, the four RK4 stages are inlined
(no list, no call per stage) and only the state components the derivative reads are formed at
the intermediate stages. Every expression keeps the operation order of
``PhysicalDynamics.derivative`` and ``PhysicalPlant.step`` (the reference path), so the
trajectory is the same float for float; ``tests/test_physical_scalar.py`` checks it.

Rewrites that change no float: a product shared by wheels (omega times a wheel's x or y,
cy^2 * v_sy * v_sy of two wheels on one axle line) is computed once per stage, using
om * (-c) == -(om * c) and a - (-p) == a + p, both exact in IEEE arithmetic; (-g) * k is
written g * (-k); vx - omega*y_i, the left operand of a wheel's slip, is computed once per
side; each stage's tau/Iw product once per substep (stages b and c share the midpoint torques,
a substep's end torques are the next one's applied torques); the spin tanh of a wheel with
|w*r/v_s| >= :data:`TANH_SATURATION` is the constant +-1.0 math.tanh returns there (no call);
the math functions are default arguments (local names). And the first stage
of a substep is the derivative at the state the previous substep ended on, so the generated
function evaluates it there, at the end of each substep, and hands the last one back
(``end``): its torque-free part starts the next period, and its contact values are the plant's
``truth()`` at the end state (:func:`end_fields`). A period thus evaluates the contact law 4
times per substep and ``truth()`` evaluates it no more.

The generated function is

    advance(state, (applied1, applied4), command1, command4, period, start)
        -> (new state list, (applied1, applied4), end)

with torques in N*m, ``period`` = (duration, substeps, h, h/2, h/6, decay_half, decay_full):
the substep ``h`` (s) and the motor-lag decays exp(-h/2/T_m), exp(-h/T_m) (0 for an instant
motor), exactly as ``PhysicalPlant.step`` prepares them once per period length, and ``start``
the ``end`` of the previous call at the same state (None: evaluate it). ``tuple_state=True``
gives the form numba compiles (:mod:`sim_bus.plant.physical_jit`): ``advance(state, applied1,
applied4, command1, command4, decay_half, decay_full, h, substeps) -> (state tuple, applied1,
applied4)``, no ``start``/``end``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from sim_bus.plant.ideal import PlantTruth
from sim_bus.plant.physical_dynamics import (
    BASE_STATE_SIZE,
    FILTERED_ACCELERATION,
    TWIST,
    WHEEL_RATE,
    PhysicalDynamics,
)
from sim_bus.plant.truth_source import truth_lines
from sim_bus.plant.tyre import SERIES_LIMIT

Advance = Callable[..., tuple[Any, ...]]

TANH_SATURATION = 22.0
"""|x| from which ``math.tanh(x)`` is exactly +-1.0 (the C library returns +-1 there: glibc from
22, musl from 20; any faithful tanh does, 1 - tanh(22) ~ 1.6e-19 being below half an ulp of 1),
so the generated code writes the spin tanh of a fast wheel as that constant instead of a call;
``tests/test_physical_scalar.py`` checks it on this platform."""

_DRIVEN = (WHEEL_RATE, WHEEL_RATE + 3)  # wheels 1 and 4 carry the motor torque
_READ = (2, TWIST, TWIST + 1, TWIST + 2, *range(WHEEL_RATE, BASE_STATE_SIZE))


def end_fields(dynamics: PhysicalDynamics) -> tuple[str, ...]:
    """Names of the ``end`` tuple's entries, in order: the torque-free derivative components
    ``d{i}`` the first stage computes (d0, d1 world velocity; d7..d9 twist rate; d10..d13 wheel
    acceleration without the motor torque; d14, d15 with load transfer), then per wheel
    ``slip{i}`` v_sx, ``lateral{i}`` v_sy (m/s), ``fx{i}``, ``fy{i}`` (N, body frame),
    ``spin_tanh{i}`` = tanh(w_i * r / v_s) and, with load transfer, ``load{i}`` (N) and
    ``coulomb{i}`` (N*m), the wheel's spin Coulomb torque."""
    components = (0, 1, TWIST, TWIST + 1, TWIST + 2, *range(WHEEL_RATE, dynamics.state_size))
    fields = [f"d{i}" for i in components]
    per_wheel = ["slip", "lateral", "fx", "fy", "spin_tanh"]
    if dynamics.load_transfer:
        per_wheel += ["load", "coulomb"]
    fields += [f"{name}{i}" for name in per_wheel for i in range(4)]
    return tuple(fields)


def _lit(value: float) -> str:
    """Source text of exactly ``value`` (repr of a float round-trips)."""
    if not math.isfinite(value):
        raise ValueError(f"physical plant parameter {value!r} is not finite")
    return f"({float(value)!r})"


class _Products:
    """``name * |c|`` computed once per stage: returns the signed term to add (exact)."""

    def __init__(self, prefix: str, lines: list[str]) -> None:
        self._prefix, self._lines, self._names = prefix, lines, {}

    def signed(self, name: str, constant: float) -> tuple[str, str]:
        """(``+`` or ``-``, the name of ``name * |constant|``) for ``name * constant``."""
        key = (name, abs(constant))
        product = self._names.get(key)
        if product is None:
            product = f"{self._prefix}{len(self._names)}"
            self._names[key] = product
            self._lines.append(f"    {product} = {name} * {_lit(abs(constant))}")
        return ("-" if constant < 0.0 else "+"), product


def _derivative_lines(
    dynamics: PhysicalDynamics,
    inputs: list[str],
    out: str,
    torques: tuple[str, str] | None,
    contacts: bool = False,
) -> list[str]:
    """Source computing ``{out}{i}`` = d(state)/dt component i from the names ``inputs``;
    ``torques`` (the names of tau_1/Iw and tau_4/Iw, 1/(kg*m^2) * N*m) None leaves the motor
    torques out of the wheel accelerations; ``contacts``
    keeps each wheel's values in numbered names (``sx{i}``, ``sy{i}``, ``fx{i}``, ``fy{i}``,
    ``th{i}``, :func:`end_fields`)."""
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
    products = _Products("om_", lines)
    lateral: dict[object, tuple[str, str]] = {}  # wheel x -> (v_sy name, cy2 * v_sy * v_sy name)
    sides: dict[str, str] = {}  # vx - om*y_i (source text) -> its name, shared by a side
    for i, ((yi, xi), n, coulomb, w) in enumerate(
        zip(dynamics._geometry, loads, coulombs, rates, strict=True)
    ):
        first = i == 0
        sx, fx, fy = (f"sx{i}", f"fx{i}", f"fy{i}") if contacts else ("sx", "fx", "fy")
        if yi == 0.0:  # om * 0.0 may be -0.0: keep the reference's subtraction
            side = f"{vx} - {om} * {_lit(yi)}"
        else:
            sign, product = products.signed(om, yi)
            flipped = "+" if sign == "-" else "-"  # vx - om*yi
            side = f"{vx} {flipped} {product}"
        if side not in sides:  # (vx - om*y_i) - r*w_i: the left operand is a side's
            sides[side] = f"side_{len(sides)}"
            lines.append(f"    {sides[side]} = {side}")
        lines.append(f"    {sx} = {sides[side]} - {_lit(r)} * {w}")
        axle: object = xi if xi != 0.0 else ("on the axis", i)  # +-0.0: not shared
        if axle not in lateral:
            sy, square = f"sy_{len(lateral)}", f"sy2_{len(lateral)}"
            if xi == 0.0:
                lines.append(f"    {sy} = {vy} + {om} * {_lit(xi)}")
            else:
                sign, product = products.signed(om, xi)
                lines.append(f"    {sy} = {vy} {sign} {product}")
            lines.append(f"    {square} = {_lit(cy2)} * {sy} * {sy}")
            lateral[axle] = (sy, square)
        sy, square = lateral[axle]
        if contacts:
            lines.append(f"    sy{i} = {sy}")
        spin = f"th{i}" if contacts else "th"
        lines += [
            f"    spin = {w} * {_lit(r_over_vs)}",
            f"    if spin >= {_lit(TANH_SATURATION)}:",  # tanh is +-1.0 there (module doc)
            f"        {spin} = 1.0",
            f"    elif spin <= {_lit(-TANH_SATURATION)}:",
            f"        {spin} = -1.0",
            "    else:",
            f"        {spin} = _tanh(spin)",
        ]
        lines += [
            f"    m2 = {_lit(cx2)} * {sx} * {sx} + {square}",
            f"    if m2 < {_lit(limit2)}:",
            f"        gain = {n} * (1.0 - m2 * (1.0 / 3.0 - m2 * (2.0 / 15.0)))",
            "    else:",
            "        u = _sqrt(m2)",
            f"        gain = {n} * _tanh(u) / u",
            f"    {fx} = gain * {_lit(-kx)} * {sx}",  # (-g)*k == g*(-k): exact
            f"    {fy} = gain * {_lit(-ky)} * {sy}",
            f"    fxt = {'0.0' if first else 'fxt'} + {fx}",
            f"    fyt = {'0.0' if first else 'fyt'} + {fy}",
            f"    mom = {'0.0' if first else 'mom'} + ({_lit(xi)} * {fy} - {_lit(yi)} * {fx})",
        ]
        acceleration = (
            f"(-{_lit(r)} * {fx} - {coulomb} * {spin} - {_lit(viscous)} * {w}) * {_lit(inv_iw)}"
        )
        torque = None
        if torques is not None and i in (0, 3):
            torque = torques[0] if i == 0 else torques[1]
        if torque is None:
            lines.append(f"    {out}{WHEEL_RATE + i} = {acceleration}")
        else:  # x*k + t*k: the reference's two statements, the same float
            lines.append(f"    {out}{WHEEL_RATE + i} = {acceleration} + {torque}")
    m = dynamics._inverse
    if dx == 0.0:
        forward = f"{vy} + {om} * {_lit(dx)}"
    else:
        sign, product = products.signed(om, dx)
        forward = f"{vy} {sign} {product}"
    if dy == 0.0:
        sideways = f"{vx} - {om} * {_lit(dy)}"
    else:
        sign, product = products.signed(om, dy)
        sideways = f"{vx} {'+' if sign == '-' else '-'} {product}"
    lines += [
        f"    mc_om = {_lit(mc)} * {om}",
        f"    rx = fxt + mc_om * ({forward})",
        f"    ry = fyt - mc_om * ({sideways})",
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


def _end_names(dynamics: PhysicalDynamics) -> list[str]:
    """The local names holding :func:`end_fields`, in the same order."""
    names = [f"e{field[1:]}" for field in end_fields(dynamics) if field.startswith("d")]
    per_wheel = ["sx", "sy", "fx", "fy", "th"]
    if dynamics.load_transfer:
        per_wheel += ["n", "q"]
    return names + [f"{name}{i}" for name in per_wheel for i in range(4)]


def advance_source(dynamics: PhysicalDynamics, *, tuple_state: bool = False) -> str:
    """The source of ``advance`` for ``dynamics`` (see the module doc)."""
    size = dynamics.state_size
    read = [*_READ, *range(BASE_STATE_SIZE, size)]
    state = [f"s{i}" for i in range(size)]
    reuse = not tuple_state
    inv_iw = _lit(dynamics._hot_constants[2])
    if reuse:
        lines = [
            "def advance(state, applied, command1, command4, period, start, "
            "_tanh=_tanh, _sqrt=_sqrt, _cos=_cos, _sin=_sin):",
            "    _, substeps, h, half, sixth, decay_half, decay_full = period",
            "    applied1, applied4 = applied",
        ]
    else:
        lines = [
            "def advance(state, applied1, applied4, command1, command4, decay_half, decay_full, "
            "h, substeps):",
            "    half = 0.5 * h",
            "    sixth = h / 6.0",
        ]
    lines.append(f"    {', '.join(state)}, = state")
    end = _end_names(dynamics)
    derivative_count = sum(1 for name in end if name.startswith("e"))
    free = end[:derivative_count]  # the first stage's torque-free components e{i}
    if reuse:
        lines.append("    if start is None:")
        lines += [
            "    " + line for line in _derivative_lines(dynamics, state, "e", None, contacts=True)
        ]
        lines.append("    else:")
        lines.append(f"        {', '.join(free)}, = start[:{derivative_count}]")
    # tau/Iw of each stage's torques once: stages b and c share the midpoint torques, and a
    # substep's end torques are the next substep's applied ones (the same product)
    lines += [f"    pa1 = applied1 * {inv_iw}", f"    pa4 = applied4 * {inv_iw}"]
    lines.append("    for _ in range(substeps):")
    body = [
        "    gap1 = applied1 - command1",
        "    gap4 = applied4 - command4",
        "    mid1 = command1 + gap1 * decay_half",
        "    mid4 = command4 + gap4 * decay_half",
        "    end1 = command1 + gap1 * decay_full",
        "    end4 = command4 + gap4 * decay_full",
        f"    pm1 = mid1 * {inv_iw}",
        f"    pm4 = mid4 * {inv_iw}",
        f"    pe1 = end1 * {inv_iw}",
        f"    pe4 = end4 * {inv_iw}",
    ]
    if reuse:  # stage a is the torque-free first stage e{i}, the driven wheels + applied/Iw
        body.append(f"    a{WHEEL_RATE} = e{WHEEL_RATE} + pa1")
        body.append(f"    a{WHEEL_RATE + 3} = e{WHEEL_RATE + 3} + pa4")

    def rate(out: str, inputs: list[str], index: int) -> str:
        name = _rate_name(out, inputs, index)
        if reuse and out == "a" and name.startswith("a") and index not in _DRIVEN:
            return f"e{index}"
        return name

    stages = (("a", "pa1", "pa4"), ("b", "pm1", "pm4"), ("c", "pm1", "pm4"), ("d", "pe1", "pe4"))
    inputs = state
    for number, (out, tau1, tau4) in enumerate(stages):
        if not (reuse and number == 0):
            body += _derivative_lines(dynamics, inputs, out, (tau1, tau4))
        if number == 3:
            break
        step = "h" if number == 2 else "half"
        stage = [f"t{out}{i}" for i in range(size)]
        for i in read:
            body.append(f"    {stage[i]} = s{i} + {step} * {rate(out, inputs, i)}")
        inputs = stage
    stage_inputs = {
        "a": state,
        "b": [f"ta{i}" for i in range(size)],
        "c": [f"tb{i}" for i in range(size)],
        "d": [f"tc{i}" for i in range(size)],
    }
    for i in range(size):
        a, b, c, d = (rate(k, stage_inputs[k], i) for k in "abcd")
        body.append(f"    s{i} = s{i} + sixth * ({a} + 2.0 * ({b} + {c}) + {d})")
    body += ["    applied1 = end1", "    applied4 = end4", "    pa1 = pe1", "    pa4 = pe4"]
    if reuse:  # the next substep's (or period's) first stage, at the state just reached
        body += _derivative_lines(dynamics, state, "e", None, contacts=True)
    lines += ["    " + line for line in body]
    if tuple_state:
        lines.append(f"    return ({', '.join(state)},), applied1, applied4")
    else:
        lines.append(f"    return [{', '.join(state)}], (applied1, applied4), ({', '.join(end)},)")
    return "\n".join(lines)


def end_source(dynamics: PhysicalDynamics) -> str:
    """The source of ``end_at(state)``: the ``end`` tuple (:func:`end_fields`) at ``state``."""
    state = [f"s{i}" for i in range(dynamics.state_size)]
    lines = [
        "def end_at(state, _tanh=_tanh, _sqrt=_sqrt, _cos=_cos, _sin=_sin):",
        f"    {', '.join(state)}, = state",
    ]
    lines += _derivative_lines(dynamics, state, "e", None, contacts=True)
    lines.append(f"    return ({', '.join(_end_names(dynamics))},)")
    return "\n".join(lines)


def truth_source(dynamics: PhysicalDynamics) -> str:
    """The source of ``truth_at(state, end, applied, time)``: the plant's ``PlantTruth`` at
    ``state`` from its ``end`` tuple (:func:`end_fields`), the applied torques ``applied`` =
    (tau1, tau4) (N*m) and the time (s); rolling torque -(C*tanh + c_b*w) (N*m), dissipated
    power (W) and kinetic energy (J) in the reference's operation order. The fields go straight
    into the instance dict (a frozen dataclass's ``__init__`` costs one ``object.__setattr__``
    per field; the object is the same)."""
    p, phys = dynamics.params, dynamics.physical
    size = dynamics.state_size
    state = [f"s{i}" for i in range(size)]
    lines = [
        "def truth_at(state, end, applied, time, _new=_new, _PlantTruth=_PlantTruth):",
        f"    {', '.join(state)}, = state",
        "    applied1, applied4 = applied",
        f"    {', '.join(_end_names(dynamics))}, = end",
    ]
    if dynamics.load_transfer:
        coulombs, loads = [f"q{i}" for i in range(4)], "(n0, n1, n2, n3)"
    else:
        coulombs = [_lit(c) for c in dynamics._static_spin_coulomb]
        loads = f"({', '.join(_lit(n) for n in dynamics.static_loads)})"
    viscous = _lit(phys.bearing_viscous)
    rates = [f"s{WHEEL_RATE + i}" for i in range(4)]
    vx, vy, om = f"s{TWIST}", f"s{TWIST + 1}", f"s{TWIST + 2}"
    lines += [f"    t{i} = -({coulombs[i]} * th{i} + {viscous} * {rates[i]})" for i in range(4)]
    power = " + ".join(f"(fx{i} * sx{i} + fy{i} * sy{i})" for i in range(4))
    spin = " + ".join(f"t{i} * {rates[i]}" for i in range(4))
    mc, (dx, dy) = p.chassis_mass, p.com_offset
    squares = " + ".join(f"{w} * {w}" for w in rates)
    lines += [
        f"    dissipated = -(0.0 + {power}) - (0.0 + {spin})",
        f"    chassis = {_lit(mc)} * ({vx} * {vx} + {vy} * {vy}) + {_lit(p.yaw_inertia)} * {om} * "
        f"{om}",
        f"    chassis += 2.0 * {_lit(mc)} * {om} * ({_lit(dx)} * {vy} - {_lit(dy)} * {vx})",
        f"    wheels = {_lit(p.wheel_inertia)} * ({squares})",
    ]
    lines += truth_lines(
        vx,
        vy,
        om,
        rates,
        {
            "longitudinal_slip": "(sx0, sx1, sx2, sx3)",
            "lateral_velocity": "(sy0, sy1, sy2, sy3)",
            "lateral_force": "(fy0, fy1, fy2, fy3)",
            "normal_load": loads,
            "constraint_residual": "0.0",
            "multipliers": "()",
            "kinetic_energy": "0.5 * chassis + 0.5 * wheels",
            "rolling_torque": "(t0, t1, t2, t3)",
            "longitudinal_force": "(fx0, fx1, fx2, fx3)",
            "input_power": f"applied1 * {rates[0]} + applied4 * {rates[3]}",
            "dissipated_power": "dissipated",
            "torque": "applied",
        },
    )
    return "\n".join(lines)


def compile_truth_at(dynamics: PhysicalDynamics) -> Callable[..., PlantTruth]:
    """The generated ``truth_at`` of ``dynamics`` (:func:`truth_source`)."""
    return _compiled(truth_source(dynamics), "truth_at")


def _compiled(source: str, name: str) -> Any:
    namespace: dict[str, Any] = {
        "_tanh": math.tanh,
        "_sqrt": math.sqrt,
        "_cos": math.cos,
        "_sin": math.sin,
        "_min": min,
        "_max": max,
        "_new": object.__new__,
        "_PlantTruth": PlantTruth,
    }
    code = compile(source, f"<ssmp physical plant: {name}>", "exec")
    exec(code, namespace)  # source built only from validated parameter floats
    return namespace[name]


def compile_advance(dynamics: PhysicalDynamics) -> Advance:
    """The generated ``advance`` of ``dynamics`` (module doc)."""
    return _compiled(advance_source(dynamics), "advance")


def compile_end_at(dynamics: PhysicalDynamics) -> Callable[[Any], tuple[float, ...]]:
    """The generated ``end_at(state)`` of ``dynamics`` (:func:`end_source`)."""
    return _compiled(end_source(dynamics), "end_at")
