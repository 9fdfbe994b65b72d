"""``drivers.protocol: cia402`` in the lockstep simulator: the firmware's CiA 402 adapters
against the simulator's emulated CiA 402 drives, in closed loop, on one thread and one clock.

The circle runs on the HIL configuration (physical plant on grass, 50 Hz: config/hil.yaml) for
a short, cheap run that still settles; the same run with native drives is the yardstick.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import can
import pytest

from firmware_py.runtime.daemon import explicit_reset
from firmware_py.runtime.firmware import build_firmware, stop_safely
from firmware_py.safety.supervisor import FaultReason, State
from hal.bus import open_bus
from hal.clock import SimClock
from hal.codec import Codec
from hal.frame_port import frame_of
from hal.packed import Frame
from sim_bus.node import SimulatorNode
from ssmp_tools.settings import load_config
from ssmp_tools.simulation import (
    build_plant,
    initial_pose,
    run_simulation,
    simulator_node,
)

REPO = Path(__file__).resolve().parents[1]
HIL_CONFIG = REPO / "config" / "hil.yaml"
CIRCLE_S = 20.0
FINAL_ERROR_BOUND_M = 0.1
NATIVE_MARGIN = 1.10  # "as well as native": within 10 % of its final error
NODE_IDS = (1, 2)
SDO_REQUESTS = frozenset(0x600 + n for n in NODE_IDS)
RPDOS = frozenset(0x200 + n for n in NODE_IDS)
_CHANNELS = itertools.count()


def config(protocol: str, duration_s: float = CIRCLE_S, **sim: Any) -> dict[str, Any]:
    return load_config(
        HIL_CONFIG,
        {
            "drivers": {"protocol": protocol},
            "sim": {"duration_s": duration_s, **sim},
        },
    )


def recording(frames: list[tuple[int, int]]) -> Callable[[SimulatorNode], None]:
    """A node hook that records (id, Syncs seen before it) of every frame the firmware sends."""

    def hook(node: SimulatorNode) -> None:
        handle = node.handle

        def recorded(frame: Frame) -> None:
            frames.append((frame[0], node.syncs_seen))
            handle(frame)

        node.handle = recorded  # type: ignore[method-assign]

    return hook


@pytest.fixture(scope="module")
def circles() -> dict[str, Any]:
    """The same circle with native and with CiA 402 drives (and the CiA 402 run's frames)."""
    frames: list[tuple[int, int]] = []
    native = run_simulation(config("native"))
    cia402 = run_simulation(config("cia402"), node_hook=recording(frames))
    return {"native": native, "cia402": cia402, "frames": frames}


def test_the_cia402_circle_tracks_as_well_as_native(circles: dict[str, Any]) -> None:
    native, cia402 = circles["native"].report, circles["cia402"].report
    assert native["faults"] == [] and cia402["faults"] == []
    assert cia402["final_position_error_m"] < FINAL_ERROR_BOUND_M
    assert cia402["final_position_error_m"] <= NATIVE_MARGIN * native["final_position_error_m"], (
        f"cia402 {cia402['final_position_error_m']:.5f} m, "
        f"native {native['final_position_error_m']:.5f} m"
    )
    assert cia402["rms_position_error_m"] <= NATIVE_MARGIN * native["rms_position_error_m"]


def test_the_firmware_counts_none_of_its_canopen_traffic_as_rejections(
    circles: dict[str, Any],
) -> None:
    assert circles["cia402"].report["rejected_frames"] == {}
    node = circles["cia402"].node
    assert node.sent["0x181"] > 0 and node.sent["0x701"] > 0  # TPDOs and heartbeats went out


def test_the_plant_is_driven_by_the_cia402_drives_torque(circles: dict[str, Any]) -> None:
    node = circles["cia402"].node
    assert [d.state_code for d in node.drivers] == [1, 1]  # OPERATION ENABLED at the end
    assert any(abs(t) > 0.1 for t in node.applied_torques)  # ‰ × 0x6076, not zero


def test_no_sdo_request_after_the_loops_first_tick(circles: dict[str, Any]) -> None:
    frames = circles["frames"]
    sdo = [syncs for frame_id, syncs in frames if frame_id in SDO_REQUESTS]
    assert sdo, "the start-up configures the drives by SDO"
    assert max(sdo) == 0, f"{sum(1 for s in sdo if s)} SDO requests after the first Sync"
    rpdo_syncs = {syncs for frame_id, syncs in frames if frame_id in RPDOS}
    assert len(rpdo_syncs) > 0.9 * CIRCLE_S * 50  # state changes and torque: RPDO every tick


def test_lockstep_with_cia402_is_deterministic() -> None:
    first = run_simulation(config("cia402", duration_s=2.0)).report
    second = run_simulation(config("cia402", duration_s=2.0)).report
    assert first["final_position_error_m"] == second["final_position_error_m"]
    assert first["rms_torque_nm"] == second["rms_torque_nm"]


def test_the_explicit_reset_clears_a_drive_fault_by_controlword_bit_7_in_the_loop() -> None:
    cfg = config("cia402")
    clock = SimClock()
    codec = Codec.default()
    channel = f"sim-cia402-{next(_CHANNELS)}"
    firmware_bus = open_bus(
        {**cfg["bus"], "interface": "lockstep", "channel": channel},
        codec=codec,
        apply_filters=False,
    )
    node_bus = can.Bus(interface="lockstep", channel=channel)
    plant = build_plant(cfg)
    node = simulator_node(cfg, plant, node_bus, clock)
    controlwords: list[int] = []
    handle = node.handle

    def recorded(msg: can.Message) -> None:
        if msg.arbitration_id == 0x201:
            controlwords.append(int.from_bytes(msg.data[:2], "little"))
        handle(frame_of(msg))  # the node speaks compact frames

    node_bus.answer_with(recorded)
    loop = build_firmware(cfg, clock, bus=firmware_bus, codec=codec)
    loop.settings = replace(loop.settings, collect_timeout_s=0.0, collect_poll=False)
    plant.reset(*initial_pose(loop.trajectory, (0.0, 0.0, 0.0)))
    loop.supervisor.start()
    period = 1.0 / cfg["controller"]["rate_hz"]
    ticks = itertools.count()

    def run_until(done: Callable[[], bool], limit_s: float) -> None:
        for _ in range(round(limit_s / period)):
            now = next(ticks) * period
            clock.sleep_until(now)
            loop.tick(now)
            if done():
                return
        pytest.fail(f"not reached within {limit_s} s; state {loop.supervisor.state.name}")

    try:
        run_until(lambda: loop.supervisor.state is State.RUNNING, 1.0)
        node.drivers.left.inject_fault("over_current")
        run_until(lambda: loop.supervisor.state is State.FAULT, 1.0)
        assert loop.supervisor.reason is FaultReason.DRIVER_FAULT
        assert 0x0080 not in controlwords
        assert explicit_reset(loop, "test")
        run_until(lambda: loop.supervisor.state is State.RUNNING, 3.0)
        assert 0x0080 in controlwords  # the fault reset went out as controlword bit 7
        edge = controlwords.index(0x0080)
        assert controlwords[edge - 1] & 0x0080 == 0  # low before high: a rising edge
    finally:
        stop_safely(loop)
        node.close()
        node_bus.shutdown()
        firmware_bus.shutdown()


def test_a_sim_faults_driver_fault_latches_the_cia402_drive_and_is_in_the_truth_log() -> None:
    cfg = config(
        "cia402",
        duration_s=3.0,
        faults=[
            {
                "kind": "driver_fault",
                "node": "driverR",
                "fault": "over_temperature",
                "start_s": 1.0,
                "end_s": 2.0,
            }
        ],
    )
    outcome = run_simulation(cfg)
    assert outcome.node is not None
    assert any("driver_fault" in line for line in outcome.report["faults"]), outcome.report
    log = outcome.node.truth_log
    times = log.column("time_s")
    state_r, faults_r = log.column("driver_r_state"), log.column("driver_r_faults")
    assert set(state_r[times < 0.9].tolist()) >= {1}  # enabled before the fault
    after = times > 1.05
    assert set(state_r[after].tolist()) == {2}  # FAULT: the loop does not reset on its own
    assert set(faults_r[after].tolist()) == {2}  # OVER_TEMPERATURE bit (0x4310)
    assert 2 not in set(log.column("driver_l_state").tolist())  # the other side did not fault


def test_the_drives_heartbeats_run_on_the_simulated_clock() -> None:
    frames: list[tuple[int, int]] = []
    cfg = config("cia402", duration_s=2.0)
    outcome = run_simulation(cfg, node_hook=recording(frames))
    assert outcome.node is not None
    # drivers.heartbeat_timeout_s / 3, written to 0x1017 at start-up (whole ms)
    period_s = int(cfg["drivers"]["heartbeat_timeout_s"] * 1e3 / 3.0) * 1e-3
    simulated_s = outcome.node.time
    for node_id in NODE_IDS:
        sent = outcome.node.sent[f"0x{0x700 + node_id:03X}"]
        assert sent == pytest.approx(simulated_s / period_s, abs=2)
