"""The core's entrance check: an input with a non-finite or physically absurd value is refused
before any estimator or controller sees it (a NaN fused once poisons the EKF's covariance for
good; an absurd accelerometer reading integrated once throws the velocity off by metres per
second). Pure: `problem(msg)` says what is wrong with a message, or None.

The limits are the sensors' own ranges (a reading beyond them is not a measurement) and the
room's size, not flight-envelope limits: a hard manoeuvre must never be refused here.
The adapters run the same check in their parsers, so a live source's garbage is counted where
it arrives; the core checks again because the simulator, the replay and the ground link feed
it directly.
"""

from __future__ import annotations

import math

from companion.msgs import (
    AttitudeSample,
    FcuStatus,
    ImuSample,
    InputMsg,
    MissionCommand,
    MocapPose,
    ModeRequest,
    ServoState,
)

GYRO_MAX_RADPS = 35.0  # 2000 deg/s: the full scale of a flight controller's gyro
ACCEL_MAX_MPS2 = 16 * 9.80665  # 16 g: the accelerometer's full scale
POSITION_MAX_M = 100.0  # far outside any mocap volume
QUAT_NORM_TOL = 0.01  # a unit quaternion, give or take the wire's rounding
JOINT_MAX_RAD = 2 * math.pi  # a servo reports within one turn of its zero
JOINT_RATE_MAX_RADPS = 50.0  # several times any hobby servo's no-load speed
BATTERY_MAX_V = 60.0


def finite(v) -> bool:
    """Every value finite (inputs here, outputs in guard.py)."""
    # every input of every tick passes here: the sum first (x - x is 0.0 for a finite sum and
    # NaN if any value is NaN or infinite), one by one only when it is not finite (or overflows)
    s = sum(v)
    return s - s == 0.0 or all(math.isfinite(x) for x in v)


def _vec(name: str, v, limit: float, unit: str) -> str | None:
    if len(v) != 3 or not finite(v):
        return f"{name} {list(v)} is not three finite numbers"
    x, y, z = v
    if abs(x) > limit or abs(y) > limit or abs(z) > limit:
        return f"{name} {list(v)} is beyond the {limit:.4g} {unit} a sensor can report"
    return None


def _quat(name: str, q) -> str | None:
    if len(q) != 4 or not finite(q):
        return f"{name} {list(q)} is not four finite numbers"
    w, x, y, z = q
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if abs(n - 1.0) > QUAT_NORM_TOL:
        return f"{name} has norm {n:.4g}, not a rotation"
    return None


_G, _A, _P, _J, _JD = (GYRO_MAX_RADPS, ACCEL_MAX_MPS2, POSITION_MAX_M, JOINT_MAX_RAD,
                       JOINT_RATE_MAX_RADPS)
# squared norms surely within QUAT_NORM_TOL of 1 (a hair inside, so rounding cannot disagree)
_N2_LO, _N2_HI = (1.0 - QUAT_NORM_TOL) ** 2 + 1e-9, (1.0 + QUAT_NORM_TOL) ** 2 - 1e-9


def plausible(msg: InputMsg) -> bool:
    """The common case fast (every tick sees a few IMU samples, poses, attitudes and servo
    readings): True if `msg` is surely fine; False means ask `problem` (a NaN fails every
    comparison, so lands there)."""
    t = type(msg)
    if msg.header.stamp_ns < 0 or msg.header.recv_ns < 0:
        return False
    if t is ImuSample:
        gx, gy, gz = msg.gyro_b
        ax, ay, az = msg.accel_b
        return (-_G <= gx <= _G and -_G <= gy <= _G and -_G <= gz <= _G and -_A <= ax <= _A
                and -_A <= ay <= _A and -_A <= az <= _A)
    if t is MocapPose and msg.valid:
        x, y, z = msg.p_w
        w, qx, qy, qz = msg.q_wb
        n2 = w * w + qx * qx + qy * qy + qz * qz
        return -_P <= x <= _P and -_P <= y <= _P and -_P <= z <= _P and _N2_LO < n2 < _N2_HI
    if t is AttitudeSample:
        q, om = msg.q_wb, msg.omega_b
        if len(q) != 4 or len(om) != 3:
            return False
        w, qx, qy, qz = q
        gx, gy, gz = om
        n2 = w * w + qx * qx + qy * qy + qz * qz
        return _N2_LO < n2 < _N2_HI and -_G <= gx <= _G and -_G <= gy <= _G and -_G <= gz <= _G
    if t is ServoState:
        q, qd = msg.q, msg.qd
        n = len(q)
        if len(qd) != n or len(msg.fresh) != n:
            return False
        for x in q:
            if not -_J <= x <= _J:
                return False
        for x in qd:  # noqa: SIM110 -- loops, not all(): no generator per reading
            if not -_JD <= x <= _JD:
                return False
        return True
    return False


def problem(msg: InputMsg) -> str | None:
    """What makes `msg` unusable, or None if the core may use it."""
    h = msg.header
    if h.stamp_ns < 0 or h.recv_ns < 0:
        return f"negative time stamp ({h.stamp_ns}, {h.recv_ns})"
    if isinstance(msg, ImuSample):
        return (_vec("gyro_b", msg.gyro_b, GYRO_MAX_RADPS, "rad/s")
                or _vec("accel_b", msg.accel_b, ACCEL_MAX_MPS2, "m/s^2"))
    if isinstance(msg, MocapPose):
        if not msg.valid:  # the mocap system's own flag: the EKF counts it, not a fault here
            return None
        return _vec("p_w", msg.p_w, POSITION_MAX_M, "m") or _quat("q_wb", msg.q_wb)
    if isinstance(msg, AttitudeSample):
        return _quat("q_wb", msg.q_wb) or _vec("omega_b", msg.omega_b, GYRO_MAX_RADPS, "rad/s")
    if isinstance(msg, ServoState):
        n = len(msg.q)
        if len(msg.qd) != n or len(msg.fresh) != n:
            return f"{n} angles, {len(msg.qd)} rates, {len(msg.fresh)} fresh flags"
        if not (finite(msg.q) and finite(msg.qd)):
            return f"non-finite joint reading q={list(msg.q)} qd={list(msg.qd)}"
        if any(abs(q) > JOINT_MAX_RAD for q in msg.q) or any(
                abs(qd) > JOINT_RATE_MAX_RADPS for qd in msg.qd):
            return f"joint reading beyond a servo's range q={list(msg.q)} qd={list(msg.qd)}"
        return None
    if isinstance(msg, FcuStatus):
        v = msg.battery_v
        if v is not None and not (math.isfinite(v) and 0.0 <= v <= BATTERY_MAX_V):
            return f"battery_v {v} is not a battery voltage"
        return None
    if isinstance(msg, ModeRequest | MissionCommand):
        return None  # parsed and checked where they are taken
    return f"unknown input type {type(msg).__name__}"
