"""The safety objects of one run, built from a validated config (pure: no bus, no clock).

``runtime`` keeps the supervisor's original timeouts; the ``safety`` block (issue 12) adds the
rest. Two values are derived when the config leaves them null:

- the E-stop timeout from the DBC: the EStop frame's comment says "no valid EStop frame for
  N cycles" and its ``GenMsgCycleTime`` gives the cycle (3 × 100 ms = 0.3 s): the daemon
  supervises the E-stop node exactly as the drives do;
- the loop-stall limit from ``drivers.command_timeout_s``: a tick later than the drives'
  command timeout has let the drives time out.
"""

from __future__ import annotations

import re

from firmware_py.safety.fault_reset import FaultResetSequence
from firmware_py.safety.receive_budget import ReceiveBudget
from firmware_py.safety.supervisor import SupervisorLimits
from firmware_py.safety.torque_ramp import TorqueRamp
from hal.frames import FrameSpec
from ssmp_config.schema import Settings

_MISSED_CYCLES = re.compile(r"for (\d+) cycles")


class SafetySettingsError(ValueError):
    """The DBC or the config cannot give a safety value; the message names which."""


def estop_timeout_from_dbc(estop: FrameSpec) -> float:
    """The EStop timeout (s) the DBC prescribes: N missed cycles × the frame's cycle time."""
    found = _MISSED_CYCLES.search(estop.comment)
    if found is None or not estop.cycle_time_ms:
        raise SafetySettingsError(
            f"DBC frame {estop.name}: no 'for N cycles' in its comment or no GenMsgCycleTime; "
            "set safety.estop_timeout_s"
        )
    return int(found.group(1)) * estop.cycle_time_ms / 1000.0


def supervisor_limits(settings: Settings, estop: FrameSpec) -> SupervisorLimits:
    """Every supervisor limit of ``settings`` (``estop``: the DBC's EStop frame)."""
    runtime, safety = settings.runtime, settings.safety
    estop_timeout = safety.estop_timeout_s
    stall = safety.loop_stall_s
    return SupervisorLimits(
        encoder_timeout_s=runtime.encoder_timeout_s,
        localization_timeout_s=runtime.localization_timeout_s,
        driver_timeout_s=runtime.driver_timeout_s,
        e2e_reject_limit=runtime.e2e_reject_limit,
        e2e_reject_window_s=runtime.e2e_reject_window_s,
        max_consecutive_misses=runtime.max_consecutive_misses,
        startup_timeout_s=runtime.startup_timeout_s,
        estop_timeout_s=estop_timeout_from_dbc(estop) if estop_timeout is None else estop_timeout,
        estop_required=safety.estop_required,
        torque_tolerance_nm=safety.torque_tolerance_nm,
        torque_implausible_s=safety.torque_implausible_s,
        loop_stall_s=settings.drivers.command_timeout_s if stall is None else stall,
        flood_ticks=safety.flood_ticks,
        spin_slip_m_s=safety.spin_slip_m_s,
        spin_time_s=safety.spin_time_s,
    )


def receive_budget(settings: Settings) -> ReceiveBudget:
    """The per-tick receive budget for the control rate and the bus bit rate."""
    safety = settings.safety
    return ReceiveBudget.for_bus(
        1.0 / settings.controller.rate_hz,
        settings.bus.bitrate,
        max_frames=safety.receive_max_frames,
        max_time_s=safety.receive_max_time_s,
    )


def fault_reset_sequence(settings: Settings) -> FaultResetSequence:
    """A fault-reset sequence with the configured pulse and timeout (s)."""
    safety = settings.safety
    return FaultResetSequence(
        pulse_s=safety.fault_reset_pulse_s, timeout_s=safety.fault_reset_timeout_s
    )


def torque_ramps(settings: Settings) -> tuple[TorqueRamp, TorqueRamp]:
    """One torque ramp per drive (left, right) up to ``platform.torque_limit``."""
    limit, ramp_s = settings.platform.torque_limit, settings.safety.torque_ramp_s
    return TorqueRamp(limit, ramp_s), TorqueRamp(limit, ramp_s)
