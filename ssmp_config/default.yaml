# ssmp default configuration: the embedded closed-loop simulation (`ssmp sim`).
# Every key is documented in docs/configuration.md; unknown keys are errors.
# SI units throughout: m, kg, s, rad, N, N·m.

platform:                 # the paper's platform (section 6)
  chassis_mass: 30.0      # kg, wheel masses lumped in
  wheel_mass: 3.0         # kg
  axle_distance: 0.8      # a, m
  half_width: 0.3         # b, m
  wheel_radius: 0.254     # r, m
  wheel_inertia: null     # null: ½·mw·r²
  yaw_inertia: null       # about (x, y); null: 2·mw·a² + mw·r² + mc·(a² + b²)/3
  com_offset: null        # body frame (dx, dy) m; null: (a/4, −b/4), the paper's implied offset (E3)
  wheel_x: null           # wheel contact x in the body frame; null: (a/2, −a/2, −a/2, a/2)
  torque_limit: 40.0      # N·m per driven wheel
  gravity: 9.81
  ground:                 # the controller's model of the wheel–ground contact (here: grass,
    lateral_friction_coefficient: 0.45   # matched to sim.physical's preset: μ, and the tanh
    lateral_viscous: 0.0                 # slope μ/v_s equal to the preset's lateral stiffness)
    smoothing_velocity: 0.09    # m/s
    rolling_resistance: 0.0

controller:
  constraint_set: "1234"  # wheels assumed not to slip longitudinally: 1234, 124, 134, 14
  k1: 1.0
  k2: 0.5
  k3: 0.5
  kd: [20.0, 20.0]        # N·m·s/rad for η1, η2
  k_factitious: 20.0      # N·m·s/rad for η3 and free-wheel slips (= their Kd entries)
  rate_hz: 500.0
  slip_compensation: false

trajectory:
  kind: circle
  start_ramp_s: 5.0       # from standstill to the path's speed in 5 s (0: start at full speed)
  circle: {radius: 10.0, angular_rate: 0.1}
  square: {side: 10.0, speed: 1.0, corner: jump}
  figure8: {}

sim:
  plant: ideal            # ideal: constrained model of the same set; physical: tyre friction
  physical: {surface: grass}
  duration_s: 100.0
  max_step_s: 0.001
  surface: null           # null: the plant has the same ground as the controller's model
  initial_offset: [0.0, 0.5, 0.2]   # forward m, lateral m (left), heading rad from the path at t = 0
  seed: 0
