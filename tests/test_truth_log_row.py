"""One truth-log row holds the truth's fields and slip_ratio() of each wheel, bit for bit."""

from __future__ import annotations

import math
import random
import struct
from types import SimpleNamespace

from sim_bus.truth_log import COLUMNS, SLIP_RATIO_FLOOR_M_S, TruthLog, slip_ratio

RADIUS = 0.254


def _bits(value: float) -> bytes:
    return struct.pack("=d", value)


def _truth(rng: random.Random, slips: tuple[float, ...], rates: tuple[float, ...]):
    def four() -> tuple[float, ...]:
        return tuple(rng.uniform(-5.0, 5.0) for _ in range(4))

    return SimpleNamespace(
        x=rng.uniform(-10, 10),
        y=rng.uniform(-10, 10),
        phi=rng.uniform(-7, 7),
        vx=rng.uniform(-2, 2),
        vy=rng.uniform(-0.1, 0.1),
        omega=rng.uniform(-1, 1),
        wheel_angle=four(),
        wheel_rate=rates,
        longitudinal_slip=slips,
        lateral_velocity=four(),
        lateral_force=four(),
    )


def test_rows_hold_the_truth_and_the_slip_ratio_function_bit_for_bit() -> None:
    rng = random.Random(5)
    floor_rate = SLIP_RATIO_FLOOR_M_S / RADIUS
    cases = [  # (slips, wheel rates): ties of |r*w| and |v|, the floor, signed zeros, reverse
        ((0.0, -0.0, 0.0, -0.0), (0.0, -0.0, -0.0, 0.0)),
        ((-2.0 * RADIUS, 0.01, -0.01, 0.0), (1.0, floor_rate, -floor_rate, 1e-9)),
        ((0.3, -0.3, 1e-3, -1e-3), (-3.0, 3.0, 0.1, -0.1)),
    ]
    cases += [
        (
            tuple(rng.choice((rng.uniform(-1, 1), rng.uniform(-1e-3, 1e-3))) for _ in range(4)),
            tuple(rng.choice((rng.uniform(-40, 40), rng.uniform(-0.3, 0.3))) for _ in range(4)),
        )
        for _ in range(300)
    ]
    log = TruthLog(RADIUS)
    truths = []
    for k, (slips, rates) in enumerate(cases):
        truth = _truth(rng, slips, rates)
        truths.append(truth)
        log.record(0.002 * k, k % 256, truth, (3.0, -4.0), (1, 2), (0, 64))
    rows = log.as_array()
    index = {name: i for i, name in enumerate(COLUMNS)}
    for k, truth in enumerate(truths):
        row = rows[k]
        for wheel in range(4):
            expected = slip_ratio(truth.longitudinal_slip[wheel], truth.wheel_rate[wheel], RADIUS)
            assert _bits(row[index[f"slip_ratio{wheel + 1}"]]) == _bits(expected)
            assert _bits(row[index[f"w{wheel + 1}_rad_s"]]) == _bits(truth.wheel_rate[wheel])
            assert row[index[f"lateral_force{wheel + 1}_n"]] == truth.lateral_force[wheel]
        assert (row[index["x_m"]], row[index["omega_rad_s"]]) == (truth.x, truth.omega)
        assert row[index["sync_counter"]] == k % 256
        assert tuple(row[-6:]) == (3.0, -4.0, 1.0, 2.0, 0.0, 64.0)
    ratios = rows[:, index["slip_ratio1"]]
    assert math.isclose(ratios[1], 2.0 * RADIUS / max(RADIUS, RADIUS, SLIP_RATIO_FLOOR_M_S))
