"""HIL scenarios of issue 12 over real SocketCAN: ``ssmp plant`` and ``ssmp run`` on vcan0, each
fault brought by the bus from outside (cansend / python-can / signals), checked on the daemon's
log and on candump's record of the bus.

- a second sender's TorqueCommandL (valid E2E, 300 N·m for 1 s) → FAULT ``foreign_sender``,
  zero torque from the daemon, and the drive applies 0 N·m once the second sender stops;
- the E-stop node heard, then silent → the daemon leaves RUNNING within the DBC's 0.3 s (plus
  the guest's slack) with zero torque;
- the daemon stopped (SIGSTOP) for twice the longer of ``safety.loop_stall_s`` and the drives'
  command timeout → FAULT ``loop_stall``; the explicit reset (SIGUSR1)
  sends FaultReset, the drives clear their command-timeout fault and the daemon is RUNNING again,
  its torque ramping from zero once RUNNING again;
- a frame flood while running (cangen, random payloads at the field report's ~6 700 frames/s):
  the Syncs keep coming or the daemon faults with zero torque (before: nothing at all);
- the drives disabled behind the daemon's back (the E-stop node silent for the drives' 0.3 s,
  not for the daemon's 2 s) → FAULT ``driver_disabled``, no torque when the E-stop comes back,
  and after the reset the torque ramps from zero;
- ``ip link set vcan0 down`` for 1 s → FAULT ``bus_error``, the plant serves on, the reset
  brings the daemon back to RUNNING.

About 65 s inside tools/vcan-run. See docs/hil.md.
"""

from __future__ import annotations

import itertools
import os
import shutil
import signal
import subprocess
import threading
import time
from collections.abc import Iterator

import can
import pytest

from firmware_py.config import load_config
from hal.e2e import ALIVE_COUNTER_MODULUS
from tests.hil.conftest import BusFrame, BusLog, HilRig, set_link
from tests.hil.test_hil import (
    AFTER_REACTION_S,
    REACTION_TIMEOUT_S,
    RUNNING_TIMEOUT_S,
    TIMING_SLACK_S,
    assert_zero_torque_after,
    e2e_payload,
    frame_id,
    heartbeat_state,
    is_driving_command,
    is_zero_command,
)

pytestmark = pytest.mark.vcan

SETTLE_S = 2.0  # of RUNNING before a fault is brought
QUICK_SETTLE_S = 0.5  # for the one-frame faults: less exposure to the guest's own stalls
STALL_FACTOR = 2.0  # SIGSTOP length: this times the longer of loop_stall_s and the drives' timeout
ESTOP_FRAMES = 5
ESTOP_PERIOD_S = 0.1  # the DBC's EStop cycle
ESTOP_WATCH_S = 2.0  # keep running after leaving RUNNING (> the 1.5 s check window)
FLOOD_S = 2.0
FLOOD_MIN_FRAMES = 1500  # candump records 4 000-6 000 of cangen's flood in 2 s in the guest
FLOOD_STOP_S = 10.0
FLOOD_GAP_MS = "2"  # cangen's gap between bursts
FLOOD_BURST = "16"  # frames per burst: at most 8 000 frames/s
FLOOD_SYNC_GAP_S = 0.5  # the longest gap between Syncs tolerated in the guest under the flood
SPOOF_S = 1.0  # the second sender's burst: the field report's 1 s of 300 N·m
SPOOF_PERIOD_S = 0.01
SPOOF_TORQUE_NM = 300.0  # beyond platform.torque_limit: the daemon never sends it itself
DRIVE_STOP_S = 0.2  # after the second sender's last frame, the drive applies 0 N·m again
DAEMON_ESTOP_TIMEOUT_S = 2.0  # the daemon's, longer than the drives' 0.3 s (the DBC's)
ESTOP_SILENCE_S = 1.0  # > the drives' 0.3 s, < 2/3 of the daemon's: only the drives stop
ESTOP_BACK_S = 1.0  # E-stop frames again before the reset: no drive may apply torque
LINK_DOWN_S = 1.0
AFTER_RECOVERY_S = 1.0  # RUNNING again this long before the end
ZERO_NM = 0.01
ESTOP_JOIN_S = 5.0  # the E-stop node's thread ends within one period; generous in the guest


def test_a_second_sender_on_the_daemons_torque_id_faults_it(hil: HilRig) -> None:
    """A spoofed TorqueCommandL (valid E2E, 300 N·m, 1 s at 100 Hz) → FAULT ``foreign_sender``
    (or ``torque_implausible``); the daemon's own commands are zero from then on and the drive
    applies 0 N·m again as soon as the second sender stops."""
    config = hil.write_config("spoof")
    dump = hil.start_candump()
    hil.start_plant(config)
    daemon = hil.start_daemon(config)
    running = daemon.wait_for_state("RUNNING", timeout_s=RUNNING_TIMEOUT_S)
    hil.run_for(QUICK_SETTLE_S)
    spoof_id = frame_id("TorqueCommandL")
    spoofed: set[bytes] = set()
    signals = {"Enable": 1, "FaultReset": 0, "TorqueSetpoint": SPOOF_TORQUE_NM, "CommandTimeout": 0}
    with can.Bus(interface="socketcan", channel=hil.channel) as bus:
        started = time.monotonic()
        k = 0
        while time.monotonic() - started < SPOOF_S:
            payload = e2e_payload("TorqueCommandL", signals, counter=k % ALIVE_COUNTER_MODULUS)
            spoofed.add(payload)
            bus.send(can.Message(arbitration_id=spoof_id, data=payload, is_extended_id=False))
            k += 1
            time.sleep(SPOOF_PERIOD_S)
    fault = daemon.wait_for_state("FAULT", timeout_s=REACTION_TIMEOUT_S, after=running.index)
    assert fault.get("reason") in ("foreign_sender", "torque_implausible"), fault.line
    if fault.get("reason") == "foreign_sender":
        assert "TorqueCommandL" in (fault.get("detail") or ""), fault.line
    hil.run_for(AFTER_REACTION_S)
    assert daemon.terminate() == 0, daemon.tail()
    log = dump.stop()
    spoof_frames = [f for f in log.with_id(spoof_id) if f.data in spoofed]
    assert len(spoof_frames) == k, f"candump saw {len(spoof_frames)} of {k} spoofed frames"
    spoof_set = set(spoof_frames)
    own = BusLog([f for f in log.frames if f not in spoof_set], log.path)
    assert_zero_torque_after(own, "Fault")  # the daemon's own commands only
    last_spoof = spoof_frames[-1].timestamp
    statuses = [f for f in log.decoded("DriverStatusL") if f.timestamp > last_spoof + DRIVE_STOP_S]
    assert statuses, "no DriverStatusL after the second sender stopped"
    applied = [f.signals["MeasuredTorque"] for f in statuses]
    assert all(abs(t) <= ZERO_NM for t in applied), f"drive L still applies {max(applied)} N·m"


def test_a_silent_estop_node_stops_the_daemon(hil: HilRig) -> None:
    config = hil.write_config("estop-silent")
    dump = hil.start_candump()
    hil.start_plant(config)
    daemon = hil.start_daemon(config)
    running = daemon.wait_for_state("RUNNING", timeout_s=RUNNING_TIMEOUT_S)
    hil.run_for(QUICK_SETTLE_S)
    estop_id = frame_id("EStop")
    with can.Bus(interface="socketcan", channel=hil.channel) as bus:  # one socket, no cansend
        for k in range(ESTOP_FRAMES):  # the E-stop node is heard, released ...
            payload = e2e_payload("EStop", {"Active": 0, "Source": 1}, counter=k)
            bus.send(can.Message(arbitration_id=estop_id, data=payload, is_extended_id=False))
            hil.run_for(ESTOP_PERIOD_S)
    # ... then silent: the daemon leaves RUNNING like the drives do (E-stop treated as active;
    # the drives, which supervise it too, may disable first: then DriverDisabled)
    left = daemon.wait_for_event(
        "state",
        timeout_s=REACTION_TIMEOUT_S,
        after=running.index,
        where=lambda e: e.get("from") == "RUNNING",
        what="a transition out of RUNNING",
    )
    assert left.get("reason") in ("estop_silent", "driver_disabled"), left.line
    hil.run_for(ESTOP_WATCH_S)  # long enough for heartbeats past the check window below
    assert daemon.terminate() == 0, daemon.tail()
    log = dump.stop()
    last_estop = log.decoded("EStop")[-1].timestamp
    heartbeats = [f for f in log.decoded("ControllerHeartbeat") if f.timestamp > last_estop + 1.5]
    assert heartbeats and all(f.signals["State"] != 2 for f in heartbeats), "still RUNNING"
    for side in ("L", "R"):
        late = [c for c in log.decoded(f"TorqueCommand{side}") if c.timestamp > last_estop + 1.5]
        assert late and all(is_zero_command(c) for c in late)


def test_a_stalled_daemon_faults_and_the_reset_clears_the_drives(hil: HilRig) -> None:
    config = hil.write_config("stall")
    cfg = load_config(config)
    # long enough for LoopStall and for the drives' own command timeout (they fault on it)
    stall_s = STALL_FACTOR * max(cfg["safety"]["loop_stall_s"], cfg["drivers"]["command_timeout_s"])
    dump = hil.start_candump()
    hil.start_plant(config)
    daemon = hil.start_daemon(config)
    running = daemon.wait_for_state("RUNNING", timeout_s=RUNNING_TIMEOUT_S)
    hil.run_for(SETTLE_S)
    os.kill(daemon.proc.pid, signal.SIGSTOP)
    time.sleep(stall_s)
    os.kill(daemon.proc.pid, signal.SIGCONT)
    fault = daemon.wait_for_state("FAULT", timeout_s=REACTION_TIMEOUT_S, after=running.index)
    assert fault.get("reason") == "loop_stall", fault.line
    hil.run_for(AFTER_REACTION_S)
    reset_at = time.time()
    os.kill(daemon.proc.pid, signal.SIGUSR1)
    # READY needs fresh inputs and no drive in FAULT: the drives' command-timeout fault is gone
    daemon.wait_for_state("READY", timeout_s=RUNNING_TIMEOUT_S, after=fault.index)
    hil.run_for(2.0)
    assert daemon.terminate() == 0, daemon.tail()
    log = dump.stop()
    fault_code = 2  # DriverStatus State "Fault"
    for side in ("L", "R"):
        commands = [c for c in log.decoded(f"TorqueCommand{side}") if c.timestamp > reset_at - 1]
        resets = [c for c in commands if c.signals["FaultReset"] == 1]
        assert resets, f"the reset sent no FaultReset to drive {side}"
        assert all(c.signals["Enable"] == 0 for c in resets)
        statuses = [
            f for f in log.decoded(f"DriverStatus{side}") if f.timestamp > resets[-1].timestamp
        ]
        assert statuses and statuses[-1].signals["State"] != fault_code, "drive still FAULT"
    limit = cfg["platform"]["torque_limit"]
    ramp_s = cfg["safety"]["torque_ramp_s"]
    period = 1.0 / cfg["controller"]["rate_hz"]
    driving = [c for c in log.decoded("TorqueCommandL") if c.timestamp > reset_at]
    driving = [c for c in driving if is_driving_command(c)]
    if driving:  # RUNNING again: the first command is within two periods of the ramp's start
        first = driving[0]
        assert abs(first.signals["TorqueSetpoint"]) <= limit * 2 * period / ramp_s + 0.01


def test_a_flood_while_running_keeps_the_syncs_coming_or_faults(hil: HilRig) -> None:
    """Item 1: 2 s of LocalizationPose ids with random payloads from ``cangen``, bursts of
    FLOOD_BURST every FLOOD_GAP_MS (about the field report's 6 700 frames/s; ``-g 0`` reaches
    ~30 000 in the guest, which starves everything on its one CPU, and shorter gaps are not
    kept by the guest's timer). The daemon either keeps its Sync
    cadence or leaves RUNNING with zero torque during the flood; before issue 12 its drain
    never ended while frames kept coming: no Sync, no command for seconds."""
    cangen = shutil.which("cangen")
    if cangen is None:
        pytest.fail("cangen (can-utils) is not installed", pytrace=False)
    config = hil.write_config("flood")
    dump = hil.start_candump()
    hil.start_plant(config)
    daemon = hil.start_daemon(config)
    daemon.wait_for_state("RUNNING", timeout_s=RUNNING_TIMEOUT_S)
    hil.run_for(SETTLE_S)
    flood_id = frame_id("LocalizationPose")  # a DBC id: the filters pass it to the daemon
    started = time.time()
    flood = subprocess.Popen(
        [
            cangen,
            hil.channel,
            "-g",
            FLOOD_GAP_MS,
            "-c",
            FLOOD_BURST,
            "-I",
            f"{flood_id:03X}",
            "-L",
            "8",
            "-D",
            "r",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        time.sleep(FLOOD_S)
        ended = time.time()  # the flood surely lasted until here (cangen may take a while to end)
    finally:
        flood.terminate()
        _, flood_errors = flood.communicate(timeout=FLOOD_STOP_S)
    hil.run_for(AFTER_REACTION_S)
    assert daemon.terminate() == 0, daemon.tail()
    log = dump.stop()
    flooded = [f for f in log.with_id(flood_id) if started <= f.timestamp <= ended]
    assert len(flooded) > FLOOD_MIN_FRAMES, f"only {len(flooded)} flood frames: {flood_errors}"
    syncs = [f.timestamp for f in log.decoded("Sync") if started <= f.timestamp <= ended]
    commands = [c for c in log.decoded("TorqueCommandL") if started <= c.timestamp <= ended]
    # the longest time without a Sync, from the flood's start to its end
    gaps = [b - a for a, b in itertools.pairwise([started, *syncs, ended])]
    if max(gaps) <= FLOOD_SYNC_GAP_S:
        return  # the loop kept its cadence through the flood
    # else it must have left RUNNING with zero torque
    assert any(is_zero_command(c) for c in commands), "no Sync cadence and no zero torque"


class EStopNode:
    """A released E-stop node on its own python-can socket: EStop (Active 0, valid E2E) every
    ESTOP_PERIOD_S from a thread, except while silenced. Times returned are Unix (candump's)."""

    def __init__(self, channel: str) -> None:
        self._bus = can.Bus(interface="socketcan", channel=channel)
        self._speaking = threading.Event()
        self._speaking.set()
        self._closed = threading.Event()
        self.sent = 0
        self._thread = threading.Thread(target=self._run, name="estop-node", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        estop_id = frame_id("EStop")
        while not self._closed.wait(ESTOP_PERIOD_S):
            if not self._speaking.is_set():
                continue
            counter = self.sent % ALIVE_COUNTER_MODULUS
            payload = e2e_payload("EStop", {"Active": 0, "Source": 1}, counter=counter)
            self._bus.send(can.Message(arbitration_id=estop_id, data=payload, is_extended_id=False))
            self.sent += 1

    def silence(self) -> float:
        self._speaking.clear()
        return time.time()

    def resume(self) -> float:
        self._speaking.set()
        return time.time()

    def close(self) -> None:
        self._closed.set()
        self._thread.join(ESTOP_JOIN_S)
        self._bus.shutdown()


@pytest.fixture
def estop_node(hil: HilRig) -> Iterator[EStopNode]:
    """An E-stop node speaking on the rig's channel until the test ends."""
    node = EStopNode(hil.channel)
    try:
        yield node
    finally:
        node.close()


def _ramp_violations(frames: list[BusFrame], key: str, since: float, bound: float) -> list[str]:
    """The frames whose ``key`` (N·m) exceeds the torque ramp from zero at ``since`` (Unix s):
    ``bound`` N·m per s, plus one control period of stamp slack (in ``since``)."""
    return [
        f"{f.name} {f.signals[key]:+.2f} N·m at +{f.timestamp - since:.3f} s"
        for f in frames
        if f.timestamp >= since and abs(f.signals[key]) > bound * (f.timestamp - since) + ZERO_NM
    ]


def test_drives_disabled_behind_the_daemons_back_fault_it_and_the_reset_ramps_from_zero(
    hil: HilRig, estop_node: EStopNode
) -> None:
    """Item 3: the E-stop node goes silent; the drives (the DBC's 0.3 s) disable themselves
    before the daemon's own E-stop supervision (set to 2 s here) notices → FAULT
    ``driver_disabled``. The E-stop frames come back: no drive applies torque (the daemon
    commands zero, drives disabled; before, its wound-up +40 N·m). After the reset the torque
    on the bus and at the drives ramps from zero."""
    plant_config = hil.write_config("disabled-plant")
    daemon_config = hil.write_config(
        "disabled-daemon", {"safety": {"estop_timeout_s": DAEMON_ESTOP_TIMEOUT_S}}
    )
    cfg = load_config(daemon_config)
    dump = hil.start_candump()
    hil.start_plant(plant_config)
    daemon = hil.start_daemon(daemon_config)
    running = daemon.wait_for_state("RUNNING", timeout_s=RUNNING_TIMEOUT_S)
    hil.run_for(QUICK_SETTLE_S)
    silent_at = estop_node.silence()
    fault = daemon.wait_for_state("FAULT", timeout_s=REACTION_TIMEOUT_S, after=running.index)
    assert fault.get("reason") == "driver_disabled", fault.line
    hil.run_for(max(0.0, silent_at + ESTOP_SILENCE_S - time.time()))
    back_at = estop_node.resume()
    hil.run_for(ESTOP_BACK_S)
    reset_at = time.time()
    os.kill(daemon.proc.pid, signal.SIGUSR1)
    daemon.wait_for_state("RUNNING", timeout_s=RUNNING_TIMEOUT_S, after=fault.index)
    hil.run_for(AFTER_RECOVERY_S)
    assert daemon.terminate() == 0, daemon.tail()
    log = dump.stop()
    fault_heartbeats = [
        f
        for f in log.decoded("ControllerHeartbeat")
        if f.timestamp > silent_at and f.signals["State"] == heartbeat_state("Fault")
    ]
    assert fault_heartbeats, "no Fault heartbeat after the E-stop node went silent"
    faulted_at = fault_heartbeats[0].timestamp
    limit = cfg["platform"]["torque_limit"]
    period = 1.0 / cfg["controller"]["rate_hz"]
    bound = limit / cfg["safety"]["torque_ramp_s"]  # N·m per s
    for side in ("L", "R"):
        commands = log.decoded(f"TorqueCommand{side}")
        held = [c for c in commands if faulted_at < c.timestamp < reset_at]
        assert held and all(is_zero_command(c) for c in held), f"{side}: non-zero while FAULT"
        statuses = log.decoded(f"DriverStatus{side}")
        back = [f for f in statuses if back_at < f.timestamp < reset_at]
        assert back and all(abs(f.signals["MeasuredTorque"]) <= ZERO_NM for f in back), (
            f"drive {side} applied torque after the E-stop frames came back"
        )
        enabled = [
            f for f in statuses if f.timestamp > reset_at and f.signals["State"] == 1
        ]  # DriverStatus State "Enabled"
        assert enabled, f"drive {side} never enabled again after the reset"
        # the tick that first saw the drive enabled started at or after the Sync before
        # that status: its start is the ramp's (the loop clock's now, not candump's)
        syncs = [f.timestamp for f in log.decoded("Sync") if f.timestamp <= enabled[0].timestamp]
        ramp_from = (syncs[-1] if syncs else enabled[0].timestamp - period) - TIMING_SLACK_S
        commands = [c for c in commands if c.timestamp > reset_at]
        assert any(is_driving_command(c) for c in commands), f"{side}: not driving after reset"
        wrong = _ramp_violations(commands, "TorqueSetpoint", ramp_from, bound)
        wrong += _ramp_violations(statuses, "MeasuredTorque", ramp_from, bound)
        assert not wrong, f"drive {side}: torque beyond the ramp from zero: {wrong[:3]}"


def test_a_link_down_and_up_faults_the_daemon_the_plant_survives_and_the_reset_recovers(
    hil: HilRig, link_admin: None
) -> None:
    """Item 11 and the field report's 1 s link-down: ``ip link set vcan0 down`` for 1 s while
    RUNNING. The daemon faults with a named reason (its sends fail: ``bus_error``), the
    simulator node serves on, and after the link is up the reset brings the daemon back to
    RUNNING with the plant answering (candump starts once the link is up: it ends on a down
    link)."""
    config = hil.write_config("link")
    plant = hil.start_plant(config)
    daemon = hil.start_daemon(config)
    running = daemon.wait_for_state("RUNNING", timeout_s=RUNNING_TIMEOUT_S)
    hil.run_for(QUICK_SETTLE_S)
    set_link(hil.channel, up=False)
    try:
        time.sleep(LINK_DOWN_S)  # not run_for: the processes' ends are checked below
    finally:
        set_link(hil.channel, up=True)
    fault = daemon.wait_for_state("FAULT", timeout_s=REACTION_TIMEOUT_S, after=running.index)
    assert fault.get("reason") == "bus_error", fault.line
    assert fault.get("detail"), fault.line
    assert plant.returncode is None, f"the plant ended on the link down\n{plant.tail()}"
    assert daemon.returncode is None, f"the daemon ended on the link down\n{daemon.tail()}"
    dump = hil.start_candump()
    reset_at = time.time()
    os.kill(daemon.proc.pid, signal.SIGUSR1)
    daemon.wait_for_state("RUNNING", timeout_s=RUNNING_TIMEOUT_S, after=fault.index)
    hil.run_for(AFTER_RECOVERY_S)
    assert daemon.terminate() == 0, daemon.tail()
    log = dump.stop()
    assert plant.returncode is None, plant.tail()
    for name in ("WheelEncoder1", "LocalizationPose", "DriverStatusL", "DriverStatusR"):
        assert any(f.timestamp > reset_at for f in log.decoded(name)), f"no {name} after reset"
    for side in ("L", "R"):
        commands = [c for c in log.decoded(f"TorqueCommand{side}") if c.timestamp > reset_at]
        assert any(is_driving_command(c) for c in commands), f"{side}: not driving after reset"
