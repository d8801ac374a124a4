"""The graspable object (sim/world.py): taken only by a closed gripper within reach, carried at
the tip with its mass on the arm, released onto whatever surface is below it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.dynamics.arm_params import ArmModelConfig
from sim.arm import SimArm
from sim.profile import GraspObject, Plane, load_profile
from sim.world import FALLING, GROUND, HELD, RESTING, Grasp, on_plane

G = 9.80665
FLOOR = Plane(name="floor", point_w=(0.0, 0.0, 0.0), inclination_deg=0.0, azimuth_deg=0.0)
SIDE = Plane(name="box-side", point_w=(1.5, 0.0, 0.25), inclination_deg=90.0,
             azimuth_deg=180.0, half_extent_m=(0.25, 0.4))
TOP = Plane(name="box-top", point_w=(1.75, 0.0, 0.5), inclination_deg=0.0, azimuth_deg=0.0,
            half_extent_m=(0.25, 0.4))
PLANES = (FLOOR, SIDE, TOP)


def _arm() -> SimArm:
    return SimArm(ArmModelConfig(gripper_servo_id=5), load_profile().arm,
                  np.random.default_rng(0), G)


def _obj(**kw) -> Grasp:
    spec = GraspObject(name="o", p_w=(0.5, 0.0, 0.06), mass_kg=0.03, **kw)
    return Grasp(spec, PLANES, G)


def _carry(obj: Grasp, arm: SimArm, path, t0: float = 0.0, dt: float = 0.004) -> float:
    t = t0
    for p in path:
        obj.update(t, p, True, arm)
        t += dt
    return t


def _release(obj: Grasp, arm: SimArm, t: float, tip, seconds: float = 1.0,
             dt: float = 0.004) -> None:
    for k in range(round(seconds / dt)):
        obj.update(t + k * dt, tip, False, arm)


def test_starts_resting_on_the_floor_and_only_a_closed_gripper_within_reach_takes_it():
    arm, obj = _arm(), _obj()
    assert obj.state == RESTING and obj.support == "floor"
    obj.update(0.0, (0.5, 0.0, 0.06), False, arm)  # open gripper on it
    obj.update(0.004, (0.5, 0.0, 0.08), True, arm)  # closed, 2 cm away (radius 1.5 cm)
    assert obj.state == RESTING and arm.model.payload_kg == 0.0
    obj.update(0.008, (0.51, 0.0, 0.065), True, arm)
    assert obj.state == HELD and obj.grasped_at_s == pytest.approx(0.008)
    assert arm.model.payload_kg == pytest.approx(0.03)  # its mass on the arm's last link
    obj.update(0.012, (0.6, 0.1, 0.4), True, arm)
    assert obj.p_w == (0.6, 0.1, 0.4)  # rigidly at the tip


def test_released_over_the_box_it_falls_and_rests_on_its_top():
    arm, obj = _arm(), _obj()
    obj.update(0.0, (0.5, 0.0, 0.06), True, arm)
    t = _carry(obj, arm, [(1.75, 0.0, 0.66)] * 3, 0.004)  # 10 cm above resting on the top
    obj.update(t, (1.75, 0.0, 0.66), False, arm)
    assert obj.state == FALLING and arm.model.payload_kg == 0.0
    fall = math.sqrt(2 * 0.1 / G)
    _release(obj, arm, t + 0.004, (1.75, 0.0, 0.66), seconds=fall - 0.03)
    assert obj.state == FALLING  # not before its free fall's time
    _release(obj, arm, t + fall, (1.75, 0.0, 0.66), seconds=0.5)
    assert obj.state == RESTING and obj.support == "box-top"
    assert obj.p_w[2] == pytest.approx(0.56) and obj.p_w[0] == pytest.approx(1.75)
    assert obj.landed_at_s == pytest.approx(t + fall, abs=0.01)
    assert on_plane(obj, TOP) and not on_plane(obj, FLOOR)


def test_released_beside_the_box_it_ends_on_the_floor():
    arm, obj = _arm(), _obj()
    obj.update(0.0, (0.5, 0.0, 0.06), True, arm)
    _carry(obj, arm, [(1.45, 0.0, 0.6)], 0.004)  # in front of the box's side
    _release(obj, arm, 0.008, (1.45, 0.0, 0.6), seconds=1.0)
    assert obj.state == RESTING and obj.support == "floor"
    assert obj.p_w[2] == pytest.approx(0.06) and not on_plane(obj, TOP)


def test_on_the_top_but_overhanging_its_edge_is_not_placed():
    arm, obj = _arm(), _obj()
    obj.update(0.0, (0.5, 0.0, 0.06), True, arm)
    _carry(obj, arm, [(1.51, 0.0, 0.56)], 0.004)  # 1 cm inside the edge, 2 cm half size
    _release(obj, arm, 0.008, (1.51, 0.0, 0.56), seconds=0.2)
    assert obj.support == "box-top" and obj.at_rest and not on_plane(obj, TOP)


def test_released_moving_it_slides_to_a_stop_on_its_friction():
    arm, obj = _arm(), _obj()
    obj.update(0.0, (0.5, 0.0, 0.06), True, arm)
    dt, v = 0.004, 0.2
    path = [(1.6 + v * dt * k, 0.0, 0.56) for k in range(5)]
    t = _carry(obj, arm, path, 0.004)
    x_open = path[-1][0] + v * dt  # the tip still moving as the gripper opens
    _release(obj, arm, t, (x_open, 0.0, 0.56), seconds=0.2)
    assert obj.support == "box-top"
    slide = v * v / (2 * obj.spec.friction * G)
    assert obj.p_w[0] == pytest.approx(x_open + slide, abs=1e-6)


def test_no_plane_below_it_lands_on_the_ground():
    arm = _arm()
    obj = Grasp(GraspObject(name="o", p_w=(0.0, 0.0, 0.06)), (), G)
    assert obj.support == GROUND
    obj.update(0.0, (0.0, 0.0, 0.06), True, arm)
    t = _carry(obj, arm, [(0.0, 0.0, 1.0)] * 3, 0.004)
    _release(obj, arm, t, (0.0, 0.0, 1.0), seconds=1.0)
    assert obj.support == GROUND and obj.p_w[2] == pytest.approx(0.06)
