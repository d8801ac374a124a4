"""Parameters of the live service: where PX4, the mocap, the servo bus and the ground link are,
and the flight's lifecycle. Part of the companion's config (`live:`); the lockstep simulator
ignores it."""

from __future__ import annotations

from companion.config.ground import GroundLinkConfig
from companion.config.schema import config, param, section
from companion.config.servo_bus import ServoBusConfig


@config
class Px4Config:
    url: str = param("udpin:0.0.0.0:14540", "",
                     desc="MAVLink link: udpin:HOST:PORT, udpout:HOST:PORT or /dev/ttyX:BAUD")
    connect_timeout_s: float = param(10.0, "s", 0.5, 600.0, "wait this long for PX4's heartbeat")
    prestream_s: float = param(1.0, "s", 0.5, 10.0,
                               "stream setpoints this long before asking for offboard")
    forward_mocap: bool = param(True, "", desc="forward mocap poses to EKF2 (ODOMETRY, VISION)")
    preflight: bool = param(True, "", desc="read PX4's parameters that matter and report them")
    resume_offboard: bool = param(True, "", desc="PX4's link back after a loss, PX4 still armed "
                                  "but out of offboard (its failsafe): once setpoints have "
                                  "streamed prestream_s again, ask for offboard and resume")
    imu_hz: float = param(250.0, "Hz", 50.0, 1000.0,
                          "HIGHRES_IMU rate asked of PX4 (the EKF predicts on each sample)")
    attitude_hz: float = param(50.0, "Hz", 0.0, 1000.0,
                               "ATTITUDE_QUATERNION rate asked of PX4: logged for comparison "
                               "only (the core flies on its own EKF), so kept low; 0: off")


@config
class MocapConfig:
    server: str = param("127.0.0.1", "", desc="Motive host (NatNet server)")
    local: str = param("0.0.0.0", "", desc="local address to bind")
    command_port: int = param(1510, "", 1, 65535, "NatNet command port")
    data_port: int = param(1511, "", 1, 65535, "NatNet data port")
    multicast: bool = param(False, "", desc="multicast (239.255.42.99) instead of unicast")
    up_axis: str = param("y", "", choices=("y", "z"), desc="Motive's streaming up axis")


@config
class TickConfig:
    """When the live service ticks. The latency that matters is the newest mocap pose's age when
    its setpoint leaves: on a fixed grid a 240 Hz pose waits 0-4 ms (its phase drifts through the
    250 Hz grid), so by default the tick is triggered by the pose itself, with the drift-free
    `tick_hz` grid as the fallback when poses stop (the EKF coasts on the IMU)."""

    trigger: str = param("mocap", "", choices=("mocap", "timer"),
                         desc="mocap: tick on each fresh pose of the EKF's body, within "
                         "min/max_interval_s; timer: the fixed tick_hz grid only")
    min_interval_s: float = param(0.002, "s", 0.0005, 0.004,
                                  "mocap trigger: no two ticks closer than this (a burst of "
                                  "poses after a stall is one tick; bounds the controllers' dt)")
    max_interval_s: float = param(0.006, "s", 0.004, 0.05,
                                  "mocap trigger: no fresh pose this long after a tick: tick "
                                  "anyway, then on the tick_hz grid until poses return (set "
                                  "about 1.5 mocap periods)")

    def check(self) -> list[str]:
        if not self.min_interval_s < self.max_interval_s:
            return [f"min_interval_s ({self.min_interval_s}) must be below max_interval_s "
                    f"({self.max_interval_s})"]
        return []


@config
class LiveConfig:
    px4: Px4Config = section(Px4Config, "PX4 link")
    mocap: MocapConfig = section(MocapConfig, "OptiTrack NatNet")
    use_servo_bus: bool = param(True, "", desc="drive the arm's servo bus (false: no arm I/O)")
    servo: ServoBusConfig = section(ServoBusConfig, "the arm's servo bus")
    ground: GroundLinkConfig = section(GroundLinkConfig, "the Zenoh ground link")
    tick: TickConfig = section(TickConfig, "when the live service ticks")
    estimator_timeout_s: float = param(20.0, "s", 1.0, 600.0,
                                       "give up if the estimator is not healthy by then")
    control_lost_abort_s: float = param(6.0, "s", 0.1, 60.0,
                                        "not in control (PX4 link down or out of offboard) this "
                                        "long in flight: abort, land and end the flight; a "
                                        "shorter loss resumes (live.px4.resume_offboard)")
    hold_wait_s: float = param(30.0, "s", 0.0, 600.0,
                               "in failsafe_hold (the mission abandoned: contact lost, attach "
                               "failed, a ground hold) hold this long for the ground to send a "
                               "mission, which is flown; then land and end the flight. Without "
                               "the ground link, or with the estimator unhealthy, land at once")
    land_wait_s: float = param(3.0, "s", 0.0, 120.0,
                               "after the mission: PX4 lands this long before the disarm")
    log_dir: str = param("logs", "", desc="where the MCAP logs go")
    shutdown_grace_s: float = param(10.0, "s", 0.5, 120.0,
                                    "first SIGTERM: land and flush within this; a second forces")
