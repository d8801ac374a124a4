"""Named joints in SI units on top of the bus: calibration, limits, torque, a safe start.

Conversions live here and only here: q = direction * (ticks * 2pi/4096 - offset_rad), so
``offset_rad`` is the raw servo angle at joint zero (pi = the centre tick 2048). Time is
integer nanoseconds, passed in; nothing here reads a clock.

Safety: ``start()`` reads where the joints are, writes those positions as goals *before*
enabling torque (a servo's goal register may hold anything), and ``step()`` slews every goal
at most ``max_speed_rad_s`` from the last goal actually sent, so a far target is approached,
never jumped to. ``step()`` returns the command it actually applied.
"""

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from .bus import Bus, CycleResult
from .protocol.tables import MODELS, TICK_RAD


@dataclass(frozen=True)
class Joint:
    name: str
    id: int
    model: str = "STS3215"
    offset_rad: float = math.pi  # raw angle at joint zero
    direction: int = 1  # +1 or -1
    min_rad: float = -math.pi / 2
    max_rad: float = math.pi / 2
    max_speed_rad_s: float = 1.0  # goal slew limit

    def __post_init__(self) -> None:
        if self.direction not in (1, -1):
            raise ValueError(f"{self.name}: direction must be +1 or -1")
        if not self.min_rad < self.max_rad:
            raise ValueError(f"{self.name}: min_rad must be below max_rad")
        if self.model not in MODELS:
            raise ValueError(f"{self.name}: unknown model {self.model}")

    @property
    def table(self):
        return MODELS[self.model]

    def to_rad(self, ticks: int) -> float:
        return self.direction * (ticks * TICK_RAD - self.offset_rad)

    def to_ticks(self, rad: float) -> int:
        return round((self.direction * rad + self.offset_rad) / TICK_RAD)

    def rate_to_si(self, raw: int) -> float:
        return self.direction * raw * self.table["present_velocity"].scale


@dataclass(frozen=True, slots=True)
class JointReading:
    position_rad: float
    velocity_rad_s: float
    t_ns: int


@dataclass(frozen=True, slots=True)
class ArmFeedback:
    t_ns: int  # caller's time of the cycle
    joints: Mapping[str, JointReading | None]  # None: no fresh reading this cycle
    age_ns: Mapping[str, int | None]  # age of the last good reading, bus clock
    lost: tuple[str, ...]
    error: str | None


@dataclass(frozen=True, slots=True)
class AppliedCommand:
    t_ns: int
    goals_rad: Mapping[str, float]  # what was put on the wire (after limits and slew)
    limited: frozenset[str]  # joints whose target was clamped to a joint limit
    slewed: frozenset[str]  # joints whose goal was held back by the speed limit
    delivered: bool  # False if the port failed: the servos kept their previous goals


class StartError(RuntimeError):
    """The arm could not be read reliably enough to enable torque safely."""


class ServoArm:
    def __init__(self, bus: Bus, joints: Sequence[Joint]) -> None:
        self.bus, self.joints = bus, {j.name: j for j in joints}
        for j in joints:
            if j.table.protocol != bus.table.protocol:
                raise ValueError(f"{j.name}: {j.model} does not speak {bus.table.protocol}")
            if j.id not in bus.ids:
                raise ValueError(f"{j.name}: id {j.id} is not polled by the bus")
        self._goal: dict[str, float] | None = None
        self._t_ns: int | None = None

    def torque(self, on: bool) -> dict[str, bool]:
        """Enable or disable torque; per joint whether the servo acknowledged."""
        out = {}
        for name, j in self.joints.items():
            reg = j.table["torque_enable"]
            out[name] = self.bus.write(j.id, reg.addr, reg.encode(1 if on else 0)) is not None
        if not on:
            self._goal = None
        return out

    def read(self, t_ns: int) -> ArmFeedback:
        return self._feedback(t_ns, self.bus.cycle())

    def start(self, t_ns: int, attempts: int = 10) -> ArmFeedback:
        """Read every joint, hold it where it is, then enable torque. Raises StartError."""
        seen: dict[str, JointReading] = {}
        fb = None
        for _ in range(attempts):
            fb = self.read(t_ns)
            seen.update({n: r for n, r in fb.joints.items() if r is not None})
            if len(seen) == len(self.joints):
                break
        else:
            missing = sorted(set(self.joints) - set(seen))
            raise StartError(f"no reading from {missing} after {attempts} cycles"
                             + (f" ({fb.error})" if fb and fb.error else ""))
        hold = {n: seen[n].position_rad for n in self.joints}
        res = self.bus.cycle(self._ticks(hold))
        if res.error:
            raise StartError(f"could not write holding goals: {res.error}")
        acks = self.torque(True)
        if not all(acks.values()):
            self.torque(False)
            raise StartError(f"torque enable not acknowledged by "
                             f"{sorted(n for n, ok in acks.items() if not ok)}")
        self._goal, self._t_ns = hold, t_ns
        return self._feedback(t_ns, res)

    def step(self, t_ns: int, targets: Mapping[str, float | None]) -> tuple[AppliedCommand,
                                                                         ArmFeedback]:
        """Move toward ``targets`` (rad; missing or None = hold), one bus cycle."""
        if self._goal is None or self._t_ns is None:
            raise RuntimeError("call start() before step()")
        dt = max(0, t_ns - self._t_ns) * 1e-9
        goals, limited, slewed = {}, set(), set()
        for name, j in self.joints.items():
            last = self._goal[name]
            target = targets.get(name)
            target = last if target is None or not math.isfinite(target) else target
            clamped = min(j.max_rad, max(j.min_rad, target))
            if clamped != target:
                limited.add(name)
            step = j.max_speed_rad_s * dt
            goal = last + min(step, max(-step, clamped - last))
            if goal != clamped:
                slewed.add(name)
            goals[name] = goal
        res = self.bus.cycle(self._ticks(goals))
        delivered = res.error is None
        if delivered:
            self._goal = goals
        self._t_ns = t_ns
        applied = AppliedCommand(t_ns, goals if delivered else dict(self._goal),
                                 frozenset(limited), frozenset(slewed), delivered)
        return applied, self._feedback(t_ns, res)

    def _ticks(self, goals: Mapping[str, float]) -> dict[int, int]:
        return {self.joints[n].id: self.joints[n].to_ticks(q) for n, q in goals.items()}

    def _feedback(self, t_ns: int, res: CycleResult) -> ArmFeedback:
        joints, ages, lost = {}, {}, []
        for name, j in self.joints.items():
            r = res.fresh.get(j.id)
            joints[name] = None if r is None else JointReading(
                j.to_rad(r.position), j.rate_to_si(r.velocity), t_ns)
            ages[name] = res.age_ns.get(j.id)
            if j.id in res.lost:
                lost.append(name)
        return ArmFeedback(t_ns, joints, ages, tuple(lost), res.error)
