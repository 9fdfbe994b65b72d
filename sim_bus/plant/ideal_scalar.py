"""The ideal plant's RK4 period as one generated function on unpacked floats.

The same idea as :mod:`sim_bus.plant.physical_scalar`: the derivative of
:class:`~sim_bus.plant.body_dynamics.BodyFrameDynamics` unrolled for its constraint set with
every parameter as a literal, the four RK4 stages of ``integrate.rk4_step`` inlined, only the
state components the derivative reads formed at the intermediate stages. Every expression keeps
the operation order of the reference (``BodyFrameDynamics.derivative`` + ``rk4_step``), so the
trajectory is the same float for float (``tests/test_ideal_scalar.py``). Shared, not rewritten:
an expression that two wheels evaluate on the same floats is computed once (the lateral
velocity vy + omega*x_i and its tanh for the wheels of one axle line, vx - omega*y_i for the
constrained wheels of one side), which changes no float.

    advance(state, tau1, tau4, h, substeps) -> new state list

with the held torques in N*m and the substep ``h`` in s.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from sim_bus.plant.body_dynamics import STATE_SIZE, TWIST, WHEEL_RATE, BodyFrameDynamics
from sim_bus.plant.truth_source import truth_lines

IdealAdvance = Callable[..., list[float]]

_READ = (2, TWIST, TWIST + 1, TWIST + 2, *range(WHEEL_RATE, STATE_SIZE))


def _lit(value: float) -> str:
    if not math.isfinite(value):
        raise ValueError(f"ideal plant parameter {value!r} is not finite")
    return f"({float(value)!r})"


def _derivative_lines(dynamics: BodyFrameDynamics, inputs: list[str], out: str) -> list[str]:
    """Source computing ``{out}{i}`` = d(state)/dt component i from the names ``inputs``."""
    (mc, dx, dy, inv_vs, cv, *rest) = dynamics._chassis_constants
    xs, cs = rest[:4], rest[4:]
    inv_r, inv_iw, stab, k_over_r, r, r_over_vs = dynamics._wheel_constants
    vx, vy, om = inputs[TWIST], inputs[TWIST + 1], inputs[TWIST + 2]
    w = inputs[WHEEL_RATE:STATE_SIZE]
    lines = []
    # wheels on one axle line have the same lateral velocity vy + om*x_i (the same expression
    # on the same floats): computed once, and its tanh once
    velocity: dict[str, str] = {}  # source text -> the v{i} holding it
    for i in range(4):
        text = f"{vy} + {om} * {_lit(xs[i])}"
        if text in velocity:
            lines.append(f"    v{i} = {velocity[text]}")
        else:
            velocity[text] = f"v{i}"
            lines += [f"    v{i} = {text}", f"    lt{i} = _tanh(v{i} * {_lit(inv_vs)})"]
    for i in range(4):
        spin = "lt" + velocity[f"{vy} + {om} * {_lit(xs[i])}"][1:]
        lines.append(f"    f{i} = -({_lit(cs[i])} * {spin} + {_lit(cv)} * v{i})")
    if dynamics._has_rolling:
        k = dynamics._rolling
        lines += [
            f"    p0 = tau1 - {_lit(k[0])} * _tanh({w[0]} * {_lit(r_over_vs)})",
            f"    p1 = -{_lit(k[1])} * _tanh({w[1]} * {_lit(r_over_vs)})",
            f"    p2 = -{_lit(k[2])} * _tanh({w[2]} * {_lit(r_over_vs)})",
            f"    p3 = tau4 - {_lit(k[3])} * _tanh({w[3]} * {_lit(r_over_vs)})",
        ]
    else:
        lines += ["    p0 = tau1", "    p1 = 0.0", "    p2 = 0.0", "    p3 = tau4"]
    lines += [
        f"    mc_om = {_lit(mc)} * {om}",
        f"    rx = mc_om * ({vy} + {om} * {_lit(dx)})",
        f"    ry = f0 + f1 + f2 + f3 - mc_om * ({vx} - {om} * {_lit(dy)})",
        f"    rw = f0 * {_lit(xs[0])} + f1 * {_lit(xs[1])} + f2 * {_lit(xs[2])} + f3 * "
        f"{_lit(xs[3])} - mc_om * ({_lit(dx)} * {vx} + {_lit(dy)} * {vy})",
    ]
    sides: dict[str, str] = {}  # vx - om*y_i (source text) -> its name, shared by a side
    for i, yi in dynamics._constrained:
        side = f"{vx} - {om} * {_lit(yi)}"
        if side not in sides:  # (vx - om*y_i) - r*w_i: the left operand is a side's
            sides[side] = f"side{len(sides)}"
            lines.append(f"    {sides[side]} = {side}")
        lines += [
            f"    res{i} = {sides[side]} - {_lit(r)} * {w[i]}",
            f"    drive = p{i} * {_lit(inv_r)} - {_lit(stab)} * res{i}",
            "    rx = rx + drive",
            f"    rw = rw - {_lit(yi)} * drive",
        ]
    m = dynamics._inverse
    lines += [
        f"    {out}{TWIST} = {_lit(m[0])} * rx + {_lit(m[1])} * ry + {_lit(m[2])} * rw",
        f"    {out}{TWIST + 1} = {_lit(m[3])} * rx + {_lit(m[4])} * ry + {_lit(m[5])} * rw",
        f"    {out}{TWIST + 2} = {_lit(m[6])} * rx + {_lit(m[7])} * ry + {_lit(m[8])} * rw",
    ]
    constrained = dict(dynamics._constrained)
    for i in range(4):
        if i in constrained:
            lines.append(
                f"    {out}{WHEEL_RATE + i} = ({out}{TWIST} - {_lit(constrained[i])} * "
                f"{out}{TWIST + 2}) * {_lit(inv_r)} + {_lit(k_over_r)} * res{i}"
            )
        else:
            lines.append(f"    {out}{WHEEL_RATE + i} = p{i} * {_lit(inv_iw)}")
    lines += [
        f"    c = _cos({inputs[2]})",
        f"    s = _sin({inputs[2]})",
        f"    {out}0 = {vx} * c - {vy} * s",
        f"    {out}1 = {vx} * s + {vy} * c",
    ]
    return lines


def _rate_name(out: str, inputs: list[str], index: int) -> str:
    """Derivative component ``index``: computed, or an input passed through (phi, theta_i)."""
    if index == 2:
        return inputs[TWIST + 2]
    if 3 <= index < TWIST:
        return inputs[WHEEL_RATE + index - 3]
    return f"{out}{index}"


def advance_source(dynamics: BodyFrameDynamics) -> str:
    """The source of ``advance`` for ``dynamics`` (module doc)."""
    state = [f"s{i}" for i in range(STATE_SIZE)]
    body: list[str] = []
    stage_inputs = {"a": state}
    inputs = state
    for number, out in enumerate("abcd"):
        stage_inputs[out] = inputs
        body += _derivative_lines(dynamics, inputs, out)
        if out == "d":
            break
        step = "h" if number == 2 else "half"
        stage = [f"t{out}{i}" for i in range(STATE_SIZE)]
        body += [f"    {stage[i]} = s{i} + {step} * {_rate_name(out, inputs, i)}" for i in _READ]
        inputs = stage
    for i in range(STATE_SIZE):
        a, b, c, d = (_rate_name(k, stage_inputs[k], i) for k in "abcd")
        body.append(f"    s{i} = s{i} + sixth * ({a} + 2.0 * ({b} + {c}) + {d})")
    lines = [
        "def advance(state, tau1, tau4, h, substeps):",
        "    half = 0.5 * h",
        "    sixth = h / 6.0",
        f"    {', '.join(state)}, = state",
        "    for _ in range(substeps):",
        *("    " + line for line in body),
        f"    return [{', '.join(state)}]",
    ]
    return "\n".join(lines)


def derivative_source(dynamics: BodyFrameDynamics) -> str:
    """The source of ``derivative(state, tau1, tau4)``: d(state)/dt as a list, the same floats
    as ``BodyFrameDynamics.derivative``: the generated lines that ``advance`` and ``truth_at``
    inline, as one function a test compares with the reference on random states."""
    state = [f"s{i}" for i in range(STATE_SIZE)]
    rates = [_rate_name("a", state, i) for i in range(STATE_SIZE)]
    lines = [
        "def derivative(state, tau1, tau4):",
        f"    {', '.join(state)}, = state",
        *_derivative_lines(dynamics, state, "a"),
        f"    return [{', '.join(rates)}]",
    ]
    return "\n".join(lines)


def truth_source(dynamics: BodyFrameDynamics) -> str:
    """The source of ``truth_at(state, torque, time)``: the ideal plant's ``PlantTruth`` at
    ``state`` with the held torques ``torque`` = (tau1, tau4) (N*m) at ``time`` (s), every field
    in the operation order of the reference ``IdealPlant`` truth: lateral forces
    -(mu N tanh(v/v_s) + c_v v) and rolling torques -(c_rr N r tanh(r w / v_s)) of the truth,
    the constrained wheels' multipliers from the derivative (inlined, the floats of
    :func:`derivative_source`), kinetic energy as ``IdealPlant.kinetic_energy``; sums by the
    built-in ``sum`` as the reference does. The fields go straight into the instance dict (the
    object a frozen dataclass ``__init__`` builds)."""
    p = dynamics.params
    surface = p.surface
    r, vs, cv = p.wheel_radius, surface.smoothing_velocity, surface.lateral_viscous
    state = [f"s{i}" for i in range(STATE_SIZE)]
    vx, vy, om = state[TWIST], state[TWIST + 1], state[TWIST + 2]
    rates = state[WHEEL_RATE:STATE_SIZE]
    lines = [
        "def truth_at(state, torque, time, _tanh=_tanh, _sum=_sum, _max=_max, _abs=_abs, "
        "_new=_new, _PlantTruth=_PlantTruth, _loads=_loads):",
        f"    {', '.join(state)}, = state",
        "    tau1, tau4 = torque",
        *_derivative_lines(dynamics, state, "a"),
    ]
    chassis_x = dynamics._chassis_constants[5:9]
    constrained_y = dict(dynamics._constrained)
    lateral_velocity = []
    constants = zip(p.wheel_x, dynamics._coulomb, dynamics._rolling, strict=True)
    for i, (xi, ci, ki) in enumerate(constants):
        if repr(float(xi)) == repr(float(chassis_x[i])):  # the derivative's v_i: same float
            lateral_velocity.append(f"v{i}")
        else:
            lines.append(f"    tv{i} = {vy} + {om} * {_lit(xi)}")
            lateral_velocity.append(f"tv{i}")
        v = lateral_velocity[i]
        lines += [
            f"    lat{i} = -({_lit(ci)} * _tanh({v} / {_lit(vs)}) + {_lit(cv)} * {v})",
            f"    rol{i} = -({_lit(ki)} * _tanh({_lit(r)} * {rates[i]} / {_lit(vs)}))",
        ]
        if i in constrained_y and _lit(p.wheel_y[i]) == _lit(constrained_y[i]):  # res_i
            lines.append(f"    slip{i} = res{i}")
        else:
            lines.append(
                f"    slip{i} = {vx} - {om} * {_lit(p.wheel_y[i])} - {_lit(r)} * {rates[i]}"
            )
    torques = ("tau1", "0.0", "0.0", "tau4")
    forces = ["0.0"] * 4
    multipliers, residuals = [], []
    for i, _ in dynamics._constrained:
        lines += [
            f"    force{i} = ({torques[i]} + rol{i} - {_lit(p.wheel_inertia)} * "
            f"a{WHEEL_RATE + i}) / {_lit(r)}",
            f"    residual{i} = _abs(res{i})",  # vx - om*y_i - r*w_i, as the reference
        ]
        forces[i] = f"force{i}"
        multipliers.append(f"force{i}")
        residuals.append(f"residual{i}")
    mc, (dx, dy) = p.chassis_mass, p.com_offset
    lateral_power = ", ".join(f"lat{i} * {v}" for i, v in enumerate(lateral_velocity))
    rolling_power = ", ".join(f"rol{i} * {w}" for i, w in enumerate(rates))
    lines += [
        f"    dissipated = -_sum(({lateral_power},)) - _sum(({rolling_power},))",
        f"    chassis = 0.5 * {_lit(mc)} * ({vx} * {vx} + {vy} * {vy}) + {_lit(mc)} * {om} * "
        f"({_lit(dx)} * {vy} - {_lit(dy)} * {vx})",
        f"    chassis += 0.5 * {_lit(p.yaw_inertia)} * {om} * {om}",
        f"    spin = _sum(({', '.join(f'{w} * {w}' for w in rates)},))",
    ]
    lines += truth_lines(
        vx,
        vy,
        om,
        rates,
        {
            "longitudinal_slip": "(slip0, slip1, slip2, slip3)",
            "lateral_velocity": f"({', '.join(lateral_velocity)})",
            "lateral_force": "(lat0, lat1, lat2, lat3)",
            "normal_load": "_loads",
            "constraint_residual": f"_max(({', '.join(residuals)},))",
            "multipliers": f"({', '.join(multipliers)},)",
            "kinetic_energy": f"chassis + 0.5 * {_lit(p.wheel_inertia)} * spin",
            "rolling_torque": "(rol0, rol1, rol2, rol3)",
            "longitudinal_force": f"({', '.join(forces)})",
            "input_power": f"tau1 * {rates[0]} + tau4 * {rates[3]}",
            "dissipated_power": "dissipated",
            "torque": "torque",
        },
    )
    return "\n".join(lines)


def _compiled(source: str, name: str, **names: Any) -> Any:
    namespace: dict[str, Any] = {
        "_tanh": math.tanh,
        "_cos": math.cos,
        "_sin": math.sin,
        **names,
    }
    code = compile(source, f"<ssmp ideal plant: {name}>", "exec")
    exec(code, namespace)  # source built only from validated parameter floats
    return namespace[name]


def compile_advance(dynamics: BodyFrameDynamics) -> IdealAdvance:
    """The generated ``advance`` of ``dynamics`` (module doc)."""
    return _compiled(advance_source(dynamics), "advance")


def compile_derivative(dynamics: BodyFrameDynamics) -> Callable[..., list[float]]:
    """The generated ``derivative`` of ``dynamics`` (:func:`derivative_source`)."""
    return _compiled(derivative_source(dynamics), "derivative")


def compile_truth_at(dynamics: BodyFrameDynamics, truth_class: type) -> Callable[..., Any]:
    """The generated ``truth_at`` of ``dynamics`` (:func:`truth_source`), building instances of
    ``truth_class`` (the ideal plant's ``PlantTruth``)."""
    return _compiled(
        truth_source(dynamics),
        "truth_at",
        _sum=sum,
        _max=max,
        _abs=abs,
        _new=object.__new__,
        _PlantTruth=truth_class,
        _loads=dynamics.normal_loads,
    )
