"""Ground commands against the flight envelope, without Zenoh (adapters/zenoh/commands.py)."""

from __future__ import annotations

import math

import orjson
import pytest

from companion.adapters.zenoh.commands import Envelope
from companion.config.params import CompanionConfig
from companion.config.schema import ConfigError, load
from companion.core.missions import parse_tasks
from companion.modes import manager as modes
from companion.msgs import Header, MissionCommand, ModeRequest

HDR = Header(stamp_ns=1, recv_ns=1, seq=1, source="ground")


def env(**ground) -> Envelope:
    return Envelope(load(CompanionConfig, {"live": {"ground": ground}}))


def mission(*tasks, **extra) -> bytes:
    return orjson.dumps({"tasks": list(tasks), **extra})


def test_goto_inside_the_box_is_accepted_and_parsed_as_tasks():
    v = env().check("mission", mission({"kind": "goto", "target_w": [1.9, -1.9, 2.4]}), HDR)
    assert v.accepted and isinstance(v.msg, MissionCommand)
    tasks, why = parse_tasks(v.msg.tasks)  # as the core takes them
    assert why is None and tasks[0].target_w == (1.9, -1.9, 2.4) and not v.msg.append


@pytest.mark.parametrize("target", [[2.01, 0, 1], [0, -2.01, 1], [0, 0, -0.01], [0, 0, 2.51]])
def test_each_face_of_the_geofence_is_enforced(target):
    v = env().check("mission", mission({"kind": "hover", "target_w": target}), HDR)
    assert not v.accepted and "outside the geofence" in v.reason and v.msg is None


def test_the_geofence_is_the_configured_one():
    e = env(geofence_min_w=[-10, -10, 0], geofence_max_w=[10, 10, 5])
    assert e.check("mission", mission({"kind": "goto", "target_w": [8, 8, 4]}), HDR).accepted


def test_circle_is_checked_on_its_whole_path():
    e = env()
    # horizontal circle: extends radius in x and y, not in z
    ok = {"kind": "circle", "center_w": [1.0, 0.0, 2.4], "radius_m": 0.99}
    assert e.check("mission", mission(ok), HDR).accepted
    wide = {**ok, "radius_m": 1.01}
    assert "leaves the geofence" in e.check("mission", mission(wide), HDR).reason
    # vertical circle (normal along y): extends in x and z
    up = {"kind": "circle", "center_w": [0.0, 1.95, 1.0], "radius_m": 0.9,
          "axis_w": [0.0, 1.0, 0.0]}
    assert e.check("mission", mission(up), HDR).accepted
    low = {**up, "center_w": [0.0, 0.0, 0.5]}
    assert "leaves the geofence" in e.check("mission", mission(low), HDR).reason
    tilted = {**ok, "center_w": [0.0, 0.0, 1.0], "radius_m": 1.5, "axis_w": [1.0, 0.0, 1.0]}
    # extent along x and z: 1.5 * sqrt(1/2) = 1.06 < 2 and 1.0 - 1.06 < 0 below the floor
    assert not e.check("mission", mission(tilted), HDR).accepted
    assert "axis_w must not be zero" in e.check(
        "mission", mission({**ok, "axis_w": [0, 0, 0]}), HDR).reason


def test_speed_above_the_trajectory_limit_is_rejected():
    e = Envelope(load(CompanionConfig, {"reference": {"max_speed_mps": 0.5}}))
    ok = {"kind": "goto", "target_w": [0, 0, 1], "speed_mps": 0.5}
    assert e.check("mission", mission(ok), HDR).accepted
    v = e.check("mission", mission({**ok, "speed_mps": 0.51}), HDR)
    assert v.reason == ("tasks[0].speed_mps 0.51 is above the envelope's 0.5 m/s "
                        "(reference.max_speed_mps)")


def test_arm_goals_inside_the_joint_limits_only():
    e = env()
    base = {"kind": "hover", "target_w": [0, 0, 1]}
    assert e.check("mission", mission({**base, "arm_q_rad": [math.pi, 2.6, -1.6, 2.0]}),
                   HDR).accepted
    v = e.check("mission", mission({**base, "arm_q_rad": [0, 0, -1.7, 0]}), HDR)
    assert "arm_q_rad[2] -1.7 is outside joint 3's limits [-1.6, 1.6] rad" in v.reason
    assert "expected 4 joint angles" in e.check(
        "mission", mission({**base, "arm_q_rad": [0, 0]}), HDR).reason
    assert "outside the geofence" in e.check(
        "mission", mission({**base, "arm_tip_w_m": [0, 0, -0.2]}), HDR).reason


def test_every_problem_of_a_mission_is_reported_by_task_and_field():
    v = env().check("mission", mission({"kind": "goto", "target_w": [9, 0, 1]},
                                       {"kind": "jump"}, {"kind": "hover", "yaw_deg": 999}),
                    HDR)
    assert not v.accepted
    assert "tasks[0].target_w" in v.reason
    assert "tasks[1].kind: 'jump' is not one of hover, goto, circle" in v.reason
    assert "tasks[2].yaw_deg: 999.0 is above the maximum 360.0 (deg)" in v.reason


@pytest.mark.parametrize("payload, reason", [
    (b"{not json", "malformed: not JSON"),
    (b"[1, 2]", "malformed: the payload must be a JSON object"),
    (orjson.dumps({"tasks": []}), "tasks must be a non-empty list"),
    (orjson.dumps({"tasks": [{}], "extra": 1}), "unknown key(s) ['extra']"),
    (orjson.dumps({"tasks": [{}], "append": "yes"}), "append must be true or false"),
    (orjson.dumps({"tasks": [5]}), "tasks[0]: expected a mapping"),
])
def test_malformed_missions_are_rejected(payload, reason):
    v = env().check("mission", payload, HDR)
    assert not v.accepted and reason in v.reason


def test_size_and_count_limits():
    e = env(max_tasks=2, max_command_bytes=200)
    three = mission(*[{"kind": "hover"}] * 3)
    assert "3 tasks is above live.ground.max_tasks 2" in e.check("mission", three, HDR).reason
    big = mission({"kind": "hover"}, id="x" * 300)
    assert "above live.ground.max_command_bytes 200" in e.check("mission", big, HDR).reason


def test_mode_requests():
    e = env()
    v = e.check("mode", orjson.dumps({"request": "land", "id": "7"}), HDR)
    assert v.accepted and v.command_id == "7" and not v.estop
    assert v.msg == ModeRequest(header=HDR, request="land", reason="land requested from the "
                                "ground")
    assert e.check("mode", orjson.dumps({"request": "hold"}), HDR).msg.request == "hold"
    assert not e.check("mode", orjson.dumps({"request": "disarm"}), HDR).accepted
    assert not e.check("mode", None, HDR).accepted
    assert not e.check("teleport", b"{}", HDR).accepted


def test_a_landing_vehicle_takes_land_and_estop_but_no_mission_or_hold():
    e = env()
    landing = modes.LANDING
    assert not e.check("mission", mission({"kind": "hover"}), HDR, landing).accepted
    assert "landing" in e.check("mode", orjson.dumps({"request": "hold"}), HDR, landing).reason
    assert e.check("mode", orjson.dumps({"request": "land"}), HDR, landing).accepted
    assert e.check("estop", None, HDR, landing).accepted


def test_estop_is_a_land_request_and_never_refused_by_the_envelope():
    v = env().check("estop", orjson.dumps({"reason": "smoke", "id": "e"}), HDR)
    assert v.accepted and v.estop and v.command_id == "e"
    assert v.msg.request == "land" and v.msg.reason == "e-stop from the ground: smoke"
    assert env().check("estop", None, HDR).accepted  # an empty e-stop is still an e-stop
    assert orjson.loads(v.reply("estop")) == {"accepted": True, "reason": "e-stop: landing now",
                                              "command": "estop", "id": "e"}


def test_ground_config_is_refused_with_field_and_reason():
    with pytest.raises(ConfigError) as e:
        load(CompanionConfig, {"live": {"ground": {
            "robot": "r/1", "prefix": "a*", "telemetry_hz": 0, "geofence_max_w": [1, 1, -1],
            "listen": ["127.0.0.1:7447"], "bogus": 1}}})
    text = str(e.value)
    assert "live.ground.telemetry_hz: 0.0 is below the minimum 0.1 (Hz)" in text
    assert "live.ground.bogus: unknown key" in text
    # the cross-checks run once the leaves are valid
    with pytest.raises(ConfigError) as e:
        load(CompanionConfig, {"live": {"ground": {
            "robot": "r/1", "prefix": "a*", "geofence_max_w": [1, 1, -1],
            "listen": ["127.0.0.1:7447"]}}})
    text = str(e.value)
    assert "robot: 'r/1' must be one key chunk" in text and "prefix: 'a*'" in text
    assert "geofence_min_w[2] 0.0 must be below geofence_max_w[2] -1.0" in text
    assert "listen[0]: '127.0.0.1:7447' is not a Zenoh endpoint" in text


def test_surface_tasks_name_a_known_surface():
    cfg = load(CompanionConfig, {"surfaces": [{"name": "wall", "point_w": [1.5, 0, 0],
                                               "inclination_deg": 90}]})
    e = Envelope(cfg)
    attach = {"kind": "attach", "target_w": [1.4, 0.0, 1.0], "surface": "wall"}
    assert e.check("mission", mission(attach, {"kind": "detach", "surface": "wall"}),
                   HDR).accepted
    assert "tasks[0].surface 'roof' is not a known surface (wall)" in e.check(
        "mission", mission({**attach, "surface": "roof"}), HDR).reason
    assert "tasks[0].surface: a attach task needs a surface" in e.check(
        "mission", mission({**attach, "surface": ""}), HDR).reason
    assert "outside the geofence" in e.check(
        "mission", mission({**attach, "target_w": [2.5, 0, 1]}), HDR).reason
