"""HIL scenarios over real SocketCAN: ``ssmp plant`` and ``ssmp run`` as two processes on vcan0.

Each scenario starts a candump recorder, the plant (physical plant on grass, config/hil.yaml)
and the daemon, drives one situation and checks it on three independent records: the daemon's
structured log (``event=state``/``event=stats``), the frames on the bus as candump saw them
(decoded with cantools from the DBC) and, for tracking, the plant's truth log. Rates and
thresholds come from the resolved config; tolerances fit a non-real-time guest (round trips up
to several ms, stalls). The CiA 402 scenario runs the adapter and the emulated drive in this
process, each on its own SocketCAN socket. See docs/hil.md.

Timings: the circle run is ~20 s of tracking, the fault scenarios 4-12 s each; the file takes
about 70 s inside tools/vcan-run.
"""

from __future__ import annotations

import itertools
import re
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

import can
import canopen
import numpy as np
import pytest

from firmware_py.config import load_config, trajectory_section
from firmware_py.trajectory import make_trajectory
from hal.drivers import cia402_od as od
from hal.drivers.base import DriverSide, DriverState
from hal.drivers.cia402 import Cia402Driver
from hal.e2e import ALIVE_COUNTER_MODULUS, frame_crc
from sim_bus.cia402_drive import DrivePowerState, EmulatedCia402Drive
from ssmp_tools.settings import sim_settings
from tests.hil.conftest import (
    DBC_PATH,
    BusFrame,
    BusLog,
    DaemonProcess,
    HilRig,
    LogEvent,
    LoggedFrame,
    cansend,
    dbc,
)

pytestmark = pytest.mark.vcan

RUNNING_TIMEOUT_S = 30.0  # daemon ready -> RUNNING (startup_timeout_s of hil.yaml is 5 s)
REACTION_TIMEOUT_S = 10.0  # an injected event -> the daemon's transition
STATS_TIMEOUT_S = 5.0  # the daemon logs event=stats every second
CIRCLE_RUN_S = 20.0
TRACKING_SETTLED_S = 10.0  # path error bound applies from this plant time on
PATH_BOUND_M = 0.5
PATH_BOUND_ANY_TIME_M = 1.0
ENCODER_SILENT_AT_S = 8.0  # plant time of the encoder-1 silence
DRIVER_SILENT_AT_S = 6.0  # plant time of the driver-L silence
ESTOP_AFTER_S = 2.0  # of RUNNING
AFTER_REACTION_S = 0.5  # keep running this long after the reaction, to see zero torque last
MIN_ZERO_COMMANDS = 10  # zero-torque commands per side expected after a reaction
TIMING_SLACK_S = 0.01  # the daemon stamps frames with the tick start, before candump's time
DETECTION_SLACK_S = 0.5  # a detection may come this much after its timeout in the guest
TRICKLE_FRAMES = 12
TRICKLE_RATE_HZ = 3.0
REJECT_SLACK = 5  # rejections the daemon may count beyond the injected ones (guest hiccups)
MOVING_TORQUE_NM = 0.05

GARBAGE_ID = 0x030  # WheelEncoder1's id with a 4-byte payload: WRONG_DLC
GARBAGE_DATA = bytes.fromhex("DEADBEEF")
CONTROL_FRAMES = frozenset(
    {
        "Sync",
        "TorqueCommandL",
        "TorqueCommandR",
        "ControllerHeartbeat",
        "WheelEncoder1",
        "WheelEncoder2",
        "WheelEncoder3",
        "WheelEncoder4",
        "LocalizationPose",
        "LocalizationTwist",
        "DriverStatusL",
        "DriverStatusR",
        "OdometryPose",
        "OdometryTwist",
    }
)
ANSWERED_PER_SYNC = (
    "WheelEncoder1",
    "WheelEncoder2",
    "WheelEncoder3",
    "WheelEncoder4",
    "LocalizationPose",
    "LocalizationTwist",
)
DECODED_LINE = re.compile(r" :: (?P<name>\w+)\(.*\)$")

CIA402_NODE_ID = 5
CIA402_RATED_NM = 10.0
CIA402_TORQUE_NM = 2.5
CIA402_WAIT_S = 10.0


# ------------------------------------------------------------------ helpers: frames and state


def frame_id(name: str) -> int:
    """The DBC id of frame ``name``."""
    return int(dbc().get_message_by_name(name).frame_id)


def e2e_payload(
    name: str, signals: Mapping[str, float], *, counter: int = 0, corrupt_crc: bool = False
) -> bytes:
    """The 8-byte payload of DBC frame ``name`` (cantools packs it) with the E2E CRC of
    hal.e2e in byte 0, or its complement when ``corrupt_crc``."""
    message = dbc().get_message_by_name(name)
    data = bytearray(message.encode({**signals, "CRC": 0, "AliveCounter": counter}))
    data[0] = frame_crc(message.frame_id, data)
    if corrupt_crc:
        data[0] ^= 0xFF
    return bytes(data)


def choice_code(frame: str, signal: str, label: str) -> int:
    """The raw value of ``label`` in the DBC value table of ``frame``.``signal``."""
    table = dbc().get_message_by_name(frame).get_signal_by_name(signal).choices or {}
    for code, value in table.items():
        if str(value) == label:
            return int(code)
    raise KeyError(f"{frame}.{signal} has no value {label!r} (values: {list(table.values())})")


def heartbeat_state(label: str) -> int:
    """ControllerHeartbeat.State code of ``label`` (``Running``, ``Fault``, ...) from the DBC."""
    return choice_code("ControllerHeartbeat", "State", label)


def is_zero_command(frame: BusFrame) -> bool:
    """Enable 0 and TorqueSetpoint 0."""
    return frame.signals["Enable"] == 0 and frame.signals["TorqueSetpoint"] == 0


def is_driving_command(frame: BusFrame) -> bool:
    """Enable 1 and a torque that moves the platform."""
    return frame.signals["Enable"] == 1 and abs(frame.signals["TorqueSetpoint"]) > MOVING_TORQUE_NM


def first_heartbeat_in(log: BusLog, label: str) -> BusFrame:
    """The first ControllerHeartbeat whose State is ``label``."""
    code = heartbeat_state(label)
    for frame in log.decoded("ControllerHeartbeat"):
        if frame.signals["State"] == code:
            return frame
    states = Counter(f.signals["State"] for f in log.decoded("ControllerHeartbeat"))
    pytest.fail(f"no ControllerHeartbeat with State {label} ({code}) on the bus; states {states}")


def assert_heartbeat_reason(heartbeat: BusFrame, label: str) -> None:
    """The heartbeat's FaultReason is ``label`` of the DBC table."""
    code = choice_code("ControllerHeartbeat", "FaultReason", label)
    assert heartbeat.signals["FaultReason"] == code, (
        f"heartbeat FaultReason {heartbeat.signals['FaultReason']}, expected {label} ({code})"
    )


def assert_zero_torque_after(log: BusLog, label: str) -> BusFrame:
    """Both sides drove before the first heartbeat in state ``label`` and sent only
    zero-torque, disabled commands after it (at least MIN_ZERO_COMMANDS each); that heartbeat."""
    heartbeat = first_heartbeat_in(log, label)
    since = heartbeat.timestamp
    for side in ("L", "R"):
        commands = log.decoded(f"TorqueCommand{side}")
        before = [c for c in commands if c.timestamp < since]
        after = [c for c in commands if c.timestamp > since]
        assert any(is_driving_command(c) for c in before), (
            f"TorqueCommand{side}: no driving command before the {label} heartbeat"
        )
        assert len(after) >= MIN_ZERO_COMMANDS, (
            f"TorqueCommand{side}: only {len(after)} commands after the {label} heartbeat"
        )
        wrong = [c for c in after if not is_zero_command(c)]
        assert not wrong, (
            f"TorqueCommand{side}: {len(wrong)} of {len(after)} commands after the {label} "
            f"heartbeat are not zero/disabled, first at {wrong[0].timestamp - since:.3f} s: "
            f"{dict(wrong[0].signals)}"
        )
    return heartbeat


def transitions_after(daemon: DaemonProcess, event: LogEvent) -> list[str]:
    """The transition lines logged after ``event``."""
    return [e.line for e in daemon.transitions() if e.index > event.index]


# ------------------------------------------------------------------ helpers: truth and path


def read_truth_log(path: Path) -> dict[str, np.ndarray]:
    """The plant's truth CSV (sim_bus.truth_log): column name -> values."""
    assert path.is_file(), f"the plant wrote no truth log at {path}"
    header = path.read_text(encoding="utf-8").partition("\n")[0].split(",")
    rows = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    assert rows.shape[0] > 0, f"truth log {path} has no rows"
    return {name: rows[:, index] for index, name in enumerate(header)}


def desired_path(config: Path, until_s: float, step_s: float = 0.02) -> np.ndarray:
    """World-frame (x, y) of the configured trajectory sampled over [0, until_s] (shape N x 2)."""
    trajectory = make_trajectory(trajectory_section(load_config(config)))
    times = np.arange(0.0, until_s + step_s, step_s)
    return np.array([(s.x, s.y) for s in map(trajectory.sample, times)])


def distance_to_polyline(points: np.ndarray, path: np.ndarray) -> np.ndarray:
    """Distance (m) of each point (N x 2) to the polyline ``path`` (M x 2)."""
    start, segment = path[:-1], np.diff(path, axis=0)
    length2 = np.maximum(np.einsum("ij,ij->i", segment, segment), 1e-18)
    out = np.empty(len(points))
    for first in range(0, len(points), 256):
        chunk = points[first : first + 256]
        rel = chunk[:, None, :] - start[None, :, :]
        along = np.clip(np.einsum("nmj,mj->nm", rel, segment) / length2, 0.0, 1.0)
        nearest = start[None, :, :] + along[..., None] * segment[None, :, :]
        out[first : first + 256] = np.linalg.norm(chunk[:, None, :] - nearest, axis=2).min(axis=1)
    return out


def polyline_length(points: np.ndarray) -> float:
    """Length (m) of the polyline through ``points``."""
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())


# ------------------------------------------------------------------ scenario 1 and 6: the circle


@dataclass(frozen=True)
class CircleRun:
    """Everything recorded by one circle run ended with SIGTERM."""

    config: Path
    daemon: DaemonProcess
    daemon_exit: int
    plant_exit: int
    sigterm_at: float  # Unix time (s) the daemon was sent SIGTERM: candump's clock
    bus: BusLog
    truth: dict[str, np.ndarray]


@pytest.fixture(scope="module")
def circle_run(
    vcan_channel: str, can_utils: None, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[CircleRun]:
    """Track the circle for CIRCLE_RUN_S s of RUNNING, then SIGTERM the daemon and the plant."""
    workdir = tmp_path_factory.mktemp("circle")
    with HilRig(workdir, vcan_channel) as rig:
        truth_path = workdir / "truth.csv"
        config = rig.write_config("circle", {"sim": {"truth_log": str(truth_path)}})
        dump = rig.start_candump()
        plant = rig.start_plant(config)
        daemon = rig.start_daemon(config)
        daemon.wait_for_state("RUNNING", timeout_s=RUNNING_TIMEOUT_S)
        rig.run_for(CIRCLE_RUN_S)
        sigterm_at = time.time()
        daemon_exit = daemon.terminate()
        bus = dump.stop()
        plant_exit = plant.terminate()
        yield CircleRun(
            config,
            daemon,
            daemon_exit,
            plant_exit,
            sigterm_at,
            bus,
            read_truth_log(truth_path),
        )


def test_circle_is_tracked_on_the_physical_plant_without_a_fault(circle_run: CircleRun) -> None:
    targets = [e.get("to") for e in circle_run.daemon.transitions()]
    assert "RUNNING" in targets
    assert not {"FAULT", "ESTOP"} & set(targets), [e.line for e in circle_run.daemon.transitions()]
    truth = circle_run.truth
    times = truth["time_s"]
    assert times[-1] >= 0.8 * CIRCLE_RUN_S, f"the plant simulated only {times[-1]:.1f} s"
    points = np.column_stack((truth["x_m"], truth["y_m"]))
    error = distance_to_polyline(points, desired_path(circle_run.config, times[-1] + 10.0))
    settled = times >= TRACKING_SETTLED_S
    assert error[settled].max() < PATH_BOUND_M, (
        f"path error after {TRACKING_SETTLED_S:g} s up to {error[settled].max():.3f} m"
    )
    assert error.max() < PATH_BOUND_ANY_TIME_M
    # The daemon follows the trajectory in wall time; the plant's clock may lag it (it clamps
    # long stalls), so the distance travelled is compared with the path over the Sync span.
    syncs = circle_run.bus.decoded("Sync")
    span = syncs[-1].timestamp - syncs[0].timestamp
    travelled = polyline_length(points)
    ahead = polyline_length(desired_path(circle_run.config, span))
    behind = polyline_length(desired_path(circle_run.config, span - 2.0))
    assert 0.9 * behind <= travelled <= 1.05 * ahead + 0.2, (
        f"travelled {travelled:.2f} m, the path over the {span:.1f} s run is "
        f"{behind:.2f}..{ahead:.2f} m"
    )


def test_candump_log_decodes_completely_with_cantools(circle_run: CircleRun) -> None:
    log_path = circle_run.bus.path
    lines = log_path.read_text(encoding="utf-8").splitlines()
    assert len(lines) > 1000, f"only {len(lines)} frames recorded"
    with log_path.open(encoding="utf-8") as stdin:
        done = subprocess.run(
            [sys.executable, "-m", "cantools", "decode", "--single-line", str(DBC_PATH)],
            stdin=stdin,
            capture_output=True,
            text=True,
            timeout=600,
            check=False,
        )
    assert done.returncode == 0, done.stderr
    decoded = done.stdout.splitlines()
    assert len(decoded) == len(lines)
    names = {m.name for m in dbc().messages}
    matches = [DECODED_LINE.search(line) for line in decoded]
    bad = [
        line for line, m in zip(decoded, matches, strict=True) if not m or m["name"] not in names
    ]
    assert not bad, f"{len(bad)} of {len(decoded)} lines do not decode, e.g. {bad[:3]}"
    seen = Counter(m["name"] for m in matches if m)
    assert set(seen) == CONTROL_FRAMES, f"frames seen: {dict(seen)}"


def test_every_frame_on_the_bus_passes_the_e2e_checks(circle_run: CircleRun) -> None:
    frames = circle_run.bus.frames
    bad_crc = [
        f.line for f in frames if len(f.data) != 8 or frame_crc(f.can_id, f.data) != f.data[0]
    ]
    assert not bad_crc, f"{len(bad_crc)} frames fail the CRC, e.g. {bad_crc[:3]}"
    last: dict[int, int] = {}
    steps: Counter[int] = Counter()
    for frame in frames:
        counter = frame.data[1] & 0x0F
        assert counter < ALIVE_COUNTER_MODULUS, frame.line
        if frame.can_id in last:
            steps[(counter - last[frame.can_id]) % ALIVE_COUNTER_MODULUS] += 1
        last[frame.can_id] = counter
    total = sum(steps.values())
    assert steps[1] >= 0.995 * total, f"alive-counter steps {dict(steps)}: frames lost or repeated"


def test_frame_counts_fit_the_control_rate(circle_run: CircleRun) -> None:
    cfg = load_config(circle_run.config)
    rate_hz = cfg["controller"]["rate_hz"]
    heartbeat_hz = 1.0 / cfg["runtime"]["heartbeat_period_s"]
    log = circle_run.bus
    syncs = log.decoded("Sync")
    start, end = syncs[0].timestamp, syncs[-1].timestamp
    span = end - start
    assert span >= 0.9 * CIRCLE_RUN_S

    def count(name: str) -> int:
        return sum(1 for f in log.decoded(name) if start <= f.timestamp <= end)

    n_sync = len(syncs)
    assert 0.8 * rate_hz * span <= n_sync <= rate_hz * span + 2, f"{n_sync} Syncs in {span:.2f} s"
    assert {f.signals["CyclePeriod"] for f in syncs} == {round(1e6 / rate_hz)}
    counter_steps = Counter(
        (b.signals["SyncCounter"] - a.signals["SyncCounter"]) % 256
        for a, b in itertools.pairwise(syncs)
    )
    assert counter_steps == Counter({1: n_sync - 1}), f"SyncCounter steps {dict(counter_steps)}"
    for name in ("TorqueCommandL", "TorqueCommandR"):
        assert n_sync - 2 <= count(name) <= n_sync + 5, f"{count(name)} {name} for {n_sync} Syncs"
    for name in ANSWERED_PER_SYNC:
        assert 0.97 * n_sync <= count(name) <= n_sync + 1, f"{count(name)} {name}, {n_sync} Syncs"
    status_hz = 1.0 / sim_settings(cfg).driver.status_period_s
    for name in ("DriverStatusL", "DriverStatusR"):
        most = n_sync + 1.1 * status_hz * span + 5
        assert 0.97 * n_sync <= count(name) <= most, f"{count(name)} {name}, {n_sync} Syncs"
    beats = count("ControllerHeartbeat")
    assert 0.8 * heartbeat_hz * span <= beats <= 1.05 * heartbeat_hz * span + 2, (
        f"{beats} heartbeats in {span:.2f} s"
    )


def test_sigterm_sends_zero_torque_before_exit_code_0(circle_run: CircleRun) -> None:
    assert circle_run.daemon_exit == 0, circle_run.daemon.tail()
    assert circle_run.plant_exit == 0
    safe = [e for e in circle_run.daemon.transitions() if e.get("to") == "SAFE"]
    assert safe and safe[-1].get("reason") == "stop_requested", safe
    stopped = circle_run.daemon.events("stopped")
    assert stopped and stopped[-1].index > safe[-1].index
    for side in ("L", "R"):
        commands = circle_run.bus.decoded(f"TorqueCommand{side}")
        before = [c for c in commands if c.timestamp < circle_run.sigterm_at]
        after = [c for c in commands if c.timestamp >= circle_run.sigterm_at]
        assert any(is_driving_command(c) for c in before[-50:]), (
            f"TorqueCommand{side} was not driving when SIGTERM came"
        )
        zero = [i for i, c in enumerate(after) if is_zero_command(c)]
        assert zero, f"no zero-torque TorqueCommand{side} after SIGTERM ({len(after)} commands)"
        assert all(is_zero_command(c) for c in after[zero[0] :]), (
            f"TorqueCommand{side}: torque again after the first zero command"
        )
        assert after[zero[0]].timestamp - circle_run.sigterm_at < 1.0


# ------------------------------------------------------------------ scenarios 2 and 3: silences


def run_until_fault(
    hil: HilRig, config: Path, fault_at_s: float, reason: str
) -> tuple[LogEvent, BusLog]:
    """Plant + daemon with ``config``; the FAULT transition (reason checked), then the bus log."""
    dump = hil.start_candump()
    hil.start_plant(config)
    daemon = hil.start_daemon(config)
    daemon.wait_for_state("RUNNING", timeout_s=RUNNING_TIMEOUT_S)
    fault = daemon.wait_for_state("FAULT", timeout_s=fault_at_s + RUNNING_TIMEOUT_S)
    assert fault.get("from") == "RUNNING", fault.line
    assert fault.get("reason") == reason, fault.line
    hil.run_for(AFTER_REACTION_S)
    assert daemon.terminate() == 0, daemon.tail()
    return fault, dump.stop()


def test_silent_encoder_node_faults_the_daemon_and_zeroes_torque(hil: HilRig) -> None:
    silence = {"kind": "silence", "node": "encoder1", "start_s": ENCODER_SILENT_AT_S}
    config = hil.write_config("encoder-silent", {"sim": {"faults": [silence]}})
    timeout_s = load_config(config)["runtime"]["encoder_timeout_s"]
    fault, log = run_until_fault(hil, config, ENCODER_SILENT_AT_S, "encoder_silent")
    assert "encoder 1" in (fault.get("detail") or ""), fault.line
    heartbeat = assert_zero_torque_after(log, "Fault")
    assert_heartbeat_reason(heartbeat, "EncoderTimeout")
    fault_at = heartbeat.timestamp
    gap = fault_at - log.decoded("WheelEncoder1")[-1].timestamp
    assert timeout_s - TIMING_SLACK_S <= gap <= timeout_s + DETECTION_SLACK_S, (
        f"FAULT {gap:.3f} s after the last WheelEncoder1 frame, timeout {timeout_s} s"
    )
    assert any(f.timestamp > fault_at for f in log.decoded("WheelEncoder2")), (
        "the other encoders went silent too"
    )


def test_silent_driver_faults_the_daemon_and_zeroes_torque(hil: HilRig) -> None:
    silence = {"kind": "silence", "node": "driverL", "start_s": DRIVER_SILENT_AT_S}
    config = hil.write_config("driver-silent", {"sim": {"faults": [silence]}})
    timeout_s = load_config(config)["runtime"]["driver_timeout_s"]
    fault, log = run_until_fault(hil, config, DRIVER_SILENT_AT_S, "driver_silent")
    assert "left" in (fault.get("detail") or ""), fault.line
    heartbeat = assert_zero_torque_after(log, "Fault")
    assert_heartbeat_reason(heartbeat, "DriverTimeout")
    fault_at = heartbeat.timestamp
    gap = fault_at - log.decoded("DriverStatusL")[-1].timestamp
    assert timeout_s - TIMING_SLACK_S <= gap <= timeout_s + DETECTION_SLACK_S, (
        f"FAULT {gap:.3f} s after the last DriverStatusL frame, timeout {timeout_s} s"
    )
    assert any(f.timestamp > fault_at for f in log.decoded("DriverStatusR"))


# ------------------------------------------------------------------ scenario 4: E-stop


def test_estop_frame_sent_with_cansend_stops_the_daemon_with_zero_torque(hil: HilRig) -> None:
    config = hil.write_config("estop")
    dump = hil.start_candump()
    hil.start_plant(config)
    daemon = hil.start_daemon(config)
    running = daemon.wait_for_state("RUNNING", timeout_s=RUNNING_TIMEOUT_S)
    hil.run_for(ESTOP_AFTER_S)
    cansend(hil.channel, frame_id("EStop"), e2e_payload("EStop", {"Active": 1, "Source": 1}))
    stop = daemon.wait_for_state("ESTOP", timeout_s=REACTION_TIMEOUT_S, after=running.index)
    assert stop.get("reason") == "estop", stop.line
    hil.run_for(AFTER_REACTION_S)
    assert daemon.terminate() == 0, daemon.tail()
    log = dump.stop()
    estops = log.decoded("EStop")
    assert [f.signals["Active"] for f in estops] == [1]
    estop_at = estops[0].timestamp
    heartbeat = assert_zero_torque_after(log, "EStop")
    assert_heartbeat_reason(heartbeat, "EStop")
    stopped_at = heartbeat.timestamp
    period_s = load_config(config)["runtime"]["heartbeat_period_s"]
    assert 0.0 < stopped_at - estop_at <= period_s + DETECTION_SLACK_S
    for side in ("L", "R"):
        late = [c for c in log.decoded(f"TorqueCommand{side}") if c.timestamp > estop_at + period_s]
        assert late and all(is_zero_command(c) for c in late)


# ------------------------------------------------------------------ scenario 5: E2E rejections


def bad_frames() -> list[tuple[int, bytes]]:
    """A WRONG_DLC frame and an EStop Active=1 whose CRC is wrong (BAD_CRC), to alternate."""
    wrong_crc = e2e_payload("EStop", {"Active": 1, "Source": 2}, corrupt_crc=True)
    return [(GARBAGE_ID, GARBAGE_DATA), (frame_id("EStop"), wrong_crc)]


def is_injected(frame: LoggedFrame, estop_id: int) -> bool:
    """True for the frames of :func:`bad_frames` (every EStop here is an injected one)."""
    return (frame.can_id == GARBAGE_ID and frame.data == GARBAGE_DATA) or frame.can_id == estop_id


def test_rejected_frames_are_counted_while_tracking_and_a_flood_faults(hil: HilRig) -> None:
    config = hil.write_config("e2e")
    limit = load_config(config)["runtime"]["e2e_reject_limit"]
    dump = hil.start_candump()
    hil.start_plant(config)
    daemon = hil.start_daemon(config)
    running = daemon.wait_for_state("RUNNING", timeout_s=RUNNING_TIMEOUT_S)
    baseline = daemon.wait_for_event("stats", timeout_s=STATS_TIMEOUT_S, after=running.index)
    rejected_before = baseline.number("rejected")
    frames = bad_frames()
    started = time.monotonic()
    for k in range(TRICKLE_FRAMES):  # a few per second: below the limit of the window
        hil.run_for(max(0.0, started + k / TRICKLE_RATE_HZ - time.monotonic()))
        cansend(hil.channel, *frames[k % len(frames)])
    wanted = rejected_before + TRICKLE_FRAMES
    counted = daemon.wait_for_event(
        "stats",
        timeout_s=STATS_TIMEOUT_S,
        after=baseline.index,
        where=lambda e: e.number("rejected") >= wanted,
        what=f"event=stats rejected>={wanted:g}",
    )
    assert counted.number("rejected") <= wanted + REJECT_SLACK, counted.line
    assert transitions_after(daemon, running) == [], "the trickle made the daemon leave RUNNING"
    with can.Bus(interface="socketcan", channel=hil.channel) as bus:  # a flood: above the limit
        for k in range(2 * limit + 10):
            can_id, data = frames[k % len(frames)]
            bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))
    fault = daemon.wait_for_state("FAULT", timeout_s=REACTION_TIMEOUT_S, after=counted.index)
    assert fault.get("reason") == "e2e_rejections", fault.line
    hil.run_for(AFTER_REACTION_S)
    assert daemon.terminate() == 0, daemon.tail()
    log = dump.stop()
    estop_id = frame_id("EStop")
    injected = [f for f in log.frames if is_injected(f, estop_id)]
    assert len(injected) == TRICKLE_FRAMES + 2 * limit + 10
    trickle_end = injected[TRICKLE_FRAMES - 1].timestamp
    flood_start = injected[TRICKLE_FRAMES].timestamp
    first_running = first_heartbeat_in(log, "Running").timestamp
    states = {
        f.signals["State"]
        for f in log.decoded("ControllerHeartbeat")
        if first_running <= f.timestamp < flood_start
    }
    assert states == {heartbeat_state("Running")}, f"heartbeat states during the trickle {states}"
    for side in ("L", "R"):
        commands = log.decoded(f"TorqueCommand{side}")
        assert any(
            is_driving_command(c) for c in commands if trickle_end < c.timestamp < flood_start
        ), f"TorqueCommand{side}: no tracking after the trickle"
    assert_heartbeat_reason(assert_zero_torque_after(log, "Fault"), "E2ERejections")


# ------------------------------------------------------------------ bad config


def test_bad_config_exits_2_with_one_line_and_never_opens_the_bus(hil: HilRig) -> None:
    config = hil.write_config("bad", {"runtime": {"no_such_timeout_s": 1.0}})
    dump = hil.start_candump()
    done = subprocess.run(
        hil.ssmp_argv("run", config), capture_output=True, text=True, timeout=120, check=False
    )
    log = dump.stop()
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "runtime.no_such_timeout_s" in lines[0], done.stderr
    assert log.frames == (), f"frames on the bus: {[f.line for f in log.frames[:5]]}"


# ------------------------------------------------------------------ scenario 7: CiA 402


def canopen_network(channel: str) -> canopen.Network:
    """A canopen Network on its own SocketCAN socket of ``channel``."""
    network = canopen.Network()
    network.NOTIFIER_CYCLE = 0.02  # short recv timeout: disconnect() returns quickly
    network.connect(interface="socketcan", channel=channel)
    return network


def wait_until(predicate: Callable[[], bool], what: str, timeout_s: float = CIA402_WAIT_S) -> None:
    """Poll ``predicate`` until true; fail naming ``what`` after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {timeout_s:g} s waiting for {what}")
        time.sleep(0.001)


def pdo_frames(sniffer: can.BusABC, node_id: int) -> Iterator[can.Message]:
    """RPDO 1 / TPDO 1 frames of ``node_id`` read from ``sniffer`` until it is quiet."""
    while (msg := sniffer.recv(0.2)) is not None:
        if msg.arbitration_id in (0x200 + node_id, 0x180 + node_id):
            yield msg


def test_cia402_adapter_delivers_torque_to_the_emulated_drive_over_socketcan(
    vcan_channel: str,
) -> None:
    node_id, permille = CIA402_NODE_ID, round(1000 * CIA402_TORQUE_NM / CIA402_RATED_NM)
    host, plant = canopen_network(vcan_channel), canopen_network(vcan_channel)
    sniffer = can.Bus(interface="socketcan", channel=vcan_channel)
    drive: EmulatedCia402Drive | None = None
    driver: Cia402Driver | None = None
    try:
        drive = EmulatedCia402Drive(plant, node_id, rated_torque_nm=CIA402_RATED_NM)
        driver = Cia402Driver(
            DriverSide.LEFT,
            host,
            node_id,
            rated_torque_nm=CIA402_RATED_NM,
            status_timeout_s=1.0,
            heartbeat_timeout_s=1.5,
            sdo_timeout_s=0.5,
        )
        wait_until(lambda: driver.heartbeat_state(time.monotonic()) == "alive", "heartbeat")
        assert drive.nmt_state == "OPERATIONAL"
        for _ in range(8):  # one state-machine step per SYNC: the adapter never waits
            if drive.power_state is DrivePowerState.OPERATION_ENABLED:
                break
            stepped = driver.received_status_count
            driver.enable(time.monotonic())
            host.sync.transmit()
            wait_until(lambda: driver.received_status_count > stepped, "TPDO 1 after SYNC")  # noqa: B023
        assert drive.power_state is DrivePowerState.OPERATION_ENABLED
        driver.set_torque(CIA402_TORQUE_NM, time.monotonic())
        before = driver.received_status_count
        host.sync.transmit()
        wait_until(lambda: driver.received_status_count > before, "TPDO 1 after SYNC")
        status = driver.status(time.monotonic())
        assert status is not None and status.state is DriverState.ENABLED
        assert status.measured_torque_nm == pytest.approx(CIA402_TORQUE_NM)
        assert drive.target_torque_permille == permille
        assert drive.applied_torque_nm == pytest.approx(CIA402_TORQUE_NM)
        seen = list(pdo_frames(sniffer, node_id))
        rpdo = [m for m in seen if m.arbitration_id == 0x200 + node_id]
        tpdo = [m for m in seen if m.arbitration_id == 0x180 + node_id]
        enable = int(od.Controlword.ENABLE_OPERATION)
        assert any(
            int.from_bytes(m.data[0:2], "little") == enable
            and int.from_bytes(m.data[2:4], "little", signed=True) == permille
            for m in rpdo
        ), f"no RPDO with controlword 0x{enable:04X} and {permille} ‰: {rpdo}"
        last = tpdo[-1]
        assert od.decode_statusword(int.from_bytes(last.data[0:2], "little")) is (
            od.Cia402State.OPERATION_ENABLED
        )
        assert int.from_bytes(last.data[2:4], "little", signed=True) == permille
        driver.disable(time.monotonic())
        host.sync.transmit()  # the RPDO acts at the SYNC
        wait_until(lambda: drive.power_state is DrivePowerState.SWITCH_ON_DISABLED, "disabled")
        assert drive.applied_torque_nm == 0.0
    finally:
        if driver is not None:
            driver.close()
        if drive is not None:
            drive.close()
        sniffer.shutdown()
        host.disconnect()
        plant.disconnect()


# ------------------------------------------------------------------ scenarios 7-9: mission

TELEOP_DRIVE_S = 3.0  # a teleop client drives this long, then goes silent
TELEOP_SILENT_S = 4.0  # > command timeout (0.5 s) + the stop (0.3 m/s at 0.5 m/s^2) + margin
TELEOP_RATE_HZ = 50.0
TELEOP_SPEED_M_S = 0.3
AT_REST_M_S = 0.05
MISSION_LEG_S = 4.0  # each phase of the ctl scenario (wall time): > the 2.5 s of a ramp
FLOOD_LINES = 2000
MISS_SLACK = 5  # deadline misses the guest's own stalls may add in a 4 s window (200 ticks):
# a loop starved by the flood misses tens to hundreds; a stall of the guest costs a few


def motion_states(log: BusLog) -> list[int]:
    """ControllerHeartbeat.MotionState of each heartbeat, in bus order, repeats collapsed."""
    states: list[int] = []
    for frame in log.decoded("ControllerHeartbeat"):
        code = int(frame.signals["MotionState"])
        if not states or states[-1] != code:
            states.append(code)
    return states


def test_teleop_client_drives_then_goes_silent_and_the_platform_stops_and_holds(
    hil: HilRig,
) -> None:
    from hal.codec import Codec

    config = hil.write_config("teleop", {"trajectory": {"kind": "command"}})
    dump = hil.start_candump()
    hil.start_plant(config)
    daemon = hil.start_daemon(config)
    daemon.wait_for_state("RUNNING", timeout_s=RUNNING_TIMEOUT_S)
    codec = Codec.default()
    with can.Bus(interface="socketcan", channel=hil.channel) as teleop:
        period = 1.0 / TELEOP_RATE_HZ
        next_at = time.monotonic()
        for _ in range(round(TELEOP_DRIVE_S * TELEOP_RATE_HZ)):
            signals = {"Mode": 1, "LinearVelocity": TELEOP_SPEED_M_S, "YawRate": 0.1}
            teleop.send(codec.encode("MotionCommand", signals))
            next_at += period
            time.sleep(max(0.0, next_at - time.monotonic()))
    hil.run_for(TELEOP_SILENT_S)
    assert daemon.terminate() == 0, daemon.tail()
    log = dump.stop()
    assert not [t for t in daemon.transitions() if t.get("to") in ("FAULT", "ESTOP")]
    codes = {
        label: choice_code("ControllerHeartbeat", "MotionState", label)
        for label in ("Following", "Stopping", "Holding")
    }
    states = motion_states(log)
    assert codes["Following"] in states, states
    following = states.index(codes["Following"])
    assert states[following : following + 3] == [
        codes["Following"],
        codes["Stopping"],
        codes["Holding"],
    ], states
    twists = log.decoded("OdometryTwist")
    driving = [t for t in twists if abs(t.signals["VelocityX"]) > 0.5 * TELEOP_SPEED_M_S]
    assert driving, "the odometry never showed the commanded motion"
    rest = [t for t in twists if t.timestamp > twists[-1].timestamp - 1.0]
    running = heartbeat_state("Running")
    assert rest and all(abs(t.signals["VelocityX"]) < AT_REST_M_S for t in rest), rest[-1]
    assert all(t.signals["State"] == running for t in rest if t.timestamp < daemon_stop(log))


def daemon_stop(log: BusLog) -> float:
    """The time of the last heartbeat still RUNNING (the SIGTERM comes after it)."""
    running = heartbeat_state("Running")
    beats = [
        f.timestamp for f in log.decoded("ControllerHeartbeat") if f.signals["State"] == running
    ]
    return beats[-1] if beats else float("inf")


def ctl(socket_path: Path, *args: str) -> dict[str, object]:
    """``ssmp ctl ARGS --socket PATH``: its JSON reply (exit status 0 or 1)."""
    import json

    done = subprocess.run(
        [sys.executable, "-m", "ssmp_tools", "ctl", *args, "--socket", str(socket_path)],
        capture_output=True,
        text=True,
        timeout=30,
        check=False,
    )
    assert done.returncode in (0, 1), done.stderr
    return json.loads(done.stdout)


MISSION_RATE_HZ = 25.0


def mission_config(hil: HilRig, name: str) -> tuple[Path, Path]:
    socket_path = hil.workdir / "mission.sock"
    overrides = {
        # 25 Hz: the guest's one CPU runs plant, daemon (with its mission socket, odometry and
        # telemetry threads) and candump; at 50 Hz a mission tick took up to 31 ms of the 20 ms
        # period there and the daemon rightly faulted on deadline misses. These scenarios test
        # the mission interface, not the rate (the 50 Hz scenarios above test that).
        "controller": {"rate_hz": MISSION_RATE_HZ},
        "trajectory": {"kind": "command"},
        "runtime": {"mission": {"socket_path": str(socket_path)}},
    }
    return hil.write_config(name, overrides), socket_path


def test_ctl_loads_and_starts_a_path_during_a_run_then_pauses_and_resumes_it(
    hil: HilRig,
) -> None:
    config, socket_path = mission_config(hil, "mission")
    hil.start_plant(config)
    daemon = hil.start_daemon(config)
    daemon.wait_for_state("RUNNING", timeout_s=RUNNING_TIMEOUT_S)
    idle = ctl(socket_path, "status")
    assert idle.get("mission") == "idle", (idle, daemon.tail())
    loaded = ctl(socket_path, "load", '{"kind": "square", "square": {"speed": 0.5}}')
    assert loaded["ok"] and loaded["mission"] == "loaded", (loaded, daemon.tail())
    started = ctl(socket_path, "start")
    assert started.get("mission") == "active", (started, daemon.tail())
    hil.run_for(MISSION_LEG_S)
    moving = ctl(socket_path, "status")
    assert moving["path_speed_ratio"] > 0.5 and moving["path_time_s"] > 1.0, (moving, daemon.tail())
    pause = ctl(socket_path, "pause")
    assert pause.get("mission") == "paused", (pause, daemon.tail())
    hil.run_for(MISSION_LEG_S)
    paused = ctl(socket_path, "status")
    assert paused["path_speed_ratio"] == 0.0 and paused["motion"] == "holding", (
        paused,
        daemon.tail(),
    )
    refused = ctl(socket_path, "start")
    assert refused["ok"] is False and "mission is paused" in str(refused["error"])
    resume = ctl(socket_path, "resume")
    assert resume.get("mission") == "active", (resume, daemon.tail())
    hil.run_for(MISSION_LEG_S)
    resumed = ctl(socket_path, "status")
    assert resumed["path_speed_ratio"] > 0.5, (resumed, daemon.tail())
    assert float(resumed["path_time_s"]) > float(paused["path_time_s"]) + 1.0  # type: ignore[arg-type]
    assert resumed["state"] == "RUNNING", (resumed, daemon.tail())
    assert daemon.terminate() == 0, daemon.tail()
    assert not socket_path.exists()


def test_malformed_requests_and_a_flood_leave_the_loop_timing_unchanged(hil: HilRig) -> None:
    import socket

    config, socket_path = mission_config(hil, "flood")
    hil.start_plant(config)
    daemon = hil.start_daemon(config)
    daemon.wait_for_state("RUNNING", timeout_s=RUNNING_TIMEOUT_S)
    hil.run_for(MISSION_LEG_S)
    quiet = daemon.events("stats")
    bad = ctl(socket_path, "load", '{"kind": "circle", "circle": {"radius": -1}}')
    assert bad["ok"] is False and "radius" in str(bad["error"])
    with (
        socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as flood,
        socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as staller,
    ):
        flood.connect(str(socket_path))
        staller.connect(str(socket_path))
        staller.sendall(b'{"verb": "sta')  # never finished
        flood.setblocking(False)
        lines = [b"\xff\xfe garbage\n", b'{"verb": "status"}\n', b"[1, 2, 3]\n"]
        sent = 0
        started = time.monotonic()
        while sent < FLOOD_LINES and time.monotonic() - started < MISSION_LEG_S:
            try:
                flood.send(lines[sent % len(lines)])
                sent += 1
            except BlockingIOError:  # the server's backpressure: the socket is full
                time.sleep(0.01)
        hil.run_for(MISSION_LEG_S)
        during = daemon.events("stats")
        status = ctl(socket_path, "status")  # another client is still served
    assert status["ok"] and status["state"] == "RUNNING", status
    assert daemon.terminate() == 0, daemon.tail()
    assert not [t for t in daemon.transitions() if t.get("to") in ("FAULT", "ESTOP")]
    quiet_misses = quiet[-1].number("misses") - quiet[0].number("misses")
    flood_misses = during[-1].number("misses") - quiet[-1].number("misses")
    assert flood_misses <= 2 * quiet_misses + MISS_SLACK, (quiet_misses, flood_misses)
