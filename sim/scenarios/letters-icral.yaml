name: letters-icral
description: >
  The paper's letters (V-B): "ICRAL", 0.20 m high on the 90 deg whiteboard, ten strokes. For each
  stroke the vehicle flies to the board, attaches where the stroke starts, rolls it with the pen
  down (the arm drawing each stroke's width across the body), detaches and flies to the next:
  the pen is lifted between strokes by flying off and re-attaching. Paper (real robot): avg
  < 0.831 cm.
duration_s: 110
metrics_from_s: 3
start: {p_w: [0.4, 0.3, 1.0], yaw_deg: 0}
sim:
  planes:
    - {name: whiteboard, point_w: [1.0, 0.0, 1.0], inclination_deg: 90, azimuth_deg: 180,
       half_extent_m: [1.0, 1.0]}
companion:
  surfaces:
    - {name: whiteboard, point_w: [1.0, 0.0, 1.0], inclination_deg: 90, azimuth_deg: 180}
  mission:
    - {kind: hover, target_w: [0.4, 0.3, 1.0], duration_s: 1}
    # I
    - {kind: attach, surface: whiteboard, arm_tip_b_m: [0.15, 0.0, 0.0]}
    - {kind: goto, tip: true, surface: whiteboard, center_w: [1.0, 0.32, 1.1], target_w: [1.0, 0.32, 0.9],
       speed_mps: 0.1, duration_s: 0.3}
    - {kind: detach, surface: whiteboard, arm_tip_b_m: [0.12, 0.0, 0.0]}
    # C
    - {kind: attach, surface: whiteboard, arm_tip_b_m: [0.15, 0.0, 0.0]}
    - {kind: circle, tip: true, surface: whiteboard, center_w: [1.0, 0.13, 1.0], radius_m: 0.1, turns: 0.5,
       axis_w: [-1, 0, 0], speed_mps: 0.1, duration_s: 0.3}
    - {kind: detach, surface: whiteboard, arm_tip_b_m: [0.12, 0.0, 0.0]}
    # R stem
    - {kind: attach, surface: whiteboard, arm_tip_b_m: [0.15, 0.0, 0.0]}
    - {kind: goto, tip: true, surface: whiteboard, center_w: [1.0, 0.05, 1.1], target_w: [1.0, 0.05, 0.9],
       speed_mps: 0.1, duration_s: 0.3}
    - {kind: detach, surface: whiteboard, arm_tip_b_m: [0.12, 0.0, 0.0]}
    # R bowl
    - {kind: attach, surface: whiteboard, arm_tip_b_m: [0.15, 0.0, 0.0]}
    - {kind: circle, tip: true, surface: whiteboard, center_w: [1.0, 0.05, 1.05], radius_m: 0.05, turns: 0.5,
       axis_w: [1, 0, 0], speed_mps: 0.1, duration_s: 0.3}
    - {kind: detach, surface: whiteboard, arm_tip_b_m: [0.12, 0.0, 0.0]}
    # R leg
    - {kind: attach, surface: whiteboard, arm_tip_b_m: [0.15, 0.0, 0.0]}
    - {kind: goto, tip: true, surface: whiteboard, center_w: [1.0, 0.05, 1.0], target_w: [1.0, -0.03, 0.9],
       speed_mps: 0.1, duration_s: 0.3}
    - {kind: detach, surface: whiteboard, arm_tip_b_m: [0.12, 0.0, 0.0]}
    # A left
    - {kind: attach, surface: whiteboard, arm_tip_b_m: [0.15, 0.0, 0.0]}
    - {kind: goto, tip: true, surface: whiteboard, center_w: [1.0, -0.1, 0.9], target_w: [1.0, -0.16, 1.1],
       speed_mps: 0.1, duration_s: 0.3}
    - {kind: detach, surface: whiteboard, arm_tip_b_m: [0.12, 0.0, 0.0]}
    # A right
    - {kind: attach, surface: whiteboard, arm_tip_b_m: [0.15, 0.0, 0.0]}
    - {kind: goto, tip: true, surface: whiteboard, center_w: [1.0, -0.16, 1.1], target_w: [1.0, -0.22, 0.9],
       speed_mps: 0.1, duration_s: 0.3}
    - {kind: detach, surface: whiteboard, arm_tip_b_m: [0.12, 0.0, 0.0]}
    # A bar
    - {kind: attach, surface: whiteboard, arm_tip_b_m: [0.15, 0.0, 0.0]}
    - {kind: goto, tip: true, surface: whiteboard, center_w: [1.0, -0.12, 0.97], target_w: [1.0, -0.2, 0.97],
       speed_mps: 0.1, duration_s: 0.3}
    - {kind: detach, surface: whiteboard, arm_tip_b_m: [0.12, 0.0, 0.0]}
    # L stem
    - {kind: attach, surface: whiteboard, arm_tip_b_m: [0.15, 0.0, 0.0]}
    - {kind: goto, tip: true, surface: whiteboard, center_w: [1.0, -0.28, 1.1], target_w: [1.0, -0.28, 0.9],
       speed_mps: 0.1, duration_s: 0.3}
    - {kind: detach, surface: whiteboard, arm_tip_b_m: [0.12, 0.0, 0.0]}
    # L foot
    - {kind: attach, surface: whiteboard, arm_tip_b_m: [0.15, 0.0, 0.0]}
    - {kind: goto, tip: true, surface: whiteboard, center_w: [1.0, -0.28, 0.9], target_w: [1.0, -0.38, 0.9],
       speed_mps: 0.1, duration_s: 0.3}
    - {kind: detach, surface: whiteboard, arm_tip_b_m: [0.12, 0.0, 0.0]}
    - {kind: hover, target_w: [0.6, -0.3, 1.0], duration_s: 2}
