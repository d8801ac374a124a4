name: slope-roll-60
description: >
  Regression of the terrestrial sequence on a 60 deg slope (told to the companion): attach,
  roll 20 cm down the slope and back up, detach. The MHE estimates the slope's inclination
  from the contact force meanwhile.
duration_s: 26
metrics_from_s: 3
start: {p_w: [0, 0, 1], yaw_deg: 0}
sim:
  planes:
    - {name: slope, point_w: [1.0, 0.0, 0.6], inclination_deg: 60, azimuth_deg: 180,
       half_extent_m: [1.0, 1.0]}
companion:
  surfaces:
    - {name: slope, point_w: [1.0, 0.0, 0.6], inclination_deg: 60, azimuth_deg: 180}
  mission:
    - {kind: hover, target_w: [0, 0, 1], duration_s: 1}
    - {kind: attach, surface: slope, target_w: [1.075, 0.0, 0.7299], arm_tip_b_m: [0.15, 0.0, 0.0]}
    - {kind: goto, target_w: [0.8278, 0.0, 0.6417], speed_mps: 0.1, duration_s: 1}
    - {kind: goto, target_w: [0.9278, 0.0, 0.8149], speed_mps: 0.1, duration_s: 1}
    - {kind: detach, surface: slope}
    - {kind: hover, target_w: [0.4, 0.0, 1.2], duration_s: 2}
