"""Terrestrial-mode controller (paper IV-B): eq. 16 position/velocity PID along x_r, the LOS
heading law of eq. 17 with K(gamma) of eq. 17b, the thrust magnitude of eq. 18 and the pitch of
eq. 19, with the rolling-frame kinematics of companion.dynamics.rolling.

What is implemented, law by law, and where it departs from the paper's text:

- Eq. 16: the cascade runs on world vectors as written, with the component along the surface
  normal removed from the errors (the contact holds it; integrating it would only wind up).
  K_d,p multiplies dP_e/dt = V_d - V (exact, no differencing); K_d,v a low-passed difference of
  V_e. ^rA_x,d is the x_r row of R_w^r applied to A'_d (eq. 16c), x_r from the *measured* heading:
  the rotor force acts in the frame the vehicle is in now.
- Eq. 17: dalpha/dt = K dq/dt, with q the LOS angle measured in the surface plane from the same
  axis as alpha (on the floor: from x_w, the paper's definition). The LOS target is the reference
  point `los_lookahead_s` ahead on the reference (p_d + T v_d), at least `los_min_lead_m`: to the
  reference point itself the LOS is undefined when the tracking is good. Within `los_min_dist_m`
  the heading is held, and until the reference has moved `los_min_dist_m` since it last stopped (a
  roll of millimetres is left to the x_r loop). What we changed: pure eq. 17 with K != 1 cannot
  follow a steady turn (the heading error to the LOS drifts at (K - 1) w), so the reference's turn
  rate is added, dalpha/dt = K dq/dt + (1 - K) dtheta/dt with theta the reference's direction of
  motion, and that is integrated in closed form, alpha = theta + K wrap(q - theta) (mod pi): pure
  pursuit for K = 1, and on the path the heading is the path's. Summing the increments instead
  left the constant of integration to every held, rate-limited or reversed tick, and it drifted
  (20 deg, 8 cm off the lens on the 30 deg slope). The law is invariant to q -> q + pi, so it
  steers the same rolling forward or backward, and where the reference reverses (theta and the LOS
  point jump by pi together) it does not jump. Plus a lead `yaw_lag_s` * w_ref for PX4's yaw lag;
  the rate limit acts on the output.
- Eq. 17b, unit of gamma: RADIANS (K = 1.105 on the floor, 1.320 on a wall). Test:
  tests/unit/test_terrestrial.py::test_eq17b_unit_from_the_closed_loop -- a unicycle with PX4's
  yaw loop (P 2.8 1/s, 50 ms rate lag, 20 ms delay) and 0.2 mm position noise tracking the 0.15 m
  circle at 0.1 m/s on 30/60/90 deg surfaces (circle-terrestrial-90). With gamma in rad the path
  error stays sub-millimetre; in degrees (K = 5.2 / 9.3 / 13.4) the LOS loop's crossover, about
  K / los_lookahead_s = 27 rad/s at 90 deg, is far above the yaw bandwidth: the heading
  oscillates into its rate limit and the vehicle leaves the circle by centimetres. In radians the
  fit is a 20 % schedule around pure pursuit (K = 1), the paper's "slightly stronger lead on
  steeper surfaces"; and it is the unit eq. 18 must be read in too.
- Eq. 18, unit of gamma: RADIANS (per the design notes: in degrees the magnitude turns negative
  above about 23 deg; in radians it is 0.673 mg on the floor, 0.696 mg on a wall).
- Eq. 19: tan(delta + theta) = F_x / F_z in the rolling frame (eq. 6: F_r = U1 [sin, 0, cos] of
  delta + theta), evaluated with atan2 so the quadrant is kept; theta_d = (delta+theta)_d - delta.
  F_x = m A_x,d + m g cos a sin g + mu_r s F_n + f_wh - f_arm,x and F_z = m g cos g - f_arm,z - F_n
  where f_arm is the arm's force ON the vehicle (the convention of the aerial controller, eq. 14;
  eq. 12 writes ^r f_0 with the opposite sign), f_wh = 2 I_wh A_x,d / r_wh^2 (eq. 10) and s the
  sign of the commanded rolling speed, smoothed. F_n is the unknown that eq. 18 fixes:
  U1^2 = F_x(F_n)^2 + F_z(F_n)^2 = ||F||^2 has two roots; we take the smaller normal force if it
  keeps the contact (F_n >= the minimum below), else F_n = that minimum with the thrust it needs
  (on steep surfaces F_z = m g cos g - F_n < 0: the thrust presses into the wall). The larger
  root is never used: on a floor it points the thrust into the ground.
- Contact requirements (eq. 12): F_n >= max(min_normal_force_n, |lateral load| / (mu_s * use),
  |arm torque about x_r| / l) -- the last keeps both wheels loaded (eq. 12, 4th row). The lateral
  load is the largest of the measured heading's, the setpoint's and that of the heading the
  setpoint turns to within `press_lead_s`: the pressing follows PX4's pitch, which lags the turn.
- When eq. 18's ||F|| cannot meet them and the x_r force at once -- always on a wall heading up,
  where the tangential component alone must carry the weight, and eq. 18 gives 0.70 mg --
  `thrust_policy = "raise"` (default) raises ||F|| to the least thrust that meets them all;
  `"eq18"` keeps eq. 18's magnitude and saturates the x_r component. Either way the thrust is
  capped at `thrust_limit_frac` of the vehicle's maximum, the contact keeps priority and the x_r
  component is saturated, and `info` reports raised / saturated / shortfall_n. The integrators
  do not integrate while saturated.
- Roll 0: the setpoint is R_wr(alpha_sp) R_y(delta + theta): no roll relative to the rolling
  frame, i.e. the axle stays in the surface (a world roll of eq. 2a on a wall).
- Arm terms: its force enters eq. 19 (above) and the lateral load; its torque about x_r is carried
  by the wheels (eq. 12, 4th row) and sets the normal force needed to keep both loaded; the rest
  is returned as `arm_torque_ff_b` for the torque feed-forward (control/torque_ff.py).
- Not in the paper: the heading's torque. PX4 holds body yaw weakly (its rotor-drag authority,
  served last by the mixer), and on a wall the thrust axis leans ~145-165 deg from the normal
  while it presses, so a turn about the normal is mostly body yaw: the arm's weight ahead of the
  axle (~0.1 N m at a 30 deg heading) ran the heading 9-15 deg past the heading band, the side
  load outgrew the pressing and the thrust margin ran out (5 of 10 wall circles). Two terms:
  every torque the rotors must meet is moved off body z onto body x (roll, ~10x stiffer in
  PX4) by adding a torque about x_r, which the wheels carry (`_heading_torque_by_roll`; the
  normal force keeps both wheels loaded under it); and a heading loop of our own on top of
  PX4's (`heading_kp_nm`, `heading_kd_nms`), weighted by the yaw share of the heading, cos^2
  beta, which is what PX4 holds weakly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from companion.config.schema import config, param
from companion.dynamics.frames import Quat, Vec3, qrotate_inv
from companion.dynamics.rolling import (
    Surface,
    attitude_on_surface,
    contact_angles,
    in_plane_angle,
    pose_on_surface,
    rolling_axes,
)

if TYPE_CHECKING:  # params.py imports this module for TerrestrialConfig: no import cycle
    from companion.config.params import VehicleModel
    from companion.reference.trajectory import RefSample


@config
class TerrestrialConfig:
    """Terrestrial-mode controller (paper IV-B). gamma in the fits is in rad (see the module)."""

    kp_pos: float = param(2.0, "1/s", 0.0, 20.0, "K_p,p of eq. 16a: position error -> velocity")
    kd_pos: float = param(0.0, "", 0.0, 5.0, "K_d,p of eq. 16a: position-error rate -> velocity")
    ki_pos: float = param(0.0, "1/s^2", 0.0, 20.0, "K_i,p of eq. 16a: integral of the error")
    kp_vel: float = param(4.0, "1/s", 0.0, 50.0, "K_p,v of eq. 16b: velocity error -> accel")
    kd_vel: float = param(0.0, "", 0.0, 5.0, "K_d,v of eq. 16b: velocity-error rate -> accel")
    ki_vel: float = param(2.0, "1/s^2", 0.0, 50.0, "K_i,v of eq. 16b: integral of the error")
    vel_d_filter_s: float = param(0.02, "s", 0.0, 1.0,
                                  "low-pass time constant of the K_d,v difference")
    pos_int_limit_mps: float = param(0.2, "m/s", 0.0, 5.0, "clamp of K_i,p's contribution")
    vel_int_limit_mps2: float = param(1.0, "m/s^2", 0.0, 10.0, "clamp of K_i,v's contribution")
    max_vel_mps: float = param(1.0, "m/s", 0.05, 5.0, "limit of the commanded velocity V'_d")
    max_accel_mps2: float = param(2.0, "m/s^2", 0.1, 10.0, "limit of ^rA_x,d")

    k_los_slope: float = param(0.137, "1/rad", -10.0, 10.0, "eq. 17b: K = slope * gamma + offset")
    k_los_offset: float = param(1.1051, "", 0.0, 20.0, "eq. 17b offset (K on the floor)")
    los_lookahead_s: float = param(0.5, "s", 0.0, 5.0,
                                   "LOS target: the reference point this far ahead (p_d + T v_d)")
    los_min_lead_m: float = param(0.05, "m", 0.0, 1.0,
                                  "the LOS point is at least this far ahead on the reference "
                                  "(where the reference stops and reverses)")
    los_min_dist_m: float = param(0.01, "m", 1e-4, 1.0,
                                  "hold the heading while the LOS target is closer than this")
    yaw_lag_s: float = param(0.0, "s", 0.0, 2.0,
                             "lead of the heading setpoint on the reference turn rate, for "
                             "PX4's yaw lag (1/MC_YAW_P = 0.357 s); 0 = off, the default: with "
                             "the closed-form eq. 17 the LOS point's lead is enough, and 0.357 "
                             "overshot the lens' turns (circle-incline-30 max tip error 1.25 -> "
                             "0.27 cm on seed 2)")
    max_heading_rate_radps: float = param(1.0, "rad/s", 0.01, 10.0,
                                          "limit of the heading setpoint's rate on the floor "
                                          "(linear in the inclination to the wall's below)")
    max_heading_rate_wall_radps: float = param(0.5, "rad/s", 0.01, 10.0,
                                               "... and on a wall: there a turn swings the "
                                               "weight onto the side friction, the pressing "
                                               "that needs lags in PX4's pitch (at 1 rad/s "
                                               "the wheels slid sideways on a letter's pen-down)")
    press_lead_s: float = param(0.3, "s", 0.0, 2.0,
                                "the wheels press for the side load at the heading the setpoint "
                                "turns to within this (PX4's pitch, and so the pressing, lags "
                                "the turn)")
    heading_kp_nm: float = param(1.5, "N m/rad", 0.0, 20.0,
                                 "heading loop on a surface: torque about the normal per rad "
                                 "of heading error, on top of PX4's own")
    heading_kd_nms: float = param(0.3, "N m s/rad", 0.0, 5.0,
                                  "... and per rad/s of turn rate error (damping)")
    heading_band_deg: float = param(40.0, "deg", 0.0, 90.0,
                                    "on a slope, the heading setpoint stays within this of "
                                    "uphill or downhill (a sideways heading hangs the weight "
                                    "on the side friction); 90 = no limit")

    band_thrust_frac: float = param(0.92, "", 0.3, 1.0,
                                    "the heading band is narrowed until holding still on the "
                                    "slope needs at most this fraction of the thrust cap")
    band_reserve_n: float = param(1.5, "N", 0.0, 20.0,
                                  "force kept in reserve in that check (rolling friction, the "
                                  "pen, accelerations)")
    thrust_c2: float = param(-0.002, "1/rad^2", -1.0, 1.0, "eq. 18: ||F||/mg, gamma^2 term")
    thrust_c1: float = param(0.0179, "1/rad", -1.0, 1.0, "eq. 18: ||F||/mg, gamma term")
    thrust_c0: float = param(0.6728, "", 0.0, 2.0, "eq. 18: ||F||/mg on the floor")
    thrust_policy: str = param("raise", "", choices=("raise", "eq18"),
                               desc="when eq. 18's ||F|| is too small: raise it to the least "
                               "feasible thrust, or keep it and saturate the x_r component")
    thrust_limit_frac: float = param(0.9, "", 0.1, 1.0, "cap, fraction of the maximum thrust")
    min_normal_force_n: float = param(2.0, "N", 0.0, 50.0, "least normal force kept (contact)")
    mu_roll: float = param(0.03, "", 0.0, 0.5, "rolling friction mu_r (eq. 9), nominal")
    mu_static: float = param(0.6, "", 0.05, 2.0, "static friction limit mu_s (eq. 12), nominal")
    lateral_friction_use: float = param(0.7, "", 0.1, 1.0,
                                        "fraction of mu_s relied on against lateral slip")
    roll_speed_eps_mps: float = param(0.02, "m/s", 1e-4, 1.0,
                                      "speed over which the rolling friction's sign is smoothed")
    wheel_inertia_kgm2: float = param(4e-4, "kg m^2", 0.0, 0.1, "I_wh, each wheel (eq. 10)")
    wheel_radius_m: float = param(0.17, "m", 0.01, 1.0, "r_wh (eq. 10)")
    half_track_m: float = param(0.24, "m", 0.01, 1.0, "l, half the wheel track (eq. 9b, 12)")


@dataclass(frozen=True, slots=True)
class TerrestrialInfo:
    alpha_rad: float  # measured heading on the surface
    alpha_sp_rad: float  # heading setpoint (eq. 17 integrated)
    los_rad: float  # LOS angle q in the plane (nan while held)
    k_los: float  # K of eq. 17b
    v_cmd_w: Vec3  # V'_d, eq. 16a
    a_cmd_w: Vec3  # A'_d, eq. 16b
    a_x_cmd_r: float  # ^rA_x,d, eq. 16c
    phi_rad: float  # eq. 2a at the setpoint heading
    dpsi_rad: float  # eq. 2b
    delta_rad: float  # eq. 3 at the measured heading
    beta_sp_rad: float  # (delta + theta)_d, eq. 19
    theta_sp_rad: float  # theta_d = beta_sp - delta
    force_r: Vec3  # rotor force in the rolling frame (F_x, 0, F_z)
    force_w: Vec3  # the same in world
    normal_force_n: float  # F_n the solution implies
    normal_force_req_n: float  # the least F_n the contact needs
    thrust_eq18_n: float  # ||F|| of eq. 18
    thrust_raised: bool  # eq. 18's ||F|| was too small and was raised
    saturated: bool  # the x_r force could not be produced in full
    shortfall_n: float  # x_r force missing (0 unless saturated)
    arm_torque_ff_b: Vec3  # torque the rotors must meet: the arm's and the heading loop's


_REST_S = 0.1  # a reference at rest this long has stopped (a reversal passes in a tick or two)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _turn_towards(a: float, goal: float, step: float) -> float:
    """The heading a turned towards goal, the shorter way, by at most step."""
    return _wrap(a + max(-step, min(step, _wrap(goal - a))))


def _wrap_line(a: float) -> float:
    """An angle between lines (mod pi), in [-pi/2, pi/2)."""
    return (a + 0.5 * math.pi) % math.pi - 0.5 * math.pi


def _dot(a: Vec3, b: Vec3) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _in_plane(a: Vec3, n: Vec3) -> Vec3:
    k = _dot(a, n)
    return (a[0] - k * n[0], a[1] - k * n[1], a[2] - k * n[2])


def heading_rate_limit(cfg: TerrestrialConfig, gamma_rad: float) -> float:
    """The heading setpoint's rate limit on a surface of inclination gamma (rad/s)."""
    f = min(1.0, max(0.0, gamma_rad / (0.5 * math.pi)))
    return cfg.max_heading_rate_radps + f * (cfg.max_heading_rate_wall_radps
                                             - cfg.max_heading_rate_radps)


def k_los(cfg: TerrestrialConfig, gamma_rad: float) -> float:
    """Eq. 17b, gamma in rad."""
    return cfg.k_los_slope * gamma_rad + cfg.k_los_offset


def thrust_eq18(cfg: TerrestrialConfig, gamma_rad: float, mass_kg: float, g: float) -> float:
    """Eq. 18, gamma in rad: ||F|| in N."""
    return (cfg.thrust_c2 * gamma_rad ** 2 + cfg.thrust_c1 * gamma_rad + cfg.thrust_c0) \
        * mass_kg * g


@dataclass(frozen=True, slots=True)
class ForceSolution:
    f_x: float  # rotor force along x_r
    f_z: float  # along z_r (negative: pressing into the surface)
    normal_force: float
    thrust: float
    raised: bool
    saturated: bool
    shortfall: float


def solve_thrust_pitch(a0: float, n0: float, mu_s: float, f_req: float, u18: float,
                       u_max: float, raise_thrust: bool = True) -> ForceSolution:
    """Eqs. 18-19 for the rotor force in the rolling frame (x_r, z_r), the normal force F_n the
    unknown: F_x = a0 + mu_s F_n, F_z = n0 - F_n, F_x^2 + F_z^2 = u18^2 (eq. 18), F_n >= f_req.

    a0: x_r force needed without rolling friction; n0: normal force without thrust; mu_s: the
    rolling friction coefficient times the (smoothed) sign of the motion.
    """
    k = 1.0 + mu_s * mu_s
    f_star = (n0 - a0 * mu_s) / k  # F_n of the least thrust

    def force(fn: float) -> tuple[float, float]:
        return a0 + mu_s * fn, n0 - fn

    fn_min_u = max(f_star, f_req)
    u_min = math.hypot(*force(fn_min_u))
    fn: float | None
    if u18 >= u_min:
        b = n0 - a0 * mu_s
        lo = (b - math.sqrt(max(0.0, b * b - k * (a0 * a0 + n0 * n0 - u18 * u18)))) / k
        # eq. 18 exactly if its smaller normal force keeps the contact; else the contact's
        # minimum, with the thrust that needs (never the other root: on a floor it would turn
        # the thrust into the ground)
        fn = lo if lo >= f_req else f_req
    elif raise_thrust:
        fn = fn_min_u
    else:
        fn = None
    if fn is not None:
        fx, fz = force(fn)
        u = math.hypot(fx, fz)
        if u <= u_max:
            return ForceSolution(fx, fz, fn, u, u > u18 + 1e-9, False, 0.0)
    else:
        u = u18
    # saturate: keep the contact (F_n >= f_req, as little pressing as allowed), give x_r the rest
    u = min(u, u_max)
    fn = max(f_req, n0)  # the most x_r force the remaining thrust can give
    need, fz = force(fn)
    if abs(fz) > u:
        fz = math.copysign(u, fz)
    fx = math.copysign(math.sqrt(max(0.0, u * u - fz * fz)), need)
    if abs(fx) > abs(need):
        fx = need
    return ForceSolution(fx, fz, n0 - fz, math.hypot(fx, fz), u > u18 + 1e-9, True,
                         abs(need) - abs(fx))


def _heading_torque_by_roll(torque_b: Vec3, x_r_b: Vec3, tau_x: float) -> float:
    """The multiple of x_r (the wheels carry any torque about it, eq. 12's 4th row) to add to
    the torque the rotors must meet, `torque_b` less its x_r part `tau_x`, so that none is left
    about z_b, which PX4 holds weakly and `TorqueFeedForward` does not send (the module's
    docstring says why). Faded out where x_r is nearly normal to z_b (on a floor: there the
    heading torque is all yaw)."""
    s = x_r_b[2]
    w = min(1.0, max(0.0, (abs(s) - 0.05) / 0.1))
    if w == 0.0:
        return 0.0
    yaw = torque_b[2] - tau_x * s  # z_b part of torque_b less its x_r part
    return -w * yaw / s


def feasible_heading_rad(c: TerrestrialConfig, gamma: float, m: float, g: float,
                         u_max: float, f_n_arm: float = 0.0) -> float:
    """The widest heading from uphill (up to `heading_band_deg`) whose standstill needs stay
    within `band_thrust_frac` of the thrust cap `u_max`: the weight's x_r part against the
    thrust, its sideways part against the side friction (eq. 12), plus a reserve for rolling
    friction and the pen (`band_reserve_n`). `f_n_arm`: the arm's force along the normal."""
    budget = c.band_thrust_frac * u_max
    step = math.radians(1.0)
    a = math.radians(c.heading_band_deg)
    while a > 0.0:
        f_x = m * g * math.cos(a) * math.sin(gamma) + c.band_reserve_n
        f_n = max(c.min_normal_force_n, m * g * math.sin(a) * math.sin(gamma)
                  / (c.mu_static * c.lateral_friction_use)) + c.band_reserve_n
        if math.hypot(f_x, m * g * math.cos(gamma) - f_n_arm - f_n) <= budget:
            return a
        a -= step
    return 0.0


class TerrestrialController:
    def __init__(self, cfg: TerrestrialConfig, vehicle: VehicleModel):
        self.cfg = cfg
        self.g = vehicle.gravity_mps2
        self.u_max = cfg.thrust_limit_frac * vehicle.max_thrust_n
        self.reset()

    def reset(self) -> None:
        self.int_p: list[float] = [0.0, 0.0, 0.0]  # K_i,p * integral of P_e (m/s)
        self.int_v: list[float] = [0.0, 0.0, 0.0]  # K_i,v * integral of V_e (m/s^2)
        self.prev_ev: Vec3 | None = None
        self.dev_lp: list[float] = [0.0, 0.0, 0.0]
        self.alpha_sp: float | None = None  # heading setpoint sent (rate limited)
        self.alpha_law = 0.0  # eq. 17 (closed form)
        self.travel_w: Vec3 | None = None  # the reference's last direction of motion (unit)
        self.moved_m = 0.0  # how far the reference has moved since it last stopped
        self.rest_s = 0.0  # how long it has been at rest
        self.saturated = False
        self.a_cmd_w: Vec3 = (0.0, 0.0, 0.0)

    def update(self, dt: float, p_w: Vec3, v_w: Vec3, q_wb: Quat, ref: RefSample,
               surface: Surface, arm_force_w: Vec3 = (0.0, 0.0, 0.0),
               arm_torque_b: Vec3 = (0.0, 0.0, 0.0), mass_kg: float = 2.22,
               min_normal_n: float = 0.0, omega_b: Vec3 = (0.0, 0.0, 0.0),
               ) -> tuple[Quat, float, TerrestrialInfo]:
        """Returns (attitude setpoint q_wb, collective thrust in N, info).

        `mass_kg` as in the aerial controller: the chassis alone when `arm_force_w` carries the
        arm's reaction (its weight included), chassis plus arm when the arm is a rigid mass.
        `arm_torque_b` is the arm's torque on the vehicle in body axes about the body origin.
        `min_normal_n` raises the least normal force (drawing: the pen's drag across).
        """
        c, g, m = self.cfg, self.g, mass_kg
        n = surface.normal_w
        gamma = surface.gamma_rad
        pose = pose_on_surface(surface, q_wb)
        alpha = pose.alpha_rad
        x_r, y_r, _ = rolling_axes(surface, alpha)

        # ---- eq. 16: P/I/D on in-plane world errors
        integrate = not self.saturated
        ep = _in_plane(tuple(ref.p_w[i] - p_w[i] for i in range(3)), n)
        dep = _in_plane(tuple(ref.v_w[i] - v_w[i] for i in range(3)), n)
        v_cmd = [0.0, 0.0, 0.0]
        for i in range(3):
            if integrate:
                lim = c.pos_int_limit_mps
                self.int_p[i] = max(-lim, min(lim, self.int_p[i] + c.ki_pos * ep[i] * dt))
            v_cmd[i] = c.kp_pos * ep[i] + c.kd_pos * dep[i] + self.int_p[i] + ref.v_w[i]
        vn = math.sqrt(_dot(v_cmd, v_cmd))
        if vn > c.max_vel_mps:
            v_cmd = [x * c.max_vel_mps / vn for x in v_cmd]
        ev = _in_plane(tuple(v_cmd[i] - v_w[i] for i in range(3)), n)
        a_cmd = [0.0, 0.0, 0.0]
        k_lp = dt / (c.vel_d_filter_s + dt) if dt > 0 else 0.0
        for i in range(3):
            if integrate:
                lim = c.vel_int_limit_mps2
                self.int_v[i] = max(-lim, min(lim, self.int_v[i] + c.ki_vel * ev[i] * dt))
            if self.prev_ev is not None and dt > 0:
                self.dev_lp[i] += k_lp * ((ev[i] - self.prev_ev[i]) / dt - self.dev_lp[i])
            a_cmd[i] = c.kp_vel * ev[i] + c.kd_vel * self.dev_lp[i] + self.int_v[i] + ref.a_w[i]
        self.prev_ev = ev
        self.a_cmd_w = (a_cmd[0], a_cmd[1], a_cmd[2])
        a_x = max(-c.max_accel_mps2, min(c.max_accel_mps2, _dot(a_cmd, x_r)))  # eq. 16c

        # ---- eq. 17: LOS heading law, K of eq. 17b
        k = k_los(c, gamma)
        if self.alpha_sp is None:
            self.alpha_sp = self.alpha_law = alpha
        # the LOS point: on the reference, ahead along its motion by los_lookahead_s of it but
        # at least los_min_lead_m (where the reference stops to roll back, a lens' top and
        # bottom, it jumps from ahead of the vehicle to behind it with the motion's direction)
        v_in = _in_plane(ref.v_w, n)
        speed = math.sqrt(_dot(v_in, v_in))
        if speed > 1e-3:
            self.travel_w = tuple(x / speed for x in v_in)
            self.moved_m += speed * dt
            self.rest_s = 0.0
        else:
            self.rest_s += dt
            if self.rest_s >= _REST_S:  # stopped, not just reversing (a lens' top)
                self.moved_m = 0.0
        # steered once the reference has rolled los_min_dist since it last stopped: a roll of
        # millimetres (to a stroke's start) is left to the x_r loop and the arm; turned to,
        # it swung the heading 12 deg on the wall as the pen came down
        moving = self.moved_m >= c.los_min_dist_m
        if self.travel_w is None:
            lead = tuple(c.los_lookahead_s * x for x in ref.v_w)
        else:
            lead = tuple(max(c.los_lookahead_s * speed, c.los_min_lead_m) * x
                         for x in self.travel_w)
        target = tuple(ref.p_w[i] + lead[i] - p_w[i] for i in range(3))
        d = _in_plane(target, n)
        q = in_plane_angle(surface, d) if math.sqrt(_dot(d, d)) >= c.los_min_dist_m else None
        # the reference's own turn rate, (v_d x a_d) . n / |v_d|^2 (0 when it is not moving)
        vd2 = _dot(ref.v_w, ref.v_w) - _dot(ref.v_w, n) ** 2
        w_ref = 0.0
        if vd2 > (c.los_min_dist_m / max(c.los_lookahead_s, 1e-3)) ** 2:
            vxa = (ref.v_w[1] * ref.a_w[2] - ref.v_w[2] * ref.a_w[1],
                   ref.v_w[2] * ref.a_w[0] - ref.v_w[0] * ref.a_w[2],
                   ref.v_w[0] * ref.a_w[1] - ref.v_w[1] * ref.a_w[0])
            w_ref = _dot(vxa, n) / vd2
        if q is not None and moving:
            # eq. 17 plus (1 - K) w_ref, integrated in closed form: alpha = theta + K (q - theta)
            # with theta the reference's direction of motion (d theta/dt = w_ref). Pure
            # pursuit for K = 1; the constant of integration is the one that puts the heading
            # on the path when the vehicle is on it. Summing the increments instead let every
            # held, clipped or reversed tick leave its part in that constant: on the 30 deg
            # slope it grew to ~20 deg and the vehicle crabbed 8 cm off the lens
            theta = in_plane_angle(surface, self.travel_w)
            self.alpha_law = _wrap(theta + k * _wrap_line(q - theta))
        # lead for PX4's yaw lag, then the rate limit
        goal = _wrap(self.alpha_law + c.yaw_lag_s * w_ref)
        # a heading and its opposite roll the same line (the wheels go either way): turn to
        # whichever is nearer, never more than 90 deg; on a slope keep it in the band about
        # uphill or downhill that the setpoint is in (never through a sideways heading)
        if abs(_wrap(goal - self.alpha_sp)) > 0.5 * math.pi:
            goal = _wrap(goal + math.pi)
        if gamma > math.radians(5.0) and c.heading_band_deg < 90.0:
            centre = 0.0 if abs(self.alpha_sp) <= 0.5 * math.pi else math.pi
            half = feasible_heading_rad(c, gamma, m, g, self.u_max, _dot(arm_force_w, n))
            goal = _wrap(centre + max(-half, min(half, _wrap(goal - centre))))
        rate = heading_rate_limit(c, gamma)
        prev_sp = self.alpha_sp
        self.alpha_sp = _turn_towards(self.alpha_sp, goal, rate * dt)
        dalpha_sp = _wrap(self.alpha_sp - prev_sp) / dt if dt > 0.0 else 0.0
        # where the setpoint will be press_lead_s on, turning towards its goal
        alpha_ahead = _turn_towards(self.alpha_sp, goal, rate * c.press_lead_s)

        # ---- eqs. 18-19 in the measured rolling frame
        f_arm = (_dot(arm_force_w, x_r), _dot(arm_force_w, y_r), _dot(arm_force_w, n))
        f_wh = 2.0 * c.wheel_inertia_kgm2 * a_x / c.wheel_radius_m ** 2  # eq. 10
        s = math.tanh(_dot(v_cmd, x_r) / c.roll_speed_eps_mps)  # direction of rolling
        a0 = m * a_x + m * g * math.cos(alpha) * math.sin(gamma) + f_wh - f_arm[0]
        n0 = m * g * math.cos(gamma) - f_arm[2]
        lateral = -m * g * y_r[2] + f_arm[1]  # what the wheels' side friction must hold
        # ... and what it will have to hold at the headings being turned to: the pressing
        # needs PX4's pitch, which lags the heading; pressing ahead of the turn keeps the
        # wheels from sliding sideways while it catches up (pressed for the setpoint alone,
        # they slid 20 cm on the 60 deg slope as a turn away from uphill began)
        for a in (self.alpha_sp, alpha_ahead):
            y_a = rolling_axes(surface, a)[1]
            lateral = max(abs(lateral), abs(-m * g * y_a[2] + f_arm[1]))
        x_r_b = qrotate_inv(q_wb, x_r)
        # the torque the rotors must meet: the arm's, and the heading's own loop (a
        # disturbance of -tau_h about n asks the rotors for +tau_h), in the share of the
        # heading that is body yaw, cos^2 beta: where PX4's own hold of it is weak (pressing
        # lightly, the heading is roll and PX4 holds it; there the extra torque only shook
        # the wheels: two letters' pen-downs lost the wall)
        n_b = qrotate_inv(q_wb, n)
        tau_h = math.cos(pose.beta_rad) ** 2 * (
            c.heading_kp_nm * _wrap(self.alpha_sp - alpha)
            + c.heading_kd_nms * (dalpha_sp - _dot(omega_b, n_b)))
        torque_b = tuple(arm_torque_b[i] - tau_h * n_b[i] for i in range(3))
        tau_x = _dot(torque_b, x_r_b)  # carried by the wheels (eq. 12, 4th row)
        tau_x -= _heading_torque_by_roll(torque_b, x_r_b, tau_x)
        f_req = max(c.min_normal_force_n, min_normal_n,
                    abs(lateral) / (c.mu_static * c.lateral_friction_use),
                    abs(tau_x) / c.half_track_m)
        u18 = thrust_eq18(c, gamma, m, g)
        sol = solve_thrust_pitch(a0, n0, c.mu_roll * s, f_req, u18, self.u_max,
                                 raise_thrust=c.thrust_policy == "raise")
        self.saturated = sol.saturated
        beta = math.atan2(sol.f_x, sol.f_z)  # eq. 19 with the quadrant kept
        delta = math.asin(max(-1.0, min(1.0, x_r[2])))  # eq. 3 (x_r's elevation)
        q_sp = attitude_on_surface(surface, self.alpha_sp, beta)
        phi, dpsi, _ = contact_angles(gamma, self.alpha_sp)
        force_w = tuple(sol.f_x * x_r[i] + sol.f_z * n[i] for i in range(3))
        ff = tuple(torque_b[i] - tau_x * x_r_b[i] for i in range(3))
        info = TerrestrialInfo(
            alpha_rad=alpha, alpha_sp_rad=self.alpha_sp, los_rad=math.nan if q is None else q,
            k_los=k, v_cmd_w=(v_cmd[0], v_cmd[1], v_cmd[2]), a_cmd_w=self.a_cmd_w,
            a_x_cmd_r=a_x, phi_rad=phi, dpsi_rad=dpsi, delta_rad=delta, beta_sp_rad=beta,
            theta_sp_rad=_wrap(beta - delta), force_r=(sol.f_x, 0.0, sol.f_z),
            force_w=force_w, normal_force_n=sol.normal_force, normal_force_req_n=f_req,
            thrust_eq18_n=u18, thrust_raised=sol.raised, saturated=sol.saturated,
            shortfall_n=sol.shortfall, arm_torque_ff_b=ff)
        return q_sp, sol.thrust, info
