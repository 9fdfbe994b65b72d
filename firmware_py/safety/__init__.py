"""The safety core: the supervisor's state machine (Health in, State out) and the pure policies
the loop applies each tick — encoder condition, torque ramps after a re-enable, the drives'
fault-reset sequence and the receive budget. Pure: no bus, no clock, no runtime imports (an
import-linter contract keeps it so); the runtime wires them from settings."""
