name: grasp-carry-aerial
description: >
  The aerial part of grasp-carry-place: fly down to a 30 g object on the floor, reach it with the
  arm (tip goal through the inverse kinematics), close the gripper, lift it and carry it 2 m at
  0.6 m/s while the arm moves. The rolling and the placing come with the terrestrial mode.
duration_s: 42
metrics_from_s: 3
start: {p_w: [0, 0, 1], yaw_deg: 0}
sim:
  objects:
    - {name: box-30g, p_w: [0.52, 0.0, 0.06], mass_kg: 0.03}
companion:
  arm: {gripper_servo_id: 5}
  mission:
    - {kind: hover, target_w: [0, 0, 1], duration_s: 2}
    - {kind: goto, target_w: [0.5, 0, 0.31], duration_s: 2, gripper: open}
    - {kind: hover, target_w: [0.5, 0, 0.31], duration_s: 2, arm_tip_w_m: [0.52, 0.0, 0.06]}
    - {kind: hover, target_w: [0.5, 0, 0.31], duration_s: 1.5, gripper: close, payload_kg: 0.03}
    - {kind: goto, target_w: [0.5, 0, 1.0], duration_s: 1, arm_q_rad: [1.2, 0.6, 0.0, 0.4]}
    - {kind: goto, target_w: [1.5, 1.0, 1.0], duration_s: 0.5, arm_q_rad: [0.4, 1.2, 0.6, -0.4]}
    - {kind: goto, target_w: [2.5, 0.5, 1.2], duration_s: 0.5, arm_q_rad: [1.5708, 0.0, 0.0, 0.0]}
    - {kind: hover, target_w: [2.5, 0.5, 1.2], duration_s: 5}
