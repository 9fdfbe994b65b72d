# ssmp on the real vehicle: `ssmp run --config /etc/ssmp/vehicle.yaml` (see docs/deploy.md).
# Everything not set here comes from default.yaml, which must sit next to this file
# (install both into /etc/ssmp/). Unknown keys are errors: `ssmp check-config` validates.
extends: default.yaml

bus:                      # SocketCAN; bring can0 up first (docs/deploy.md, "CAN bring-up")
  interface: socketcan
  channel: can0
  bitrate: 1000000        # bit/s; must match `ip link set can0 type can bitrate ...`
  fd: false               # classical CAN frames

drivers:
  protocol: native        # the DBC's TorqueCommand / DriverStatus frames

runtime:
  realtime:               # each setting reports applied / not permitted at start-up
    sched_fifo_priority: 80   # needs CAP_SYS_NICE (the unit grants it) and LimitRTPRIO
    mlockall: true            # needs CAP_IPC_LOCK or LimitMEMLOCK=infinity
    cpu_affinity: [1]         # the loop thread on CPU 1; keep other load off it
    gc_freeze: true           # no garbage collection inside the loop
  telemetry:
    path: /var/lib/ssmp/telemetry.csv   # StateDirectory=ssmp of the unit; 5 old runs kept as .1 .. .5
