"""MAVSDK itself (the native 4.x binding, not our code) against the simulator's PX4 peer:
it discovers the autopilot, arms, starts offboard with attitude setpoints and reads the flight
mode back, so the peer is PX4-like enough for a third-party client.

MAVSDK's blocking calls are ctypes calls that release the GIL, so the peer's real-time thread
keeps running while they wait.
"""

from __future__ import annotations

import math
import time

import pytest

from companion.dynamics.frames import qmul
from sim.peers import free_udp_ports
from sim.peers.px4_peer import q_enu_flu
from sim.peers.realtime import run_px4_peer

try:
    from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.offboard import Attitude, Offboard
    from mavsdk.plugins.telemetry import FlightMode, Telemetry
except (OSError, ImportError) as e:  # the native libcmavsdk.so needs glibc >= 2.28
    pytest.skip(f"the mavsdk native library cannot load here: {e}", allow_module_level=True)

YAW0_ENU = math.radians(30.0)  # start heading: 30 deg from east = 60 deg from north


def wait(pred, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.01)


def q_ned_from_euler(roll: float, pitch: float, yaw: float):
    """PX4/MAVSDK's ZYX Euler angles (rad) to the FRD -> NED quaternion."""
    qz = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
    qy = (math.cos(pitch / 2), 0.0, math.sin(pitch / 2), 0.0)
    qx = (math.cos(roll / 2), math.sin(roll / 2), 0.0, 0.0)
    return qmul(qmul(qz, qy), qx)


def test_mavsdk_connects_arms_and_starts_offboard_on_the_peer():
    port = free_udp_ports(1)[0]
    m = Mavsdk(Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER))
    sim = None
    try:
        assert m.add_any_connection(f"udpin://127.0.0.1:{port}") == ConnectionResult.SUCCESS
        sim = run_px4_peer(f"udpout:127.0.0.1:{port}", yaw=YAW0_ENU)
        system = m.first_autopilot(8.0)
        assert system is not None, "MAVSDK did not discover the peer as an autopilot"
        action, offboard, telemetry = Action(system), Offboard(system), Telemetry(system)

        action.arm()
        assert sim.peer.armed
        wait(lambda: telemetry.armed(), 5.0, "MAVSDK to see the armed heartbeat")

        hover = sim.fcu.hover_thrust_param
        sp = Attitude(roll_deg=4.0, pitch_deg=-3.0, yaw_deg=60.0, thrust_value=hover)
        t0 = time.monotonic()
        while time.monotonic() - t0 < 1.2:  # the pre-stream, driven from "our loop"
            offboard.set_attitude(sp)
            time.sleep(0.02)
        offboard.start()
        assert sim.peer.main_mode == 6
        for _ in range(25):
            offboard.set_attitude(sp)
            time.sleep(0.02)
        wait(lambda: telemetry.flight_mode() == FlightMode.OFFBOARD, 5.0,
             "MAVSDK to see OFFBOARD in the heartbeat")
        assert offboard.is_active()

        # what the peer's Fcu got, back in ENU/FLU, is MAVSDK's Euler setpoint
        want = q_enu_flu(q_ned_from_euler(math.radians(4.0), math.radians(-3.0),
                                          math.radians(60.0)))
        _, q, thrust = sim.peer.applied[-1]
        d = min(max(abs(a - b) for a, b in zip(q, want, strict=True)),
                max(abs(a + b) for a, b in zip(q, want, strict=True)))
        assert d < 1e-5
        assert abs(thrust - hover) < 1e-5
        assert sim.peer.client is not None and sim.peer.client[1] == 195  # MAVSDK's compid

        offboard.stop()  # MAVSDK asks for Hold: AUTO.LOITER
        assert (sim.peer.main_mode, sim.peer.sub_mode) == (4, 3)
        action.disarm()
        assert not sim.peer.armed
        assert sim.peer.bad_frames == 0
    finally:
        m.destroy()
        if sim is not None:
            sim.stop()
            assert sim.error is None
