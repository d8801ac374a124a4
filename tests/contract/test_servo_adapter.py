"""ServoBusAdapter (ArmBus) over a real pseudo-terminal against the HIL servo peer.

The peer is servo_driver's emulator whose servos are a SimArm stepped at 500 Hz in real time, so
every goal and every reading crosses the wire as bytes. Nothing asserts on elapsed time: waits are
bounded guards, and timing claims are made in bus cycles or by ordering on the shared monotonic
clock (the peer stamps each published truth state under the lock its register reads take).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time

import numpy as np
import pytest

from companion.adapters.servo import ServoBusAdapter, ServoBusConfig, servo_joints
from companion.dynamics.arm_params import ArmModelConfig
from companion.msgs import Header, JointGoals, ServoState
from servo_driver.protocol.tables import MODELS, TICK_RAD
from sim.arm import SimArm
from sim.peers.servo_peer import ServoPeer
from sim.profile import load_profile

MODEL = {"sts": "STS3215", "dxl": "XL330-M288"}
ARM = ArmModelConfig(gripper_servo_id=5)
Q0 = (0.3, 0.1, -0.2, 0.0)
GOAL = (1.5, -1.2, 1.0, 1.2)  # ~1.2 rad per joint: 0.2 s at the 6 rad/s slew limit
GRIP_OPEN, GRIP_CLOSED = 0.0, 1.0
pytestmark = pytest.mark.timeout(60)


@pytest.fixture(params=["sts", "dxl"])
def protocol(request):
    return request.param


def bus_config(protocol: str, path: str, **kw) -> ServoBusConfig:
    m = MODEL[protocol]
    # the direction of joint 2 and the offset of joint 4 are not the defaults: a calibration
    # handled on one side only would show up as a wrong pose
    kw = {"port": path, "protocol": protocol, "models": (m,) * 4, "gripper_model": m,
          "direction": (1, -1, 1, 1), "offset_rad": (math.pi, math.pi, math.pi, 2.5),
          "adapter_latency_s": 0.5e-3, "margin_s": 2e-3, "reconnect_interval_s": 0.05,
          "start_retry_s": 0.05, **kw}
    return ServoBusConfig(**kw)


def goals(q, gripper=None) -> JointGoals:
    return JointGoals(header=Header(stamp_ns=0, recv_ns=0, seq=0, source="test"), q=tuple(q),
                      qd=(0.0,) * len(q), gripper=gripper)


@contextlib.contextmanager
def rig(protocol: str, start_peer: bool = True, **cfg_kw):
    cfg = bus_config(protocol, path="", **cfg_kw)
    sim = SimArm(ARM, load_profile().arm, np.random.default_rng(7), q0=Q0)
    peer = ServoPeer(sim, *servo_joints(cfg, ARM), gripper_open_rad=GRIP_OPEN,
                     gripper_closed_rad=GRIP_CLOSED, history=20_000)
    cfg = bus_config(protocol, peer.path, **cfg_kw)
    adapter = ServoBusAdapter(cfg, ARM)
    if start_peer:
        peer.start()
        peer.start_physics(500.0)
    try:
        yield adapter, peer, sim
    finally:
        adapter.stop()
        peer.stop()


def wait_until(pred, what: str, timeout_s: float = 10.0) -> None:
    """A guard against hanging, not a timing claim."""
    end = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > end:
            pytest.fail(f"timed out waiting for {what}")
        time.sleep(0.002)


def near(q, target, tol) -> bool:
    return all(abs(a - b) <= tol for a, b in zip(q, target, strict=True))


def truth_candidates(history, t_send: int, t_recv: int):
    """Published truth states a reading between t_send and t_recv can have sampled: the one
    current at t_send and every one published before the reply was parsed."""
    h = list(history)
    k = max((i for i, (t, _, _) in enumerate(h) if t <= t_send), default=0)
    return [e for e in h[k:] if e[0] <= t_recv]


def check_against_truth(states: list[ServoState], adapter, peer, protocol: str) -> int:
    noise = peer.noise_ticks
    q_tol = (0.5 + noise) * TICK_RAD + 1e-9
    qd_tol = 0.5 * MODELS[MODEL[protocol]]["present_velocity"].scale + 1e-9
    checked = 0
    for s in states:
        t_send = s.header.stamp_ns - adapter._tx_wire_ns
        assert t_send <= s.header.stamp_ns <= s.header.recv_ns
        cands = truth_candidates(peer.history, t_send, s.header.recv_ns)
        assert cands, "no truth state published before the reply"
        for i in range(4):
            if not s.fresh[i]:
                continue
            ok = any(abs(s.q[i] - q[i]) <= q_tol and abs(s.qd[i] - qd[i]) <= qd_tol
                     for _, q, qd in cands)
            assert ok, (f"joint {i + 1} read {s.q[i]:.5f} rad {s.qd[i]:.4f} rad/s, truth "
                        f"{[(round(q[i], 5), round(qd[i], 4)) for _, q, qd in cands]}")
            checked += 1
    return checked


def test_goals_move_the_arm_and_feedback_is_the_truth(protocol):
    """Through the async port: the safe start holds the arm, goals move it there, every reading
    equals the truth within encoder resolution and the cycle's own latency, and cancelling runs
    the failsafe to the safe pose (torque stays on: not asked)."""
    with rig(protocol, start_peer=True) as (adapter, peer, sim):
        states: list[ServoState] = []

        async def main():
            task = asyncio.create_task(adapter.run(states.append))

            async def until(pred, what, timeout_s=10.0):
                end = time.monotonic() + timeout_s
                while not pred():
                    if time.monotonic() > end:
                        pytest.fail(f"timed out waiting for {what}")
                    await asyncio.sleep(0.002)

            await until(lambda: len(states) >= 25, "25 servo states after the start")
            # safe start: torque on, goals = where the joints were, the arm did not move
            for j in adapter.joints:
                assert peer.emulator.servo(j.id).torque_enabled
            assert near(sim.q, Q0, 2e-3)
            assert near(states[-1].q, Q0, (1.5 + peer.noise_ticks) * TICK_RAD)
            n_before = len(states)
            adapter.send_goals(goals(GOAL, gripper=GRIP_CLOSED))
            await until(lambda: near(states[-1].q, GOAL, 0.006) and all(states[-1].fresh)
                            and abs(adapter.gripper_q - GRIP_CLOSED) < 0.01, "the arm at the goal")
            moving = states[n_before:]
            assert near(sim.q, GOAL, 0.006)  # truth, not just what the adapter says
            assert sim.gripper_closed
            seqs = [s.header.seq for s in states]
            assert seqs == sorted(set(seqs))  # one state per cycle, in order
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
            return moving

        moving = asyncio.run(main())
        fast = sum(f and abs(v) > 1.0 for s in moving for f, v in zip(s.fresh, s.qd, strict=True))
        assert fast >= 10, "too few readings under motion to test the feedback"
        # every fresh reading is checked; how many are fresh depends on the host's load
        assert check_against_truth(moving, adapter, peer, protocol) >= 20
        h = adapter.health()
        safe = adapter.cfg.safe_pose_rad
        assert h.state == "stopped" and h.safe_pose_reached
        assert near(states[-1].q, safe, adapter.cfg.stop_tolerance_rad)
        wait_until(lambda: near(sim.q, safe, 0.01), "the truth arm at the safe pose")
        assert h.torque_off is None
        assert all(peer.emulator.servo(j.id).torque_enabled for j in adapter.joints)
        c = adapter.counters()
        assert c["internal_errors"] == c["put_errors"] == 0 and c["starts"] == 1


def test_dead_servo_reported_lost_and_the_arm_keeps_going(protocol):
    with rig(protocol) as (adapter, peer, sim):
        states: list[ServoState] = []
        adapter.start(states.append)
        wait_until(lambda: adapter.health().ok and len(states) > 20, "a running bus")
        emu, j3 = peer.emulator, adapter.joints[2]

        def lose_and_revive(brownout: bool) -> None:
            emu.faults.dead_ids.add(j3.id)
            wait_until(lambda: "j3" in adapter.health().lost, "j3 reported lost")
            h = adapter.health()
            last, lost_at = h.last_fresh_cycle["j3"], h.lost_at_cycle["j3"]
            by_seq = {s.header.seq: s for s in states}
            for seq in range(last + 1, lost_at + 1):  # not fresh from the first silent cycle
                assert not by_seq[seq].fresh[2]
            # lost once lost_after silent cycles span lost_after_s of requests, and not a cycle
            # later (the states' stamps are their requests', within the microseconds between
            # the cycle's clock reading and its send when no servo answered)
            cfg, tol = adapter.cfg, 200_000
            span = [by_seq[k].header.stamp_ns - by_seq[last + 1].header.stamp_ns
                    for k in (lost_at - 1, lost_at)]
            assert lost_at - last >= cfg.lost_after and span[1] >= cfg.lost_after_s * 1e9 - tol
            assert lost_at - last == cfg.lost_after or span[0] < cfg.lost_after_s * 1e9 + tol
            # the others keep being driven while j3 is silent
            target = (sim.q[0] - 0.3, *sim.q[1:])
            adapter.send_goals(goals(target))
            wait_until(lambda: abs(sim.q[0] - target[0]) < 0.01, "joint 1 to move")
            if brownout:  # power loss: the servo comes back limp, its goal register reset
                emu.servo(j3.id).set("torque_enable", 0)
                emu.servo(j3.id).set("goal_position", 0)
            emu.faults.dead_ids.clear()
            wait_until(lambda: adapter.health().ok and states[-1].fresh[2], "j3 back")

        lose_and_revive(brownout=False)
        assert adapter.counters()["restarts"] == 0  # torque was still on: no new start
        lose_and_revive(brownout=True)
        wait_until(lambda: adapter.counters()["starts"] == 2, "a new safe start")
        c = adapter.counters()
        assert c["restarts"] == 1 and c["lost_events"] >= 2 and c["internal_errors"] == 0
        wait_until(lambda: emu.servo(j3.id).torque_enabled, "j3 torque back on")
        # the reset goal register (0 ticks) was never acted on: j3 held, then follows goals
        assert abs(sim.q[2] - Q0[2]) < 0.01
        target = (*sim.q[:2], 0.4, sim.q[3])
        adapter.send_goals(goals(target))
        wait_until(lambda: abs(sim.q[2] - 0.4) < 0.01, "j3 follows goals again")


def test_port_vanishes_is_reported_then_reconnects(protocol):
    with rig(protocol) as (adapter, peer, sim):
        states: list[ServoState] = []
        adapter.start(states.append)
        wait_until(lambda: adapter.health().ok and len(states) > 20, "a running bus")
        peer.emulator.vanish()
        wait_until(lambda: len(adapter.health().lost) == 5 and not adapter.health().connected,
                   "every servo lost with the port")
        h = adapter.health()
        assert h.error and h.state == "running"
        n = len(states)
        wait_until(lambda: len(states) > n + 5, "states to keep coming while the port is gone")
        assert not any(any(s.fresh) for s in states[n:])
        assert adapter.counters()["port_errors"] > 0
        adapter.send_goals(goals((0.3, 0.1, 0.3, 0.0)))  # waits in the adapter for the port
        adapter.send_goals(goals((1.0, 2.0, 3.0)))  # malformed: counted and dropped
        peer.emulator.restore()
        wait_until(lambda: adapter.health().ok and all(states[-1].fresh), "reconnected")
        wait_until(lambda: near(sim.q, (0.3, 0.1, 0.3, 0.0), 0.01), "the goal after reconnect")
        c = adapter.counters()
        assert c["reconnects"] >= 1 and c["restarts"] == 0 and c["internal_errors"] == 0
        assert c["goals_rejected"] == 1 and adapter.health().error is None


def test_start_waits_for_the_port_and_stop_turns_torque_off_when_asked():
    with rig("sts", start_peer=False, torque_off_on_stop=True,
             safe_pose_rad=(0.0, 0.0, 0.0, 0.0)) as (adapter, peer, sim):
        adapter.start()
        wait_until(lambda: adapter.counters()["start_failures"] >= 2, "failed start attempts")
        h = adapter.health()
        assert h.state == "starting" and h.error and adapter.latest is None
        peer.start()
        peer.start_physics(500.0)
        wait_until(lambda: adapter.health().ok, "the safe start once the port exists")
        assert near(sim.q, Q0, 2e-3)
        h = adapter.stop()
        assert h.state == "stopped" and h.safe_pose_reached and h.torque_off
        assert near(adapter.latest.q, (0.0,) * 4, adapter.cfg.stop_tolerance_rad)
        assert not any(peer.emulator.servo(j.id).torque_enabled for j in adapter.joints)
        adapter.start()  # again: a new safe start, not the old goals
        wait_until(lambda: adapter.health().ok and adapter.counters()["starts"] == 2,
                   "a second start")
        assert all(peer.emulator.servo(j.id).torque_enabled for j in adapter.joints)
