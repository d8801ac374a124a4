"""The mission as a sequence of tasks, each planned when it starts.

Free-flight tasks end on time; `attach` ends when the mode manager confirms contact (an event,
not a time), so each task's segments are laid out from where the previous one ended, at the
moment it starts. A task's sample gives the vehicle's reference and, for a drawing task
(`tip: true`), the tool tip's.

Drawing (whole-body split, see companion/control/tip.py): the task's path is the tip's, on the
named surface. In flight the vehicle follows it at the wheel radius plus `aerial_standoff_m` off
the surface, facing it. On the surface the vehicle is a unicycle whose heading must stay within
`max_heading_deg` of uphill (on a wall, a sideways heading hangs the weight on the wheels' side
friction: mg / mu_s = 39 N of normal force, 0.9 of the maximum thrust). Its path narrows the tip's
across coordinate y to a lens, y_v = sign(y) min(|y|, L(z)) on the figure's half height h, and
stretches its uphill coordinate, z_v = k z (`tip.lens_stretch`; the arm reaches ~0.17 m along the
heading, only ~0.10 m across it). L is integrated from a heading profile over the tip's angle: 0 at
the top and bottom (vertical tangents: the vehicle stops and rolls back without turning), ramped at
`tip.lens_rate_frac` of the controller's rate limit to the heading limit, held, and ramped through
0 at the middle (`_Lens`). The arm covers the rest, y - y_v across and z - z_v along. A stroke
narrower than twice `tip.arm_across_m` (a letter's) is rolled straight instead: the vehicle keeps
the stroke's middle across and follows it uphill and down, heading uphill, and the arm draws its
width (a column). A drawing starts with the pen carried, lifted off the surface, from under the
vehicle to the stroke's start. An `attach` right before a drawing aims at where that drawing's
vehicle path starts.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from companion.config.params import CompanionConfig, SurfaceConfig, Task
from companion.config.schema import ConfigError
from companion.control.terrestrial import feasible_heading_rad, heading_rate_limit
from companion.core.frozen import frozen_slots
from companion.dynamics.rolling import Surface
from companion.reference.trajectory import RefSample, _Circle, _Hold, _Line, flight_segments

Vec3 = tuple[float, float, float]
_ZERO: Vec3 = (0.0, 0.0, 0.0)
_FD_S = 0.002  # central differences of the lens path


def _add(a: Vec3, b: Vec3, k: float = 1.0) -> Vec3:
    return (a[0] + k * b[0], a[1] + k * b[1], a[2] + k * b[2])


def _dot(a: Vec3, b: Vec3) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@dataclass(frozen=True, slots=True)
class KnownSurface:
    name: str
    point_w: Vec3
    surface: Surface

    @classmethod
    def from_config(cls, s: SurfaceConfig) -> KnownSurface:
        return cls(s.name, s.point_w, Surface(math.radians(s.inclination_deg),
                                              math.radians(s.azimuth_deg)))

    @property
    def n_w(self) -> Vec3:
        return self.surface.normal_w

    def facing_yaw(self) -> float:
        """Yaw that points x_b into the surface (heading uphill once on it)."""
        n = self.n_w
        return math.atan2(-n[1], -n[0]) if math.hypot(n[0], n[1]) > 1e-9 else 0.0


@frozen_slots  # built every tick: the fast __init__
class MissionSample:
    ref: RefSample  # the vehicle's reference
    tip: tuple[Vec3, Vec3, Vec3] | None  # the tip's (p, v, a) on a drawing task
    drawing: bool  # the pen is on the figure (False while it is put down at the start)
    task: int
    surface: KnownSurface | None  # the surface the task works on
    task_over: bool  # the task's planned motion has ended


class _Lens:
    """The vehicle's path on the surface for a tip circle (module docstring)."""

    def __init__(self, tip_seg, centre: Vec3, surf: KnownSurface, half_height: float,
                 max_heading_rad: float, offset: Vec3, stretch: float = 1.0,
                 heading_rate_radps: float = 0.7):
        self.tip, self.c, self.offset = tip_seg, centre, offset
        self.up, self.across = surf.surface.uphill_w, surf.surface.across_w
        self.h = half_height
        self.k = stretch
        self.duration = tip_seg.duration
        # the slope of the vehicle's path against uphill as the tip goes round, phi from the
        # top: ramped linearly in phi from 0 at the top and bottom (the vehicle stops and rolls
        # back there) to tan(max heading), held, and ramped through 0 again at the middle. The
        # tip's angle runs uniformly, so a ramp costs the same heading rate wherever it is:
        # the least peak rate for the width. (The earlier L = A (1 - (z/h)^2)^2 turned at
        # 1 rad/s in the middle, twice the controller's rate limit then, and the vehicle
        # crabbed off the lens by centimetres)
        omega = tip_seg.v / tip_seg.r
        # dtheta/dt <= omega ds/dphi = omega s_max / r; the ramps fill the quarter at most,
        # beyond that the rate caps the slope
        sm = math.tan(max_heading_rad)
        r = max(1e-9, min(0.25 * math.pi, omega * sm / heading_rate_radps))  # > 0: no heading
        sm = min(sm, heading_rate_radps * r / omega)
        mid = 0.5 * math.pi
        self.pieces = ((0.0, r, 0.0, sm / r), (r, mid - r, sm, 0.0), (mid - r, mid, sm, -sm / r))

    def _width(self, x: float) -> float:
        """L at x = z / h: the slope integrated against the vehicle's uphill motion k z,
        k h int_0^phi s(u) sin u du with phi = acos |x|, in closed form on each linear piece
        s = s0 + m (u - u0) (the integrand's antiderivative is m sin u - s cos u)."""
        phi = math.acos(min(1.0, abs(x)))
        total = 0.0
        for u0, u1, s0, m in self.pieces:
            if phi <= u0:
                break
            u1 = min(phi, u1)
            total += (m * math.sin(u1) - (s0 + m * (u1 - u0)) * math.cos(u1)
                      - m * math.sin(u0) + s0 * math.cos(u0))
        return self.k * self.h * total

    def _p(self, tau: float) -> Vec3:
        p = self.tip.at(tau)[0]
        d = (p[0] - self.c[0], p[1] - self.c[1], p[2] - self.c[2])
        z, y = _dot(d, self.up), _dot(d, self.across)
        y_v = math.copysign(min(abs(y), self._width(z / self.h)), y)
        return _add(_add(_add(p, self.across, y_v - y), self.up, (self.k - 1.0) * z),
                    self.offset)

    def at(self, tau: float):
        e = _FD_S
        p0, pm, pp = self._p(tau), self._p(tau - e), self._p(tau + e)
        v = tuple((b - a) / (2 * e) for a, b in zip(pm, pp, strict=True))
        a = tuple((b - 2 * c + m) / (e * e) for m, c, b in zip(pm, p0, pp, strict=True))
        return p0, v, a


class _Column:
    """A narrow stroke rolled straight: the vehicle keeps the stroke's middle across the
    surface and follows the tip uphill and down; the arm draws the across part."""

    def __init__(self, tip_seg, surf: KnownSurface, across_mid: float, offset: Vec3):
        self.tip, self.offset, self.duration = tip_seg, offset, tip_seg.duration
        self.across, self.mid = surf.surface.across_w, across_mid

    def at(self, tau: float):
        p, v, a = self.tip.at(tau)
        k = self.across
        dy = self.mid - _dot(p, k)
        return (_add(_add(p, k, dy), self.offset), _add(v, k, -_dot(v, k)),
                _add(a, k, -_dot(a, k)))


class _Delayed:
    """A segment that waits `delay` at its start point first."""

    def __init__(self, seg, delay: float):
        self.seg, self.delay, self.duration = seg, delay, seg.duration + delay

    def at(self, tau: float):
        if tau < self.delay:
            return self.seg.at(0.0)[0], _ZERO, _ZERO
        return self.seg.at(tau - self.delay)


class _PenDown:
    """The pen from `a` to `b` over `duration` (minimum jerk), lifted up to `lift` off the
    surface of normal `n` on the way and put down at `b`."""

    def __init__(self, a: Vec3, b: Vec3, n: Vec3, lift: float, duration: float):
        self.a, self.b, self.n, self.lift, self.duration = a, b, n, lift, duration

    def _p(self, tau: float) -> Vec3:
        x = min(1.0, max(0.0, tau / self.duration)) if self.duration > 0 else 1.0
        s = x * x * x * (10.0 + x * (6.0 * x - 15.0))
        h = self.lift * math.sin(math.pi * min(1.0, 1.25 * s))  # down before the end
        return _add(_add(self.a, tuple(bi - ai for ai, bi in zip(self.a, self.b,
                                                                  strict=True)), s), self.n, h)

    def at(self, tau: float):
        e = _FD_S
        p0, pm, pp = self._p(tau), self._p(tau - e), self._p(tau + e)
        return (p0, tuple((b - a) / (2 * e) for a, b in zip(pm, pp, strict=True)),
                tuple((b - 2 * c + m) / (e * e) for m, c, b in zip(pm, p0, pp, strict=True)))


class _Then:
    """One segment, then another."""

    def __init__(self, first, second):
        self.first, self.second = first, second
        self.duration = first.duration + second.duration

    def at(self, tau: float):
        if tau < self.first.duration:
            return self.first.at(tau)
        return self.second.at(tau - self.first.duration)


class _Offset:
    """A tip path carried at a fixed offset (drawing in flight)."""

    def __init__(self, seg, offset: Vec3):
        self.seg, self.offset, self.duration = seg, offset, seg.duration

    def at(self, tau: float):
        p, v, a = self.seg.at(tau)
        return _add(p, self.offset), v, a


class Mission:
    def __init__(self, cfg: CompanionConfig):
        self.cfg = cfg
        self.tasks = cfg.mission
        self.surfaces = {s.name: KnownSurface.from_config(s) for s in cfg.surfaces}
        self.known = {s.name: s.inclination_known for s in cfg.surfaces}
        self.priors = dict(self.surfaces)  # as configured (for an unknown one: the prior)
        problems = []
        attached = False
        self.on_surface: list[bool] = []  # is the vehicle on a surface during task i
        for i, t in enumerate(self.tasks):
            if t.surface and t.surface not in self.surfaces:
                problems.append(f"mission[{i}].surface: {t.surface!r} is not in `surfaces` "
                                f"({', '.join(self.surfaces) or 'none'})")
            if (t.kind in ("attach", "detach") or t.tip) and not t.surface:
                problems.append(f"mission[{i}].surface: a {'tip' if t.tip else t.kind} task "
                                "needs a surface")
            if t.kind == "attach":
                if attached:
                    problems.append(f"mission[{i}]: attach while already attached")
                attached = True
            self.on_surface.append(attached and t.kind != "attach")
            if t.kind == "detach":
                if not attached:
                    problems.append(f"mission[{i}]: detach while not attached")
                attached = False
        if problems:
            raise ConfigError(problems)
        self.index = -1
        self.t0 = 0.0
        self._segs: list[tuple[float, object, float]] = []
        self._tip_segs: list[tuple[float, object]] = []
        self.end_w: Vec3 = _ZERO
        self.t_end = 0.0
        self._pen_down_s = 0.0  # this drawing's pen-down (planned with it)
        self.done = False

    def extended(self, tasks) -> Mission:
        """This mission with `tasks` appended (a ground command), checked as a whole (attach and
        detach in order) and its progress kept: the task being flown goes on, and once the
        mission was over the next `start_next` starts the first new task. Raises ConfigError."""
        new = Mission(dataclasses.replace(self.cfg, mission=(*self.tasks, *tasks)))
        keep = new.cfg, new.tasks, new.on_surface
        new.__dict__.update(self.__dict__)
        new.cfg, new.tasks, new.on_surface = keep
        new.done = False
        return new

    # ------------------------------------------------------------------------------ sequencing
    def start_next(self, t: float, p_w: Vec3) -> Task | None:
        """Start the next task at mission time t from `p_w`; None when the mission is over."""
        self.index += 1
        if self.index >= len(self.tasks):
            self.done = True
            self.index = len(self.tasks) - 1
            self._segs = [(0.0, _Hold(p_w, 0.0), self._segs[-1][2] if self._segs else 0.0)]
            self._tip_segs = []
            self.t0, self.t_end = t, 0.0
            return None
        task = self.tasks[self.index]
        self.t0 = t
        self._plan(task, p_w)
        return task

    @property
    def task(self) -> Task | None:
        return self.tasks[self.index] if 0 <= self.index < len(self.tasks) else None

    def surface_of(self, i: int | None = None) -> KnownSurface | None:
        i = self.index if i is None else i
        if not 0 <= i < len(self.tasks):
            return None
        return self.surfaces.get(self.tasks[i].surface)

    def sample(self, t: float) -> MissionSample:
        tau = t - self.t0
        p, v, a, yaw = self._at(self._segs, tau)
        tip, drawing = None, False
        if self._tip_segs and not self.done and tau >= self._tip_segs[0][0]:
            t0, seg = self._tip_segs[0]
            tip = seg.at(min(tau - t0, seg.duration))
            drawing = tau >= t0 + self._pen_down_s
        over = self.done or tau >= self.t_end
        if over:
            v, a = _ZERO, _ZERO
        return MissionSample(RefSample(p, v, a, yaw, self.index), tip, drawing, self.index,
                             None if self.done else self.surface_of(), over)

    @staticmethod
    def _at(segs, tau: float):
        t0, seg, yaw = segs[0]
        for s in segs:
            if s[0] <= tau:
                t0, seg, yaw = s
        p, v, a = seg.at(min(tau - t0, seg.duration))
        return p, v, a, yaw

    # ------------------------------------------------------------------------------ planning
    def _plan(self, task: Task, p: Vec3) -> None:
        lim, cc = self.cfg.reference, self.cfg.contact
        r_wh = self.cfg.terrestrial.wheel_radius_m
        vmax = min(task.speed_mps or lim.max_speed_mps, lim.max_speed_mps)
        amax = lim.max_accel_mps2
        yaw = math.radians(task.yaw_deg)
        surf = self.surfaces.get(task.surface)
        self._segs, self._tip_segs = [], []
        self.t_end = 0.0

        def add(seg, y=yaw, tip_seg=None):
            self._segs.append((self.t_end, seg, y))
            if tip_seg is not None:
                self._tip_segs.append((self.t_end, tip_seg))
            self.t_end += seg.duration

        if task.kind == "attach":
            n = surf.n_w
            y = surf.facing_yaw() if surf.surface.gamma_rad > 1e-6 else yaw
            aim = self.stroke_start_w(self.index + 1) or task.target_w
            touch = _add(aim, n, r_wh)  # body origin with the rims on the surface
            standoff = _add(touch, n, cc.standoff_m)
            if math.dist(p, standoff) > 1e-3:
                add(_Line(p, standoff, vmax, amax), y)
            press = cc.approach_press_m + (0.0 if self.known[task.surface]
                                           else cc.approach_search_m)
            add(_Line(standoff, _add(touch, n, -press), cc.approach_speed_mps, amax), y)
            p = _add(touch, n, -press)
        elif task.kind == "detach":
            n = surf.n_w
            away = _add(p, n, cc.standoff_m)
            add(_Line(p, away, cc.approach_speed_mps * 2.0, amax), surf.facing_yaw())
            p = away
        elif task.tip:
            self._plan_tip(task, p, surf, vmax, amax, add)
            p = self._segs[-1][1].at(self._segs[-1][1].duration)[0]
        else:
            segs, p = flight_segments(task, p, lim)
            for seg in segs:
                add(seg)
        if task.duration_s > 0:
            add(_Hold(p, task.duration_s), self._segs[-1][2] if self._segs else yaw)
        if not self._segs:
            add(_Hold(p, 0.0))
        self.end_w = p

    def _plan_tip(self, task: Task, p: Vec3, surf: KnownSurface, vmax, amax, add) -> None:
        """A drawing: the tip's stroke on the surface, the vehicle's path from it."""
        tip, veh = self._stroke(self.index, vmax, amax)
        start = veh.at(0.0)[0]
        y = surf.facing_yaw()
        if math.dist(p, start) > 1e-3:  # to the figure's start, the pen along (not drawing)
            add(_Line(p, start, vmax, amax), y)
        # the pen is put down on the start first, the vehicle holding still: carried in a
        # straight line lifted off the surface from where the arm holds it (between the wheels
        # on a surface, off the start in flight); a joint move would cut through the surface
        tc = self.cfg.tip
        n = surf.n_w
        b = tip.at(0.0)[0]
        a = _add(start, n, -self.cfg.terrestrial.wheel_radius_m)  # on the surface, under it
        d = max(tc.pen_down_s, 1.875 * math.dist(a, b) / tc.pen_move_mps)  # min-jerk peak
        self._pen_down_s = d
        add(_Delayed(veh, d), y, tip_seg=_Then(_PenDown(a, b, n, tc.pen_lift_m, d), tip))

    def _stroke(self, i: int, vmax: float, amax: float):
        """(tip segment, vehicle segment) of drawing task i. The tip's: a line from `center_w`
        to `target_w` (goto), or a circle or arc (`turns` < 1) about `center_w` in the
        surface, turning about its normal (or the opposite when `axis_w` says so). The
        vehicle's: in flight the tip's at the standoff; on the surface a column when the
        stroke is narrow enough for the arm across the body, else the lens (module doc)."""
        task, surf = self.tasks[i], self.surfaces[self.tasks[i].surface]
        tc, r_wh = self.cfg.tip, self.cfg.terrestrial.wheel_radius_m
        n = surf.n_w
        if task.kind == "circle":
            flip = sum(a * b for a, b in zip(task.axis_w, n, strict=True)) < -0.5
            axis = tuple(-x for x in n) if flip else n
            tip = _Circle(task.center_w, task.radius_m, axis, task.turns, vmax, amax)
        else:  # a line stroke, from `center_w` to `target_w`
            tip = _Line(task.center_w, task.target_w, vmax, amax)
        if not self.on_surface[i]:
            return tip, _Offset(tip, tuple((r_wh + tc.aerial_standoff_m) * x for x in n))
        across = [_dot(tip.at(tip.duration * k / 50)[0], surf.surface.across_w)
                  for k in range(51)]
        mid = 0.5 * (max(across) + min(across))
        if 0.5 * (max(across) - min(across)) <= tc.arm_across_m:
            return tip, _Column(tip, surf, mid, tuple(r_wh * x for x in n))
        if task.kind != "circle":
            raise ConfigError([f"mission[{i}]: a stroke {max(across) - min(across):.3f} m wide "
                               "on the surface: lines wider than the arm reaches across "
                               f"(2 x tip.arm_across_m = {2 * tc.arm_across_m:.2f} m) cannot "
                               "be rolled"])
        # the lens' heading: what the thrust and side friction allow on this surface (as the
        # controller's band), less a margin for steering
        vm, tr = self.cfg.vehicle, self.cfg.terrestrial
        band = feasible_heading_rad(tr, surf.surface.gamma_rad, vm.mass_kg, vm.gravity_mps2,
                                    tr.thrust_limit_frac * vm.max_thrust_n)
        heading = min(math.radians(tc.max_heading_deg),
                      max(0.0, band - math.radians(tc.heading_margin_deg)))
        return tip, _Lens(tip, task.center_w, surf, task.radius_m, heading,
                          tuple(r_wh * x for x in n), tc.lens_stretch,
                          tc.lens_rate_frac * heading_rate_limit(tr, surf.surface.gamma_rad))

    def stroke_start_w(self, i: int) -> Vec3 | None:
        """The point on the surface under the vehicle where drawing task i starts (an attach
        before it aims there), or None if task i is not a drawing."""
        if not 0 <= i < len(self.tasks) or not self.tasks[i].tip:
            return None
        task = self.tasks[i]
        surf = self.surfaces[task.surface]
        lim = self.cfg.reference
        vmax = min(task.speed_mps or lim.max_speed_mps, lim.max_speed_mps)
        _, veh = self._stroke(i, vmax, lim.max_accel_mps2)
        v0 = veh.at(0.0)[0]
        r_wh = self.cfg.terrestrial.wheel_radius_m
        return tuple(v0[k] - r_wh * surf.n_w[k] for k in range(3))
