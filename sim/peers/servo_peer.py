"""HIL servo peer: servo_driver's emulator on a pseudo-terminal, its servos played by a `SimArm`.

The companion's live adapter opens `peer.path` and talks to it byte for byte as to the real bus.
Goals written on the bus (SYNC_WRITE / WRITE of goal_position, honoured only while torque is on)
become `SimArm.set_goals`; every read samples the present position / speed registers from the
arm's latest published state. Ticks <-> radians go through the same servo_driver `Joint`s (ids,
offset, direction) the adapter uses, so a calibration mismatch shows up as a wrong pose.

Two ways to run the physics:
- inside a real-time simulator: call `sync()` right after each `SimArm.step` on the physics
  thread (it publishes q, qd to the registers and hands pending goals to the arm, which applies
  them from its next step: at most one physics step later, as a bus write reaching a servo);
- standalone: `start_physics(rate_hz=500)` steps the arm on a still base (no vehicle) against
  the wall clock in its own thread, calling `sync()` after each step.

Register feed: the STS encoder is single-turn (present position wraps at 4096 ticks, as on the
real servo), Dynamixel's is multi-turn (signed 32 bit). Speed is the register's own unit. The
profile's encoder noise (uniform integer ticks) is added per read. A servo whose torque is off is
not modelled as limp: the arm holds (the truth servo model has no limp state).
The gripper (optional) maps its goal to open/closed at the midpoint between `gripper_open_rad`
and `gripper_closed_rad`, and reports the closure as an angle between them.
"""

from __future__ import annotations

import math
import random
import threading
import time
from collections import deque
from collections.abc import Sequence

from servo_driver.emulator import EmulatedServo, Emulator
from servo_driver.servos import Joint
from sim.arm import SimArm

_STILL = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
_ZERO = (0.0, 0.0, 0.0)


class ServoPeer:
    def __init__(self, arm: SimArm, joints: Sequence[Joint], gripper: Joint | None = None, *,
                 gripper_open_rad: float = 0.0, gripper_closed_rad: float = 1.0,
                 baud: int = 1_000_000, return_delay_s: float = 0.0,
                 noise_ticks: int | None = None, seed: int = 0, link_path: str | None = None,
                 history: int = 0, **emulator_kw):
        """`joints`: the arm's joints 1..4 in the arm model's order. `noise_ticks`: None takes
        the arm profile's. `history`: keep that many published truth states (t_ns, q, qd) on
        the monotonic clock, for tests. Further keywords go to `Emulator` (faults, wire model)."""
        if len(joints) != len(arm.servos):
            raise ValueError(f"expected {len(arm.servos)} joints, got {len(joints)}")
        if gripper is not None and not arm.has_gripper:
            raise ValueError("a gripper joint was given but the simulated arm has none")
        self.arm, self.joints, self.gripper = arm, tuple(joints), gripper
        self.grip_open, self.grip_closed = gripper_open_rad, gripper_closed_rad
        everyone = [*self.joints, *((gripper,) if gripper else ())]
        self._joint = {j.id: j for j in everyone}
        self._index = {j.id: i for i, j in enumerate(self.joints)}
        self.emulator = Emulator([EmulatedServo(j.id, j.table) for j in everyone], baud=baud,
                                 return_delay_s=return_delay_s, seed=seed, link_path=link_path,
                                 **emulator_kw)
        self.emulator.on_sample = self._on_sample
        self.emulator.on_write = self._on_write
        self.noise_ticks = arm.noise_ticks if noise_ticks is None else noise_ticks
        self._rng = random.Random(seed)
        self._lock = threading.Lock()  # registers-to-be vs the emulator thread
        self._present: dict[int, tuple[int, int]] = {}
        self._sent: dict[int, int] = {}  # goal register last forwarded, per id
        self._pending: list[float] | None = None
        self._goals = list(arm.q)
        self._grip_pending: bool | None = None
        self.history: deque | None = deque(maxlen=history) if history else None
        self.goals_forwarded = 0
        self.samples = 0
        self.physics_steps = 0
        self.physics_slips = 0  # wall time the standalone physics dropped (could not keep up)
        self._phys_stop = threading.Event()
        self._phys: threading.Thread | None = None
        self.sync()  # the registers show the arm's initial pose before anyone reads

    @property
    def path(self) -> str:
        return self.emulator.path

    # ---- lifecycle -----------------------------------------------------------------------
    def start(self) -> ServoPeer:
        self.emulator.start()
        return self

    def stop(self) -> None:
        self.stop_physics()
        self.emulator.stop()

    def __enter__(self) -> ServoPeer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # ---- physics -------------------------------------------------------------------------
    def sync(self) -> None:
        """Call on the physics thread after each `SimArm.step`: goals in, state out."""
        arm = self.arm
        with self._lock:
            pending, self._pending = self._pending, None
            grip, self._grip_pending = self._grip_pending, None
        if pending is not None:
            arm.set_goals(tuple(pending), arm.t_s)
            self.goals_forwarded += 1
        if grip is not None:
            arm.set_gripper(grip, arm.t_s)
        q, qd = arm.q, arm.qd
        present = {}
        for i, j in enumerate(self.joints):
            present[j.id] = self._ticks(j, q[i], qd[i])
        if self.gripper is not None:
            span = self.grip_closed - self.grip_open
            g = self.grip_open + arm.gripper_closure * span
            present[self.gripper.id] = self._ticks(self.gripper, g, 0.0)
        with self._lock:
            self._present = present
            if self.history is not None:  # stamped inside the lock: ordered with every read
                self.history.append((time.monotonic_ns(), q, qd))

    def start_physics(self, rate_hz: float = 500.0, max_catchup_steps: int = 50) -> None:
        """Step the arm on a still base at `rate_hz` against the wall clock (own thread). A late
        wake-up is made up with several steps, at most `max_catchup_steps`; beyond, wall time
        is dropped and counted in `physics_slips` (the arm then lags real time)."""
        if self._phys is not None:
            raise RuntimeError("the physics thread is already running")
        dt = 1.0 / rate_hz
        self._phys_stop.clear()

        def loop() -> None:
            t0 = time.monotonic()
            done = 0
            while not self._phys_stop.is_set():
                due = int((time.monotonic() - t0) / dt)
                if due - done > max_catchup_steps:
                    self.physics_slips += 1
                    done = due - max_catchup_steps
                while done < due:
                    self.arm.step(dt, _STILL, _ZERO, _ZERO, _ZERO)
                    self.physics_steps += 1
                    done += 1
                self.sync()
                self._phys_stop.wait(max(0.0, t0 + (done + 1) * dt - time.monotonic()))

        self._phys = threading.Thread(target=loop, name="servo-peer-physics", daemon=True)
        self._phys.start()

    def stop_physics(self) -> None:
        if self._phys is not None:
            self._phys_stop.set()
            self._phys.join(timeout=5)
            self._phys = None

    # ---- emulator hooks (emulator thread) ------------------------------------------------
    def _on_write(self, servo: EmulatedServo) -> None:
        if not servo.torque_enabled:
            return
        g = servo.goal_position
        if self._sent.get(servo.id) == g:
            return
        self._sent[servo.id] = g
        j = self._joint[servo.id]
        rad = j.to_rad(g)
        with self._lock:
            if j is self.gripper:
                self._grip_pending = abs(rad - self.grip_closed) < abs(rad - self.grip_open)
            else:
                self._goals[self._index[servo.id]] = rad
                self._pending = list(self._goals)

    def _on_sample(self, servo: EmulatedServo, t_ns: int) -> None:
        with self._lock:
            pos, vel = self._present[servo.id]
        n = self.noise_ticks
        if n:
            pos += self._rng.randint(-n, n)
            if servo.table.protocol == "sts":
                pos %= servo.table.ticks_per_rev
        servo.set_present(pos, vel)
        self.samples += 1

    def _ticks(self, j: Joint, q: float, qd: float) -> tuple[int, int]:
        pos = j.to_ticks(q)
        table = j.table
        if table.protocol == "sts":
            pos %= table.ticks_per_rev  # single-turn magnetic encoder
        vreg = table["present_velocity"]
        vmax = (1 << 15) - 1 if vreg.encoding == "sm15" else (1 << 31) - 1
        vel = round(j.direction * qd / vreg.scale) if math.isfinite(qd) else 0
        return pos, max(-vmax, min(vmax, vel))
