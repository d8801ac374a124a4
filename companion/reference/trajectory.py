"""Reference trajectories that respect the speed and acceleration limits.

A mission (a tuple of `Task`s) compiles into segments laid end to end in time; `sample(t)` gives
position, velocity, acceleration and yaw at t seconds after the mission started. Straight lines
use a trapezoidal speed profile (accel, cruise, decel); circles ramp their tangential speed up and
down while the centripetal acceleration v^2/r stays inside the limit too.
"""

from __future__ import annotations

import bisect
import math

from companion.config.params import ReferenceConfig, Task
from companion.core.frozen import frozen_slots

Vec3 = tuple[float, float, float]
_ZERO: Vec3 = (0.0, 0.0, 0.0)


@frozen_slots  # built every tick: the fast __init__
class RefSample:
    p_w: Vec3
    v_w: Vec3
    a_w: Vec3
    yaw: float
    task: int  # index of the mission task this sample belongs to


class _Hold:
    def __init__(self, p: Vec3, duration: float):
        self.p, self.duration = p, duration

    def at(self, tau: float) -> tuple[Vec3, Vec3, Vec3]:
        return self.p, _ZERO, _ZERO


def _profile(length: float, vmax: float, amax: float) -> tuple[float, float, float]:
    """Trapezoid (or triangle) for a distance: (cruise speed, ramp time, total time)."""
    if length <= 0.0:
        return 0.0, 0.0, 0.0
    v = min(vmax, math.sqrt(length * amax))
    t_ramp = v / amax
    t_cruise = (length - v * t_ramp) / v
    return v, t_ramp, 2 * t_ramp + t_cruise


def _distance(s_v: float, t_ramp: float, total: float, amax: float, tau: float):
    """Arc length, speed and tangential acceleration of the trapezoid at time tau."""
    tau = min(max(tau, 0.0), total)
    if tau < t_ramp:
        return 0.5 * amax * tau * tau, amax * tau, amax
    if tau <= total - t_ramp:
        return 0.5 * s_v * t_ramp + s_v * (tau - t_ramp), s_v, 0.0
    r = total - tau
    length = s_v * (total - t_ramp)
    return length - 0.5 * amax * r * r, amax * r, -amax


class _Line:
    def __init__(self, p0: Vec3, p1: Vec3, vmax: float, amax: float):
        d = tuple(b - a for a, b in zip(p0, p1, strict=True))
        self.length = math.sqrt(sum(x * x for x in d))
        self.u = tuple(x / self.length for x in d) if self.length > 0 else _ZERO
        self.p0, self.amax = p0, amax
        self.v, self.t_ramp, self.duration = _profile(self.length, vmax, amax)

    def at(self, tau: float):
        s, v, a = _distance(self.v, self.t_ramp, self.duration, self.amax, tau)
        u, p = self.u, self.p0  # written out: this runs every tick
        return ((p[0] + s * u[0], p[1] + s * u[1], p[2] + s * u[2]),
                (v * u[0], v * u[1], v * u[2]), (a * u[0], a * u[1], a * u[2]))


class _Circle:
    def __init__(self, center: Vec3, radius: float, axis: Vec3, turns: float, vmax: float,
                 amax: float):
        n = math.sqrt(sum(x * x for x in axis))
        ax = tuple(x / n for x in axis)
        # in-plane basis: e1 along the horizontal part of the plane when there is one
        ref = (0.0, 0.0, 1.0) if abs(ax[2]) < 0.9 else (1.0, 0.0, 0.0)
        e2 = _cross(ax, ref)
        m = math.sqrt(sum(x * x for x in e2))
        e2 = tuple(x / m for x in e2)
        e1 = _cross(e2, ax)
        self.c, self.r, self.e1, self.e2 = center, radius, e1, e2
        v = min(vmax, 0.95 * math.sqrt(amax * radius))  # keep v^2/r inside the limit
        at = math.sqrt(max(amax * amax - (v * v / radius) ** 2, (0.1 * amax) ** 2))
        self.at_max = at
        self.v, self.t_ramp, self.duration = _profile(2 * math.pi * radius * turns, v, at)

    @property
    def start(self) -> Vec3:
        return tuple(c + self.r * e for c, e in zip(self.c, self.e1, strict=True))

    def at(self, tau: float):
        s, v, at = _distance(self.v, self.t_ramp, self.duration, self.at_max, tau)
        th = s / self.r
        c, sn = math.cos(th), math.sin(th)
        r, (a0, a1, a2), (b0, b1, b2), o = self.r, self.e1, self.e2, self.c
        # written out (this runs every tick), the same operations as per component
        r0, r1, r2 = c * a0 + sn * b0, c * a1 + sn * b1, c * a2 + sn * b2  # radial
        t0, t1, t2 = -sn * a0 + c * b0, -sn * a1 + c * b1, -sn * a2 + c * b2  # tangent
        p = (o[0] + r * r0, o[1] + r * r1, o[2] + r * r2)
        vel = (v * t0, v * t1, v * t2)
        k = v * v / r
        acc = (at * t0 - k * r0, at * t1 - k * r1, at * t2 - k * r2)
        return p, vel, acc


def _cross(a: Vec3, b: Vec3) -> Vec3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _far(a: Vec3, b: Vec3, tol: float = 1e-3) -> bool:
    return math.dist(a, b) > tol


def flight_segments(task: Task, p: Vec3, limits: ReferenceConfig) -> tuple[list, Vec3]:
    """The free-flight motion of one task from `p` (a circle, with a line to its start; or a
    line to `target_w`), and where it ends. A task's hold (`duration_s`) is its caller's."""
    vmax = min(task.speed_mps or limits.max_speed_mps, limits.max_speed_mps)
    amax = limits.max_accel_mps2
    if task.kind == "circle":
        seg = _Circle(task.center_w, task.radius_m, task.axis_w, task.turns, vmax, amax)
        lead = [_Line(p, seg.start, limits.max_speed_mps, amax)] if _far(p, seg.start) else []
        return [*lead, seg], seg.at(seg.duration)[0]
    if task.kind == "goto" or _far(p, task.target_w):
        return [_Line(p, task.target_w, vmax, amax)], task.target_w
    return [], p


class Trajectory:
    def __init__(self, tasks: tuple[Task, ...], limits: ReferenceConfig, start_w: Vec3):
        self._segs: list[tuple[float, object, float, int]] = []  # (t0, segment, yaw, task)
        self.t_end = 0.0
        p = start_w
        for i, task in enumerate(tasks):
            yaw = math.radians(task.yaw_deg)
            segs, p = flight_segments(task, p, limits)
            for seg in segs:
                self._add(seg, yaw, i)
            if task.duration_s > 0:
                self._add(_Hold(p, task.duration_s), yaw, i)
        if not self._segs:
            self._add(_Hold(p, 0.0), 0.0, 0)
        self._t0s = [s[0] for s in self._segs]

    def _add(self, seg, yaw: float, task: int) -> None:
        self._segs.append((self.t_end, seg, yaw, task))
        self.t_end += seg.duration

    def sample(self, t: float) -> RefSample:
        i = max(0, bisect.bisect_right(self._t0s, t) - 1)
        t0, seg, yaw, task = self._segs[i]
        p, v, a = seg.at(t - t0)
        if t >= self.t_end:  # mission over: hold the last point
            return RefSample(p, _ZERO, _ZERO, yaw, task)
        return RefSample(p, v, a, yaw, task)
