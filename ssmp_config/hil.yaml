# Hardware-in-the-loop (HIL) configuration: `ssmp plant` and `ssmp run` as two processes on
# real SocketCAN (vcan0), also inside the user-mode-Linux guest of tools/vcan-run, which is not
# real-time quality (docs/vcan.md: round trips up to several ms; the whole guest stalls for
# 100-180 ms now and then when the host VM is busy or slow, docs/hil.md). Hence a slow loop and
# every timeout at least 0.25 s: far looser than on the vehicle. Used by tests/hil (pytest -m
# vcan), which read every rate and threshold from here; see docs/hil.md.
# Only what differs from default.yaml is written here. SI units: m, kg, s, rad, N, N·m.
extends: default.yaml

platform:
  ground:                       # the controller's model, matched to the grass preset below
    lateral_friction_coefficient: 0.45   # = grass mu
    smoothing_velocity: 0.09             # m/s, = grass mu / lateral_stiffness (0.45 / 5)
    lateral_viscous: 0.0                 # N·s/m; the tyre law has no viscous term

controller:
  rate_hz: 50.0                 # Hz. One guest CPU runs plant, daemon and candump, and every
                                # CAN syscall costs 0.1-0.3 ms there: 100 Hz left no margin on
                                # a slower CI machine (docs/hil.md)

trajectory:
  kind: circle                  # R = 10 m, 0.1 rad/s (default.yaml)
  start_ramp_s: 5.0             # from standstill: no torque step at the start

bus:
  interface: socketcan
  channel: vcan0

drivers:
  status_timeout_s: 0.4         # a DriverStatus older than this is stale (enable refused)
  command_timeout_s: 0.25       # sent as CommandTimeout (8 bits of ms: at most 0.255 s): the
                                # drives zero torque after this
  heartbeat_timeout_s: 0.4      # CiA 402: a drive heartbeat older than this is lost

runtime:
  encoder_timeout_s: 0.3        # an encoder silent this long -> FAULT encoder_silent
  localization_timeout_s: 0.3
  driver_timeout_s: 0.4         # no DriverStatus this long -> FAULT driver_silent
  heartbeat_period_s: 0.02      # one ControllerHeartbeat per tick
  collect_timeout_s: 0.004      # wait up to 4 ms of the 20 ms period for this cycle's frames
  collect_poll: false           # block in that wait: polling would take the guest's one CPU
                                # from the plant that is about to answer
  max_consecutive_misses: 20    # 400 ms of overruns in a row before FAULT deadline_misses
  startup_timeout_s: 5.0        # Python start-up in the guest is slow
  odometry: {period_s: 0.1}     # 10 Hz: every frame costs the guest's one CPU 0.1-0.3 ms

estimator:
  stale_after_s: 0.3            # an encoder reading older than this is invalid

sim:
  plant: physical
  physical: {surface: grass}
  max_step_s: 0.001             # s, plant integration step (<= the control period)
  initial_offset: [0.0, 0.0, 0.0]   # start on the path
  driver:
    command_timeout_s: 0.25     # the emulated drives' own timeout (CommandTimeout 0 only)
    status_period_s: 0.02       # DriverStatus once per tick

safety:
  loop_stall_s: 0.5             # the guest freezes for 100-180 ms now and then; the SIGSTOP
                                # of tests/hil (twice this) still ends in LoopStall
  receive_max_time_s: 0.012     # decoding one cycle's frames can take > 5 ms in the guest
