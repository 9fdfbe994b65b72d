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
  ground:                 # the controller's model of the wheel–ground contact: ONE default for
    lateral_friction_coefficient: 0.45   # every surface (grass-like: μ, and the tanh slope μ/v_s
    lateral_viscous: 0.0                 # of the grass preset); controller.ground_estimation adapts it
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
  slip_compensation: true
  # issue 11, docs/control-core.md "Robust additions": the recommended configuration
  clip_feedback: true     # clipped torques fed back into the integrated extra references
  sideslip_rate: false    # slip compensation without the β̇ feed-forward (docs: why)
  traction:               # slip limiter on the driven wheels, from their M/T rates
    enabled: true
    slip_ratio_limit: 0.2 # allowed |r·θ̇ − v_c| / max(|v_c|, speed_floor)
    speed_floor: 0.1      # m/s
    proportional_gain: 100.0  # N·m per m/s of excess slip
    integral_gain: 400.0  # N·m/s per m/s of slip margin
    headroom: 2.0         # N·m above the last applied torque the bound may sit
    recovery_rate: 5.0    # N·m/s, the bound climbs back this fast while the wheel grips
  governor:               # feasible-speed governor: path time s with 0 ≤ ṡ ≤ 1
    enabled: true
    deceleration: 0.5     # 1/s, fastest fall of ṡ
    acceleration: 0.1     # 1/s, fastest rise of ṡ back towards 1
    min_ratio: 0.02       # the look-ahead and the heading term hold ṡ this low at a corner
    target_usage: 0.8     # hold max(|τ|/τ_max, |slip|/allowed) at this
    gain: 2.0             # 1/s per unit of usage error
    count_torque_limit: false  # the usage is the driven wheels' slip only
    lookahead_s: 2.0      # s of path time scanned for turns the ground cannot take (0: off)
    lookahead_step_s: 0.05  # s of path time per look-ahead interval
    heading_tolerance: 0.5  # rad: the usage also counts |φd − φ|/this (0: off)
    corner_yaw_acceleration: 0.5  # rad/s²: a heading jump of the path is turned through (0: off)
  ground_estimation:      # online θ = (lateral scale, c_rr) of platform.ground
    enabled: true
    lateral_gain: 0.02
    rolling_gain: 0.03
    lateral_scale_bounds: [0.2, 5.0]
    rolling_bounds: [0.0, 0.2]
    min_speed: 0.2        # m/s, frozen below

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
