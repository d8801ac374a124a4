"""Rolling-frame kinematics of terrestrial mode (paper III-B, eqs. 2-5), on plain floats.

Conventions (fixed here; the paper's figure leaves them implicit):

- World z_w up; gravity enters as in eq. 1, m r'' + m g = R F with g = [0, 0, g].
- A `Surface` is a plane of inclination gamma in [0, pi/2] whose outward normal leans towards
  the azimuth `azimuth_rad` (about z_w): n = (sin g cos z, sin g sin z, cos g). The azimuth is the
  downhill direction, i.e. the horizontal direction the surface faces (a wall at azimuth 0 faces
  +x_w). In-plane axes: u = the uphill direction (steepest ascent), v = n x u (horizontal).
- The heading alpha is the angle about n from u to x_r (right-handed about n):
  x_r = cos a u + sin a v, y_r = n x x_r = -sin a u + cos a v (the wheel axle), z_r = n.
- The body sits on the rolling frame turned about the axle: R_wb = R_wr R_y(delta + theta)
  (eq. 5), y_b = y_r, so both wheels touch the plane for any delta + theta.

Why alpha = 0 is *uphill*: the notes' construction (u = R_y(gamma) e_x, downhill) reproduces
eqs. 2a and 3 only up to sign. With u uphill every equation of the paper holds literally: eq. 2a
is the elevation of y_r, atan(y_r,z / |y_r,horizontal|); eq. 3 is the elevation of x_r; eq. 2b
(with atan2) is the yaw, in yaw-roll-pitch (Z-X-Y) order, of the direction normal to the axle,
measured from the uphill yaw psi_s = azimuth + pi, so psi = psi_s + dpsi in eq. 4; and eq. 19's
gravity term +m g cos a sin g (the weight's x_r component, to be overcome when heading up) has
the paper's sign. phi of eq. 2a is therefore a Z-X-Y roll, not PX4's Z-Y-X roll, and theta of
eq. 5 is defined as (delta + theta) - delta, which equals the body's Euler pitch only when
phi = 0 (alpha = 0 or pi, or gamma = 0): attitudes are built from frames, never from these angles.

For a floor (gamma = 0) the azimuth only fixes where alpha is counted from: `Surface.floor()`
uses azimuth pi, so alpha is the world yaw there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.dynamics.frames import Mat3, Quat, Vec3, qfrom_rotmat, rotmat


def _wrap(a: float) -> float:
    """Angle in (-pi, pi]."""
    a = math.fmod(a + math.pi, 2.0 * math.pi)
    if a <= 0.0:
        a += 2.0 * math.pi
    return a - math.pi


def _dot(a: Vec3, b: Vec3) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a: Vec3, b: Vec3) -> Vec3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _unit(a: Vec3) -> Vec3:
    n = math.sqrt(_dot(a, a))
    return (a[0] / n, a[1] / n, a[2] / n)


def _matmul(a: Mat3, b: Mat3) -> Mat3:
    return tuple(tuple(sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3))
                 for i in range(3))  # type: ignore[return-value]


def transpose(m: Mat3) -> Mat3:
    return ((m[0][0], m[1][0], m[2][0]), (m[0][1], m[1][1], m[2][1]),
            (m[0][2], m[1][2], m[2][2]))


def mat_vec(m: Mat3, v: Vec3) -> Vec3:
    return (_dot(m[0], v), _dot(m[1], v), _dot(m[2], v))


def rot_y(a: float) -> Mat3:
    c, s = math.cos(a), math.sin(a)
    return ((c, 0.0, s), (0.0, 1.0, 0.0), (-s, 0.0, c))


def rot_z(a: float) -> Mat3:
    c, s = math.cos(a), math.sin(a)
    return ((c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, 1.0))


@dataclass(frozen=True, slots=True)
class Surface:
    """A plane: inclination gamma (rad) and the azimuth of its downhill direction (rad)."""

    gamma_rad: float
    azimuth_rad: float = 0.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.gamma_rad <= 0.5 * math.pi + 1e-12:
            raise ValueError(f"inclination {self.gamma_rad} rad outside [0, pi/2]")

    @classmethod
    def floor(cls) -> Surface:
        """Horizontal ground, alpha counted from +x_w (alpha = world yaw)."""
        return cls(0.0, math.pi)

    @classmethod
    def from_normal(cls, n_w: Vec3) -> Surface:
        """The surface with outward normal n_w (any length, n_z >= 0)."""
        nx, ny, nz = _unit(n_w)
        if nz < -1e-12:
            raise ValueError("the normal must not point down (an overhang is not a surface here)")
        h = math.hypot(nx, ny)
        az = math.atan2(ny, nx) if h > 1e-12 else math.pi
        return cls(math.atan2(h, max(nz, 0.0)), az)

    @property
    def normal_w(self) -> Vec3:
        sg, cg = math.sin(self.gamma_rad), math.cos(self.gamma_rad)
        return (sg * math.cos(self.azimuth_rad), sg * math.sin(self.azimuth_rad), cg)

    @property
    def uphill_w(self) -> Vec3:
        """u: in-plane steepest ascent (for gamma = 0, the direction azimuth + pi)."""
        sg, cg = math.sin(self.gamma_rad), math.cos(self.gamma_rad)
        return (-cg * math.cos(self.azimuth_rad), -cg * math.sin(self.azimuth_rad), sg)

    @property
    def across_w(self) -> Vec3:
        """v = n x u, horizontal, to the left of the uphill direction."""
        return (math.sin(self.azimuth_rad), -math.cos(self.azimuth_rad), 0.0)

    @property
    def uphill_yaw_rad(self) -> float:
        """psi_s = azimuth + pi: the yaw of eq. 4 is psi = psi_s + dpsi."""
        return _wrap(self.azimuth_rad + math.pi)


# ------------------------------------------------------------------------ the paper's angles
def contact_angles(gamma_rad: float, alpha_rad: float) -> tuple[float, float, float]:
    """(phi, dpsi, delta) of eqs. 2a, 2b and 3, in rad.

    phi: the axle's elevation (eq. 2a, a Z-X-Y roll); dpsi: the Z-X-Y yaw relative to the uphill
    yaw (eq. 2b, written atan2(cos g sin a, cos a) so the branch is kept for |alpha| > pi/2);
    delta: the elevation of x_r (eq. 3).
    """
    sg, cg = math.sin(gamma_rad), math.cos(gamma_rad)
    sa, ca = math.sin(alpha_rad), math.cos(alpha_rad)
    phi = math.atan2(-sg * sa, math.sqrt(ca * ca + sa * sa * cg * cg))
    dpsi = math.atan2(cg * sa, ca)
    delta = math.atan2(sg * ca, math.sqrt(sa * sa + ca * ca * cg * cg))
    return phi, dpsi, delta


def rot_r_w(surface: Surface, alpha_rad: float) -> Mat3:
    """R_w^r of eq. 4, as the paper writes it: R_z(-alpha) R_y(gamma) R_z(dpsi - psi).

    Maps world coordinates to rolling-frame ones (f_g = m R_w^r g, eq. 8). psi - dpsi is the
    uphill yaw psi_s of the surface. Equal to transpose(rot_w_r(...)) (tested).
    """
    return _matmul(_matmul(rot_z(-alpha_rad), rot_y(surface.gamma_rad)),
                   rot_z(-surface.uphill_yaw_rad))


def rot_r_b(delta_plus_theta_rad: float) -> Mat3:
    """R_b^r = R_y(delta + theta), eq. 5: body coordinates to rolling-frame ones."""
    return rot_y(delta_plus_theta_rad)


# ------------------------------------------------------------------ the frame construction
def rolling_axes(surface: Surface, alpha_rad: float) -> tuple[Vec3, Vec3, Vec3]:
    """(x_r, y_r, z_r) in world: heading, axle, normal."""
    u, v, n = surface.uphill_w, surface.across_w, surface.normal_w
    ca, sa = math.cos(alpha_rad), math.sin(alpha_rad)
    x = (ca * u[0] + sa * v[0], ca * u[1] + sa * v[1], ca * u[2] + sa * v[2])
    y = (-sa * u[0] + ca * v[0], -sa * u[1] + ca * v[1], -sa * u[2] + ca * v[2])
    return x, y, n


def rot_w_r(surface: Surface, alpha_rad: float) -> Mat3:
    """R_wr: rolling-frame coordinates to world (columns x_r, y_r, z_r)."""
    x, y, z = rolling_axes(surface, alpha_rad)
    return ((x[0], y[0], z[0]), (x[1], y[1], z[1]), (x[2], y[2], z[2]))


def delta_of(surface: Surface, alpha_rad: float) -> float:
    """delta of eq. 3 from the frame: the elevation of x_r, asin(x_r,z) = asin(sin g cos a)."""
    return math.asin(max(-1.0, min(1.0, math.sin(surface.gamma_rad) * math.cos(alpha_rad))))


def attitude_on_surface(surface: Surface, alpha_rad: float, beta_rad: float) -> Quat:
    """q_wb = R_wr R_y(beta), beta = delta + theta (eq. 5): the axle y_b stays in the plane
    ("roll 0" relative to the rolling frame), the thrust axis z_b = sin b x_r + cos b z_r (eq. 6).
    """
    return qfrom_rotmat(_matmul(rot_w_r(surface, alpha_rad), rot_y(beta_rad)))


def in_plane_angle(surface: Surface, d_w: Vec3) -> float | None:
    """Angle about n from u of the in-plane part of d_w (None when d_w is along n)."""
    a, b = _dot(d_w, surface.uphill_w), _dot(d_w, surface.across_w)
    if math.hypot(a, b) < 1e-12:
        return None
    return math.atan2(b, a)


@dataclass(frozen=True, slots=True)
class SurfacePose:
    """A measured attitude seen from the surface."""

    alpha_rad: float  # heading about n
    beta_rad: float  # delta + theta: angle about the axle from n to z_b
    theta_rad: float  # beta - delta
    axle_tilt_rad: float  # elevation of y_b out of the plane: 0 when both wheels touch


def pose_on_surface(surface: Surface, q_wb: Quat) -> SurfacePose:
    """The inverse of `attitude_on_surface`: alpha and theta of a measured attitude.

    The axle y_b is projected onto the plane (exact when the wheels touch; the part out of the
    plane is reported as `axle_tilt_rad`). If y_b is along n (the vehicle on its side), alpha is
    taken from the projection of x_b instead.
    """
    m = rotmat(q_wb)
    xb = (m[0][0], m[1][0], m[2][0])
    yb = (m[0][1], m[1][1], m[2][1])
    zb = (m[0][2], m[1][2], m[2][2])
    n, u, v = surface.normal_w, surface.uphill_w, surface.across_w
    yn = _dot(yb, n)
    tilt = math.asin(max(-1.0, min(1.0, yn)))
    yp = (yb[0] - yn * n[0], yb[1] - yn * n[1], yb[2] - yn * n[2])
    if math.sqrt(_dot(yp, yp)) > 1e-9:
        xr = _cross(_unit(yp), n)
    else:
        xn = _dot(xb, n)
        xr = _unit((xb[0] - xn * n[0], xb[1] - xn * n[1], xb[2] - xn * n[2]))
    alpha = math.atan2(_dot(xr, v), _dot(xr, u))
    beta = math.atan2(_dot(zb, xr), _dot(zb, n))
    return SurfacePose(alpha, beta, _wrap(beta - delta_of(surface, alpha)), tilt)
