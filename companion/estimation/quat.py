"""Quaternion and rotation helpers, w first, Hamilton convention, q_wb maps body to world.

Scalar float math on tuples on purpose: the EKF calls these a few times per IMU sample, and for
4-vectors plain Python is several times cheaper than building numpy arrays. Any sequence of
floats (tuple, list, ndarray) is accepted; tuples come back.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

Quat = tuple[float, float, float, float]
Vec3 = tuple[float, float, float]

IDENTITY: Quat = (1.0, 0.0, 0.0, 0.0)

# Below this angle Exp/Log use their Taylor series: sin(x)/x loses digits near 0.
_SMALL = 1e-8


def mul(a: Sequence[float], b: Sequence[float]) -> Quat:
    """Hamilton product a ⊗ b (apply b first, then a)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def conj(q: Sequence[float]) -> Quat:
    return (q[0], -q[1], -q[2], -q[3])


def norm(q: Sequence[float]) -> float:
    return math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])


def normalize(q: Sequence[float]) -> Quat:
    n = norm(q)
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def canonical(q: Sequence[float]) -> Quat:
    """The representative with w >= 0 (q and -q are the same rotation); at w = 0 the first
    non-zero of x, y, z is made positive so the choice is still unique."""
    w, x, y, z = q
    if w < 0.0 or (w == 0.0 and (x < 0.0 or (x == 0.0 and (y < 0.0 or (y == 0.0 and z < 0.0))))):
        return (-q[0], -q[1], -q[2], -q[3])
    return (q[0], q[1], q[2], q[3])


def exp(r: Sequence[float]) -> Quat:
    """Unit quaternion of the rotation vector r (axis * angle, rad)."""
    x, y, z = r
    th2 = x * x + y * y + z * z
    if th2 < _SMALL * _SMALL:
        # second-order series keeps |q| = 1 to rounding for tiny angles
        return normalize((1.0 - th2 / 8.0, 0.5 * x, 0.5 * y, 0.5 * z))
    th = math.sqrt(th2)
    s = math.sin(0.5 * th) / th
    return (math.cos(0.5 * th), s * x, s * y, s * z)


def log(q: Sequence[float]) -> Vec3:
    """Rotation vector of q, the shortest one: q and -q give the same answer, |r| <= pi."""
    w, x, y, z = q
    if w < 0.0:  # antipodal: pick the hemisphere with the short rotation
        w, x, y, z = -w, -x, -y, -z
    vn = math.sqrt(x * x + y * y + z * z)
    # series limit of 2 atan2(vn, w) / vn at vn -> 0
    k = 2.0 / w if vn < _SMALL else 2.0 * math.atan2(vn, w) / vn
    return (k * x, k * y, k * z)


def to_rotmat(q: Sequence[float]) -> tuple[float, ...]:
    """Row-major 3x3 rotation matrix R (v_w = R v_b) of a unit quaternion, as a 9-tuple."""
    w, x, y, z = q
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    return (1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy),
            2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx),
            2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy))


def from_rotmat(m: Sequence[Sequence[float]]) -> Quat:
    """Unit quaternion (w >= 0) of a 3x3 rotation matrix (Shepperd's method: stable everywhere)."""
    m00, m01, m02 = m[0][0], m[0][1], m[0][2]
    m10, m11, m12 = m[1][0], m[1][1], m[1][2]
    m20, m21, m22 = m[2][0], m[2][1], m[2][2]
    tr = m00 + m11 + m22
    if tr > 0.0:
        s = 2.0 * math.sqrt(1.0 + tr)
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
    return canonical(normalize(q))


def rotate(q: Sequence[float], v: Sequence[float]) -> Vec3:
    """q ⊗ v ⊗ q*: a body vector expressed in world for q = q_wb."""
    r = to_rotmat(q)
    x, y, z = v
    return (r[0] * x + r[1] * y + r[2] * z,
            r[3] * x + r[4] * y + r[5] * z,
            r[6] * x + r[7] * y + r[8] * z)


def angle_between(a: Sequence[float], b: Sequence[float]) -> float:
    """Rotation angle (rad, in [0, pi]) taking a to b; antipodal-safe."""
    d = abs(a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3])
    return 2.0 * math.acos(min(1.0, d / (norm(a) * norm(b))))


def from_euler_zyx(yaw: float, pitch: float, roll: float) -> Quat:
    """q = Rz(yaw) Ry(pitch) Rx(roll), angles in rad."""
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    return (cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy)
