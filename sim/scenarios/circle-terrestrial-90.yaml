name: circle-terrestrial-90
description: >
  The paper's terrestrial drawing (V-B): the same circle (r 0.15 m, 0.1 m/s) on the 90 deg
  whiteboard with the wheels on it. Fly to the board, approach along its normal, attach, roll the
  circle with the pen between the wheels, detach. On the wall the vehicle keeps its heading within
  35 deg of uphill (a sideways heading would hang its weight on the wheels' side friction), so it
  rolls a narrowed lens and the arm draws the rest of the circle (companion/reference/mission.py).
  Paper (real robot): max 0.52 cm, avg 0.39 cm.
duration_s: 27
metrics_from_s: 3
start: {p_w: [0, 0, 1], yaw_deg: 0}
sim:
  planes:
    - {name: whiteboard, point_w: [1.0, 0.0, 1.0], inclination_deg: 90, azimuth_deg: 180,
       half_extent_m: [1.0, 1.0]}
companion:
  surfaces:
    - {name: whiteboard, point_w: [1.0, 0.0, 1.0], inclination_deg: 90, azimuth_deg: 180}
  mission:
    - {kind: hover, target_w: [0, 0, 1], duration_s: 1}
    - {kind: attach, surface: whiteboard, target_w: [1.0, 0.0, 1.15],
       arm_tip_b_m: [0.15, 0.0, 0.0]}
    - {kind: circle, tip: true, surface: whiteboard, center_w: [1.0, 0.0, 1.0], radius_m: 0.15,
       speed_mps: 0.1, duration_s: 0.5}
    - {kind: detach, surface: whiteboard, arm_tip_b_m: [0.12, 0.0, 0.0]}
    - {kind: hover, target_w: [0.6, 0.0, 1.15], duration_s: 1.5}
