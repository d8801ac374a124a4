# The simulator realism profile (shared/design/sim-profile.md), unchanged. Every benchmark and
# every figure quoted from the simulator uses it; scenarios may add to it, never weaken it.
physics_hz: 1000
vehicle:
  mass_kg: 2.22            # truth = nominal +- 3 %
  mass_frac: 0.03
  inertia_kgm2: [0.025, 0.025, 0.045]
  inertia_frac: 0.10
  com_offset_max_m: 0.005
  diagonal_m: 0.330
  rotor_max_thrust_n: 11.0
  kt_frac: 0.03
  battery_sag_frac: 0.02   # thrust falls 2 % linearly over 5 min of flight
  battery_sag_time_s: 300
  motor_tau_s: 0.030
  motor_tau_frac: 0.20
  rotor_drag_n_per_mps: 0.3
  rotor_drag_frac: 0.30
  dist_sigma_n: 0.1        # Ornstein-Uhlenbeck per axis
  dist_tau_s: 1.0
fcu:
  att_p: [6.5, 6.5, 2.8]
  rate_p: [0.15, 0.15, 0.2]
  rate_i: [0.2, 0.2, 0.1]
  rate_d: [0.003, 0.003, 0.0]
  rate_max_dps: [220, 220, 200]
  loop_hz: 400
  gyro_cutoff_hz: 40
  dgyro_cutoff_hz: 20
  offboard_loss_s: 1.0
imu:
  rate_hz: 250
  gyro_density: 2.4e-4
  gyro_vibration: 0.02
  accel_density: 2.0e-3
  accel_vibration: 0.3
  gyro_bias_max_dps: 0.5
  accel_bias_max: 0.05
  gyro_bias_rw: 1.0e-5
  accel_bias_rw: 1.0e-4
attitude:
  rate_hz: 250
  error_deg: 0.3
mocap:
  rate_hz: 240
  pos_sigma_m: 0.0002
  att_sigma_deg: 0.1
  latency_s: 0.006
  jitter_s: 0.001
  loss_frac: 0.005
  occlusion_s: 0.2
  occlusions_per_min: 1
link:
  mavlink_latency_s: 0.002
  mavlink_jitter_s: 0.001
arm:
  mass_frac: 0.05          # each link and the gripper +- 5 %
  mount_offset_max_m: 0.003
  servo_tau_s: 0.020       # internal position loop
  servo_speed_max_radps: 6.0
  # The profile names no torque limit, but a servo has one: an STS3215's ~1.9 N m stall torque
  # over the arm's ~4e-3 kg m^2 about joint 1 is ~475 rad/s^2. Without it the first-order loop
  # accelerates without bound at every 4 ms goal update (80 N spikes on the vehicle).
  servo_accel_max_radps2: 400
  backlash_deg: 0.3
  encoder_ticks_per_rev: 4096  # 12 bit, 0.088 deg
  encoder_noise_ticks: 1
  bus_rate_hz: 250
  feedback_latency_s: 0.001
  feedback_jitter_s: 0.0005
  gripper_travel_s: 0.3
contact:
  wheel_radius_m: 0.17
  wheel_inertia_kgm2: 4.0e-4   # each of the two passive wheels
  half_track_m: 0.24
  rolling_friction: 0.03       # mu_r, truth = nominal +- 30 %
  rolling_friction_frac: 0.30
  static_friction: 0.6         # mu_s: no lateral slip while |F_lat| <= mu_s F_n
