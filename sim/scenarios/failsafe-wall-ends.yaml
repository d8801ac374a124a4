name: failsafe-wall-ends
description: >
  Failsafe: the whiteboard ends 10 cm below the contact point (its lower edge at z = 0.9 m) and
  the mission rolls 40 cm down: the wheels run off its edge, contact is lost, and the vehicle
  must end holding clear of the board in flight (failsafe_hold), logged, without a crash.
duration_s: 26
metrics_from_s: 3
start: {p_w: [0, 0, 1], yaw_deg: 0}
sim:
  planes:
    - {name: whiteboard, point_w: [1.0, 0.0, 1.05], inclination_deg: 90, azimuth_deg: 180,
       half_extent_m: [0.15, 1.0]}
companion:
  surfaces:
    - {name: whiteboard, point_w: [1.0, 0.0, 1.0], inclination_deg: 90, azimuth_deg: 180}
  mission:
    - {kind: hover, target_w: [0, 0, 1], duration_s: 1}
    - {kind: attach, surface: whiteboard, target_w: [1.0, 0.0, 1.15],
       arm_tip_b_m: [0.15, 0.0, 0.0]}
    - {kind: goto, target_w: [0.83, 0.0, 0.75], speed_mps: 0.1, duration_s: 1}
    - {kind: goto, target_w: [0.83, 0.0, 1.15], speed_mps: 0.1, duration_s: 1}
    - {kind: detach, surface: whiteboard}
    - {kind: hover, target_w: [0.6, 0.0, 1.15], duration_s: 2}
