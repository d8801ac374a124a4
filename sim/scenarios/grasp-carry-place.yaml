name: grasp-carry-place
description: >
  The paper's grasp-carry-place (V-A): lift a 30 g object from the floor, carry it to a 0.5 m
  box, attach to the box's 90 deg side and roll straight up it with the object held, detach
  below its top edge, fly over the top and place the object on it. Reference limits 0.6 m/s,
  0.2 m/s^2 (the paper's).
duration_s: 48
metrics_from_s: 3
start: {p_w: [0, 0, 1], yaw_deg: 0}
sim:
  planes:
    - {name: floor, point_w: [0, 0, 0], inclination_deg: 0, azimuth_deg: 0}
    - {name: box-side, point_w: [3.0, 0.0, 0.25], inclination_deg: 90, azimuth_deg: 180,
       half_extent_m: [0.25, 0.4]}
    - {name: box-top, point_w: [3.25, 0.0, 0.5], inclination_deg: 0, azimuth_deg: 0,
       half_extent_m: [0.25, 0.4]}
  objects:
    - {name: object-30g, p_w: [0.52, 0.0, 0.06], mass_kg: 0.03, place_on: box-top}
companion:
  arm: {gripper_servo_id: 5}
  # the roll is straight up: the LOS heading law (eq. 17) only steers while its target is
  # 5 cm or more ahead (a steady 0.1 m/s roll). With the default 1 cm, as the reference stops
  # at the top the target closes in on the vehicle and a few millimetres of sideways error
  # swing the heading setpoint by 8-16 deg, the normal force it needs following: in a first
  # layout of this scenario (the box 1.5 m closer) one wheel unloaded and the vehicle left
  # the side (seed 0); in this one all 10 seeds pass with 1 cm too, the swing up to ~8 deg
  terrestrial: {los_min_dist_m: 0.05}
  surfaces:
    - {name: box-side, point_w: [3.0, 0.0, 0.25], inclination_deg: 90, azimuth_deg: 180}
  mission:
    - {kind: hover, target_w: [0, 0, 1], duration_s: 2}
    # down to the object on the floor, reach it with the arm, grasp it (its place is the
    # user's: told in the task, never read from the simulator)
    - {kind: goto, target_w: [0.5, 0, 0.31], duration_s: 2, gripper: open}
    - {kind: hover, target_w: [0.5, 0, 0.31], duration_s: 2, arm_tip_w_m: [0.52, 0.0, 0.06]}
    - {kind: hover, target_w: [0.5, 0, 0.31], duration_s: 1.5, gripper: close, payload_kg: 0.03}
    # lift it, the arm forward (the object 7 cm off the side once the wheels are on it), and
    # carry it 2.2 m to the box (the attach flies there at up to 0.6 m/s)
    - {kind: goto, target_w: [0.6, 0, 0.5], duration_s: 1, arm_tip_b_m: [0.10, 0.0, 0.0]}
    # wheels on the box's side (contact at 0.25 m), roll straight up to 5 cm under its edge
    - {kind: attach, surface: box-side, target_w: [3.0, 0.0, 0.25]}
    - {kind: goto, target_w: [2.83, 0.0, 0.45], speed_mps: 0.1, duration_s: 1}
    - {kind: detach, surface: box-side}
    # up clear of the edge (the wheels' lowest point 14 cm over the top), then over the top
    - {kind: goto, target_w: [2.75, 0.0, 0.81], duration_s: 0.5}
    - {kind: goto, target_w: [3.23, 0.0, 0.81], duration_s: 1}
    # the arm down until the object is 1 cm over the top (the tip tracks within millimetres:
    # never pressed into it), open: it drops onto the top; away
    - {kind: hover, target_w: [3.23, 0.0, 0.81], duration_s: 2, arm_tip_w_m: [3.25, 0.0, 0.57]}
    - {kind: hover, target_w: [3.23, 0.0, 0.81], duration_s: 1.5, gripper: open, payload_kg: 0.0}
    - {kind: goto, target_w: [3.23, 0.0, 1.1], duration_s: 2, arm_q_rad: [1.5708, 0, 0, 0]}
