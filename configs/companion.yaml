# The companion's configuration for the internal simulator (the embedded default).
# Every key is documented with its unit and bounds: `companion check-config configs/companion.yaml`
# validates a file, `companion params` lists them all.
tick_hz: 250
vehicle:
  mass_kg: 2.22
  inertia_kgm2: [0.025, 0.025, 0.045]
  rotor_max_thrust_n: 11.0
aerial:
  compensate_arm: true
reference:
  max_speed_mps: 0.6
  max_accel_mps2: 0.2
mission:
  - {kind: hover, target_w: [0, 0, 1], duration_s: 10}
arm:
  payload_kg: 0.0          # what the gripper holds at start
arm_control:
  start_q_rad: [1.5708, 0, 0, 0]   # hanging below the body
