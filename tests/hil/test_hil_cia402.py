"""HIL: the circle with ``drivers.protocol: cia402`` over real SocketCAN, against native.

``ssmp plant`` (its emulated CiA 402 drives, node ids 1 and 2) and the daemon ``ssmp run`` run
as two processes on vcan0 from config/hil.yaml (physical plant on grass, 50 Hz), with native
and with CiA 402 drives, alternated, CIRCLE_REPEATS times each, each for CIRCLE_RUN_S s of
RUNNING. Checked on the plant's truth log (mean tracking error within 10 % of native's), the
daemon's structured log (no fault, no frame of its own CANopen traffic counted as a rejection)
and the frames candump saw (SDO only before the first Sync; RPDO and TPDO every cycle;
heartbeats). See docs/hil.md and docs/cia402.md. About 2 min inside tools/vcan-run.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from tests.hil.conftest import BusLog, DaemonProcess, HilRig
from tests.hil.test_hil import (
    RUNNING_TIMEOUT_S,
    TRACKING_SETTLED_S,
    desired_path,
    distance_to_polyline,
    polyline_length,
    read_truth_log,
)

pytestmark = pytest.mark.vcan

CIRCLE_RUN_S = 20.0
NATIVE_MARGIN = 1.10  # "as well as native": within 10 %
CIRCLE_REPEATS = 3  # circles per protocol, alternated: the comparison is of their means
NODE_IDS = (1, 2)  # drivers.left_node_id / right_node_id of the default config
SYNC_ID = 0x080
SDO_REQUESTS = frozenset(0x600 + n for n in NODE_IDS)
SDO_ANSWERS = frozenset(0x580 + n for n in NODE_IDS)
RPDOS = frozenset(0x200 + n for n in NODE_IDS)
TPDOS = frozenset(0x180 + n for n in NODE_IDS)
HEARTBEATS = frozenset(0x700 + n for n in NODE_IDS)
PER_SYNC_SHARE = 0.9  # PDOs per Sync and node, allowing for the run's first and last cycles


@dataclass(frozen=True)
class Circle:
    """One circle run ended with SIGTERM."""

    config: Path
    daemon: DaemonProcess
    daemon_exit: int
    plant_exit: int
    bus: BusLog
    truth: dict[str, np.ndarray]

    def settled_rms_error_m(self) -> float:
        """RMS distance (m) of the plant to the path from TRACKING_SETTLED_S on."""
        times = self.truth["time_s"]
        points = np.column_stack((self.truth["x_m"], self.truth["y_m"]))
        error = distance_to_polyline(points, desired_path(self.config, times[-1] + 10.0))
        settled = times >= TRACKING_SETTLED_S
        assert settled.any(), f"the plant simulated only {times[-1]:.1f} s"
        return float(np.sqrt(np.mean(error[settled] ** 2)))


def run_circle(workdir: Path, channel: str, protocol: str) -> Circle:
    with HilRig(workdir, channel) as rig:
        truth_path = workdir / "truth.csv"
        config = rig.write_config(
            f"circle-{protocol}",
            {"sim": {"truth_log": str(truth_path)}, "drivers": {"protocol": protocol}},
        )
        dump = rig.start_candump()
        plant = rig.start_plant(config)
        daemon = rig.start_daemon(config)
        daemon.wait_for_state("RUNNING", timeout_s=RUNNING_TIMEOUT_S)
        rig.run_for(CIRCLE_RUN_S)
        daemon_exit = daemon.terminate()
        bus = dump.stop()
        plant_exit = plant.terminate()
        return Circle(config, daemon, daemon_exit, plant_exit, bus, read_truth_log(truth_path))


@pytest.fixture(scope="module")
def circle_runs(
    vcan_channel: str, can_utils: None, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[dict[str, list[Circle]]]:
    """CIRCLE_REPEATS circles per protocol, alternated native, cia402, native, …"""
    runs: dict[str, list[Circle]] = {"native": [], "cia402": []}
    for _ in range(CIRCLE_REPEATS):
        for protocol, done in runs.items():
            done.append(run_circle(tmp_path_factory.mktemp(protocol), vcan_channel, protocol))
    yield runs


@pytest.fixture(scope="module")
def circles(circle_runs: dict[str, list[Circle]]) -> dict[str, Circle]:
    """The first circle of each protocol."""
    return {protocol: runs[0] for protocol, runs in circle_runs.items()}


def assert_clean(run: Circle, what: str) -> None:
    """RUNNING, never FAULT/ESTOP, both processes exit 0."""
    targets = [e.get("to") for e in run.daemon.transitions()]
    assert "RUNNING" in targets, f"{what}: never RUNNING"
    assert not {"FAULT", "ESTOP"} & set(targets), (
        f"{what}: {[e.line for e in run.daemon.transitions()]}"
    )
    assert run.daemon_exit == 0 and run.plant_exit == 0


@pytest.mark.parametrize("protocol", ["native", "cia402"])
def test_the_circle_runs_without_a_fault_and_ends_cleanly(
    circle_runs: dict[str, list[Circle]], protocol: str
) -> None:
    for index, run in enumerate(circle_runs[protocol]):
        assert_clean(run, f"{protocol} run {index + 1}")


def test_the_cia402_circle_tracks_within_10_percent_of_native(
    circle_runs: dict[str, list[Circle]],
) -> None:
    """Each protocol's distance travelled and settled RMS error are means over its
    CIRCLE_REPEATS runs, compared within 10 % plus the spread of the native runs of this very
    session: one real-time run in the one-CPU guest varies by ~15 % on its own (0.0100–0.0114 m
    native in one CI run; one CiA 402 run of two travelled 13.9 m against 16.7 m on one tree),
    more than the 10 % alone allows, so the machine's own run-to-run noise, measured beside the
    comparison, is part of the bound."""
    for protocol, runs in circle_runs.items():  # a faulted run stopped: nothing to compare
        for index, run in enumerate(runs):
            assert_clean(run, f"{protocol} run {index + 1}")
    travelled = {
        p: [polyline_length(np.column_stack((r.truth["x_m"], r.truth["y_m"]))) for r in runs]
        for p, runs in circle_runs.items()
    }
    native_travelled, cia402_travelled = (
        float(np.mean(travelled[p])) for p in ("native", "cia402")
    )
    spread = float(np.ptp(travelled["native"]))  # this session's own run-to-run noise
    assert cia402_travelled >= (2.0 - NATIVE_MARGIN) * native_travelled - spread, travelled
    errors = {p: [r.settled_rms_error_m() for r in runs] for p, runs in circle_runs.items()}
    native_error, cia402_error = (float(np.mean(errors[p])) for p in ("native", "cia402"))
    spread = float(np.ptp(errors["native"]))
    assert cia402_error <= NATIVE_MARGIN * native_error + spread, (
        f"settled RMS path error (mean of {CIRCLE_REPEATS} runs): cia402 {cia402_error:.4f} m, "
        f"native {native_error:.4f} m (+ its runs' spread {spread:.4f} m); runs {errors}"
    )


def test_the_daemon_counts_none_of_its_canopen_traffic_as_rejections(
    circles: dict[str, Circle],
) -> None:
    stats = circles["cia402"].daemon.events("stats")
    assert stats, "the daemon logged no event=stats"
    assert stats[-1].number("rejected") == 0, stats[-1].line


def test_sdo_only_before_the_first_sync_then_pdos_every_cycle(circles: dict[str, Circle]) -> None:
    frames = [f for f in circles["cia402"].bus.frames if not f.extended]
    syncs = [f.timestamp for f in frames if f.can_id == SYNC_ID]
    assert syncs, "no Sync on the bus"
    first_sync = syncs[0]
    sdo = [f for f in frames if f.can_id in SDO_REQUESTS]
    assert sdo, "the daemon configured the drives without SDO?"
    late = [f for f in sdo if f.timestamp >= first_sync]
    assert not late, f"{len(late)} SDO requests after the first Sync, first 0x{late[0].can_id:X}"
    assert {f.can_id for f in frames if f.can_id in SDO_ANSWERS} == SDO_ANSWERS
    for ids, what in ((RPDOS, "RPDO 1"), (TPDOS, "TPDO 1")):
        for can_id in ids:
            count = sum(1 for f in frames if f.can_id == can_id)
            assert count >= PER_SYNC_SHARE * len(syncs), (
                f"{what} 0x{can_id:X}: {count} frames for {len(syncs)} Syncs"
            )
    assert {f.can_id for f in frames if f.can_id in HEARTBEATS} == HEARTBEATS
