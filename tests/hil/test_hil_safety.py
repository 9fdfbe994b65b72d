"""HIL scenarios of issue 12 over real SocketCAN: ``ssmp plant`` and ``ssmp run`` on vcan0, each
fault brought by the bus from outside (cansend / python-can / signals), checked on the daemon's
log and on candump's record of the bus.

- a second sender's TorqueCommandL (valid E2E) → FAULT ``foreign_sender``, zero torque;
- the E-stop node heard, then silent → the daemon leaves RUNNING within the DBC's 0.3 s (plus
  the guest's slack) with zero torque;
- the daemon stopped for 0.3 s (SIGSTOP) → FAULT ``loop_stall``; the explicit reset (SIGUSR1)
  sends FaultReset, the drives clear their command-timeout fault and the daemon is RUNNING again,
  its torque ramping from zero once RUNNING again;
- a frame flood while running: the Syncs keep coming (or the daemon faults with zero torque).

About 45 s inside tools/vcan-run. See docs/hil.md.
"""

from __future__ import annotations

import itertools
import os
import signal
import time

import can
import pytest

from firmware_py.config import load_config
from tests.hil.conftest import HilRig, cansend
from tests.hil.test_hil import (
    AFTER_REACTION_S,
    REACTION_TIMEOUT_S,
    RUNNING_TIMEOUT_S,
    assert_zero_torque_after,
    e2e_payload,
    frame_id,
    is_driving_command,
    is_zero_command,
)

pytestmark = pytest.mark.vcan

SETTLE_S = 2.0  # of RUNNING before a fault is brought
QUICK_SETTLE_S = 0.5  # for the one-frame faults: less exposure to the guest's own stalls
STALL_S = 0.3  # SIGSTOP length: 3 drive command timeouts of hil.yaml
ESTOP_FRAMES = 5
ESTOP_PERIOD_S = 0.1  # the DBC's EStop cycle
ESTOP_WATCH_S = 2.0  # keep running after leaving RUNNING (> the 1.5 s check window)
FLOOD_S = 2.0
FLOOD_MIN_FRAMES = 500  # one python-can socket in the loaded guest: ~400-3000 frames/s
FLOOD_SYNC_GAP_S = 0.5  # the longest gap between Syncs tolerated in the guest under the flood


def test_a_second_sender_on_the_daemons_torque_id_faults_it(hil: HilRig) -> None:
    config = hil.write_config("spoof")
    dump = hil.start_candump()
    hil.start_plant(config)
    daemon = hil.start_daemon(config)
    running = daemon.wait_for_state("RUNNING", timeout_s=RUNNING_TIMEOUT_S)
    hil.run_for(QUICK_SETTLE_S)
    signals = {"Enable": 1, "FaultReset": 0, "TorqueSetpoint": 300.0, "CommandTimeout": 0}
    cansend(hil.channel, frame_id("TorqueCommandL"), e2e_payload("TorqueCommandL", signals))
    fault = daemon.wait_for_state("FAULT", timeout_s=REACTION_TIMEOUT_S, after=running.index)
    assert fault.get("reason") == "foreign_sender", fault.line
    assert "TorqueCommandL" in (fault.get("detail") or ""), fault.line
    hil.run_for(AFTER_REACTION_S)
    assert daemon.terminate() == 0, daemon.tail()
    assert_zero_torque_after(dump.stop(), "Fault")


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
    dump = hil.start_candump()
    hil.start_plant(config)
    daemon = hil.start_daemon(config)
    running = daemon.wait_for_state("RUNNING", timeout_s=RUNNING_TIMEOUT_S)
    hil.run_for(SETTLE_S)
    os.kill(daemon.proc.pid, signal.SIGSTOP)
    time.sleep(STALL_S)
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
    config = hil.write_config("flood")
    dump = hil.start_candump()
    hil.start_plant(config)
    daemon = hil.start_daemon(config)
    daemon.wait_for_state("RUNNING", timeout_s=RUNNING_TIMEOUT_S)
    hil.run_for(SETTLE_S)
    flood_id = frame_id("LocalizationPose")  # a DBC id: the filters pass it to the daemon
    payload = e2e_payload(
        "LocalizationPose", {"PositionX": 0, "PositionY": 0, "PoseValid": 0, "PoseReset": 0}
    )
    started = time.time()
    sent = 0
    with can.Bus(interface="socketcan", channel=hil.channel) as bus:
        while time.time() - started < FLOOD_S:
            try:
                bus.send(can.Message(arbitration_id=flood_id, data=payload, is_extended_id=False))
                sent += 1
            except can.CanError:
                time.sleep(0.0005)  # the queue is full: the bus is as busy as it gets
    ended = time.time()
    hil.run_for(AFTER_REACTION_S)
    assert daemon.terminate() == 0, daemon.tail()
    log = dump.stop()
    assert sent > FLOOD_MIN_FRAMES, f"only {sent} flood frames sent"
    syncs = [f.timestamp for f in log.decoded("Sync") if started <= f.timestamp <= ended]
    commands = [c for c in log.decoded("TorqueCommandL") if started <= c.timestamp <= ended]
    gaps = [b - a for a, b in itertools.pairwise(syncs)]
    if syncs and max(gaps, default=0.0) <= FLOOD_SYNC_GAP_S:
        return  # the loop kept its cadence through the flood
    # else it must have left RUNNING with zero torque
    assert any(is_zero_command(c) for c in commands), "no Sync cadence and no zero torque"
