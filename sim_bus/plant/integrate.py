"""Classical fixed-step Runge-Kutta 4 on a state held as a list of floats, and its stability."""

from __future__ import annotations

from collections.abc import Callable, Sequence

Derivative = Callable[[Sequence[float]], list[float]]

RK4_REAL_AXIS_LIMIT = 2.785293563405282
"""|h*mu| at which classical RK4 loses stability for a real negative eigenvalue mu."""


def rk4_step(derivative: Derivative, state: Sequence[float], h: float) -> list[float]:
    """One classical RK4 step of size ``h`` (s) of ds/dt = derivative(s)."""
    half = 0.5 * h
    k1 = derivative(state)
    k2 = derivative([s + half * d for s, d in zip(state, k1, strict=True)])
    k3 = derivative([s + half * d for s, d in zip(state, k2, strict=True)])
    k4 = derivative([s + h * d for s, d in zip(state, k3, strict=True)])
    sixth = h / 6.0
    return [
        s + sixth * (a + 2.0 * (b + c) + d)
        for s, a, b, c, d in zip(state, k1, k2, k3, k4, strict=True)
    ]


def rk4_amplification(z: complex) -> complex:
    """Amplification factor R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24 of RK4 for y' = mu y, z = h mu."""
    return 1.0 + z * (1.0 + z * (0.5 + z * (1.0 / 6.0 + z / 24.0)))


def rk4_stable_step(eigenvalue: complex, tolerance: float = 1e-12) -> float:
    """Largest h (s) with |R(h*eigenvalue)| <= 1 on [0, h] for a decaying mode (Re <= 0).

    A (numerically) zero eigenvalue gives infinity. Scans the ray h*eigenvalue outward and
    bisects the first exit from the stability region.
    """
    magnitude = abs(eigenvalue)
    if magnitude < 1e-9:
        return float("inf")
    if eigenvalue.real > 1e-9 * magnitude:
        raise ValueError(f"eigenvalue: {eigenvalue!r} grows; no step size is stable")
    direction = eigenvalue / magnitude
    step = 0.01
    low = 0.0
    while abs(rk4_amplification(direction * (low + step))) <= 1.0 + tolerance:
        low += step
        if low > 10.0:
            return float("inf")
    high = low + step
    for _ in range(60):
        middle = 0.5 * (low + high)
        if abs(rk4_amplification(direction * middle)) <= 1.0 + tolerance:
            low = middle
        else:
            high = middle
    return low / magnitude
