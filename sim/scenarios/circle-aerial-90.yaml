name: circle-aerial-90
description: >
  The paper's aerial drawing (V-B): a circle of radius 0.15 m at 0.1 m/s on the 90 deg whiteboard,
  the vehicle flying 3 cm clear of it, the pen touching. Whole-body: the vehicle carries the arm
  along the circle, the arm puts the pen on the circle for the vehicle where the estimator sees it.
  Paper (real robot): max 1.24 cm, avg 0.86 cm.
duration_s: 24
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
    - {kind: goto, target_w: [0.8, 0.0, 1.15], duration_s: 2, arm_tip_b_m: [0.19, 0.0, 0.0]}
    - {kind: circle, tip: true, surface: whiteboard, center_w: [1.0, 0.0, 1.0], radius_m: 0.15,
       speed_mps: 0.1, duration_s: 0.5}
    - {kind: hover, target_w: [0.7, 0.0, 1.15], duration_s: 1.5, arm_tip_b_m: [0.15, 0.0, 0.0]}
