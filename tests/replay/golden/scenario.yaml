# The golden replay log's flight (tests/replay/make_golden.py): two seconds that go through
# wait -> ready -> aerial, a hold, then a climbing diagonal with an arm move. Rates lowered
# (make_golden.py's OVERRIDES) so the log stays small enough to commit.
name: golden
description: short flight of the golden replay log
duration_s: 2.0
metrics_from_s: 0.5
start: {p_w: [0, 0, 1], yaw_deg: 0}
companion:
  mission:
    - {kind: hover, target_w: [0, 0, 1], duration_s: 0.5}
    - {kind: goto, target_w: [0.3, 0.2, 1.1], duration_s: 0.3, arm_q_rad: [0.6, 0.3, 0.0, 0.2]}
    - {kind: hover, target_w: [0.3, 0.2, 1.1], duration_s: 1.0}
