"""Rotations on plain floats: quaternions (w, x, y, z), rotation matrices as 3x3 tuples.

Written on scalars on purpose: for 3-vectors and 4-vectors, CPython float arithmetic is several
times faster than numpy calls, and these run in the simulator's 1 kHz loop and in every tick.
`q_ab` rotates vectors from frame b into frame a: v_a = q_ab * v_b * q_ab^-1.
"""

from __future__ import annotations

import math

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]

Q_IDENTITY: Quat = (1.0, 0.0, 0.0, 0.0)


def qmul(a: Quat, b: Quat) -> Quat:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def qconj(q: Quat) -> Quat:
    return (q[0], -q[1], -q[2], -q[3])


def qnorm(q: Quat) -> float:
    w, x, y, z = q
    return math.sqrt(w * w + x * x + y * y + z * z)


def qnormalize(q: Quat) -> Quat:
    w, x, y, z = q
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return (w / n, x / n, y / n, z / n)


def qcanonical(q: Quat) -> Quat:
    """The representative with w >= 0 (q and -q are the same rotation); at w = 0 the first
    non-zero of x, y, z is made positive so the choice is still unique."""
    w, x, y, z = q
    if w < 0.0 or (w == 0.0 and (x < 0.0 or (x == 0.0 and (y < 0.0 or (y == 0.0 and z < 0.0))))):
        return (-w, -x, -y, -z)
    return (w, x, y, z)


def qrotate(q: Quat, v: Vec3) -> Vec3:
    """Rotate v by q (v_a = R_ab v_b for q = q_ab)."""
    w, x, y, z = q
    vx, vy, vz = v
    # t = 2 * cross(q.xyz, v); v' = v + w t + cross(q.xyz, t)
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (vx + w * tx + y * tz - z * ty,
            vy + w * ty + z * tx - x * tz,
            vz + w * tz + x * ty - y * tx)


def qrotate_inv(q: Quat, v: Vec3) -> Vec3:
    return qrotate((q[0], -q[1], -q[2], -q[3]), v)


def qexp(rx: float, ry: float, rz: float) -> Quat:
    """Quaternion of the rotation vector (axis * angle)."""
    a = math.sqrt(rx * rx + ry * ry + rz * rz)
    if a < 1e-12:
        return qnormalize((1.0, 0.5 * rx, 0.5 * ry, 0.5 * rz))
    s = math.sin(0.5 * a) / a
    return (math.cos(0.5 * a), rx * s, ry * s, rz * s)


def qmul_exp(q: Quat, rx: float, ry: float, rz: float) -> Quat:
    """qnormalize(qmul(q, qexp(rx, ry, rz))) in one call, the same arithmetic (the EKF's
    attitude step, several times a tick)."""
    qw, qx, qy, qz = q
    ew, ex, ey, ez = qexp(rx, ry, rz)
    rw = qw * ew - qx * ex - qy * ey - qz * ez
    rx_ = qw * ex + qx * ew + qy * ez - qz * ey
    ry_ = qw * ey - qx * ez + qy * ew + qz * ex
    rz_ = qw * ez + qx * ey - qy * ex + qz * ew
    n = math.sqrt(rw * rw + rx_ * rx_ + ry_ * ry_ + rz_ * rz_)
    return (rw / n, rx_ / n, ry_ / n, rz_ / n)


def qlog(q: Quat) -> Vec3:
    """Rotation vector of q, the short way round (|angle| <= pi)."""
    w, x, y, z = qcanonical(q)
    n = math.sqrt(x * x + y * y + z * z)
    if n < 1e-12:
        return (2.0 * x, 2.0 * y, 2.0 * z)
    k = 2.0 * math.atan2(n, w) / n
    return (x * k, y * k, z * k)


def qangle(a: Quat, b: Quat) -> float:
    """Angle of the rotation between a and b, in [0, pi]; antipodal-safe, any norms."""
    d = abs(a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3])
    return 2.0 * math.acos(min(1.0, d / (qnorm(a) * qnorm(b))))


def qfrom_euler_zyx(yaw: float, pitch: float, roll: float) -> Quat:
    """q = Rz(yaw) Ry(pitch) Rx(roll), angles in rad."""
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    return (cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy)


def qfrom_rotmat(m: Mat3) -> Quat:
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = m
    tr = m00 + m11 + m22
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = (0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s)
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        q = ((m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s)
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        q = ((m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        q = ((m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s)
    return qcanonical(qnormalize(q))


def rotmat(q: Quat) -> Mat3:
    w, x, y, z = q
    return ((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
            (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
            (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))


def yaw_of(q: Quat) -> float:
    """Heading of the body x axis projected on the horizontal plane (rad)."""
    w, x, y, z = q
    return math.atan2(2 * (x * y + w * z), 1 - 2 * (y * y + z * z))


def attitude_from_thrust_axis(z_w: Vec3, yaw: float) -> Quat:
    """The attitude whose body z points along z_w and whose heading is `yaw`.

    Built from frames, not Euler angles: x_b is the yaw direction projected onto the plane normal
    to z_b (as PX4's `bodyzToAttitude`), so there is no roll/pitch ordering to get wrong.
    """
    zx, zy, zz = z_w
    n = math.sqrt(zx * zx + zy * zy + zz * zz)
    zx, zy, zz = zx / n, zy / n, zz / n
    # x_b = y_c x z_b with y_c the horizontal left of the heading: x_b stays in the vertical
    # plane of the heading, so the yaw of the result is exactly `yaw`
    ycx, ycy = -math.sin(yaw), math.cos(yaw)
    xx, xy, xz = ycy * zz, -ycx * zz, ycx * zy - ycy * zx
    m = math.sqrt(xx * xx + xy * xy + xz * xz)
    if m < 1e-9:  # thrust axis horizontal and across the heading: pick any x
        xx, xy, xz, m = 0.0, 0.0, 1.0, 1.0
    xx, xy, xz = xx / m, xy / m, xz / m
    yx, yy, yz = zy * xz - zz * xy, zz * xx - zx * xz, zx * xy - zy * xx
    return qfrom_rotmat(((xx, yx, zx), (xy, yy, zy), (xz, yz, zz)))
