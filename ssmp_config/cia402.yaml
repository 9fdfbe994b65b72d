# The default circle (`ssmp sim`) with the motor drives behind CANopen CiA 402 instead of the
# native DBC protocol: the firmware's Cia402Driver adapters configure the drives by SDO at
# start-up, then run cyclic synchronous torque by PDO (RPDO 1 controlword + target torque,
# TPDO 1 statusword + torque actual + error code, at every Sync); the simulator emulates two
# CiA 402 drives (sim_bus/devices/cia402_device.py). See docs/cia402.md.
#   ssmp sim --config config/cia402.yaml
# Only what differs from default.yaml is written here. SI units: m, kg, s, rad, N, N·m.
extends: default.yaml

drivers:
  protocol: cia402
  left_node_id: 1               # CANopen node id of the wheel-1 drive
  right_node_id: 2              # CANopen node id of the wheel-4 drive
  rated_torque_nm: 40.0         # N·m at 1000 ‰ (0x6076; the emulated drives report this)
