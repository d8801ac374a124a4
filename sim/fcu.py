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

from companion.dynamics.frames import Quat, qconj, qmul, qnormalize, qrotate, yaw_of
from sim.profile import FcuProfile

# Quad-X mixer rows (roll, pitch, yaw) per motor: the same geometry as sim/vehicle.py, each
# torque command in [-1, 1] moves a motor by at most 0.5 (PX4's normalised allocation).
_MIX = ((-0.5, -0.5, 0.5), (0.5, 0.5, 0.5), (0.5, -0.5, -0.5), (-0.5, 0.5, -0.5))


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
        e_z = qrotate(q, (0.0, 0.0, 1.0))
        e_z_d = qrotate(qd, (0.0, 0.0, 1.0))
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
        out = []
        for i in range(3):
            r = s * qe[i + 1] * kp[i]
            if i == 2 and yw > 1e-4:
                r /= yw  # PX4 compensates the yaw weight in the gain
            lim = self.rate_max[i]
            out.append(-lim if r < -lim else (lim if r > lim else r))
        return out[0], out[1], out[2]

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
        r, p, y = (max(-1.0, min(1.0, t)) for t in torque)
        rp = [m[0] * r + m[1] * p for m in _MIX]
        spread = max(rp) - min(rp)
        sat = [False, False, False]
        if spread > 1.0:  # not even roll/pitch fit: scale them down
            k = 1.0 / spread
            rp = [x * k for x in rp]
            sat[0] = sat[1] = True
        # shift the collective so roll/pitch fit in [0, 1]
        lo = min(rp) + thrust
        hi = max(rp) + thrust
        if hi > 1.0:
            thrust -= hi - 1.0
        elif lo < 0.0:
            thrust -= lo
        u = [thrust + x for x in rp]
        # yaw only with the headroom that is left
        room = min(min(1.0 - ui, ui) for ui in u) / 0.5
        if abs(y) > room:
            y = math.copysign(room, y)
            sat[2] = True
        u = [ui + m[2] * y for ui, m in zip(u, _MIX, strict=True)]
        self.saturated = sat
        self.u = u
        return u
