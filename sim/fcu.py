"""An emulation of PX4's multicopter attitude and rate loops and mixer, as the companion meets
them: it takes an attitude quaternion + normalised collective thrust (SET_ATTITUDE_TARGET, type
mask 7) and drives the four motors.

Modelled after PX4's `AttitudeControl::update` (reduced attitude first, yaw blended in with
MC_YAW_WEIGHT, P on the quaternion error, rate limits), `RateControl::update` (P on the error,
I with the large-error reduction and clamp, D on the filtered angular acceleration), the 40 Hz
2nd-order gyro filter and the 20 Hz D-term filter, and a mixer that keeps roll/pitch authority
over yaw and thrust when it saturates. Frames are FLU/ENU here (the companion's); the real PX4
works in FRD/NED, which changes no algebra. The offboard-loss failsafe (COM_OF_LOSS_T) levels the
vehicle and descends.
"""

from __future__ import annotations

import math

from companion.dynamics.frames import Quat, qconj, qmul, qnormalize, yaw_of
from sim.profile import FcuProfile

# Quad-X mixer rows (roll, pitch, yaw) per motor: the same geometry as sim/vehicle.py, each
# torque command in [-1, 1] moves a motor by at most 0.5 (PX4's normalised allocation).
_MIX = ((-0.5, -0.5, 0.5), (0.5, 0.5, 0.5), (0.5, -0.5, -0.5), (-0.5, 0.5, -0.5))


def _z_axis(q: Quat) -> tuple[float, float, float]:
    """Body z axis in world: the third column of R(q)."""
    w, x, y, z = q
    return (2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y))


class Biquad:
    """2nd-order Butterworth low-pass (PX4's LowPassFilter2p)."""

    __slots__ = ("b0", "b1", "b2", "a1", "a2", "d1", "d2")

    def __init__(self, fs: float, fc: float):
        k = math.tan(math.pi * fc / fs)
        q = math.sqrt(2.0)
        c = 1.0 + q * k + k * k
        self.b0 = k * k / c
        self.b1 = 2.0 * self.b0
        self.b2 = self.b0
        self.a1 = 2.0 * (k * k - 1.0) / c
        self.a2 = (1.0 - q * k + k * k) / c
        self.d1 = self.d2 = 0.0

    def apply(self, x: float) -> float:
        d0 = x - self.a1 * self.d1 - self.a2 * self.d2
        y = self.b0 * d0 + self.b1 * self.d1 + self.b2 * self.d2
        self.d2 = self.d1
        self.d1 = d0
        return y


class Fcu:
    def __init__(self, prof: FcuProfile, hover_thrust: float):
        self.p = prof
        self.dt = 1.0 / prof.loop_hz
        self.att_p = prof.att_p
        self.rate_p, self.rate_i, self.rate_d = prof.rate_p, prof.rate_i, prof.rate_d
        self.rate_max = tuple(math.radians(r) for r in prof.rate_max_dps)
        self.gyro_lpf = [Biquad(prof.loop_hz, prof.gyro_cutoff_hz) for _ in range(3)]
        a = 2 * math.pi * prof.dgyro_cutoff_hz * self.dt
        self.dlpf_alpha = a / (1.0 + a)
        self.dterm = [0.0, 0.0, 0.0]
        self.rate_prev = [0.0, 0.0, 0.0]
        self.integ = [0.0, 0.0, 0.0]
        self.saturated = [False, False, False]
        # the vehicle starts hovering under PX4's own control, level; offboard takes over
        self.q_sp: Quat = (1.0, 0.0, 0.0, 0.0)
        self.thrust_sp = hover_thrust
        self.hover_thrust_param = hover_thrust  # MPC_THR_HOVER, used by the failsafe descent
        self.last_setpoint_s = 0.0
        self.failsafe = False
        self.u = [hover_thrust] * 4

    def set_setpoint(self, q_wb: Quat, thrust: float, t_s: float) -> None:
        self.q_sp = q_wb
        self.thrust_sp = thrust
        self.last_setpoint_s = t_s
        self.failsafe = False

    def update(self, t_s: float, q: Quat, gyro: tuple[float, float, float]) -> list[float]:
        """One rate-loop cycle: attitude estimate q (body->world) and raw gyro -> motor commands."""
        if t_s - self.last_setpoint_s > self.p.offboard_loss_s:
            if not self.failsafe:
                self.failsafe = True
            yaw = yaw_of(q)
            self.q_sp = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
            self.thrust_sp = 0.9 * self.hover_thrust_param  # descend (land failsafe)
        rate_sp = self._attitude(q, self.q_sp)
        return self._rate(rate_sp, gyro, self.thrust_sp)

    # ------------------------------------------------------------------ attitude (P)
    def _attitude(self, q: Quat, qd: Quat) -> tuple[float, float, float]:
        e_z = _z_axis(q)
        e_z_d = _z_axis(qd)
        # shortest rotation taking the current thrust axis to the desired one (reduced attitude)
        cx = e_z[1] * e_z_d[2] - e_z[2] * e_z_d[1]
        cy = e_z[2] * e_z_d[0] - e_z[0] * e_z_d[2]
        cz = e_z[0] * e_z_d[1] - e_z[1] * e_z_d[0]
        dot = e_z[0] * e_z_d[0] + e_z[1] * e_z_d[1] + e_z[2] * e_z_d[2]
        qr = qnormalize((1.0 + dot, cx, cy, cz)) if dot > -0.99999 else (0.0, 1.0, 0.0, 0.0)
        qd_red = qmul(qr, q)
        # blend in the yaw with MC_YAW_WEIGHT
        qm = qmul(qconj(qd_red), qd)
        if qm[0] < 0.0:
            qm = (-qm[0], -qm[1], -qm[2], -qm[3])
        w = min(1.0, qm[0])
        zq = max(-1.0, min(1.0, qm[3]))
        yw = self.p.yaw_weight
        qd = qmul(qd_red, (math.cos(yw * math.acos(w)), 0.0, 0.0, math.sin(yw * math.asin(zq))))
        qe = qmul(qconj(q), qd)
        s = 2.0 if qe[0] >= 0.0 else -2.0
        kp = self.att_p
        lim = self.rate_max
        r0 = s * qe[1] * kp[0]
        r1 = s * qe[2] * kp[1]
        r2 = s * qe[3] * kp[2]
        if yw > 1e-4:
            r2 /= yw  # PX4 compensates the yaw weight in the gain
        return (max(-lim[0], min(lim[0], r0)), max(-lim[1], min(lim[1], r1)),
                max(-lim[2], min(lim[2], r2)))

    # ------------------------------------------------------------------ rate (PID) + mixer
    def _rate(self, rate_sp, gyro, thrust: float) -> list[float]:
        dt = self.dt
        torque = [0.0, 0.0, 0.0]
        lim = self.p.rate_int_lim
        a = self.dlpf_alpha
        for i in range(3):
            rate = self.gyro_lpf[i].apply(gyro[i])
            accel = (rate - self.rate_prev[i]) / dt
            self.rate_prev[i] = rate
            self.dterm[i] += a * (accel - self.dterm[i])
            err = rate_sp[i] - rate
            torque[i] = self.rate_p[i] * err + self.integ[i] - self.rate_d[i] * self.dterm[i]
            if not self.saturated[i]:
                f = err / math.radians(400.0)
                f = max(0.0, 1.0 - f * f)
                it = self.integ[i] + f * self.rate_i[i] * err * dt
                self.integ[i] = -lim if it < -lim else (lim if it > lim else it)
        return self._mix(torque, thrust)

    def _mix(self, torque: list[float], thrust: float) -> list[float]:
        r, p, y = torque
        r = -1.0 if r < -1.0 else (1.0 if r > 1.0 else r)
        p = -1.0 if p < -1.0 else (1.0 if p > 1.0 else p)
        y = -1.0 if y < -1.0 else (1.0 if y > 1.0 else y)
        # roll/pitch part of each motor (rows of _MIX, unrolled: this runs at 400 Hz)
        a, b = 0.5 * (r + p), 0.5 * (r - p)
        rp = (-a, a, b, -b)
        hi, lo = max(rp), min(rp)
        spread = hi - lo
        sat_rp = spread > 1.0
        if sat_rp:  # not even roll/pitch fit: scale them down
            k = 1.0 / spread
            rp = (rp[0] * k, rp[1] * k, rp[2] * k, rp[3] * k)
            hi, lo = hi * k, lo * k
        # shift the collective so roll/pitch fit in [0, 1]
        if hi + thrust > 1.0:
            thrust = 1.0 - hi
        elif lo + thrust < 0.0:
            thrust = -lo
        u0, u1, u2, u3 = thrust + rp[0], thrust + rp[1], thrust + rp[2], thrust + rp[3]
        # yaw only with the headroom that is left
        room = 2.0 * min(u0, u1, u2, u3, 1.0 - u0, 1.0 - u1, 1.0 - u2, 1.0 - u3)
        sat_y = abs(y) > room
        if sat_y:
            y = room if y > 0.0 else -room
        hy = 0.5 * y
        self.saturated = [sat_rp, sat_rp, sat_y]
        u = [u0 + hy, u1 + hy, u2 - hy, u3 - hy]
        self.u = u
        return u
