"""Things in the world besides the vehicle: graspable objects (planes and contact: sim/contact).

An object is a small rigid body reduced to its grasp point, `rest_height_m` above its base:

- resting: it stays where it is (on the surface below it, or where the scenario put it);
- held: a closing gripper whose tip is within `grasp_radius_m` of the grasp point takes it (the
  gripper fully closed); from then on it rides rigidly at the tool tip and its mass loads the
  arm's last link (the truth arm's payload), until the gripper starts to open;
- falling: released, it leaves with the tip's velocity and falls freely until its base meets a
  surface that can hold it, then it rests there: a support is a scenario plane facing up, no
  steeper than the object's friction holds (tan(inclination) <= `friction`), whose rectangle
  holds the grasp point, or the ground z = 0 under everything. On landing it slides to a stop
  on its friction (v^2 / (2 mu g), about a millimetre for a 0.1 m/s release) and does not
  bounce (a 30 g block dropped a few centimetres onto wood).

The object is stepped at the companion's tick (4 ms), which is ample for drops of centimetres.
It pushes back on nothing: carried, its weight acts through the arm's payload; a held object
touching a surface is not modelled (the tool tip itself is, sim/contact.py).
"""

from __future__ import annotations

import math

from sim.contact import _Surface
from sim.profile import GraspObject, Plane

Vec3 = tuple[float, float, float]
RESTING, HELD, FALLING = "resting", "held", "falling"
GROUND = "ground"
_START_TOL_M = 0.005  # the scenario's start position counts as on a support within this
_LAND_TOL_M = 1e-6  # released at its rest height (to rounding) it rests at once


class Grasp:
    """One object (module docstring). `update` once per tick with the truth tool tip."""

    def __init__(self, spec: GraspObject, planes: tuple[Plane, ...] = (),
                 gravity_mps2: float = 9.80665):
        self.spec = spec
        self.g = gravity_mps2
        self.p_w: Vec3 = spec.p_w
        self.v_w: Vec3 = (0.0, 0.0, 0.0)
        self.state = RESTING
        self.grasped_at_s: float | None = None
        self.released_at_s: float | None = None
        self.landed_at_s: float | None = None
        self._last_tip: tuple[float, Vec3] | None = None
        tan_max = spec.friction
        self._supports = [_Surface(p) for p in planes
                          if p.inclination_deg < 90.0
                          and math.tan(math.radians(p.inclination_deg)) <= tan_max]
        self.support = self._support_at_start()

    @property
    def held(self) -> bool:
        return self.state == HELD

    @property
    def at_rest(self) -> bool:
        return self.state == RESTING

    def update(self, t_s: float, tip_w: Vec3, gripper_closed: bool, arm) -> None:
        tip_v = (0.0, 0.0, 0.0)
        if self._last_tip is not None and t_s > self._last_tip[0]:
            t0, p0 = self._last_tip
            tip_v = tuple((a - b) / (t_s - t0) for a, b in zip(tip_w, p0, strict=True))
        prev_t = self._last_tip[0] if self._last_tip is not None else t_s
        self._last_tip = (t_s, tip_w)
        if self.state == HELD:
            self.p_w, self.v_w = tip_w, tip_v
            if not gripper_closed:
                self.state, self.support = FALLING, None
                self.released_at_s = t_s
                arm.release_payload()
                self._fall(t_s, 0.0)  # released onto a surface: it rests at once
            return
        if self.state == FALLING:
            self._fall(t_s, t_s - prev_t)
            return
        if gripper_closed and math.dist(tip_w, self.p_w) <= self.spec.grasp_radius_m:
            self.state, self.support = HELD, None
            self.grasped_at_s = t_s
            self.landed_at_s = None
            arm.attach_payload(self.spec.mass_kg)

    # ------------------------------------------------------------------------------ falling
    def _height(self, s: _Surface | None, p: Vec3) -> float:
        """Height of the grasp point above support s (the ground for None), along z."""
        if s is None:
            return p[2]
        n = s.n
        z_s = s.p[2] - (n[0] * (p[0] - s.p[0]) + n[1] * (p[1] - s.p[1])) / n[2]
        return p[2] - z_s

    def _fall(self, t_s: float, dt: float) -> None:
        p0 = self.p_w
        v = (self.v_w[0], self.v_w[1], self.v_w[2] - self.g * dt)
        p1 = (p0[0] + v[0] * dt, p0[1] + v[1] * dt, p0[2] + v[2] * dt)
        h = self.spec.rest_height_m
        # the highest support the base reaches this step: the grasp point was above it, and
        # now its base is at or below it
        best, best_z = None, -math.inf
        for s in [*self._supports, None]:
            if s is not None and not s.inside(*p1):
                continue
            if self._height(s, p0) > 0.0 and self._height(s, p1) <= h + _LAND_TOL_M:
                z = p1[2] - self._height(s, p1)
                if z > best_z:
                    best, best_z = s, z
        if best_z == -math.inf:
            self.p_w, self.v_w = p1, v
            return
        # on it: the base on the surface, sliding to a stop on the friction
        vh = math.hypot(v[0], v[1])
        slide = vh * vh / (2.0 * self.spec.friction * self.g) if vh > 0.0 else 0.0
        x = p1[0] + (v[0] / vh * slide if vh > 0.0 else 0.0)
        y = p1[1] + (v[1] / vh * slide if vh > 0.0 else 0.0)
        rest = (x, y, p1[2])
        if best is not None and not best.inside(*rest):  # slid off its edge: falls on
            self.p_w, self.v_w = rest, (v[0], v[1], 0.0)
            return
        self.p_w = (x, y, p1[2] - self._height(best, rest) + h)
        self.v_w = (0.0, 0.0, 0.0)
        self.state, self.support = RESTING, (best.name if best is not None else GROUND)
        self.landed_at_s = t_s

    def _support_at_start(self) -> str | None:
        h = self.spec.rest_height_m
        for s in self._supports:
            if s.inside(*self.p_w) and abs(self._height(s, self.p_w) - h) <= _START_TOL_M:
                return s.name
        return GROUND if abs(self.p_w[2] - h) <= _START_TOL_M else None


def on_plane(obj: Grasp, plane: Plane) -> bool:
    """The object rests on `plane`, its footprint (`half_size_m` about the grasp point) inside
    the plane's rectangle."""
    if not obj.at_rest or obj.support != plane.name:
        return False
    s = _Surface(plane)
    m = obj.spec.half_size_m
    p = obj.p_w
    d = tuple(p[i] - s.p[i] for i in range(3))
    du = sum(d[i] * s.u[i] for i in range(3))
    dv = sum(d[i] * s.v[i] for i in range(3))
    return abs(du) <= s.hu - m and abs(dv) <= s.hv - m
