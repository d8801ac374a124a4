"""Contact of the vehicle's two passive wheels and of the tool tip with the scenario's planes.

Plain floats, like sim/vehicle.py: it runs at the physics rate (1 kHz).

Frames. World w: z up. Body b: FLU, origin at the geometric centre; the centre of mass (CoM)
sits at `com_b` from it (sim/truth.py). A plane (sim/profile.py `Plane`) has its outward normal
n = R_z(az) R_y(gamma) e_z and in-plane axes u = R_z(az) R_y(gamma) e_x, v = R_z(az) e_y
(shared/design/paper-notes.md), and a rectangle of half sizes (hu, hv) about its point.

Wheels. The axle is y_b through `axle_offset_b` (default: the body origin; the 0.34 m wheels
then enclose the chassis, as on the prototype of 480 x 340 x 340 mm, and guard the propellers).
Wheel 0 (left) is centred at +l y_b, wheel 1 (right) at -l y_b. A wheel is a disc of radius r
normal to the axle a: its point deepest into a plane is hub + r d, d = -(n - (n.a) a)/|...|. At
that point the rolling direction is t = a x n / |a x n| (forward for a level vehicle) and the
lateral one t_lat = n x t (the axle projected into the plane): the paper's x_r and y_r (eq. 4).

Per wheel and plane (paper section III-B, eq. 9-12):
- Normal: spring-damper along n on the penetration, never pulling (eq. 12c: F_n balances what
  presses the wheel in; the wheel detaches when nothing does).
- Lateral (along t_lat): a stick spring-damper on the displacement since the wheel stuck,
  capped by the Coulomb limit mu_s F_n (eq. 12b: no lateral slip while |F_lat| <= mu_s |F_n|);
  at the cap the anchor follows the wheel, so it slides with friction mu_s F_n.
- Rolling (along t): each wheel's absolute spin Omega about its axle is a state with inertia
  I_wh. The ground holds the rim to the hub speed (slip s = v_hub.t - r Omega: a stiff stick
  spring-damper, capped by what the friction cone leaves) and the rolling resistance torque
  mu_r F_n r opposes the spin (eq. 9a, Coulomb, with stiction at rest). In steady rolling the
  ground force on the vehicle is thus -(I_wh / r^2) vdot - mu_r F_n per wheel: eq. 10 and 9a;
  turning about the normal, the two wheels at +-l give eq. 11 and 9b by themselves. The
  wheel's gyroscopic torque (I_wh Omega x omega, ~1e-3 N m) is left out, and the bearing is
  frictionless (a lifted wheel keeps spinning).
The normal and lateral forces act at the contact point; the rolling force acts at the hub,
since its moment about the axle goes into the wheel's spin, not into the chassis.

Integration. A 1 mm contact under 2.2 kg is a ~300 rad/s mode, and the chassis' light roll
inertia (0.025 kg m^2 at the wheels' 0.24 m) puts the antisymmetric one at ~700 rad/s:
critically damped, both are unstable with the vehicle's explicit 1 kHz step (h k + 2 c exceeds
4 m / h for the roll mode). So the normal and lateral forces of all touching wheels are solved
together, linearly implicit: f = -(K x+ + C v+), x+ = x + h v+, v+ = v + h (a + W f), with W
the contact-space inverse mass of the chassis (its truth mass and inertia) and a the rows'
acceleration by everything else, i.e. (1 + h D W) f = -(K x + D (v + h a)), D = h K + C.
This is implicit Euler in the contact coordinates: stable for any stiffness, and a critically
damped or overdamped mode maps to real eigenvalues in (0, 1), so no bounce. Never pulling and
the friction cap are an active set: a lateral row over its cap is replaced by
f_lat = +-mu_s f_n, a normal row that would pull is dropped, and the system is solved again.
The other forces (thrust, gravity, arm) are not known here: each row learns their acceleration
from what its last prediction missed (a += (v - v+_predicted) / h), so the static penetration
is F/k exactly and a sticking wheel does not creep under a steady push. The rolling rows are
solved per wheel afterwards, against the row's own inverse mass (their stiffness is almost all
in the wheel's tiny inertia, I/r^2 = 0.014 kg).

Numbers (defaults, per wheel): k = 1e5 N/m, c = 750 N s/m. Static on the floor: 11.8 N per
wheel, 0.12 mm; 50 N pressing one wheel, 0.5 mm. Vertical mode: zeta = c / sqrt(2 k m) = 1.0
at m = 2.8 kg (1.13 at 2.22 kg), so a 0.5 m/s drop sinks the wheels 0.65 mm at most and creeps
back to rest without overshoot (tests/sim/test_contact.py). Cost: ~65 us a step with both
wheels down, ~6 us in the air (pure Python). The tip (pen) is a separate explicit
spring-damper (its effective mass is >= 0.2 kg at the arm's reach: k h^2 + 2 c h < 4 m) with
regularised Coulomb friction; the caller turns its force into the arm's tip wrench.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from companion.dynamics.frames import qrotate, qrotate_inv
from sim.profile import ContactProfile, Plane, SimProfile
from sim.truth import Truth

Vec3 = tuple[float, float, float]
_MAX_ACTIVE_SET_PASSES = 6


@dataclass(frozen=True, slots=True)
class ContactTruth:
    """The frictions of one seed's world (profile: mu_r truth = nominal +- 30 %)."""

    rolling_friction: float
    static_friction: float


def nominal_contact_truth(prof: ContactProfile) -> ContactTruth:
    return ContactTruth(prof.rolling_friction, prof.static_friction)


def draw_contact_truth(prof: ContactProfile, rng: np.random.Generator) -> ContactTruth:
    mu_r = prof.rolling_friction * (1.0 + prof.rolling_friction_frac * rng.uniform(-1.0, 1.0))
    return ContactTruth(float(mu_r), prof.static_friction)


@dataclass(slots=True)
class WheelInfo:
    """One wheel after a step. Forces are the ground's on the wheel, along the plane's normal,
    the axle's projection (lateral) and the rolling direction."""

    in_contact: bool = False
    plane: str | None = None  # the plane bearing most of its load
    normal_force_n: float = 0.0
    lateral_force_n: float = 0.0
    rolling_force_n: float = 0.0
    slipping: bool = False  # at the Coulomb cap, laterally or along the rolling direction
    penetration_m: float = 0.0
    contact_point_w: Vec3 | None = None
    spin_radps: float = 0.0  # absolute spin about +y_b; rolling forward is positive


@dataclass(slots=True)
class TipInfo:
    in_contact: bool = False
    plane: str | None = None
    normal_force_n: float = 0.0
    friction_force_n: float = 0.0
    sliding: bool = False
    penetration_m: float = 0.0


def plane_axes(plane: Plane) -> tuple[Vec3, Vec3, Vec3]:
    """(n, u, v) in world: the outward normal and the in-plane axes of `Plane`'s docstring."""
    g, a = math.radians(plane.inclination_deg), math.radians(plane.azimuth_deg)
    sg, cg, sa, ca = math.sin(g), math.cos(g), math.sin(a), math.cos(a)
    n = (ca * sg, sa * sg, cg)
    u = (ca * cg, sa * cg, -sg)
    v = (-sa, ca, 0.0)
    return n, u, v


class _Surface:
    __slots__ = ("name", "p", "n", "u", "v", "hu", "hv")

    def __init__(self, plane: Plane):
        self.name = plane.name
        self.p = plane.point_w
        self.n, self.u, self.v = plane_axes(plane)
        self.hu, self.hv = plane.half_extent_m

    def inside(self, x: float, y: float, z: float) -> bool:
        p, u, v = self.p, self.u, self.v
        dx, dy, dz = x - p[0], y - p[1], z - p[2]
        return (abs(dx * u[0] + dy * u[1] + dz * u[2]) <= self.hu
                and abs(dx * v[0] + dy * v[1] + dz * v[2]) <= self.hv)


def _cross(a, b) -> Vec3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _solve(a: list[list[float]], b: list[float]) -> list[float]:
    """Gaussian elimination with partial pivoting, in place (n <= 8 here)."""
    n = len(b)
    for i in range(n):
        piv, big = i, abs(a[i][i])
        for r in range(i + 1, n):
            if abs(a[r][i]) > big:
                piv, big = r, abs(a[r][i])
        if piv != i:
            a[i], a[piv] = a[piv], a[i]
            b[i], b[piv] = b[piv], b[i]
        ai = a[i]
        inv = 1.0 / ai[i]
        for r in range(i + 1, n):
            ar = a[r]
            f = ar[i] * inv
            if f != 0.0:
                for c in range(i, n):
                    ar[c] -= f * ai[c]
                b[r] -= f * b[i]
    x = [0.0] * n
    for i in range(n - 1, -1, -1):
        ai = a[i]
        s = b[i]
        for c in range(i + 1, n):
            s -= ai[c] * x[c]
        x[i] = s / ai[i]
    return x


class _Touch:
    """One wheel touching one plane during a step: geometry and its two implicit rows."""

    __slots__ = ("wheel", "plane", "depth", "cp", "t", "en", "rn", "el", "rl",
                 "vn", "vl", "an", "al", "vpn", "vpl", "u", "fn", "fl", "slip", "sign",
                 "active")


class Contact:
    """Wheels and tool tip against the planes. Call `step_forces` exactly once per physics step
    (it integrates the wheels' spin and the lateral stick anchors over `dt_s`)."""

    def __init__(self, prof: ContactProfile, planes: Sequence[Plane], body: Truth, dt_s: float,
                 truth: ContactTruth | None = None):
        """`body`: the vehicle's truth (the chassis' mass and inertia, which the vehicle
        integrates, and its CoM offset)."""
        self.prof = prof
        self.truth = truth or nominal_contact_truth(prof)
        self.surfaces = [_Surface(p) for p in planes]
        self.h = dt_s
        self.m = body.mass_kg
        self.ix, self.iy, self.iz = body.inertia_kgm2
        self.com_b = body.com_b
        ox, oy, oz = prof.axle_offset_b
        cx, cy, cz = body.com_b
        l = prof.half_track_m
        self.hubs_b = ((ox, oy + l, oz), (ox, oy - l, oz))
        self.hubs_com_b = ((ox - cx, oy + l - cy, oz - cz), (ox - cx, oy - l - cy, oz - cz))
        self.r = prof.wheel_radius_m
        self.iw = prof.wheel_inertia_kgm2
        self.spin = [0.0, 0.0]
        # per (wheel, plane) while touching: the lateral stick displacement, the rows' other
        # accelerations (normal, lateral) and their predicted velocities; None while not
        self._anchor: list[list[tuple | None]] = [[None] * len(planes) for _ in range(2)]
        # the rim's stick displacement along the rolling direction: (plane index, metres)
        self._rim: list[tuple[int, float] | None] = [None, None]

    @classmethod
    def from_profile(cls, profile: SimProfile, body: Truth,
                     rng: np.random.Generator | None = None) -> Contact:
        """The scenario's planes and the profile's contact; truth frictions drawn from `rng`
        (nominal without one)."""
        c = profile.contact
        truth = draw_contact_truth(c, rng) if rng is not None else None
        return cls(c, profile.planes, body, 1.0 / profile.physics_hz, truth)

    # ------------------------------------------------------------------------------ wheels
    def step_forces(self, p_com_w: Sequence[float], v_com_w: Sequence[float],
                    q_wb: Sequence[float], omega_b: Sequence[float],
                    ) -> tuple[Vec3, Vec3, tuple[WheelInfo, WheelInfo]]:
        """The wheels' contact wrench on the chassis: force in world and torque about the CoM in
        body axes (add them to `Vehicle.ext_force_w` / `ext_torque_b`), and each wheel's info.
        Inputs are the vehicle's state: CoM position and velocity (world), attitude q_wb and
        body rates (body)."""
        qw, qx, qy, qz = q_wb
        r00 = 1 - 2 * (qy * qy + qz * qz)
        r01 = 2 * (qx * qy - qw * qz)
        r02 = 2 * (qx * qz + qw * qy)
        r10 = 2 * (qx * qy + qw * qz)
        r11 = 1 - 2 * (qx * qx + qz * qz)
        r12 = 2 * (qy * qz - qw * qx)
        r20 = 2 * (qx * qz - qw * qy)
        r21 = 2 * (qy * qz + qw * qx)
        r22 = 1 - 2 * (qx * qx + qy * qy)
        ax, ay, az = r01, r11, r21  # axle y_b in world
        px, py, pz = p_com_w
        vx, vy, vz = v_com_w
        wx, wy, wz = omega_b
        prof, r, h = self.prof, self.r, self.h
        max_depth = prof.max_depth_m
        touches: list[_Touch] = []
        hub_v: list[Vec3] = []
        hub_lever: list[Vec3] = []  # hub - CoM, world
        for i in range(2):
            bx, by, bz = self.hubs_com_b[i]
            lx = r00 * bx + r01 * by + r02 * bz
            ly = r10 * bx + r11 * by + r12 * bz
            lz = r20 * bx + r21 * by + r22 * bz
            hx, hy, hz = px + lx, py + ly, pz + lz
            hub_lever.append((lx, ly, lz))
            # hub velocity: v_com + omega x lever, the cross product in body axes
            cwx, cwy, cwz = wy * bz - wz * by, wz * bx - wx * bz, wx * by - wy * bx
            hub_v.append((vx + r00 * cwx + r01 * cwy + r02 * cwz,
                          vy + r10 * cwx + r11 * cwy + r12 * cwz,
                          vz + r20 * cwx + r21 * cwy + r22 * cwz))
            anchors = self._anchor[i]
            for j, s in enumerate(self.surfaces):
                n = s.n
                na = n[0] * ax + n[1] * ay + n[2] * az
                sp2 = 1.0 - na * na
                sp = math.sqrt(sp2) if sp2 > 0.0 else 0.0
                gap = n[0] * (hx - s.p[0]) + n[1] * (hy - s.p[1]) + n[2] * (hz - s.p[2]) - r * sp
                if gap >= 0.0 or gap < -max_depth or sp < 1e-6:
                    anchors[j] = None  # (sp ~ 0: the wheel lies flat on its face; not modelled)
                    continue
                k = r / sp
                cpx = hx - k * (n[0] - na * ax)
                cpy = hy - k * (n[1] - na * ay)
                cpz = hz - k * (n[2] - na * az)
                if not s.inside(cpx, cpy, cpz):
                    anchors[j] = None  # the wall ends: no contact beyond the rectangle
                    continue
                tc = _cross((ax, ay, az), n)
                t = (tc[0] / sp, tc[1] / sp, tc[2] / sp)
                lat = _cross(n, t)
                lever = (cpx - px, cpy - py, cpz - pz)
                c = _Touch()
                c.wheel, c.plane, c.depth, c.cp, c.t = i, j, -gap, (cpx, cpy, cpz), t
                c.en, c.el = n, lat
                c.rn = self._body_moment(lever, n, r00, r01, r02, r10, r11, r12, r20, r21, r22)
                c.rl = self._body_moment(lever, lat, r00, r01, r02, r10, r11, r12, r20, r21,
                                         r22)
                c.vn = n[0] * vx + n[1] * vy + n[2] * vz + (
                    c.rn[0] * wx + c.rn[1] * wy + c.rn[2] * wz)
                c.vl = lat[0] * vx + lat[1] * vy + lat[2] * vz + (
                    c.rl[0] * wx + c.rl[1] * wy + c.rl[2] * wz)
                prev = anchors[j]
                if prev is None:
                    c.u = c.an = c.al = 0.0
                else:
                    # the stick anchor moves with the vehicle's position update x+ = x + h v+;
                    # what the last prediction missed is the acceleration by the other forces
                    u, an, al, vpn, vpl = prev
                    c.u = u + h * c.vl
                    c.an = an + (c.vn - vpn) / h
                    c.al = al + (c.vl - vpl) / h
                c.slip, c.sign, c.active, c.fn, c.fl = False, 0.0, True, 0.0, 0.0
                touches.append(c)

        if touches:
            self._solve_normal_lateral(touches)
        infos = (WheelInfo(spin_radps=self.spin[0]), WheelInfo(spin_radps=self.spin[1]))
        fx = fy = fz = 0.0
        tx = ty = tz = 0.0
        mu_s = self.truth.static_friction
        k_lat = prof.lateral_stiffness_n_per_m
        for c in touches:
            if not c.active:
                self._anchor[c.wheel][c.plane] = None
                continue
            fn, fl = c.fn, c.fl
            self._anchor[c.wheel][c.plane] = (-fl / k_lat if c.slip else c.u, c.an, c.al,
                                              c.vpn, c.vpl)
            n, lat = c.en, c.el
            fx += n[0] * fn + lat[0] * fl
            fy += n[1] * fn + lat[1] * fl
            fz += n[2] * fn + lat[2] * fl
            tx += c.rn[0] * fn + c.rl[0] * fl
            ty += c.rn[1] * fn + c.rl[1] * fl
            tz += c.rn[2] * fn + c.rl[2] * fl
            info = infos[c.wheel]
            if fn > info.normal_force_n:  # the plane bearing the most reports for the wheel
                info.in_contact = True
                info.plane = self.surfaces[c.plane].name
                info.normal_force_n = fn
                info.lateral_force_n = fl
                info.penetration_m = c.depth
                info.contact_point_w = c.cp
                info.slipping = c.slip
        # rolling: per wheel, along the plane bearing it (a second plane touching the same
        # wheel, as in a corner, gets normal and lateral forces only)
        for i in range(2):
            best = None
            for c in touches:
                if c.active and c.wheel == i and (best is None or c.fn > best.fn):
                    best = c
            if best is None:
                self._rim[i] = None
                continue
            t = best.t
            rb = self._body_moment(hub_lever[i], t, r00, r01, r02, r10, r11, r12, r20, r21, r22)
            f_roll, skid = self._roll(i, best, hub_v[i], rb, mu_s)
            fx += t[0] * f_roll
            fy += t[1] * f_roll
            fz += t[2] * f_roll
            tx += rb[0] * f_roll
            ty += rb[1] * f_roll
            tz += rb[2] * f_roll
            info = infos[i]
            info.rolling_force_n = f_roll
            info.slipping = info.slipping or skid
            info.spin_radps = self.spin[i]
        return (fx, fy, fz), (tx, ty, tz), infos

    @staticmethod
    def _body_moment(lever, e, r00, r01, r02, r10, r11, r12, r20, r21, r22) -> Vec3:
        """(lever x e) in body axes: the torque about the CoM of a unit force e at lever."""
        m = _cross(lever, e)
        return (r00 * m[0] + r10 * m[1] + r20 * m[2], r01 * m[0] + r11 * m[1] + r21 * m[2],
                r02 * m[0] + r12 * m[1] + r22 * m[2])

    def _w(self, e1, r1, e2, r2) -> float:
        """Contact-space inverse mass: unit force along row 2 -> acceleration along row 1."""
        return ((e1[0] * e2[0] + e1[1] * e2[1] + e1[2] * e2[2]) / self.m
                + r1[0] * r2[0] / self.ix + r1[1] * r2[1] / self.iy + r1[2] * r2[2] / self.iz)

    def _solve_normal_lateral(self, touches: list[_Touch]) -> None:
        """The implicit normal and lateral forces with the active set (see the module doc)."""
        prof, h = self.prof, self.h
        kn, cn = prof.normal_stiffness_n_per_m, prof.normal_damping_ns_per_m
        kl, cl = prof.lateral_stiffness_n_per_m, prof.lateral_damping_ns_per_m
        dn, dl = h * kn + cn, h * kl + cl
        mu = self.truth.static_friction
        im, iix, iiy, iiz = 1.0 / self.m, 1.0 / self.ix, 1.0 / self.iy, 1.0 / self.iz
        every = []  # (touch, is_normal, e, rho) of every touch, and W over all of them once
        for c in touches:
            every.append((c, True, c.en, c.rn))
            every.append((c, False, c.el, c.rl))
        n_all = len(every)
        w_all = [[0.0] * n_all for _ in range(n_all)]
        for p in range(n_all):
            e1, r1 = every[p][2], every[p][3]
            e1x, e1y, e1z = e1[0] * im, e1[1] * im, e1[2] * im
            r1x, r1y, r1z = r1[0] * iix, r1[1] * iiy, r1[2] * iiz
            wp = w_all[p]
            for q in range(p, n_all):
                e2, r2 = every[q][2], every[q][3]
                wp[q] = w_all[q][p] = (e1x * e2[0] + e1y * e2[1] + e1z * e2[2]
                                       + r1x * r2[0] + r1y * r2[1] + r1z * r2[2])
        for _ in range(_MAX_ACTIVE_SET_PASSES):
            idx = [p for p in range(n_all) if every[p][0].active]
            if not idx:
                return
            rows = [every[p] for p in idx]
            nr = len(rows)
            a = [[0.0] * nr for _ in range(nr)]
            b = [0.0] * nr
            w = [[w_all[p][q] for q in idx] for p in idx]
            for p, (c, normal, _, _) in enumerate(rows):
                ap = a[p]
                if not normal and c.slip:  # f_lat - sign mu f_n = 0
                    ap[p] = 1.0
                    ap[p - 1] = -c.sign * mu
                    continue
                d = dn if normal else dl
                wp = w[p]
                for q in range(nr):
                    ap[q] = h * d * wp[q]
                ap[p] += 1.0
                # normal row: gap x = -depth, velocity = vn; lateral: x = u, velocity = vl
                if normal:
                    b[p] = kn * c.depth - d * (c.vn + h * c.an)
                else:
                    b[p] = -(kl * c.u + d * (c.vl + h * c.al))
            f = _solve(a, b)
            changed = False
            # slips first: a sticking row's trial force over its cap is not admissible, and
            # its moment could lift another wheel that the sliding force would not
            for p in range(0, nr, 2):
                c = rows[p][0]
                c.fn, c.fl = f[p], f[p + 1]
                if not c.slip and abs(c.fl) > mu * c.fn:
                    c.slip, c.sign = True, (1.0 if c.fl > 0.0 else -1.0)
                    changed = True
            if changed:
                continue
            for p in range(0, nr, 2):
                c = rows[p][0]
                if c.fn < 0.0:  # it would pull: the wheel leaves this plane
                    c.active = False
                    changed = True
            if not changed:
                for p in range(0, nr, 2):  # the velocities this step will give, to learn from
                    c, wn, wl = rows[p][0], w[p], w[p + 1]
                    sn = sl = 0.0
                    for q in range(nr):
                        sn += wn[q] * f[q]
                        sl += wl[q] * f[q]
                    c.vpn = c.vn + h * (c.an + sn)
                    c.vpl = c.vl + h * (c.al + sl)
                return
        for c in touches:  # not settled in the passes: clip to the admissible set
            c.vpn, c.vpl = c.vn + h * c.an, c.vl + h * c.al
            c.fn = max(c.fn, 0.0)
            cap = mu * c.fn
            c.fl = min(max(c.fl, -cap), cap)

    def _roll(self, i: int, c: _Touch, v_hub: Vec3, rb: Vec3, mu_s: float) -> tuple[float, bool]:
        """Wheel i's rolling force on the chassis along c.t, and whether it skids; advances
        its spin. Unknowns: f (ground on rim, along t), the resistance torque tau, the new spin
        W+. Wheel: I (W+ - W) / h = -r f + tau, tau = -T sign(W+) turning, |tau| <= T at rest.
        Rim on ground: a stick spring-damper on the rim's slip s = v - r W, f = -(k x+ + c s+),
        with the hub speed v+ = v + h w_b f (the row's own inverse mass)."""
        prof, h, r, iw = self.prof, self.h, self.r, self.iw
        kx = prof.rolling_stiffness_n_per_m
        dx = h * kx + prof.rolling_damping_ns_per_m
        spin = self.spin[i]
        t = c.t
        v = v_hub[0] * t[0] + v_hub[1] * t[1] + v_hub[2] * t[2]
        prev = self._rim[i]
        xs = 0.0 if prev is None or prev[0] != c.plane else prev[1] + h * (v - r * spin)
        wb = self._w(t, rb, t, rb)
        big_t = self.truth.rolling_friction * c.fn * r
        f = -(kx * xs + dx * v) / (1.0 + h * dx * wb)  # the resistance holds the wheel: W+ = 0
        tau = r * f - iw * spin / h
        if abs(tau) > big_t:  # it cannot: the wheel turns, tau = -T sign(W+)
            tau = math.copysign(big_t, tau)
            f = -(kx * xs + dx * (v - r * spin - r * h * tau / iw)) / (
                1.0 + h * dx * (wb + r * r / iw))
        cap2 = (mu_s * c.fn) ** 2 - c.fl * c.fl
        cap = math.sqrt(cap2) if cap2 > 0.0 else 0.0
        skid = abs(f) > cap
        if skid:  # the rim slides on the plane: the force is the rest of the friction cone
            f = math.copysign(cap, f)
            b = iw * spin / h - r * f  # W+ = (h / I) (b + tau), tau opposing W+
            tau = -b if abs(b) <= big_t else -math.copysign(big_t, b)
            xs = -f / kx
        self._rim[i] = (c.plane, xs)
        self.spin[i] = spin + h * (-r * f + tau) / iw
        return f, skid

    # ------------------------------------------------------------------------------ tool tip
    def tip_force(self, p_tip_w: Sequence[float], v_tip_w: Sequence[float],
                  ) -> tuple[Vec3, TipInfo]:
        """Force of the planes on a tool-tip point (pen, gripper) in world: explicit
        spring-damper along the normal, never pulling, and Coulomb friction regularised as a
        viscous drag below mu F_n / c_t. The caller applies it at the tip (the arm's tip wrench
        or, for a position-servoed arm, at the tip point on the chassis)."""
        prof = self.prof
        k, c = prof.tip_stiffness_n_per_m, prof.tip_damping_ns_per_m
        mu, ct = prof.tip_friction, prof.tip_tangent_damping_ns_per_m
        x, y, z = p_tip_w
        vx, vy, vz = v_tip_w
        info = TipInfo()
        fx = fy = fz = 0.0
        for s in self.surfaces:
            n, p = s.n, s.p
            depth = -(n[0] * (x - p[0]) + n[1] * (y - p[1]) + n[2] * (z - p[2]))
            if depth <= 0.0 or depth > prof.max_depth_m or not s.inside(x, y, z):
                continue
            vn = n[0] * vx + n[1] * vy + n[2] * vz
            fn = k * depth - c * vn
            if fn <= 0.0:
                continue
            tvx, tvy, tvz = vx - vn * n[0], vy - vn * n[1], vz - vn * n[2]
            vt = math.sqrt(tvx * tvx + tvy * tvy + tvz * tvz)
            ft = min(ct * vt, mu * fn)
            g = ft / vt if vt > 0.0 else 0.0
            fx += fn * n[0] - g * tvx
            fy += fn * n[1] - g * tvy
            fz += fn * n[2] - g * tvz
            if fn > info.normal_force_n:
                info.in_contact, info.plane = True, s.name
                info.normal_force_n, info.friction_force_n = fn, ft
                info.sliding, info.penetration_m = ct * vt > mu * fn, depth
        return (fx, fy, fz), info

    def tip_wrench(self, veh, tip_b: Vec3, tip_bd: Vec3, com_b: Vec3,
                   ) -> tuple[Vec3, Vec3, TipInfo]:
        """`tip_force` at the tool tip `tip_b` (body frame, moving at `tip_bd` in it) of the
        vehicle `veh`: the force (world), its torque about the CoM `com_b` (body axes) and the
        contact's info."""
        w = veh.w
        r_w = qrotate(veh.q, tip_b)
        o, vo = veh.body_origin_w(), veh.body_origin_velocity_w()
        rel_w = qrotate(veh.q, (w[1] * tip_b[2] - w[2] * tip_b[1] + tip_bd[0],
                                w[2] * tip_b[0] - w[0] * tip_b[2] + tip_bd[1],
                                w[0] * tip_b[1] - w[1] * tip_b[0] + tip_bd[2]))
        f_w, info = self.tip_force((o[0] + r_w[0], o[1] + r_w[1], o[2] + r_w[2]),
                                   (vo[0] + rel_w[0], vo[1] + rel_w[1], vo[2] + rel_w[2]))
        if not info.in_contact:
            return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), info
        f_b = qrotate_inv(veh.q, f_w)
        r = (tip_b[0] - com_b[0], tip_b[1] - com_b[1], tip_b[2] - com_b[2])
        return f_w, (r[1] * f_b[2] - r[2] * f_b[1], r[2] * f_b[0] - r[0] * f_b[2],
                     r[0] * f_b[1] - r[1] * f_b[0]), info
