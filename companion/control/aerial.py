"""Aerial-mode controller (paper IV-A): cascaded position/velocity PID with feed-forward, the
desired force, and the attitude determination of eq. 14.

Eq. 14 writes the desired pitch and roll as atan of the horizontal force over the vertical one,
rotated by yaw, with the arm force ^0f_0 subtracted. That is a small-angle, Euler-angle form of
"point the thrust axis along the force the rotors must produce". We implement the exact vector
form: the rotors must produce F = m (a_cmd + g e_z) + drag_ff - f_arm_w, the desired body z is
F / |F| and the attitude is built from that axis and the reference yaw (frames, not Euler angles,
so no roll/pitch ordering error and no sign convention of the paper's F_z to get wrong). The
collective thrust is |F|, through the learnt thrust model to PX4's [0, 1].
"""

from __future__ import annotations

import math

from companion.config.params import AerialConfig, VehicleModel
from companion.dynamics.frames import Quat, Vec3, attitude_from_thrust_axis
from companion.reference.trajectory import RefSample


class AerialController:
    def __init__(self, cfg: AerialConfig, vehicle: VehicleModel):
        self.cfg = cfg
        self.g = vehicle.gravity_mps2
        self.max_tilt = math.radians(cfg.max_tilt_deg)
        self._tan_max_tilt = math.tan(self.max_tilt)
        self.reset()

    def reset(self) -> None:
        self.int_p = [0.0, 0.0, 0.0]
        self.int_v = [0.0, 0.0, 0.0]
        self.prev_ev: list[float] | None = None
        self.lead_lp: list[float] | None = None
        self.a_cmd_w: Vec3 = (0.0, 0.0, 0.0)  # the acceleration asked for at the last update

    def update(self, dt: float, p_w: Vec3, v_w: Vec3, ref: RefSample, mass_kg: float,
               arm_force_w: Vec3 = (0.0, 0.0, 0.0)) -> tuple[Quat, float, Vec3]:
        """Returns (attitude setpoint q_wb, collective thrust in N, rotor force in world).

        `mass_kg` is the mass whose motion the rotors must produce: the chassis alone when the
        arm's reaction force (gravity included) is given in `arm_force_w` (eq. 1 and 14), the
        chassis plus the arm when the arm is treated as a rigid mass.
        """
        c = self.cfg
        vlim = c.max_vel_mps
        ilim = c.vel_int_limit_mps2
        # the config's fields and the reference's vectors read once, and the three axes written
        # out (250 Hz); each clamp as max(-lim, min(lim, x)) evaluates, NaN included
        kpp, kip, kpv, kiv, kdv = c.kp_pos, c.ki_pos, c.kp_vel, c.ki_vel, c.kd_vel
        rp, rv, ra = ref.p_w, ref.v_w, ref.a_w
        int_p, int_v, prev = self.int_p, self.int_v, self.prev_ev
        a_cmd = [0.0, 0.0, 0.0]
        ev_now = [0.0, 0.0, 0.0]
        for i in (0, 1, 2):
            ep = rp[i] - p_w[i]
            ip = int_p[i] + ep * dt
            int_p[i] = ip
            v_cmd = rv[i] + kpp[i] * ep + kip[i] * ip
            v_cmd = v_cmd if v_cmd < vlim else vlim
            v_cmd = v_cmd if v_cmd > -vlim else -vlim
            ev = v_cmd - v_w[i]
            ev_now[i] = ev
            iv = int_v[i] + kiv[i] * ev * dt  # integrate the acceleration it adds
            iv = iv if iv < ilim else ilim
            iv = iv if iv > -ilim else -ilim
            int_v[i] = iv
            d = 0.0 if prev is None else (ev - prev[i]) / dt
            a_cmd[i] = ra[i] + kpv[i] * ev + iv + kdv[i] * d
        self.prev_ev = ev_now
        self.a_cmd_w = (a_cmd[0], a_cmd[1], a_cmd[2])
        ah = math.hypot(a_cmd[0], a_cmd[1])
        if ah > c.max_accel_mps2:
            a_cmd[0] *= c.max_accel_mps2 / ah
            a_cmd[1] *= c.max_accel_mps2 / ah

        m = mass_kg
        kd = c.rotor_drag_n_per_mps  # rotor drag opposes the horizontal velocity
        f = [m * a_cmd[0] + kd * ref.v_w[0] - arm_force_w[0],
             m * a_cmd[1] + kd * ref.v_w[1] - arm_force_w[1],
             m * (a_cmd[2] + self.g) - arm_force_w[2]]
        if c.att_lead_s > 0.0:
            self._lead(f, dt, c.att_lead_s, c.att_lead_ratio, 0)
        if c.att_lead2_s > 0.0:
            self._lead(f, dt, c.att_lead2_s, c.att_lead_ratio, 1)
        f[2] = max(f[2], 0.1 * m * self.g)  # never ask to push down
        # tilt limit: keep the vertical component, shorten the horizontal one
        fh = math.hypot(f[0], f[1])
        max_h = f[2] * self._tan_max_tilt
        if fh > max_h:
            f[0] *= max_h / fh
            f[1] *= max_h / fh
        thrust = math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2])
        q_sp = attitude_from_thrust_axis((f[0], f[1], f[2]), ref.yaw)
        return q_sp, thrust, (f[0], f[1], f[2])

    def _lead(self, f: list[float], dt: float, T: float, ratio: float, stage: int) -> None:
        """Lead (1 + T s) / (1 + a T s) on the horizontal force, in place (`stage` 0 or 1).

        PX4's attitude loop is a P controller (rate_sp = MC_ROLL_P * error): the tilt follows the
        setpoint with a lag of about 1/MC_ROLL_P, and the rate loop and the motors add a few tens
        of ms more. Those lags are what limit the position loop's bandwidth, and so its rejection
        of disturbances. Stage 0 cancels most of the attitude lag, stage 1 the rest; each one's
        high-frequency gain is limited to 1/a so sensor noise is not amplified without bound.
        Written as x + (1/a - 1) (x - lowpass_{aT}(x)).
        """
        tau_lp = ratio * T
        if self.lead_lp is None:
            self.lead_lp = [[f[0], f[1]], [f[0], f[1]]]
        lp = self.lead_lp[stage]
        k = dt / (tau_lp + dt)
        gain = 1.0 / ratio - 1.0
        f0, f1 = f[0], f[1]
        l0 = lp[0] + k * (f0 - lp[0])
        l1 = lp[1] + k * (f1 - lp[1])
        lp[0], lp[1] = l0, l1
        f[0], f[1] = f0 + gain * (f0 - l0), f1 + gain * (f1 - l1)
