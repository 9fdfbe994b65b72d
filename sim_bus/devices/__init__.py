"""The simulator's CAN devices: encoder nodes, motor drivers and the localization node.

Each device is a pure state machine fed with times and plant samples by
:class:`sim_bus.node.SimulatorNode`, which owns the bus, the codec and the fault injector.
"""

from sim_bus.devices.encoder_node import EncoderBoot, EncoderNode, EncoderReading
from sim_bus.devices.localization import LocalizationNode, LocalizationSample, wrap_angle
from sim_bus.devices.motor_driver import DriveFault, DriveState, EmulatedDriver

__all__ = [
    "DriveFault",
    "DriveState",
    "EmulatedDriver",
    "EncoderBoot",
    "EncoderNode",
    "EncoderReading",
    "LocalizationNode",
    "LocalizationSample",
    "wrap_angle",
]
