# The live service pointed at `sim serve` on this machine: the HIL dry run.
#   sim serve --scenario waypoint-box &
#   companion run --config configs/hil.yaml --scenario waypoint-box
# For the robot, copy this file and change only `live:` (the PX4 serial port, Motive's address,
# the servo bus device); the rest is the same companion.
tick_hz: 250
require_offboard: true        # fly the mission only while PX4 is in offboard and armed
arm:
  payload_kg: 0.0
arm_control:
  start_q_rad: [1.5708, 0, 0, 0]
live:
  px4:
    url: udpin:127.0.0.1:14540
    prestream_s: 1.0
    forward_mocap: true
  mocap:
    server: 127.0.0.1
    local: 127.0.0.1
    command_port: 1510
    data_port: 1511
  use_servo_bus: true
  servo:
    port: /tmp/chat-pm-hil-servo
    protocol: sts
  log_dir: logs
  land_wait_s: 2.0
mission:
  - {kind: hover, target_w: [0, 0, 1], duration_s: 5}
