"""Arm motion: joint trajectories within the speed and acceleration limits, tip goals through the
inverse kinematics, the gripper, and the safe poses.

Every move is a synchronised trapezoid in joint space: all joints start and stop together, the
slowest joint sets the duration, none exceeds its speed or acceleration limit, and the goal is
clipped to the joint limits. A new goal starts from where the current reference is, never from a
jump in position (a goal changed mid-move steps the joint speed, which the servo loop smooths).
The trajectory's acceleration is the feed-forward q̈ of the arm's reaction wrench (eq. 13): the
servos track it within their 20 ms lag, and the measured q̈ would be a double derivative of a
12-bit encoder.
"""

from __future__ import annotations

import math
from collections import deque

from companion.config.schema import config, param
from companion.core.frozen import frozen_slots
from companion.dynamics.arm import ArmModel

Vec4 = tuple[float, float, float, float]

STREAM_FILTER_S = 0.02  # low-pass of the streamed goals' rate and acceleration
STREAM_FIRST_DT_S = 0.004  # the first streamed goal: one tick's step from the reference


@config
class ArmControlConfig:
    start_q_rad: Vec4 = param((1.5708, 0.0, 0.0, 0.0), "rad", -6.3, 6.3,
                              "pose taken at start (arm hanging below the body)")
    stow_q_rad: Vec4 = param((1.5708, 0.0, 0.0, 0.0), "rad", -6.3, 6.3,
                             "pose for transit and landing")
    failsafe_q_rad: Vec4 = param((1.5708, 0.0, 0.0, 0.0), "rad", -6.3, 6.3,
                                 "pose taken on any failsafe")
    speed_frac: float = param(1.0, "", 0.05, 1.0,
                              "fraction of the joint speed limits used by moves")
    servo_lag_s: float = param(0.021, "s", 0.0, 0.5,
                               "how far the servos' output trails the reference (position loop "
                               "time constant + bus latency): the wrench uses the reference "
                               "this much earlier")
    gripper_open: float = param(0.0, "rad", -3.2, 3.2, "gripper servo angle when open")
    gripper_closed: float = param(1.0, "rad", -3.2, 3.2, "gripper servo angle when closed")


@frozen_slots  # built every tick: the fast __init__
class JointRef:
    q: tuple[float, ...]
    qd: tuple[float, ...]
    qdd: tuple[float, ...]


class _Move:
    """Synchronised trapezoid from q0 to q1, at rest at both ends."""

    def __init__(self, t0: float, q0, q1, vmax, amax):
        self.t0, self.q0, self.q1 = t0, q0, q1
        d = [b - a for a, b in zip(q0, q1, strict=True)]
        # one normalised profile s(t) for all joints, ramps of T/4 at each end: its peak speed is
        # 4|d|/(3T) and its peak acceleration 16|d|/(3T^2); the slowest joint sets T
        self.T = max((max(4 * abs(di) / (3 * v), math.sqrt(16 * abs(di) / (3 * a)))
                      for di, v, a in zip(d, vmax, amax, strict=True)), default=0.0)
        self.d = d
        self.tr = self.T / 4
        self._end: JointRef | None = None

    def at(self, t: float) -> JointRef:
        T, tr = self.T, self.tr
        if T <= 0.0 or t - self.t0 >= T:  # at rest on the goal: one (immutable) sample
            if self._end is None:
                n = len(self.q1)
                self._end = JointRef(tuple(self.q1), (0.0,) * n, (0.0,) * n)
            return self._end
        tau = max(0.0, t - self.t0)
        vpk = 1.0 / (T - tr)  # peak of ds/dt for ramps of length tr
        apk = vpk / tr
        if tau < tr:
            s, sd, sdd = 0.5 * apk * tau * tau, apk * tau, apk
        elif tau <= T - tr:
            s, sd, sdd = 0.5 * vpk * tr + vpk * (tau - tr), vpk, 0.0
        else:
            r = T - tau
            s, sd, sdd = 1.0 - 0.5 * apk * r * r, apk * r, -apk
        return JointRef.make(tuple(a + s * di for a, di in zip(self.q0, self.d, strict=True)),
                             tuple(sd * di for di in self.d), tuple(sdd * di for di in self.d))


class ArmController:
    def __init__(self, cfg: ArmControlConfig, model: ArmModel):
        self.cfg = cfg
        self.model = model
        mc = model.cfg
        self.q_min, self.q_max = mc.q_min_rad, mc.q_max_rad
        self.vmax = tuple(v * cfg.speed_frac for v in mc.qd_max_radps)
        self.amax = tuple(mc.qdd_max_radps2)
        self.move: _Move | None = None
        self.gripper = cfg.gripper_open
        self.last_ik = None
        self._stream: deque[tuple[float, JointRef]] = deque(maxlen=32)  # (t, ref), newest last
        self._rest: JointRef | None = None

    def clip(self, q) -> tuple[float, ...]:
        return tuple(min(max(x, lo), hi) for x, lo, hi in zip(q, self.q_min, self.q_max,
                                                               strict=True))

    def go(self, t: float, q_goal, q_now) -> None:
        start = self.ref(t).q if self.move is not None or self._stream else tuple(q_now)
        self._stream.clear()
        self.move = _Move(t, start, self.clip(q_goal), self.vmax, self.amax)

    def stream(self, t: float, q_goal) -> JointRef:
        """Follow a goal sent every tick (tip tracking), within the joint limits and speeds.
        Its rate and acceleration, for the arm's wrench, are filtered differences (the goals
        carry the estimator's noise; a raw second difference would be mostly noise)."""
        prev = self.ref(t)
        dt = t - self._stream[-1][0] if self._stream else STREAM_FIRST_DT_S
        if dt <= 0.0:  # asked twice in one tick
            return prev
        q = tuple(p + max(-v * dt, min(v * dt, g - p))
                  for p, g, v in zip(prev.q, self.clip(q_goal), self.vmax, strict=True))
        k = min(1.0, dt / STREAM_FILTER_S)
        qd = tuple(a + k * ((b - p) / dt - a) for a, b, p in zip(prev.qd, q, prev.q, strict=True))
        qdd = tuple(a + k * ((b - p) / dt - a) for a, b, p in zip(prev.qdd, qd, prev.qd,
                                                                     strict=True))
        ref = JointRef.make(q, qd, qdd)
        self.move = None
        self._stream.append((t, ref))
        return ref

    def go_tip_b(self, t: float, p_b, q_now) -> bool:
        """Move the tool tip to p_b (body frame); False (and no move) if unreachable."""
        res = self.model.ik_tip_b(p_b, q0=self.ref(t).q if self.move else q_now)
        self.last_ik = res
        if not res.reached:
            return False
        self.go(t, tuple(float(x) for x in res.q), q_now)  # plain floats: the log's JSON
        return True

    def set_gripper(self, closed: bool) -> None:
        self.gripper = self.cfg.gripper_closed if closed else self.cfg.gripper_open

    def ref(self, t: float) -> JointRef:
        if self._stream:  # the newest goal sent by t (the wrench asks for a lagged one)
            for ts, r in reversed(self._stream):
                if ts <= t:
                    return r
            return self._stream[0][1]
        if self.move is None:
            if self._rest is None:  # at rest at the start pose: one (immutable) sample
                q = self.cfg.start_q_rad
                self._rest = JointRef(tuple(q), (0.0,) * len(q), (0.0,) * len(q))
            return self._rest
        return self.move.at(t)

    def moving(self, t: float) -> bool:
        return bool(self._stream) or (self.move is not None and t - self.move.t0 < self.move.T)
