name: waypoint-box
description: >
  A 2 m x 2 m box at 1 m height with a climb to 1.5 m, flown at 0.6 m/s and 0.2 m/s^2
  (the paper's aerial-flight limits), with a hold at each corner.
duration_s: 40
metrics_from_s: 3
start: {p_w: [0, 0, 1], yaw_deg: 0}
companion:
  mission:
    - {kind: hover, target_w: [0, 0, 1], duration_s: 3}
    - {kind: goto, target_w: [2, 0, 1], duration_s: 1}
    - {kind: goto, target_w: [2, 2, 1.5], duration_s: 1}
    - {kind: goto, target_w: [0, 2, 1.5], duration_s: 1}
    - {kind: goto, target_w: [0, 0, 1], duration_s: 3}
