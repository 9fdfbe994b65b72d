"""One telemetry row per tick, from the loop's result: the daemon and ``ssmp sim --telemetry``.

:func:`telemetry_row` fills every column of :data:`~firmware_py.runtime.telemetry.FULL_COLUMN_NAMES`
(SI units, frames as :data:`~firmware_py.runtime.telemetry.KNOWN_COLUMNS` states) from the
tick's :class:`~firmware_py.runtime.loop.TickResult`, the loop's tick statistics and, when the
loop has one, the mission runtime (command state and clipping).
"""

from __future__ import annotations

import math

from firmware_py.control.samson import tracking_errors
from firmware_py.mission.runtime import MissionRuntime
from firmware_py.runtime.loop import FirmwareLoop, TickResult
from firmware_py.runtime.telemetry import TelemetryRow

_NAN = math.nan


def telemetry_row(
    result: TickResult,
    loop: FirmwareLoop,
    rejected: int,
    runtime: MissionRuntime | None = None,
) -> TelemetryRow:
    """The row of one tick; ``rejected``: frames the codec rejected during it."""
    out, desired = result.output, result.desired
    meas = loop.io.measurement(result.time)
    pose, nu = meas.pose, meas.body_velocity
    if desired is not None:
        ex, ey, ephi = tracking_errors(pose, desired)
        xd, yd, phid, vd, omegad = desired.x, desired.y, desired.phi, desired.v, desired.omega
    else:
        ex = ey = ephi = xd = yd = phid = vd = omegad = _NAN
    eta = out.eta if out is not None else (_NAN, _NAN, _NAN)
    stats = loop.stats.data[(loop.stats.count - 1) % loop.stats.capacity]
    command_state = command_clipped = _NAN
    if runtime is not None and runtime.commands is not None:
        command_state = float(("holding", "following", "stopping").index(runtime.commands.state))
        command_clipped = float(runtime.last_command_clipped)
    return TelemetryRow(
        t_s=result.time,
        state=float(result.state),
        x_m=pose.x,
        y_m=pose.y,
        phi_rad=pose.phi,
        xd_m=xd,
        yd_m=yd,
        phid_rad=phid,
        ex_m=float(ex),
        ey_m=float(ey),
        ephi_rad=float(ephi),
        tau1_nm=result.torque[0],
        tau4_nm=result.torque[1],
        saturated=float(out.saturated) if out is not None else 0.0,
        eta1=float(eta[0]),
        eta2=float(eta[1]),
        eta3=float(eta[2]),
        eta_err_max=float(max(abs(e) for e in out.eta_error)) if out is not None else _NAN,
        slip_estimate_m_s=out.lateral_slip_estimate if out is not None else _NAN,
        lateness_s=float(stats[1]),
        compute_s=float(stats[2]),
        frames_in=float(stats[3]),
        frames_out=float(stats[4]),
        rejected=float(rejected),
        fault_reason=float(loop.supervisor.reason),
        vd_m_s=vd,
        omegad_rad_s=omegad,
        omega1_rad_s=float(nu[3]),
        omega2_rad_s=float(nu[4]),
        omega3_rad_s=float(nu[5]),
        omega4_rad_s=float(nu[6]),
        command_state=command_state,
        command_clipped=command_clipped,
        path_speed_ratio=loop.path_speed_ratio,
    )
