"""ENU/FLU (ours) <-> NED/FRD (PX4's) conversions of vectors and quaternions. Pure functions.

Both frame maps are half turns, hence their own inverse: ENU <-> NED swaps x and y and negates z
(pi about the axis (1, 1, 0)/sqrt 2), FLU <-> FRD negates y and z (pi about x). So each
function below converts in both directions, and the named aliases only document the intent at
the call site.

Quaternions are w first and rotate body vectors into the world: q_wb. Converting q_enu_flu to
q_ned_frd = q_ned_enu * q_enu_flu * q_flu_frd with q_ned_enu = (0, s, s, 0), q_flu_frd =
(0, 1, 0, 0), s = sqrt(1/2), which multiplies out to s * (w + z, x + y, x - y, w - z). The sign
of a quaternion is free (q and -q are the same rotation): the result is returned with its first
non-zero component positive, so that golden bytes and comparisons do not depend on the input's
sign.
"""

from __future__ import annotations

import math

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

_S = math.sqrt(0.5)


def enu_ned(v: Vec3) -> Vec3:
    """World vector ENU <-> NED (either way)."""
    return (v[1], v[0], -v[2])


def flu_frd(v: Vec3) -> Vec3:
    """Body vector FLU <-> FRD (either way)."""
    return (v[0], -v[1], -v[2])


def _canonical(r: Quat) -> Quat:
    """The sign with the first non-zero component positive: w > 0 in general, and a unique
    choice for half turns too (w = 0), where "w >= 0" would keep both q and -q."""
    for c in r:
        if c != 0.0:
            return r if c > 0.0 else (-r[0], -r[1], -r[2], -r[3])
    return r


def q_enu_flu_ned_frd(q: Quat) -> Quat:
    """Attitude FLU->ENU <-> FRD->NED (either way), canonical sign."""
    w, x, y, z = q
    return _canonical((_S * (w + z), _S * (x + y), _S * (x - y), _S * (w - z)))


def q_enu_flu_frd_frd(q: Quat) -> Quat:
    """Attitude FLU->ENU <-> FRD->local FRD (x kept, y and z flipped in both frames),
    canonical sign.

    The local FRD frame of MAVLink's LOCAL_FRD is our world with y and z negated: conjugating
    by the half turn about x negates the y and z parts of the quaternion.
    """
    w, x, y, z = q
    return _canonical((w, x, -y, -z))


def frd_local(v: Vec3) -> Vec3:
    """World vector ENU <-> local FRD (LOCAL_FRD: x kept, y and z negated)."""
    return (v[0], -v[1], -v[2])


# named directions, for readable call sites
ned_from_enu = enu_ned
enu_from_ned = enu_ned
frd_from_flu = flu_frd
flu_from_frd = flu_frd
q_ned_frd_from_enu_flu = q_enu_flu_ned_frd
q_enu_flu_from_ned_frd = q_enu_flu_ned_frd
