"""`preflight(link)`: read the PX4 parameters the companion depends on and say what to change.

Each finding is "ok" or "warning" with the fix. What is checked and why:
- MAV_TYPE must be 2 (quadrotor): PX4's `fill_thrust()` drops the scalar thrust of
  SET_ATTITUDE_TARGET for MAV_TYPE GENERIC, so the vehicle would get no thrust in offboard.
- COM_OF_LOSS_T: the offboard-loss failsafe delay; at a 250 Hz stream 0.1-1.0 s is sensible.
- EKF2_EV_CTRL must fuse horizontal and vertical position and yaw (bits 1, 2, 8: 11); we send
  no velocity, so bit 4 asks for data that never comes.
- EKF2_HGT_REF = 3: height from vision, not the barometer, indoors under mocap.
- EKF2_EV_DELAY: the mocap latency PX4 has to allow for (compared when it is known).
- MC_ROLL_P / MC_PITCH_P / MC_ROLLRATE_P/I / MC_PITCHRATE_P/I: the companion's torque
  feed-forward and gains assume these (its `px4` config section); a mismatch detunes it.
- IMU_GYRO_RATEMAX: the rate loop frequency the companion's model of PX4 assumes.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass

from companion.adapters.px4.link import Px4Error, Px4Link

PARAMS = ("MAV_TYPE", "COM_OF_LOSS_T", "EKF2_EV_CTRL", "EKF2_HGT_REF", "EKF2_EV_DELAY",
          "MC_ROLL_P", "MC_PITCH_P", "MC_ROLLRATE_P", "MC_ROLLRATE_I", "MC_PITCHRATE_P",
          "MC_PITCHRATE_I", "IMU_GYRO_RATEMAX")

_GAINS = {"MC_ROLL_P": "mc_roll_p", "MC_PITCH_P": "mc_pitch_p",
          "MC_ROLLRATE_P": "mc_rollrate_p", "MC_ROLLRATE_I": "mc_rollrate_i",
          "MC_PITCHRATE_P": "mc_pitchrate_p", "MC_PITCHRATE_I": "mc_pitchrate_i"}


@dataclass(frozen=True, slots=True)
class Finding:
    param: str
    value: float | int | None  # None: could not be read
    level: str  # "ok" | "warning"
    message: str


async def preflight(link: Px4Link, loop_model=None, ev_delay_ms: float | None = None,
                    min_gyro_rate_hz: float = 400.0, gain_tol: float = 0.05,
                    timeout_s: float = 1.5) -> list[Finding]:
    """`loop_model`: the companion's `Px4LoopModel` (PX4 gains it assumes), or None to skip
    the gain comparison. `ev_delay_ms`: the measured mocap latency, or None."""

    async def read(name: str):
        try:
            return await link.read_param(name, timeout_s)
        except Px4Error:
            return None

    values = dict(zip(PARAMS, await asyncio.gather(*(read(p) for p in PARAMS)), strict=True))
    out: list[Finding] = []

    def ok(p, msg="ok"):
        out.append(Finding(p, values[p], "ok", msg))

    def warn(p, msg):
        out.append(Finding(p, values[p], "warning", msg))

    for p, v in values.items():
        if v is None:
            warn(p, "could not be read: check the link, and the firmware (names of PX4 >= 1.14; "
                    "older: EKF2_AID_MASK, EKF2_HGT_MODE)")
            continue
        if p == "MAV_TYPE":
            if v == 2:
                ok(p, "quadrotor")
            else:
                warn(p, f"is {v}; set MAV_TYPE=2 (quadrotor): GENERIC (0) makes PX4 drop the "
                        "offboard thrust")
        elif p == "COM_OF_LOSS_T":
            if 0.1 <= v <= 1.0:
                ok(p, f"offboard loss failsafe after {v:.2f} s")
            else:
                warn(p, f"is {v:.2f} s; set COM_OF_LOSS_T between 0.1 and 1.0 s (0.5 s: a "
                        "stalled companion is caught quickly, a VM hiccup is not)")
        elif p == "EKF2_EV_CTRL":
            if int(v) & 11 == 11 and not int(v) & 4:
                ok(p, "vision horizontal + vertical position and yaw")
            else:
                warn(p, f"is {int(v)}; set EKF2_EV_CTRL=11 (horizontal and vertical position, "
                        "yaw; no velocity: the companion sends none)")
        elif p == "EKF2_HGT_REF":
            if int(v) == 3:
                ok(p, "height from vision")
            else:
                warn(p, f"is {int(v)}; set EKF2_HGT_REF=3 (vision) under motion capture")
        elif p == "EKF2_EV_DELAY":
            if ev_delay_ms is None:
                ok(p, f"{v:.0f} ms (mocap latency unknown here: not compared)")
            elif abs(v - ev_delay_ms) <= max(5.0, 0.3 * ev_delay_ms):
                ok(p, f"{v:.0f} ms, measured latency {ev_delay_ms:.0f} ms")
            else:
                warn(p, f"is {v:.0f} ms; set EKF2_EV_DELAY={ev_delay_ms:.0f} (the measured mocap "
                        "latency; needs a reboot)")
        elif p in _GAINS:
            if loop_model is None:
                ok(p, f"{v:.4g} (no companion model given: not compared)")
                continue
            want = getattr(loop_model, _GAINS[p])
            if abs(v - want) <= gain_tol * max(abs(want), 1e-9):
                ok(p, f"{v:.4g} as the companion assumes")
            else:
                warn(p, f"is {v:.4g}, the companion assumes {want:.4g}: set {p}={want:.4g} or "
                        f"change the companion's px4.{_GAINS[p]}")
        elif p == "IMU_GYRO_RATEMAX":
            if v >= min_gyro_rate_hz:
                ok(p, f"rate loop at {v} Hz")
            else:
                warn(p, f"is {v} Hz; set IMU_GYRO_RATEMAX>={min_gyro_rate_hz:.0f} (the rate "
                        "loop the companion's model of PX4 assumes)")
    return out
