name: arm-sweep-hover
description: >
  Hover at 1 m while the arm sweeps every joint through its range at the servos' speed limit
  (6 rad/s, 40 rad/s^2 trajectories), twice. Compare with the arm compensation switched off:
  --set aerial.compensate_arm=false.
duration_s: 24
metrics_from_s: 3
start: {p_w: [0, 0, 1], yaw_deg: 0}
companion:
  mission:
    - {kind: hover, target_w: [0, 0, 1], duration_s: 3}
    # joint 1 (about the body's lateral axis): down -> forward -> back -> down
    - {kind: hover, target_w: [0, 0, 1], duration_s: 1.0, arm_q_rad: [0.0, 0.0, 0.0, 0.0]}
    - {kind: hover, target_w: [0, 0, 1], duration_s: 1.2, arm_q_rad: [3.0, 0.0, 0.0, 0.0]}
    - {kind: hover, target_w: [0, 0, 1], duration_s: 1.0, arm_q_rad: [1.5708, 0.0, 0.0, 0.0]}
    # joints 2-4 with the arm forward
    - {kind: hover, target_w: [0, 0, 1], duration_s: 1.0, arm_q_rad: [0.3, 2.4, 1.5, 1.8]}
    - {kind: hover, target_w: [0, 0, 1], duration_s: 1.0, arm_q_rad: [0.3, -2.4, -1.5, -1.8]}
    - {kind: hover, target_w: [0, 0, 1], duration_s: 1.0, arm_q_rad: [0.3, 0.0, 0.0, 0.0]}
    - {kind: hover, target_w: [0, 0, 1], duration_s: 1.0, arm_q_rad: [-0.8, 1.2, -1.0, 0.0]}
    - {kind: hover, target_w: [0, 0, 1], duration_s: 1.0, arm_q_rad: [1.5708, 0.0, 0.0, 0.0]}
    # and once more
    - {kind: hover, target_w: [0, 0, 1], duration_s: 1.0, arm_q_rad: [0.0, 0.0, 0.0, 0.0]}
    - {kind: hover, target_w: [0, 0, 1], duration_s: 1.2, arm_q_rad: [3.0, 0.0, 0.0, 0.0]}
    - {kind: hover, target_w: [0, 0, 1], duration_s: 1.0, arm_q_rad: [1.5708, 0.0, 0.0, 0.0]}
    - {kind: hover, target_w: [0, 0, 1], duration_s: 1.0, arm_q_rad: [0.3, 2.4, 1.5, 1.8]}
    - {kind: hover, target_w: [0, 0, 1], duration_s: 1.0, arm_q_rad: [0.3, -2.4, -1.5, -1.8]}
    - {kind: hover, target_w: [0, 0, 1], duration_s: 1.0, arm_q_rad: [0.3, 0.0, 0.0, 0.0]}
    - {kind: hover, target_w: [0, 0, 1], duration_s: 1.0, arm_q_rad: [-0.8, 1.2, -1.0, 0.0]}
    - {kind: hover, target_w: [0, 0, 1], duration_s: 4.0, arm_q_rad: [1.5708, 0.0, 0.0, 0.0]}
