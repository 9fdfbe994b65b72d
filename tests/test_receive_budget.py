"""The receive budget: bounded drains, defaults a 1 Mbit/s bus cannot exceed, flood counting."""

from __future__ import annotations

import math
import re

import pytest

from firmware_py.safety.receive_budget import (
    MIN_FRAME_BITS,
    FloodMonitor,
    ReceiveBudget,
    ReceiveBudgetError,
    max_frames_per_second,
)
from firmware_py.safety.supervisor import FaultReason, Health, State, Supervisor, SupervisorLimits


def test_the_shortest_classical_frame_is_47_bits():
    fields = {"SOF": 1, "id": 11, "RTR": 1, "IDE": 1, "r0": 1, "DLC": 4, "CRC": 15}
    fields |= {"CRC delimiter": 1, "ACK": 2, "EOF": 7, "intermission": 3}
    assert sum(fields.values()) == MIN_FRAME_BITS
    assert max_frames_per_second(1_000_000) == pytest.approx(21_276.6, abs=0.1)


@pytest.mark.parametrize(("rate_hz", "frames"), [(500.0, 43), (50.0, 426), (1000.0, 22)])
def test_default_frame_budget_is_a_full_bus_period(rate_hz, frames):
    budget = ReceiveBudget.for_bus(1.0 / rate_hz, 1_000_000)
    assert budget.max_frames == frames
    # a saturated 1 Mbit/s bus delivers fewer frames in one period than the budget
    assert max_frames_per_second(1_000_000) / rate_hz <= budget.max_frames
    assert budget.max_time_s == pytest.approx(0.25 / rate_hz)


def test_configured_values_take_precedence():
    budget = ReceiveBudget.for_bus(0.002, 1_000_000, max_frames=10, max_time_s=0.0003)
    assert (budget.max_frames, budget.max_time_s) == (10, 0.0003)


def _drain(queue: list[int], budget: ReceiveBudget, cost_s: float) -> tuple[int, bool]:
    """FirmwareIO's drain rule on a simulated queue (each frame costs ``cost_s``): it stops at
    the first exhausted limit (tests/test_safety_wiring.py drains the real IO)."""
    read, elapsed = 0, 0.0
    while queue:
        if read >= budget.max_frames or elapsed >= budget.max_time_s:
            return read, True
        queue.pop()
        read += 1
        elapsed += cost_s
    return read, False


def test_a_flood_ends_in_fault_within_a_few_ticks_while_every_tick_still_finishes():
    period = 0.02
    budget = ReceiveBudget.for_bus(period, 1_000_000)
    monitor = FloodMonitor()
    sup = Supervisor(SupervisorLimits(flood_ticks=3))
    sup.start()
    queue: list[int] = []
    sent_syncs = 0
    for tick in range(10):
        queue.extend(range(134))  # 6 700 frames/s at 50 Hz, 0.3 ms of decoding each
        read, exhausted = _drain(queue, budget, cost_s=0.0003)
        assert read <= budget.max_frames
        sent_syncs += 1  # the tick goes on: Sync and commands are sent
        health = Health(
            now=tick * period,
            encoder_age=(0.001,) * 4,
            encoder_valid=(True,) * 4,
            localization_age=0.001,
            driver_age=(0.002, 0.002),
            driver_fault=(False, False),
            driver_enabled=(True, True),
            rejected_frames=0,
            consecutive_misses=0,
            flood_ticks=monitor.record(exhausted),
        )
        if sup.update(health) is State.FAULT:
            break
    assert sup.reason is FaultReason.RECEIVE_FLOOD
    assert tick <= 3
    assert sent_syncs == tick + 1


def test_the_monitor_counts_exhausted_ticks_in_a_row():
    monitor = FloodMonitor()
    assert [monitor.record(x) for x in (True, True, False, True)] == [1, 2, 0, 1]
    assert monitor.consecutive == 1


@pytest.mark.parametrize(
    ("kwargs", "key"),
    [
        ({"max_frames": 0, "max_time_s": 0.001}, "safety.receive_max_frames"),
        ({"max_frames": 5, "max_time_s": math.inf}, "safety.receive_max_time_s"),
    ],
)
def test_unusable_budgets_name_their_key(kwargs, key):
    with pytest.raises(ReceiveBudgetError, match=re.escape(key)):
        ReceiveBudget(**kwargs)


def test_an_unusable_bitrate_names_its_key():
    with pytest.raises(ReceiveBudgetError, match=r"bus\.bitrate"):
        max_frames_per_second(0)
