"""The live arm bus: `ArmBus` on servo_driver, one control cycle per period in a worker thread.

The bus is blocking I/O (a write, then reads bounded by a computed deadline), so it runs in its own
thread and the asyncio loop only ever sees `call_soon_threadsafe(put, ServoState)`. Each cycle
sends the latest `JointGoals` (through `ServoArm.step`: joint limits, then a slew limit from the
last goal actually sent) and reads every servo back. Ticks never leave servo_driver: calibration
(offset, direction) is handed to its `Joint`s and everything here is radians.

Start: servo_driver's safe start reads where the joints are, writes those positions as goals and
only then enables torque; the ramp toward the first goals follows from the slew limit. A start that
fails (a joint silent, port absent) is retried every `start_retry_s`, never raised.

Faults: a servo that stops answering is `fresh=False` at once and in `health().lost` after
`lost_after` cycles spanning `lost_after_s` (back after `back_after` fresh cycles in a row: a
loaded host's late cycles make no lost/back pairs); a vanished port fails each cycle fast until
the bus reopens it (`reconnect_interval_s`). A joint that answers again after being lost is
asked for its torque flag: a servo that browned out comes back limp with an arbitrary goal
register, and only a new safe start (hold where it is, then torque) re-enables it without a jump.

Stop: the worker ramps to `safe_pose_rad` (bounded by `stop_timeout_s`), then switches torque off
only if `torque_off_on_stop`; a hovering arm that goes limp can swing into the propellers.

Joint feed-forward `JointGoals.qd` is not sent: both servo families run their own position loop.
The gripper servo (`ArmModelConfig.gripper_servo_id`) rides in the same cycle; its reading is
`gripper_q`, outside `ServoState` whose q is the arm model's four joints.
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import math
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass

from companion.adapters.ports import Put
from companion.config.servo_bus import ServoBusConfig
from companion.core.clock import Clock, MonotonicClock
from companion.dynamics.arm_params import N_JOINTS, ArmModelConfig
from companion.msgs import Header, InputMsg, JointGoals, ServoState
from servo_driver.bus import Bus
from servo_driver.protocol.tables import MODELS
from servo_driver.servos import ArmFeedback, Joint, ServoArm, StartError
from servo_driver.transport import LinkTiming, PortGone, SerialPort

log = logging.getLogger(__name__)

Vec4 = tuple[float, float, float, float]
JOINT_NAMES = tuple(f"j{i + 1}" for i in range(N_JOINTS))
GRIPPER = "gripper"


def servo_joints(cfg: ServoBusConfig, arm: ArmModelConfig) -> tuple[tuple[Joint, ...],
                                                                    Joint | None]:
    """servo_driver's joints (ids, calibration, limits, slew) for the arm model's joints 1..4 in
    its order, and the gripper's if the arm has one. The HIL servo peer uses the same ones."""
    joints = tuple(
        Joint(JOINT_NAMES[i], arm.joint_servo_ids[i], cfg.models[i], cfg.offset_rad[i],
              cfg.direction[i], arm.q_min_rad[i], arm.q_max_rad[i], arm.qd_max_radps[i])
        for i in range(N_JOINTS))
    gripper = None
    if arm.gripper_servo_id is not None:
        gripper = Joint(GRIPPER, arm.gripper_servo_id, cfg.gripper_model, cfg.gripper_offset_rad,
                        cfg.gripper_direction, cfg.gripper_min_rad, cfg.gripper_max_rad,
                        cfg.gripper_speed_rad_s)
    return joints, gripper


@dataclass(frozen=True, slots=True)
class ServoBusHealth:
    state: str  # "idle", "starting", "running", "stopping", "stopped"
    cycle: int  # bus cycles so far (the unit of ServoState.header.seq)
    connected: bool  # the port is open
    lost: tuple[str, ...]  # joints (and "gripper") the bus declares lost (lost_after, _s)
    last_fresh_cycle: Mapping[str, int | None]  # cycle of each joint's last fresh reading
    lost_at_cycle: Mapping[str, int | None]  # cycle each joint was last declared lost
    error: str | None  # last port or start problem, None once the bus works again
    safe_pose_reached: bool | None = None  # after stop: did every joint arrive
    torque_off: bool | None = None  # after stop: torque off acknowledged by every servo

    @property
    def ok(self) -> bool:
        return self.state == "running" and self.connected and not self.lost


class ServoBusAdapter:
    """`ArmBus` on servo_driver. `run(put)` for the service; `start(put)` / `stop()` without
    asyncio (then `put` is called on the worker thread). The clock must be live (monotonic):
    the worker paces itself on it."""

    def __init__(self, cfg: ServoBusConfig, arm: ArmModelConfig, clock: Clock | None = None):
        self.cfg = cfg
        self.clock = clock or MonotonicClock()
        self.joints, self.gripper = servo_joints(cfg, arm)
        self._all = (*self.joints, *((self.gripper,) if self.gripper else ()))
        table = MODELS[cfg.models[0]]
        for j in self._all:  # one SYNC_READ block and goal register for every servo on the bus
            if (j.table["goal_position"] != table["goal_position"]
                    or j.table.extra["feedback"] != table.extra["feedback"]
                    or j.table["present_position"] != table["present_position"]):
                raise ValueError(f"{j.name}: {j.model} has another register layout than "
                                 f"{table.model}")
        ids = [j.id for j in self._all]
        timing = LinkTiming(cfg.baud, cfg.return_delay_s, cfg.turnaround_s,
                            cfg.adapter_latency_s, cfg.margin_s)
        self.bus = Bus(SerialPort(cfg.port, cfg.baud), table, ids, timing=timing,
                       lost_after=cfg.lost_after, lost_after_s=cfg.lost_after_s,
                       back_after=cfg.back_after, echo=cfg.echo,
                       reconnect_interval_s=cfg.reconnect_interval_s, clock=self.clock.now_ns)
        self.servos = ServoArm(self.bus, self._all)
        # the servos sample when the request has crossed the wire: the stamp is that moment
        g = table["goal_position"]
        fb_addr, fb_len = table.block(*table.extra["feedback"])
        codec = self.bus.codec
        tx = (len(codec.sync_write(g.addr, g.size, {i: bytes(g.size) for i in ids}))
              + len(codec.sync_read(fb_addr, fb_len + 1, ids)))
        self._tx_wire_ns = round(timing.wire_s(tx) * 1e9)
        self._period_ns = round(1e9 / cfg.rate_hz)
        # written by send_goals (caller's thread), read by the worker: one reference, swapped
        self._goals: JointGoals | None = None
        self._goals_received = 0
        self._goals_rejected = 0
        self._c = dict.fromkeys(("overruns", "states", "withheld", "undelivered", "starts",
                                 "start_failures", "restarts", "lost_events", "put_errors",
                                 "internal_errors"), 0)
        names = [j.name for j in self._all]
        self._q = [math.nan] * N_JOINTS
        self._qd = [0.0] * N_JOINTS
        self.gripper_q: float | None = None  # rad, last reading of the gripper servo
        self._last_fresh: dict[str, int | None] = dict.fromkeys(names)
        self._lost_at: dict[str, int | None] = dict.fromkeys(names)
        self._lost: set[str] = set()
        self._suspect: set[str] = set()  # answered again after being lost: torque unknown
        self._state = "idle"
        self._started = False
        self._next_start_ns: int | None = None
        self._error: str | None = None
        self._safe_reached: bool | None = None
        self._torque_off: bool | None = None
        self.latest: ServoState | None = None
        self._health = self._snapshot()
        self._put: Put | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop_req = threading.Event()
        self._thread: threading.Thread | None = None

    # ---- the port ------------------------------------------------------------------------
    async def run(self, put: Put) -> None:
        """Cycle the bus until cancelled; on cancellation the safe-pose stop runs to its end
        (off the loop) before this returns."""
        self.start(put, asyncio.get_running_loop())
        try:
            await asyncio.Event().wait()
        finally:
            await asyncio.to_thread(self.stop)

    def send_goals(self, goals: JointGoals) -> None:
        """Never blocks: the next cycle sends the latest goals. Malformed goals are counted and
        dropped (the arm keeps the previous ones)."""
        if len(goals.q) != N_JOINTS or not all(math.isfinite(q) for q in goals.q):
            self._goals_rejected += 1
            return
        self._goals_received += 1
        self._goals = goals

    def counters(self) -> dict[str, int]:
        out = dataclasses.asdict(self.bus.counters)
        out.update(self._c, goals_received=self._goals_received,
                   goals_rejected=self._goals_rejected)
        return out

    def health(self) -> ServoBusHealth:
        return self._health

    # ---- without asyncio -----------------------------------------------------------------
    def start(self, put: Put | None = None, loop: asyncio.AbstractEventLoop | None = None) -> None:
        """Start the worker. With `loop`, `put` runs on that loop; without, on the worker."""
        if self._thread is not None:
            raise RuntimeError("the servo bus adapter is already running")
        self._put, self._loop = put, loop
        self._stop_req.clear()
        self._state = "starting"
        self._thread = threading.Thread(target=self._work, name="servo-bus", daemon=True)
        self._thread.start()

    def stop(self, timeout_s: float | None = None) -> ServoBusHealth:
        """Ramp to the safe pose (then torque off if configured), close the port, join."""
        if self._thread is not None:
            self._stop_req.set()
            limit = (self.cfg.stop_timeout_s + 5.0) if timeout_s is None else timeout_s
            self._thread.join(limit)
            if self._thread.is_alive():
                log.error("servo bus worker did not stop within %.1f s", limit)
            else:
                self._thread = None
        return self._health

    # ---- the worker ----------------------------------------------------------------------
    def _work(self) -> None:
        period = self._period_ns
        next_ns = self.clock.now_ns()
        while not self._stop_req.is_set():
            try:
                if self._started:
                    self._cycle()
                else:
                    self._try_start()
            except Exception:  # a bug must not end the arm's feedback: count, log, go on
                self._c["internal_errors"] += 1
                log.exception("servo bus cycle failed")
            self._health = self._snapshot()
            next_ns += period
            now = self.clock.now_ns()
            if now > next_ns:  # overran: skip the missed slots rather than burst to catch up
                self._c["overruns"] += 1
                next_ns += ((now - next_ns) // period + 1) * period
            self._stop_req.wait((next_ns - now) * 1e-9)
        self._state = "stopping"
        try:
            self._failsafe()
        except Exception:
            self._c["internal_errors"] += 1
            log.exception("servo bus stop failed")
        self.bus.port.close()
        self._started = False  # a later start() begins with a safe start again
        self._state = "stopped"
        self._health = self._snapshot()

    def _try_start(self) -> None:
        t = self.clock.now_ns()
        if self._next_start_ns is not None and t < self._next_start_ns:
            return
        self._state = "starting"
        try:
            fb = self.servos.start(t, attempts=self.cfg.start_attempts)
        except (StartError, PortGone) as exc:
            self._c["start_failures"] += 1
            if str(exc) != self._error:
                log.error("servo bus: safe start failed: %s", exc)
            self._error = str(exc)
            self._next_start_ns = t + round(self.cfg.start_retry_s * 1e9)
            return
        self._started, self._state, self._error = True, "running", None
        self._c["starts"] += 1
        self._lost.clear()
        self._suspect.clear()
        self._emit(fb)

    def _cycle(self) -> None:
        goals = self._goals
        targets: dict[str, float | None] = {}
        if goals is not None:
            targets.update(zip(JOINT_NAMES, goals.q, strict=True))
            if self.gripper is not None:
                targets[GRIPPER] = goals.gripper
        cmd, fb = self.servos.step(self.clock.now_ns(), targets)
        if not cmd.delivered:
            self._c["undelivered"] += 1
        self._emit(fb)
        self._track_loss(fb)

    def _emit(self, fb: ArmFeedback) -> None:
        cycle = self.bus.counters.cycles
        requests, replies = [], []
        for j in self._all:
            r = fb.joints[j.name]
            if r is None:
                continue
            self._last_fresh[j.name] = cycle
            raw = self.bus.health(j.id).last  # this cycle's reading, with its bus times
            requests.append(raw.request_ns)
            replies.append(raw.t_ns)
            if j is self.gripper:
                self.gripper_q = r.position_rad
            else:
                i = JOINT_NAMES.index(j.name)
                self._q[i], self._qd[i] = r.position_rad, r.velocity_rad_s
        if fb.error:
            self._error = fb.error
        elif self._started:
            self._error = None  # the bus works again
        if any(math.isnan(q) for q in self._q):  # a joint never read: nothing honest to say
            self._c["withheld"] += 1
            return
        now = self.clock.now_ns()
        if requests:
            stamp = min(requests) + self._tx_wire_ns
        else:  # no reply: when the servos would have sampled (a failed port returns sooner)
            stamp = min(fb.t_ns + self._tx_wire_ns, now)
        msg = ServoState(
            header=Header(stamp_ns=stamp, recv_ns=max(replies) if replies else now, seq=cycle,
                          source="servo"),
            q=tuple(self._q), qd=tuple(self._qd),
            fresh=tuple(fb.joints[n] is not None for n in JOINT_NAMES))
        self.latest = msg
        self._c["states"] += 1
        put, loop = self._put, self._loop
        if put is None:
            return
        if loop is None:
            self._safe_put(msg)
            return
        try:
            loop.call_soon_threadsafe(self._safe_put, msg)
        except RuntimeError:  # the loop is closed: the service is going away
            self._c["put_errors"] += 1

    def _safe_put(self, msg: InputMsg) -> None:
        try:
            self._put(msg)
        except Exception:
            self._c["put_errors"] += 1
            log.exception("servo bus: put failed")

    def _track_loss(self, fb: ArmFeedback) -> None:
        cycle = self.bus.counters.cycles
        for j in self._all:
            name = j.name
            if name in fb.lost:
                if name not in self._lost:
                    self._lost.add(name)
                    self._lost_at[name] = cycle
                    self._c["lost_events"] += 1
            elif fb.joints[name] is not None and name in self._lost:
                self._lost.discard(name)
                self._suspect.add(name)
        if self._suspect:
            self._check_torque()

    def _check_torque(self) -> None:
        for j in [j for j in self._all if j.name in self._suspect]:
            reg = j.table["torque_enable"]
            try:
                st = self.bus.read(j.id, reg.addr, reg.size)
            except PortGone:
                return  # ask again once the port is back
            if st is None or len(st.params) < reg.size:
                continue  # silent again: the next fresh reading asks again
            self._suspect.discard(j.name)
            if reg.decode(st.params) == 0:
                log.warning("servo bus: %s came back with torque off (power loss?): restarting",
                            j.name)
                self._c["restarts"] += 1
                self._started, self._next_start_ns, self._state = False, None, "starting"
                self._suspect.clear()
                return

    def _failsafe(self) -> None:
        cfg = self.cfg
        if self._started:
            target: dict[str, float | None] = dict(zip(JOINT_NAMES, cfg.safe_pose_rad,
                                                       strict=True))
            if self.gripper is not None:
                target[GRIPPER] = cfg.safe_gripper_rad
            period = self._period_ns
            t = self.clock.now_ns()
            deadline = t + round(cfg.stop_timeout_s * 1e9)
            reached = False
            while True:
                cmd, fb = self.servos.step(t, target)
                self._emit(fb)
                self._track_loss(fb)
                if cmd.delivered and not cmd.slewed and all(
                        fb.joints[n] is not None
                        and abs(fb.joints[n].position_rad - cmd.goals_rad[n])
                        <= cfg.stop_tolerance_rad for n in JOINT_NAMES):
                    reached = True
                    break
                t_next = t + period
                t = self.clock.now_ns()
                if t >= deadline or not self._started:
                    break
                if t < t_next:  # _stop_req is set, so pace with a plain sleep
                    time.sleep((t_next - t) * 1e-9)
                    t = self.clock.now_ns()
            self._safe_reached = reached
            if not reached:
                log.error("servo bus: safe pose not reached before stopping")
        if cfg.torque_off_on_stop:
            try:
                acks = self.servos.torque(False)
            except PortGone as exc:
                self._error = str(exc)
                acks = {}
            self._torque_off = bool(acks) and all(acks.values())

    def _snapshot(self) -> ServoBusHealth:
        return ServoBusHealth(
            state=self._state, cycle=self.bus.counters.cycles, connected=self.bus.port.is_open,
            lost=tuple(j.name for j in self._all if j.name in self._lost),
            last_fresh_cycle=dict(self._last_fresh), lost_at_cycle=dict(self._lost_at),
            error=self._error, safe_pose_reached=self._safe_reached, torque_off=self._torque_off)
