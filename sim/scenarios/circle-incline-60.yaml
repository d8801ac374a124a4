name: circle-incline-60
description: >
  The paper's MHE experiment (V-C): a circle of radius 0.15 m at 0.1 m/s drawn in terrestrial mode
  on a 60 deg surface whose inclination the companion is not told: it knows the point to draw
  at and which way the surface faces, and starts from a prior of 45 deg. It approaches along the
  prior normal until the force balance says contact; the MHE estimates the inclination from the
  contact force and the drawing is planned and rolled on the estimate. Paper (real robot): max
  tip error < 2.2 cm, inclination estimated 57.72 deg.
duration_s: 28
metrics_from_s: 3
start: {p_w: [0, 0, 1], yaw_deg: 0}
sim:
  planes:
    - {name: slope, point_w: [1.0, 0.0, 0.6], inclination_deg: 60, azimuth_deg: 180,
       half_extent_m: [1.0, 1.0]}
companion:
  surfaces:
    - {name: slope, point_w: [1.0, 0.0, 0.6], inclination_deg: 45, inclination_known: false,
       azimuth_deg: 180}
  mission:
    - {kind: hover, target_w: [0, 0, 1], duration_s: 1}
    - {kind: attach, surface: slope, arm_tip_b_m: [0.15, 0.0, 0.0]}
    - {kind: circle, tip: true, surface: slope, center_w: [1.0, 0.0, 0.6], radius_m: 0.15,
       speed_mps: 0.1, duration_s: 0.5}
    - {kind: detach, surface: slope, arm_tip_b_m: [0.12, 0.0, 0.0]}
    - {kind: hover, target_w: [0.4, 0.0, 1.2], duration_s: 1.5}
