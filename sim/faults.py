"""Scripted faults (`sim.faults`, `FaultProfile`): what the simulator does to the companion's inputs
and to its host so that a scenario can dry-run a failure. Deterministic: only the message stamps
and the simulated time decide, and a fault draws no random numbers (a run with a fault shares
every sensor noise sample with the run without it).
"""

from __future__ import annotations

import dataclasses
import math

from companion.msgs import ImuSample, MocapPose
from sim.profile import FaultProfile

_ABSURD_M = 1.0e4  # a position no mocap volume holds
_ABSURD_MPS2 = 1.0e3  # over 100 g


def _ns(windows) -> tuple[tuple[int, int], ...]:
    return tuple((round(a * 1e9), round((a + d) * 1e9)) for a, d in windows)


def _inside(windows, t_ns: int) -> bool:
    return any(a <= t_ns < b for a, b in windows)


class MheFault(RuntimeError):
    """What a scripted MHE failure raises."""


class Faults:
    def __init__(self, prof: FaultProfile):
        self.imu_stalls = _ns(prof.imu_stalls)
        self.imu_corrupt = _ns(prof.imu_corrupt)
        self.mocap_corrupt = _ns(prof.mocap_corrupt)
        self.tick_stalls = _ns(prof.tick_stalls)
        self.mhe_raises = _ns(prof.mhe_raises)
        self.value = {"nan": math.nan, "inf": math.inf}.get(prof.corrupt_value)
        self.injected = dict.fromkeys(("imu_dropped", "imu_corrupted", "mocap_corrupted",
                                       "ticks_skipped", "mhe_raised"), 0)

    @property
    def any(self) -> bool:
        return bool(self.imu_stalls or self.imu_corrupt or self.mocap_corrupt
                    or self.tick_stalls or self.mhe_raises)

    def imu(self, msg: ImuSample) -> ImuSample | None:
        t = msg.header.stamp_ns
        if _inside(self.imu_stalls, t):
            self.injected["imu_dropped"] += 1
            return None
        if _inside(self.imu_corrupt, t):
            self.injected["imu_corrupted"] += 1
            a = msg.accel_b
            bad = self.value if self.value is not None else _ABSURD_MPS2
            return dataclasses.replace(msg, accel_b=(a[0], a[1], bad))
        return msg

    def mocap(self, msg: MocapPose) -> MocapPose:
        if msg.valid and _inside(self.mocap_corrupt, msg.header.stamp_ns):
            self.injected["mocap_corrupted"] += 1
            p = msg.p_w
            bad = self.value if self.value is not None else _ABSURD_M
            return dataclasses.replace(msg, p_w=(p[0], bad, p[2]))
        return msg

    def wrap_sensors(self, imu, mocap) -> None:
        """For the HIL dry run, whose peers sample the sensor models themselves: IMU samples
        through `imu` (None: not sent) and mocap poses through `mocap`."""
        imu_sample, mocap_sample = imu.sample, mocap.sample
        if self.imu_stalls or self.imu_corrupt:
            imu.sample = lambda t_ns, veh: self.imu(imu_sample(t_ns, veh))
        if self.mocap_corrupt:
            def pose(t_ns, veh):
                m = mocap_sample(t_ns, veh)
                return None if m is None else self.mocap(m)

            mocap.sample = pose

    def tick_stalled(self, t_ns: int) -> bool:
        if _inside(self.tick_stalls, t_ns):
            self.injected["ticks_skipped"] += 1
            return True
        return False

    def wrap_mhe(self, mhe, now_ns) -> None:
        """Make `mhe.solve` raise inside the `mhe_raises` windows (`now_ns()`: simulated time)."""
        if not self.mhe_raises:
            return
        solve = mhe.solve

        def faulty():
            if _inside(self.mhe_raises, now_ns()):
                self.injected["mhe_raised"] += 1
                raise MheFault("scripted MHE failure (sim.faults.mhe_raises)")
            return solve()

        mhe.solve = faulty
