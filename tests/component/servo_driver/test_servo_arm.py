"""Named joints against the emulator: the safe start never jumps, limits and slew hold."""

import math

import pytest
from servo_emu_helpers import IDS, MODEL, make_bus, make_emulator

from servo_driver.servos import Joint, ServoArm, StartError

NAMES = ("yaw", "shoulder", "elbow", "wrist")


def arm_on(emu, protocol, speed=1.0):
    joints = [Joint(n, i, MODEL[protocol], direction=1 if i % 2 else -1, max_speed_rad_s=speed)
              for n, i in zip(NAMES, IDS, strict=True)]
    return ServoArm(make_bus(emu, protocol), joints)


def test_safe_start_holds_then_ramps_without_jumping(protocol):
    emu = make_emulator(protocol)
    try:
        for i, ticks in zip(IDS, (1000, 2048, 3000, 2500), strict=True):
            emu.servo(i).set("present_position", ticks)
            emu.servo(i).set("goal_position", 4000)  # stale goal left in the servo
        arm = arm_on(emu, protocol, speed=2.0)
        fb = arm.start(t_ns=0)
        for i, ticks in zip(IDS, (1000, 2048, 3000, 2500), strict=True):
            assert emu.servo(i).torque_enabled
            assert emu.servo(i).goal_position == ticks  # held where it was, not 4000
        start = {n: r.position_rad for n, r in fb.joints.items()}
        t, period = 0, 4_000_000
        last = dict(start)
        for _ in range(300):  # farthest joint is 2.1 rad away: 1.05 s at 2 rad/s
            t += period
            cmd, fb = arm.step(t, {n: 0.5 for n in NAMES})
            assert cmd.delivered
            for n in NAMES:  # never more than max_speed * dt per step
                assert abs(cmd.goals_rad[n] - last[n]) <= 2.0 * period * 1e-9 + 1e-12
            last = dict(cmd.goals_rad)
        assert all(g == pytest.approx(0.5) for g in last.values())  # 1.2 s of steps: arrived
        for n, i in zip(NAMES, IDS, strict=True):
            assert arm.joints[n].to_rad(emu.servo(i).goal_position) == pytest.approx(
                0.5, abs=0.002)
    finally:
        emu.stop()


def test_limits_clamp_and_nan_holds(protocol):
    emu = make_emulator(protocol)
    try:
        arm = arm_on(emu, protocol, speed=100.0)
        arm.start(t_ns=0)
        cmd, _ = arm.step(1_000_000_000, {"yaw": 10.0, "shoulder": math.nan})
        assert cmd.goals_rad["yaw"] == pytest.approx(math.pi / 2) and "yaw" in cmd.limited
        assert cmd.goals_rad["shoulder"] == pytest.approx(0.0, abs=1e-3)
        assert arm.torque(False) == {n: True for n in NAMES}
        assert not any(emu.servo(i).torque_enabled for i in IDS)
    finally:
        emu.stop()


def test_start_refuses_when_a_joint_is_silent(protocol):
    emu = make_emulator(protocol)
    emu.faults.dead_ids.add(3)
    try:
        with pytest.raises(StartError, match="elbow"):
            arm_on(emu, protocol).start(t_ns=0, attempts=3)
        assert not any(emu.servo(i).torque_enabled for i in IDS)
    finally:
        emu.stop()


def test_step_during_port_loss_reports_not_delivered(protocol):
    emu = make_emulator(protocol)
    try:
        arm = arm_on(emu, protocol)
        arm.start(t_ns=0)
        emu.vanish()
        cmd, fb = arm.step(10_000_000, {"yaw": 0.3})
        assert not cmd.delivered and fb.error
        assert cmd.goals_rad["yaw"] == pytest.approx(0.0, abs=1e-3)  # the goal servos still hold
    finally:
        emu.stop()
