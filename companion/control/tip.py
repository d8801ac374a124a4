"""Whole-body tool-tip tracking: the vehicle carries the arm near the figure, the arm closes the
loop on the tip.

Why this split (issue 5, "whole-body tip tracking"): the vehicle's position is the slow, coarse
actuator (centimetres of error in flight, a nonholonomic unicycle on a surface), the arm the fast,
fine one (servo loops of 20 ms, encoders of 0.09 deg, 0.27 m of reach). So the vehicle flies or
rolls a path that keeps the figure inside the arm's workspace (companion/reference/mission.py),
and every tick the arm is sent to the joint angles that put the tip on the figure *for the
vehicle where the estimator says it is*: the vehicle's tracking error drops out of the drawing
up to the estimator's error, the servo lag and the arm's reach. The lag is met by aiming at the
pose predicted `lead_s` ahead (constant velocity and body rate), where the servos will be when
they get there.

The pen presses `press_m` into the surface (a position-servoed arm against a stiff surface: the
press sets the force); the surface's push on the pen, `pen_force_n` along the normal, is fed to
the vehicle's controllers with the arm's reaction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from companion.config.schema import config, param
from companion.dynamics.arm import ArmModel
from companion.dynamics.frames import Quat, Vec3, qexp, qmul, qrotate_inv

MAX_RESEED_SWING_RAD = 0.4  # a reseeded IK solution further than this would swing the arm (and
# its reaction would shake the vehicle off the surface): not taken


@config
class TipConfig:
    press_m: float = param(0.003, "m", 0.0, 0.02,
                           "how far the pen is aimed into the surface: with a "
                           "spring-loaded holder of ~1 N/mm this sets its force, and covers "
                           "the arm's mount and calibration errors of a few mm")
    pen_force_n: float = param(3.0, "N", 0.0, 30.0,
                               "expected push of the surface on the pen, along the normal "
                               "(fed forward to the vehicle's controllers)")
    lead_s: float = param(0.025, "s", 0.0, 0.2,
                          "aim at the vehicle pose predicted this far ahead (servo lag + bus)")
    correct: bool = param(True, "", desc="close the loop on the tip with the arm (false: the "
                          "arm holds the nominal pose, the vehicle alone draws)")
    aerial_standoff_m: float = param(0.03, "m", 0.0, 0.3,
                                     "drawing in flight: the wheel rims stay this far off the "
                                     "surface")
    pen_down_s: float = param(0.4, "s", 0.0, 5.0,
                               "a drawing starts by holding still this long while the arm puts "
                               "the pen on the figure's start (not scored as drawing)")
    pen_lift_m: float = param(0.01, "m", 0.0, 0.1,
                              "putting the pen down on a stroke's start, it is carried this "
                              "far off the surface")
    pen_move_mps: float = param(0.25, "m/s", 0.01, 2.0,
                                "... at up to this speed (the pen-down lasts at least "
                                "pen_down_s)")
    heading_margin_deg: float = param(3.0, "deg", 0.0, 45.0,
                                      "the lens keeps its heading this far inside the band "
                                      "the terrestrial controller may steer in (room to "
                                      "correct)")
    arm_across_m: float = param(0.07, "m", 0.0, 0.3,
                                "a stroke on a surface at most twice this wide is rolled "
                                "straight, the arm drawing its width across the body (the arm "
                                "reaches ~0.10 m across at the wheels' distance)")
    drawing_normal_force_n: float = param(10.0, "N", 0.0, 50.0,
                                          "drawing on a surface, the wheels press at least "
                                          "this hard: their side friction (mu_s N, ~6 N) "
                                          "holds the pen's drag and the arm's reaction "
                                          "across them (at 2 N they slid sideways)")
    joint_centring_radps: float = param(1.5, "rad/s", 0.0, 6.0,
                                        "while tracking, the arm's spare (4th) degree of "
                                        "freedom moves joints 2-4 away from their limits this "
                                        "fast from a limit (0: off; ArmModel.centring_step)")
    lens_stretch: float = param(1.25, "", 1.0, 3.0,
                                "the lens' height over the figure's: the vehicle rolls this "
                                "much further up and down than the tip (the arm reaches ~0.17 m "
                                "along the heading but only ~0.10 m across it), so a smaller "
                                "heading gives the same width")
    lens_rate_frac: float = param(0.7, "", 0.05, 1.0,
                                  "the lens turns the vehicle's heading at most this fraction "
                                  "of the controller's rate limit on its surface (the rest is "
                                  "room to correct)")
    max_heading_deg: float = param(30.0, "deg", 0.0, 90.0,
                                   "drawing on a surface: the vehicle's path keeps its heading "
                                   "within this of the uphill direction (on a wall, a sideways "
                                   "heading would hang the weight on the wheels' side friction)")


@dataclass(frozen=True, slots=True)
class TipGoal:
    q: tuple[float, ...]
    p_b: Vec3  # the tip target in the body frame (at the predicted pose)
    error_m: float  # IK residual: > 0 when the target is out of reach


class TipTracker:
    def __init__(self, cfg: TipConfig, model: ArmModel, dt_s: float):
        self.cfg = cfg
        self.model = model
        self.centring_step = cfg.joint_centring_radps * dt_s  # per call (one a tick)
        self.q: np.ndarray | None = None
        self.out_of_reach = 0  # ticks whose target the arm could not reach

    def reset(self) -> None:
        self.q = None

    def update(self, p_w: Vec3, v_w: Vec3, q_wb: Quat, omega_b: Vec3, tip_w: Vec3,
               n_w: Vec3, q_now, p_ref_w: Vec3) -> TipGoal:
        """Joint goals putting the tip at `tip_w` (on the surface of normal `n_w`, pressed in
        by `press_m`) for the vehicle predicted `lead_s` ahead of the estimate.

        Only the in-plane part of the vehicle's error is corrected; along the normal the arm
        reaches for the vehicle's reference (`p_ref_w`). Correcting the normal too would close
        a loop through the pen's stiff contact (1e4 N/m on 2.4 kg is ~65 rad/s) behind the
        servos' ~25 ms of lag: 1.6 rad of phase, and it oscillates. Left open, the pen is a
        passive spring between the vehicle and the surface, and the drawing is judged in
        the plane anyway."""
        c = self.cfg
        L = c.lead_s
        p_pred = [p_w[i] + v_w[i] * L for i in range(3)]
        off = sum((p_pred[i] - p_ref_w[i]) * n_w[i] for i in range(3))
        p_pred = tuple(p_pred[i] - off * n_w[i] for i in range(3))
        q_pred = qmul(q_wb, qexp(omega_b[0] * L, omega_b[1] * L, omega_b[2] * L))
        target = tuple(tip_w[i] - c.press_m * n_w[i] - p_pred[i] for i in range(3))
        p_b = qrotate_inv(q_pred, target)
        if self.q is None:
            q0 = np.asarray(q_now, dtype=float)
        else:  # the spare joint steered away from the limits first (ArmModel.centring_step)
            q0 = self.model.centring_step(self.q, self.centring_step) if self.centring_step \
                else self.q
        res = self.model.ik_tip_b(p_b, q0=q0, tol_m=2e-6, max_iter=12, restarts=0)
        if not res.reached and res.error_m > 1e-3:
            # the warm start can sit in a joint limit of the redundant chain: try the seeds,
            # and keep the better unless it swings the arm far (a jump the servos would chase)
            alt = self.model.ik_tip_b(p_b, q0=q0, tol_m=2e-6, max_iter=40, restarts=8)
            swing = float(np.max(np.abs(np.asarray(alt.q) - np.asarray(q0))))
            if alt.error_m < 0.5 * res.error_m and swing < MAX_RESEED_SWING_RAD:
                res = alt
        if not res.reached:
            self.out_of_reach += 1
        self.q = np.asarray(res.q, dtype=float)
        return TipGoal(tuple(float(x) for x in res.q), p_b, float(res.error_m))
