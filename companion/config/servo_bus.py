"""Parameters of the servo-bus adapter, apart from the adapter so that the configuration can be
loaded (and checked) without pulling in the serial and threading machinery."""

from __future__ import annotations

import math

from companion.config.schema import config, param
from servo_driver.protocol.tables import MODELS

Vec4 = tuple[float, float, float, float]
_MODEL_NAMES = tuple(MODELS)
_PI = math.pi


@config
class ServoBusConfig:
    port: str = param("/dev/serial/by-id/usb-servo-bus", "",
                      desc="serial device of the bus adapter (a /dev/serial/by-id name keeps "
                           "pointing at the adapter after a replug)")
    protocol: str = param("sts", "", choices=("sts", "dxl"),
                          desc="Feetech STS or Dynamixel Protocol 2.0")
    baud: int = param(1_000_000, "bit/s", 9600, 4_500_000, "bus rate")
    models: tuple[str, str, str, str] = param(("STS3215",) * 4, "", choices=_MODEL_NAMES,
                                              desc="servo model of joints 1..4")
    offset_rad: Vec4 = param((_PI,) * 4, "rad", 0.0, 2 * _PI,
                             "raw servo angle at joint zero, joints 1..4 (pi = centre tick)")
    direction: tuple[int, int, int, int] = param((1, 1, 1, 1), "", -1, 1,
                                                 "+1 or -1: joint angle sign vs servo angle")
    gripper_model: str = param("STS3215", "", choices=_MODEL_NAMES, desc="gripper servo model")
    gripper_offset_rad: float = param(_PI, "rad", 0.0, 2 * _PI, "raw gripper angle at zero")
    gripper_direction: int = param(1, "", -1, 1, "+1 or -1")
    gripper_min_rad: float = param(-0.5, "rad", -3.2, 3.2, "gripper goal lower limit")
    gripper_max_rad: float = param(1.5, "rad", -3.2, 3.2, "gripper goal upper limit")
    gripper_speed_rad_s: float = param(6.0, "rad/s", 0.1, 50.0, "gripper goal slew limit")
    rate_hz: float = param(250.0, "Hz", 10.0, 1000.0, "control cycles per second")
    lost_after: int = param(3, "cycle", 1, 100,
                            "a servo is lost after this many silent cycles in a row...")
    lost_after_s: float = param(0.05, "s", 0.0, 1.0,
                                "...spanning this long (a loaded host's late cycles are not a "
                                "dead servo)")
    back_after: int = param(3, "cycle", 1, 100,
                            "a lost servo is back after this many fresh readings in a row")
    return_delay_s: float = param(0.0, "s", 0.0, 0.001,
                                  "servo Return Delay Time (set 0 on the servos: DXL ships 500 us)")
    turnaround_s: float = param(50e-6, "s", 0.0, 0.001, "servo processing before it answers")
    adapter_latency_s: float = param(1e-3, "s", 0.0, 0.02,
                                     "USB adapter latency timer (FTDI: 1 ms after the udev rule)")
    margin_s: float = param(1e-3, "s", 0.0, 0.01, "host scheduling slack of a reply deadline")
    echo: bool = param(False, "", desc="the adapter hands our own bytes back (no echo suppression)")
    reconnect_interval_s: float = param(0.2, "s", 0.01, 10.0, "between reopen attempts")
    start_attempts: int = param(10, "cycle", 1, 1000, "read cycles a safe start may take")
    start_retry_s: float = param(0.5, "s", 0.01, 60.0, "wait after a failed safe start")
    safe_pose_rad: Vec4 = param((1.5708, 0.0, 0.0, 0.0), "rad", -6.3, 6.3,
                                "pose ramped to on stop (normally arm_control.failsafe_q_rad)")
    safe_gripper_rad: float | None = param(None, "rad", -3.2, 3.2,
                                           "gripper goal on stop; null: keep")
    stop_timeout_s: float = param(3.0, "s", 0.0, 30.0, "longest ramp to the safe pose on stop")
    stop_tolerance_rad: float = param(0.05, "rad", 0.001, 1.0,
                                      "the safe pose counts as reached within this, every joint")
    torque_off_on_stop: bool = param(False, "", desc="switch torque off after the safe pose "
                                     "(a limp arm falls: only on the ground)")

    def check(self) -> list[str]:
        out = []
        for i, d in enumerate(self.direction):
            if d not in (1, -1):
                out.append(f"direction[{i}]: must be +1 or -1, got {d}")
        if self.gripper_direction not in (1, -1):
            out.append(f"gripper_direction: must be +1 or -1, got {self.gripper_direction}")
        for name in (*self.models, self.gripper_model):
            if MODELS[name].protocol != self.protocol:
                out.append(f"model {name} does not speak {self.protocol}")
        if not self.gripper_min_rad < self.gripper_max_rad:
            out.append("gripper_min_rad must be below gripper_max_rad")
        return out
