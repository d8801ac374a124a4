"""Compensation of the arm's torque on the vehicle (^0n_0, eq. 13) through PX4's attitude
interface.

The companion cannot command a torque: PX4 takes an attitude and a thrust. But PX4's loops are
known (the parameters `companion preflight` reads): rate_sp = K_att * e_att, and the rate loop's
normalised torque is P_r * (rate_sp - w) + I with dI/dt = I_r * (rate_sp - w). An attitude
setpoint offset d therefore produces, while the vehicle stays put (w = 0, e_att = 0), the torque
G * (P_r * K_att * d + I), G being the physical torque of one unit of normalised command.

To cancel a disturbance torque n the rotors must give -n. At steady state PX4's own integrator
holds it; the integrator itself obeys dI/dt = I_r * K_att * d. Solving both, the offset is

    d = HP(-n / G) / (P_r * K_att),    HP(s) = T s / (1 + T s),   T = P_r / I_r,

i.e. the part of the torque that PX4's integrator has not taken over yet, turned into the attitude
error that makes PX4's proportional path produce it. A steady arm torque (the arm held out) thus
costs no steady tilt, and a moving arm's torque is met as it comes instead of after the attitude
has been knocked off and the integrator has wound up. Roll and pitch only: the arm's first joint
turns about y_b, and its yaw torques are small against PX4's yaw authority.
"""

from __future__ import annotations

import math

from companion.config.schema import config, param

Vec3 = tuple[float, float, float]


@config
class Px4LoopModel:
    """PX4's multicopter loop parameters as the companion assumes them (checked at preflight)."""

    mc_roll_p: float = param(6.5, "1/s", 0.0, 20.0, "MC_ROLL_P")
    mc_pitch_p: float = param(6.5, "1/s", 0.0, 20.0, "MC_PITCH_P")
    mc_rollrate_p: float = param(0.15, "", 0.0, 2.0, "MC_ROLLRATE_P")
    mc_rollrate_i: float = param(0.2, "", 0.0, 2.0, "MC_ROLLRATE_I")
    mc_pitchrate_p: float = param(0.15, "", 0.0, 2.0, "MC_PITCHRATE_P")
    mc_pitchrate_i: float = param(0.2, "", 0.0, 2.0, "MC_PITCHRATE_I")
    diagonal_m: float = param(0.330, "m", 0.1, 2.0, "motor-to-motor diagonal (quad X)")
    max_offset_deg: float = param(8.0, "deg", 0.0, 30.0,
                                  "largest attitude offset the torque feed-forward may send")


class TorqueFeedForward:
    def __init__(self, px4: Px4LoopModel, rotor_max_thrust_n: float):
        # quad X, each motor moved by at most 0.5 per unit command: G = 2 * (d / 2 / sqrt 2) * T
        self.gain_nm = 2.0 * (px4.diagonal_m / 2.0 / math.sqrt(2.0)) * rotor_max_thrust_n
        self.kp = (px4.mc_rollrate_p * px4.mc_roll_p, px4.mc_pitchrate_p * px4.mc_pitch_p)
        self.T = (px4.mc_rollrate_p / px4.mc_rollrate_i, px4.mc_pitchrate_p / px4.mc_pitchrate_i)
        self.max_offset = math.radians(px4.max_offset_deg)
        self.integ = [0.0, 0.0]  # the model of PX4's integrator (normalised torque)

    def reset(self) -> None:
        self.integ = [0.0, 0.0]

    def update(self, dt: float, torque_b: Vec3) -> Vec3:
        """Attitude offset (rotation vector, body axes) for the disturbance torque `torque_b`."""
        out = [0.0, 0.0]
        gain, integ, T, kp, lim = self.gain_nm, self.integ, self.T, self.kp, self.max_offset
        for i in (0, 1):
            need = -torque_b[i] / gain  # normalised torque the rotors must add
            hp = need - integ[i]
            integ[i] += hp * dt / T[i]  # dI/dt = I_r K_att d = (need - I) / T
            d = hp / kp[i]
            d = d if d < lim else lim  # max(-lim, min(lim, d)), NaN included
            out[i] = d if d > -lim else -lim
        return (out[0], out[1], 0.0)
