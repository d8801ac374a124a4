"""Is the vehicle on the surface? Geometry from the estimator and the force balance, with
hysteresis.

Two independent witnesses must agree before contact is declared:
- geometry: the gap between the surface and the wheels' rims, from the EKF pose (the rim point
  deepest toward the surface: hub - r n projected normal to the axle);
- force balance: the surface's push along its normal, from Newton on the chassis,
  F_c = m s - T z_b - f_arm, with s the IMU's specific force (bias removed), T the thrust
  commanded (the thrust model's newtons) and f_arm the arm's reaction (eq. 13). Every term is
  low-passed with the same filter, so the motor lag and the accelerometer's vibration cancel
  to first order. The MHE (issue 6) estimates the same force properly; this is the quick,
  always-available witness the mode manager needs.
Contact is declared after both hold for `confirm_s`; it is lost when either fails for `lost_s`
with wider thresholds (the hysteresis).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.config.schema import config, param
from companion.dynamics.frames import Quat, Vec3, qrotate


@config
class ContactConfig:
    """Approach, contact detection and detach (paper IV-B, V: attaching to walls and slopes)."""

    standoff_m: float = param(0.08, "m", 0.01, 1.0,
                              "wheel rims' distance from the surface where an approach starts "
                              "and a detach ends")
    approach_speed_mps: float = param(0.05, "m/s", 0.005, 0.5,
                                      "speed along the normal while approaching (slow: the "
                                      "wheels meet the surface at this speed)")
    approach_press_m: float = param(0.015, "m", 0.0, 0.1,
                                    "the approach reference ends this far beyond the surface, "
                                    "so the controller presses the wheels on")
    approach_search_m: float = param(0.06, "m", 0.0, 0.5,
                                     "on a surface of unknown inclination the approach goes on "
                                     "this much further (the prior plane may be off the true "
                                     "one there)")
    approach_timeout_s: float = param(2.0, "s", 0.1, 30.0,
                                      "after the approach reference has stopped, give up this "
                                      "long without contact")
    gap_on_m: float = param(0.004, "m", 0.0, 0.05, "rim gap under which contact may be declared")
    gap_off_m: float = param(0.015, "m", 0.001, 0.2, "rim gap over which contact is lost")
    prior_gap_slack_m: float = param(0.1, "m", 0.0, 1.0,
                                     "on a surface known only by a prior (inclination not told, "
                                     "not yet estimated) the rims' gap to the prior plane counts "
                                     "with this slack: the prior's tilt misplaces the plane by "
                                     "centimetres, and the force balance alone once took a 0.9 N "
                                     "reading in free air, 0.8 m off the wall, for contact")
    force_on_n: float = param(0.5, "N", 0.0, 20.0,
                              "normal push (force balance) over which contact may be declared")
    force_off_n: float = param(-0.5, "N", -20.0, 20.0,
                               "normal push under which contact is lost (the surface never "
                               "pulls: a negative reading is the model's error)")
    lost_push_frac: float = param(0.3, "", 0.0, 1.0,
                                  "on the surface, contact is also lost when the push falls "
                                  "under this fraction of the normal force the controller "
                                  "presses with (off the edge of a wall nothing pushes back)")
    confirm_s: float = param(0.1, "s", 0.0, 2.0, "both witnesses agree this long: contact")
    lost_s: float = param(0.15, "s", 0.0, 2.0, "either witness fails this long: contact lost")
    force_filter_s: float = param(0.05, "s", 0.0, 1.0, "low-pass of the force balance")
    settle_s: float = param(0.5, "s", 0.0, 5.0,
                            "after contact, hold still this long before rolling (the pitch "
                            "into the terrestrial attitude and the press settle)")
    unknown_press_n: float = param(10.0, "N", 0.0, 50.0,
                                   "on a surface of unknown inclination the wheels press at "
                                   "least this hard, settling and rolling: the MHE reads its "
                                   "normal from the force's direction (~0.1 N / F_n rad: "
                                   "degrees off at the ~2 N a prior asks for) and fits the "
                                   "plane of the path only while pressing >= 8 N")
    shortfall_n: float = param(1.5, "N", 0.0, 50.0,
                               "x_r force the terrestrial controller could not produce ...")
    shortfall_s: float = param(0.3, "s", 0.0, 5.0,
                               "... for this long: thrust margin exhausted, leave the surface")


@dataclass(frozen=True, slots=True)
class ContactState:
    in_contact: bool
    gap_m: float  # rims' distance from the surface (negative: pressed in)
    push_n: float  # the surface's push along its normal, force balance, low-passed


def rim_gap_m(p_w: Vec3, q_wb: Quat, n_w: Vec3, point_w: Vec3, radius_m: float,
              half_track_m: float) -> float:
    """Smallest signed distance of the two wheels' rims from the plane (n, point)."""
    a = qrotate(q_wb, (0.0, 1.0, 0.0))  # the axle
    k = n_w[0] * a[0] + n_w[1] * a[1] + n_w[2] * a[2]
    d = (n_w[0] - k * a[0], n_w[1] - k * a[1], n_w[2] - k * a[2])
    dn = math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
    # the rim's deepest point is hub - r d/|d|; its height over the plane is hub.n - r |d|
    base = sum(n_w[i] * (p_w[i] - point_w[i]) for i in range(3)) - radius_m * dn
    off = half_track_m * k  # the hubs at +-l along the axle
    return base - abs(off)


class ContactMonitor:
    def __init__(self, cfg: ContactConfig, radius_m: float, half_track_m: float):
        self.cfg = cfg
        self.radius_m, self.half_track_m = radius_m, half_track_m
        self.reset()

    def reset(self) -> None:
        self.in_contact = False
        self._since: int | None = None  # the witnesses have disagreed with the state since
        self._f: list[float] | None = None  # low-passed m s - f_arm, T z_b (world)
        self.push_n = 0.0
        self.gap_m = math.inf

    def update(self, t_ns: int, dt: float, p_w: Vec3, q_wb: Quat, n_w: Vec3, point_w: Vec3,
               specific_force_b: Vec3, mass_kg: float, thrust_n: float,
               arm_force_w: Vec3, pressing_n: float = 0.0,
               geometry_ok: bool = True, gap_slack_m: float = 0.0) -> ContactState:
        """`pressing_n`: the normal force the controller presses with (0 off the surface).
        `geometry_ok` False (the estimator coasting without mocap): the pose drifts, so the
        gap is not evidence; the force balance alone keeps the contact. `gap_slack_m`: how far
        the plane itself may be off (a prior's), added to both gap thresholds."""
        c = self.cfg
        s_w = qrotate(q_wb, specific_force_b)
        z_w = qrotate(q_wb, (0.0, 0.0, 1.0))
        raw = [mass_kg * s_w[i] - thrust_n * z_w[i] - arm_force_w[i] for i in range(3)]
        if self._f is None or c.force_filter_s <= 0.0:
            self._f = raw
        else:
            k = min(1.0, dt / c.force_filter_s)
            self._f = [f + k * (r - f) for f, r in zip(self._f, raw, strict=True)]
        self.push_n = sum(self._f[i] * n_w[i] for i in range(3))
        self.gap_m = rim_gap_m(p_w, q_wb, n_w, point_w, self.radius_m, self.half_track_m)
        if not geometry_ok:  # only the force balance can tell
            self.gap_m = math.nan
        if self.in_contact:
            near = self.gap_m <= c.gap_off_m + gap_slack_m or not geometry_ok
            agree = near and self.push_n >= max(c.force_off_n, c.lost_push_frac * pressing_n)
            hold = c.lost_s
        else:
            agree = not ((self.gap_m <= c.gap_on_m + gap_slack_m or not geometry_ok)
                         and self.push_n >= c.force_on_n)
            hold = c.confirm_s
        if agree:
            self._since = None
        elif self._since is None:
            self._since = t_ns
        if self._since is not None and t_ns - self._since >= hold * 1e9:
            self.in_contact = not self.in_contact
            self._since = None
        return ContactState(self.in_contact, self.gap_m, self.push_n)
