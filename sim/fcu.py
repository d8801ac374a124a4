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

from companion.dynamics.frames import Quat, yaw_of
from sim.profile import FcuProfile

# Quad-X mixer rows (roll, pitch, yaw) per motor: the same geometry as sim/vehicle.py, each
# torque command in [-1, 1] moves a motor by at most 0.5 (PX4's normalised allocation).
_MIX = ((-0.5, -0.5, 0.5), (0.5, 0.5, 0.5), (0.5, -0.5, -0.5), (-0.5, 0.5, -0.5))


# PX4's large-error reduction of the rate integrator: full rate below, none beyond 400 deg/s
_I_ERR_SCALE = math.radians(400.0)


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
        """PX4's AttitudeControl::update. The quaternion products are written out on local
        floats (this runs at 400 Hz): qr * q, conj(qd_red) * qd, qd_red * q_yaw, conj(q) * qd,
        each term as `qmul` computes it (a conjugate's negation folded into the sign)."""
        qw, qx, qy, qz = q
        dw, dx, dy, dz = qd
        # thrust axes: the third columns of R(q) and R(qd)
        ex = 2.0 * (qx * qz + qw * qy)
        ey = 2.0 * (qy * qz - qw * qx)
        ez = 1.0 - 2.0 * (qx * qx + qy * qy)
        fx = 2.0 * (dx * dz + dw * dy)
        fy = 2.0 * (dy * dz - dw * dx)
        fz = 1.0 - 2.0 * (dx * dx + dy * dy)
        # shortest rotation taking the current thrust axis to the desired one (reduced attitude)
        cx = ey * fz - ez * fy
        cy = ez * fx - ex * fz
        cz = ex * fy - ey * fx
        dot = ex * fx + ey * fy + ez * fz
        if dot > -0.99999:
            rw = 1.0 + dot
            n = math.sqrt(rw * rw + cx * cx + cy * cy + cz * cz)
            rw, rx, ry, rz = rw / n, cx / n, cy / n, cz / n
        else:
            rw, rx, ry, rz = 0.0, 1.0, 0.0, 0.0
        # qd_red = qr * q
        aw = rw * qw - rx * qx - ry * qy - rz * qz
        ax = rw * qx + rx * qw + ry * qz - rz * qy
        ay = rw * qy - rx * qz + ry * qw + rz * qx
        az = rw * qz + rx * qy - ry * qx + rz * qw
        # blend in the yaw with MC_YAW_WEIGHT: qm = conj(qd_red) * qd, its w and z
        mw = aw * dw + ax * dx + ay * dy + az * dz
        mz = aw * dz - ax * dy + ay * dx - az * dw
        if mw < 0.0:
            mw, mz = -mw, -mz
        w = mw if mw < 1.0 else 1.0  # min(1.0, mw) and max(-1.0, min(1.0, mz)), uncalled
        zq = mz if mz < 1.0 else 1.0
        zq = zq if zq > -1.0 else -1.0
        yw = self.p.yaw_weight
        c, s = math.cos(yw * math.acos(w)), math.sin(yw * math.asin(zq))
        # qd = qd_red * (c, 0, 0, s)
        nw = aw * c - az * s
        nx = ax * c + ay * s
        ny = -ax * s + ay * c
        nz = aw * s + az * c
        # qe = conj(q) * qd
        ew = qw * nw + qx * nx + qy * ny + qz * nz
        e1 = qw * nx - qx * nw - qy * nz + qz * ny
        e2 = qw * ny + qx * nz - qy * nw - qz * nx
        e3 = qw * nz - qx * ny + qy * nx - qz * nw
        sg = 2.0 if ew >= 0.0 else -2.0
        kp = self.att_p
        l0, l1, l2 = self.rate_max
        r0 = sg * e1 * kp[0]
        r1 = sg * e2 * kp[1]
        r2 = sg * e3 * kp[2]
        if yw > 1e-4:
            r2 /= yw  # PX4 compensates the yaw weight in the gain
        return (-l0 if r0 < -l0 else (l0 if r0 > l0 else r0),
                -l1 if r1 < -l1 else (l1 if r1 > l1 else r1),
                -l2 if r2 < -l2 else (l2 if r2 > l2 else r2))

    # ------------------------------------------------------------------ rate (PID) + mixer
    def _rate(self, rate_sp, gyro, thrust: float) -> list[float]:
        dt = self.dt
        torque = [0.0, 0.0, 0.0]
        lim = self.p.rate_int_lim
        a = self.dlpf_alpha
        lpf, prev, dterm, integ = self.gyro_lpf, self.rate_prev, self.dterm, self.integ
        kp, ki, kd, sat = self.rate_p, self.rate_i, self.rate_d, self.saturated
        f = lpf[0]  # the three axes' filters share their coefficients (same rate and cutoff)
        b0, b1, b2, a1, a2 = f.b0, f.b1, f.b2, f.a1, f.a2
        for i in (0, 1, 2):
            f = lpf[i]  # Biquad.apply, inlined
            d1, d2 = f.d1, f.d2
            d0 = gyro[i] - a1 * d1 - a2 * d2
            rate = b0 * d0 + b1 * d1 + b2 * d2
            f.d2, f.d1 = d1, d0
            accel = (rate - prev[i]) / dt
            prev[i] = rate
            dt_i = dterm[i]
            dt_i += a * (accel - dt_i)
            dterm[i] = dt_i
            err = rate_sp[i] - rate
            it = integ[i]
            torque[i] = kp[i] * err + it - kd[i] * dt_i
            if not sat[i]:
                r = err / _I_ERR_SCALE
                r = 1.0 - r * r
                if not r > 0.0:  # max(0.0, r), as max evaluates it
                    r = 0.0
                it = it + r * ki[i] * err * dt
                integ[i] = -lim if it < -lim else (lim if it > lim else it)
        return self._mix(torque, thrust)

    def _mix(self, torque: list[float], thrust: float) -> list[float]:
        r, p, y = torque
        r = -1.0 if r < -1.0 else (1.0 if r > 1.0 else r)
        p = -1.0 if p < -1.0 else (1.0 if p > 1.0 else p)
        y = -1.0 if y < -1.0 else (1.0 if y > 1.0 else y)
        # roll/pitch part of each motor (rows of _MIX, unrolled: this runs at 400 Hz)
        a, b = 0.5 * (r + p), 0.5 * (r - p)
        na, nb = -a, -b
        rp = (na, a, b, nb)
        # max(rp), min(rp) as the builtins take them (the first of equals), without the calls
        hi = lo = na
        if a > hi:
            hi = a
        if a < lo:
            lo = a
        if b > hi:
            hi = b
        if b < lo:
            lo = b
        if nb > hi:
            hi = nb
        if nb < lo:
            lo = nb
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
        m = u0  # min(u0, u1, u2, u3, 1 - u0, ..., 1 - u3), the builtin's way
        for x in (u1, u2, u3, 1.0 - u0, 1.0 - u1, 1.0 - u2, 1.0 - u3):
            if x < m:
                m = x
        room = 2.0 * m
        sat_y = abs(y) > room
        if sat_y:
            y = room if y > 0.0 else -room
        hy = 0.5 * y
        self.saturated = [sat_rp, sat_rp, sat_y]
        u = [u0 + hy, u1 + hy, u2 - hy, u3 - hy]
        self.u = u
        return u
