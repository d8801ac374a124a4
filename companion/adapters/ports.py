"""The ports: what crosses the edge between the pure core and the outside, as small Protocols.

Each port has a live implementation (PX4 over MAVLink, OptiTrack NatNet, the servo bus), and the
lockstep simulator and the replay drive the core without any of them. Rules for every adapter:
- conversions happen here and only here (NED/FRD in the PX4 adapter, Motive's y-up in the mocap
  adapter, servo ticks in servo_driver), so the core sees world z up, body FLU, SI, int ns;
- every message is stamped with `recv_ns` from the clock port when it arrives, and `stamp_ns`
  is the sample time on the same clock (converted from the device's own timestamps);
- malformed or foreign input is dropped and counted (`counters()`), never raised into the loop;
- sends never block the tick: they write to a socket / queue and return;
- a sink that cannot deliver reports it in `counters()` and its health; it never raises.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

from companion.msgs import AttitudeSetpoint, FcuStatus, InputMsg, JointGoals, MocapPose

Put = Callable[[InputMsg], None]  # the mailbox's put


class Source(Protocol):
    async def run(self, put: Put) -> None:
        """Read until cancelled, calling `put` with each decoded message."""
        ...

    def counters(self) -> dict[str, int]: ...


class FcuLink(Source, Protocol):
    """PX4: telemetry in (ImuSample, AttitudeSample, FcuStatus), setpoints and commands out."""

    def send_setpoint(self, sp: AttitudeSetpoint) -> None: ...

    def send_mocap(self, pose: MocapPose) -> None:
        """Forward a pose to PX4's EKF2 (ODOMETRY, estimator VISION)."""
        ...

    async def arm(self, timeout_s: float = 3.0) -> None: ...

    async def disarm(self, timeout_s: float = 3.0) -> None: ...

    async def start_offboard(self, timeout_s: float = 3.0) -> None:
        """Requires setpoints streaming already; confirmed from the heartbeat's custom mode."""
        ...

    async def land(self, timeout_s: float = 3.0) -> None: ...

    @property
    def status(self) -> FcuStatus | None: ...


class MocapSource(Source, Protocol):
    """Motion capture: MocapPose per rigid body and frame."""


class ArmBus(Source, Protocol):
    """The arm's servo bus: ServoState in, JointGoals out."""

    def send_goals(self, goals: JointGoals) -> None: ...
