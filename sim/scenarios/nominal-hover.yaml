name: nominal-hover
description: >
  Aerial hover at 1 m for 30 s on the realism profile (disturbance, sensor noise and biases,
  mocap latency, frame loss and one 200 ms occlusion). Regression baseline.
duration_s: 30
metrics_from_s: 3
start: {p_w: [0, 0, 1], yaw_deg: 0}
companion:
  mission:
    - {kind: hover, target_w: [0, 0, 1], duration_s: 30}
