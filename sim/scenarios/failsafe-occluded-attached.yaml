name: failsafe-occluded-attached
description: >
  Failsafe: mocap goes dark for 2 s (scripted, beside the profile's own occlusion) while the
  vehicle is rolling on the whiteboard. The estimator coasts on the IMU and turns unhealthy; the
  vehicle must keep pressing without rolling (failsafe_attached: the wheels' friction holds it),
  and once the mocap has been back for 1 s leave the board and hold clear of it (failsafe_hold).
duration_s: 26
metrics_from_s: 3
start: {p_w: [0, 0, 1], yaw_deg: 0}
sim:
  mocap: {scripted_occlusions: [[8.0, 2.0]]}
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
    - {kind: goto, target_w: [0.83, 0.0, 0.95], speed_mps: 0.1, duration_s: 1}
    - {kind: goto, target_w: [0.83, 0.0, 1.15], speed_mps: 0.1, duration_s: 1}
    - {kind: detach, surface: whiteboard}
    - {kind: hover, target_w: [0.6, 0.0, 1.15], duration_s: 2}
