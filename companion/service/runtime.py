"""The live service: the pure core driven by the live adapters, in real time.

    startup (config, PX4 link and parameters, mocap stream, servo bus)
      -> stream hold setpoints -> arm -> offboard -> fly the mission -> land -> disarm -> exit

asyncio lives here and in the adapters only. One reader task per source puts messages in the
mailbox (and the log); the `Ticker` (`ticker.py`) runs each tick when a fresh mocap pose
arrives, or on its drift-free timer when none does (live.tick), and the tick drains the
mailbox, steps the `Pipeline` and hands its outputs to the sinks; the flight task walks the
lifecycle.
The first SIGTERM/SIGINT ends the flight safely (arm to its failsafe pose through the pipeline,
PX4 told to land, the log flushed) within `shutdown_grace_s`; a second one forces the exit.
Both are logged (`/service/event`: "stop_requested", "forced_exit"), as are a servo that stops
answering and answers again ("servo_lost", "servo_back") and, on stderr, systemd's status and
the ground's errors, a log that stopped (a full disk: the log itself can no longer say so).
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import gc
import json
import logging
import signal
import sys
import time
from pathlib import Path

from companion.adapters.mocap.natnet import NatNetSource
from companion.adapters.px4 import Px4Error, Px4Link
from companion.adapters.px4.link import DEFAULT_STREAMS, mavlink2
from companion.adapters.px4.preflight import preflight
from companion.config.params import CompanionConfig
from companion.config.schema import to_dict
from companion.core.clock import Clock, MonotonicClock
from companion.core.mailbox import Mailbox
from companion.core.pipeline import Pipeline
from companion.logging.writer import McapLog
from companion.modes import manager as modes
from companion.msgs import (
    Header,
    InputMsg,
    MocapPose,
    ModeRequest,
    Outputs,
    ServiceEvent,
    ServoState,
)
from companion.service.recovery import recover_logs, torn_logs
from companion.service.systemd import Notifier
from companion.service.ticker import Ticker

log = logging.getLogger("companion.service")


class FlightAborted(RuntimeError):
    pass


class Service:
    def __init__(self, cfg: CompanionConfig, *, clock: Clock | None = None,
                 log_path: str | Path | None = None, meta: dict | None = None):
        self.cfg = cfg
        self.clock = clock or MonotonicClock()
        self.mailbox = Mailbox()
        self.pipeline = Pipeline(cfg)
        live = cfg.live
        self.ground = None  # the Zenoh ground link: telemetry out, checked commands in
        self._stop_reason: str | None = None
        if live.ground.enabled:  # first: a refused ground config leaves nothing running
            from companion.adapters.zenoh import GroundLink

            self.ground = GroundLink(cfg, self.clock, on_estop=self._estop)
        streams = dict(DEFAULT_STREAMS)
        streams[mavlink2.MAVLINK_MSG_ID_HIGHRES_IMU] = live.px4.imu_hz
        streams[mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION] = live.px4.attitude_hz
        self.px4 = Px4Link(live.px4.url, clock=self.clock, prestream_s=live.px4.prestream_s,
                           streams=streams)
        self.mocap = NatNetSource(server=live.mocap.server, local=live.mocap.local,
                                  command_port=live.mocap.command_port,
                                  data_port=live.mocap.data_port,
                                  multicast=live.mocap.multicast, up_axis=live.mocap.up_axis,
                                  bodies=[cfg.ekf.mocap_body_id], clock=self.clock)
        self.servo = None
        if live.use_servo_bus:
            from companion.adapters.servo import ServoBusAdapter

            self.servo = ServoBusAdapter(live.servo, cfg.arm, self.clock)
        stamp = time.strftime("%Y%m%d-%H%M%S")
        self.log_path = Path(log_path or Path(live.log_dir) / f"flight-{stamp}.mcap")
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        meta = dict(meta or {})
        meta.setdefault("config", json.dumps(to_dict(cfg), sort_keys=True))
        torn = torn_logs(self.log_path.parent, self.log_path)  # a previous run killed
        self._loop: asyncio.AbstractEventLoop | None = None
        self.log = McapLog(self.log_path, meta, cfg.log, backend="process",
                           on_error=self._log_failed)
        self._servo_lost: tuple[str, ...] = ()
        self._servo_warned_ns = -1_000_000_000_000
        self._took_control = False  # we armed PX4: ours to land and disarm
        self._events = 0
        self.recovered = recover_logs(torn, self.log, self.clock)
        self.stop = asyncio.Event()
        self.systemd = Notifier()
        self._overrun_warned_ns = -1_000_000_000_000
        tk = live.tick
        self.ticker = Ticker(self.clock, self._tick, period_ns=cfg.tick_period_ns,
                             trigger=tk.trigger, min_interval_ns=round(tk.min_interval_s * 1e9),
                             max_interval_ns=round(tk.max_interval_s * 1e9),
                             on_overrun=self._overrun)
        self._body = cfg.ekf.mocap_body_id
        self._forward = live.px4.forward_mocap
        wd = self.systemd.watchdog_period_s
        self._wd_ns = None if wd is None else round(wd * 1e9)
        self._wd_next = 0
        self.last_out: Outputs | None = None
        # timing of the live loop, for `benchmarks/live_io.py` and the shutdown summary
        self.setpoint_sent_ns: collections.deque[int] = collections.deque(maxlen=200_000)
        self.mocap_to_setpoint_ns: collections.deque[int] = collections.deque(maxlen=200_000)
        self.result: str | None = None
        self.hold_result: str | None = None  # how a hold ended the flight (see _hold_over)
        self._held_since: float | None = None

    # ------------------------------------------------------------------------------ edges
    def _put(self, msg: InputMsg) -> None:
        self.mailbox.put(msg)
        self.log.write(msg, msg.header.recv_ns)
        if type(msg) is ServoState:
            self._watch_servo()
        if type(msg) is MocapPose and msg.valid:
            # one datagram to PX4 for the pose's ODOMETRY and the setpoint of the tick it
            # triggers (PX4 parses both at once; one sendto instead of two)
            with self.px4.batch():
                if self._forward:
                    self.px4.send_mocap(msg)
                if msg.body_id == self._body:
                    self.ticker.on_pose()

    def _sink(self, out: Outputs, t_ns: int) -> None:
        if out.setpoint is not None:
            self.px4.send_setpoint(out.setpoint)
        if out.joint_goals is not None and self.servo is not None:
            self.servo.send_goals(out.joint_goals)
        self.log.write(out, t_ns)
        for ev in out.events:
            log.info("mode %s -> %s: %s", ev.previous, ev.mode, ev.reason)
        if self.ground is not None:
            m = self.pipeline.modes
            self.ground.on_tick(t_ns, out, m.mode, m.since_ns, self._health,
                                self.pipeline.resume_refusal)

    def _event(self, kind: str, detail: str) -> None:
        """A `ServiceEvent` in the log (its count: the service's events so far)."""
        t = self.clock.now_ns()
        self._events += 1
        self.log.write(ServiceEvent(header=Header(stamp_ns=t, recv_ns=t, seq=self._events,
                                                  source="service"),
                                    kind=kind, detail=detail, count=self._events), t)

    def _watch_servo(self) -> None:
        """Report the joints the bus declares lost (`ServoBusConfig.lost_after` silent cycles)
        and those that answer again; the core meanwhile uses the arm's reference for them."""
        lost = self.servo.health().lost
        if lost == self._servo_lost:
            return
        gone = [n for n in lost if n not in self._servo_lost]
        back = [n for n in self._servo_lost if n not in lost]
        self._servo_lost = lost
        for kind, names, what in (("servo_lost", gone, "not answering"),
                                  ("servo_back", back, "answering again")):
            if names:
                text = f"servo {', '.join(names)} {what}; lost now: {list(lost)}"
                t = self.clock.now_ns()
                if t - self._servo_warned_ns >= 1_000_000_000:  # stderr at most once a second
                    self._servo_warned_ns = t
                    log.warning("%s", text)
                self._event(kind, text)
                if self.ground is not None:
                    self.ground.report_error(t, "servo", text)

    def _log_failed(self, error: str) -> None:
        """The log stopped (the writer's thread calls this): say so where it can still be
        seen. The control loop goes on."""
        what = f"log stopped: {error}"
        self.systemd.status(what)
        loop = self._loop
        if self.ground is not None and loop is not None:
            with contextlib.suppress(RuntimeError):  # the loop closed: we are going away
                loop.call_soon_threadsafe(self.ground.report_error, self.clock.now_ns(),
                                          "log", what)

    def _health(self) -> dict:
        """The counters the ground sees in its health telemetry."""
        st, fcu = self.log.stats(), self.px4.status
        return {"ticks": self.ticks, "overruns": self.overruns,
                "mailbox_dropped": self.mailbox.dropped, "ignored": self.pipeline.ignored,
                "inputs_rejected": self.pipeline.diags.per_source("input_rejected"),
                "mission_done": self.pipeline.mission_done, "task": self.pipeline.task_index,
                "holding": self.pipeline.holding,
                "fcu": None if fcu is None else {"link_ok": fcu.link_ok, "armed": fcu.armed,
                                                 "offboard": fcu.offboard,
                                                 "battery_v": fcu.battery_v},
                "px4": self.px4.counters(), "mocap": self.mocap.counters(),
                "servo": None if self.servo is None else self.servo.counters(),
                "log": {"dropped": st.dropped, "failed": st.failed, "bytes": st.bytes}}

    def _estop(self, reason: str) -> None:
        """A ground e-stop (its land request is already in the mailbox): end the flight as the
        first SIGTERM does."""
        log.warning("%s", reason)
        self._stop_reason = reason
        self.stop.set()

    def _tick(self, t: int) -> None:
        """One tick at `t` (called by the `Ticker`): drain, step, hand the outputs on."""
        inputs = self.mailbox.drain(t)
        out = self.pipeline.step(t, inputs)
        self.last_out = out
        self._sink(out, t)
        sent = self.clock.now_ns()
        if out.setpoint is not None:
            self.setpoint_sent_ns.append(sent)
            # how long the freshest pose waited: arrival on the socket to setpoint on the wire
            for m in reversed(inputs):
                if type(m) is MocapPose:
                    self.mocap_to_setpoint_ns.append(sent - m.header.recv_ns)
                    break
        if self._wd_ns is not None and sent >= self._wd_next:  # a stalled loop starves it
            self.systemd.watchdog()
            self._wd_next = sent + self._wd_ns

    @property
    def ticks(self) -> int:
        return self.ticker.ticks

    @property
    def overruns(self) -> int:
        return self.ticker.overruns

    async def _tick_loop(self) -> None:
        await self.ticker.run()

    def _overrun(self, late_ns: int) -> None:
        """Called by the `Ticker` on each overrun it counts."""
        t = self.clock.now_ns()
        self.log.write(ServiceEvent(
            header=Header(stamp_ns=t, recv_ns=t, seq=self.overruns, source="service"),
            kind="tick_overrun", detail=f"tick loop {late_ns * 1e-6:.1f} ms behind: the missed "
            "ticks are not run, the schedule restarts from now", count=self.overruns), t)
        if t - self._overrun_warned_ns >= 1_000_000_000:  # stderr at most once a second
            self._overrun_warned_ns = t
            log.warning("tick overrun %d: %.1f ms behind", self.overruns, late_ns * 1e-6)

    # ------------------------------------------------------------------------------ lifecycle
    async def _until(self, cond, timeout_s: float, what: str) -> None:
        deadline = time.monotonic() + timeout_s
        while not cond():
            if self.stop.is_set():
                raise FlightAborted(f"stopped while waiting for {what}")
            if time.monotonic() > deadline:
                raise FlightAborted(f"timed out after {timeout_s:.0f} s waiting for {what}")
            await asyncio.sleep(0.02)

    async def _fly(self) -> None:
        live = self.cfg.live
        await self.px4.wait_connected(live.px4.connect_timeout_s)
        log.info("PX4 connected")
        self._check_px4_idle()
        if live.px4.preflight:
            for f in await preflight(self.px4, self.cfg.px4):
                (log.warning if f.level == "warning" else log.info)("preflight %s = %s: %s",
                                                                   f.param, f.value, f.message)
        await self._until(lambda: self.pipeline.modes.mode == modes.READY,
                          live.estimator_timeout_s, "a healthy estimate (mocap)")
        log.info("estimator healthy; streaming setpoints")
        await asyncio.sleep(live.px4.prestream_s)
        self._check_px4_idle()  # (a pilot may have armed meanwhile)
        await self.px4.arm()
        self._took_control = True
        await self.px4.start_offboard()
        log.info("offboard: flying the mission")
        await self._supervise()
        log.info("%s", self.hold_result or "mission done")

    def _check_px4_idle(self) -> None:
        """Take control only of a PX4 on the ground, disarmed. Armed already, it is flying on
        its own: after a crash of ours (a restarted service) in its offboard-loss failsafe, or
        a pilot's. We do not know where the mission was; taking offboard would override PX4's
        failsafe with a mission flown from its start. Refused, logged; PX4 is then told to
        land (see `_land`), its land detector disarms it."""
        px4 = self.px4
        if not px4.armed:
            return
        what = (f"PX4 already armed (mode {px4.main_mode}.{px4.sub_mode}"
                f"{', its failsafe active' if px4.failsafe else ''}"
                f"{', in offboard' if px4.offboard else ''}): not taking control")
        self._event("px4_busy", what)
        raise FlightAborted(what)

    async def _supervise(self) -> None:
        """Fly the mission to its end, watching PX4's link and who is in control.

        In control means PX4's link is up and PX4 is in offboard, flying our setpoints (the
        core's own failsafes, e.g. the descent when the mocap is lost, included).
        Link silent (`Px4Link`: no frame for its stream timeout, or no heartbeat): reported
        (log, systemd status, the ground's errors); the core leaves AERIAL (READY: it streams
        hold setpoints and claims no control; with the IMU gone its estimator fails first, and
        it descends level into the dead link until it is healthy again), PX4 runs its own
        offboard-loss failsafe. Link back: reported; if PX4 is still armed but out of offboard
        and control has been lost for less than `control_lost_abort_s`, then once setpoints
        have streamed `prestream_s` since the link came back (what PX4 needs), offboard is
        asked for again and the mission resumes. Out of control longer, or PX4 disarmed (its
        land detector): abort, which lands and ends the flight.
        A hold (failsafe_hold: the mission abandoned) is a pause: see `_hold_over`."""
        live = self.cfg.live
        px4 = self.px4
        lost_since = None
        link_ok, link_back = True, None
        self._held_since = None
        while not self.pipeline.mission_done:
            if self.stop.is_set():
                raise FlightAborted("stopped during the mission")
            now = time.monotonic()
            if self._hold_over(now):
                return
            if px4.link_ok != link_ok:
                link_ok = px4.link_ok
                link_back = now if link_ok else None
                self._report_link(link_ok)
            if link_ok and px4.offboard:  # PX4 flies our setpoints (the core's failsafes too)
                lost_since = None
            else:
                lost_since = lost_since or now
                if now - lost_since > live.control_lost_abort_s:
                    raise FlightAborted(f"not in control for {live.control_lost_abort_s:.0f} s "
                                        f"(mode {self.pipeline.modes.mode}, PX4 link "
                                        f"{'up' if link_ok else 'down'})")
                if link_ok and self.px4.ever_connected and not px4.armed:
                    raise FlightAborted("PX4 disarmed while we were not in control (it landed)")
                # only from READY: the core holds a point on a healthy estimate (PX4 would
                # otherwise take over in the middle of the core's failsafe descent)
                if (link_ok and live.px4.resume_offboard and not px4.offboard
                        and self.pipeline.modes.mode == modes.READY
                        and link_back is not None and now - link_back >= live.px4.prestream_s):
                    await self._retake_offboard()
            await asyncio.sleep(0.02)

    def _hold_over(self, now: float) -> bool:
        """In failsafe_hold the core holds a point clear of any surface and waits for the
        ground: a mission it takes there, or a resume of the paused one (checked, logged), is
        flown, the flight goes on. True
        (land and end the flight) once it has held `live.hold_wait_s` without one, at once
        without the ground link (nobody can send one), and when the estimate turns unhealthy
        in the hold (the core's hold would fly on a coasting estimate: PX4 lands instead)."""
        if not self.pipeline.holding:
            if self._held_since is not None:
                self._held_since = None
                log.info("hold left: %s", self.pipeline.modes.mode)
                self.systemd.status(f"flying: {self.pipeline.modes.mode} after a hold")
            return False
        wait = self.cfg.live.hold_wait_s if self.ground is not None else 0.0
        if self._held_since is None:
            self._held_since = now
            what = (f"failsafe_hold: holding up to {wait:.0f} s for a ground mission or resume, "
                    "then landing" if wait > 0 else "failsafe_hold without a ground link: landing")
            log.warning("%s", what)
            self._event("hold_wait", what)
            self.systemd.status(what)
            if self.ground is not None:
                self.ground.report_error(self.clock.now_ns(), "service", what)
        est = self.last_out.estimate if self.last_out is not None else None
        why = None
        if est is not None and not est.healthy:
            why = "estimator unhealthy in failsafe_hold"
        elif now - self._held_since >= wait:
            why = (f"held {wait:.0f} s in failsafe_hold without a ground mission" if wait > 0
                   else "failsafe_hold without a ground link")
        if why is None:
            return False
        self.hold_result = f"{why}: landing"
        self._event("hold_over", self.hold_result)
        return True

    def _report_link(self, ok: bool) -> None:
        what = ("PX4 link restored" if ok else
                "PX4 link lost: no heartbeat; not claiming control (PX4 runs its failsafe)")
        (log.info if ok else log.warning)("%s", what)
        self.systemd.status(what)
        if self.ground is not None:
            self.ground.report_error(self.clock.now_ns(), "px4", what)

    async def _retake_offboard(self) -> None:
        try:
            await self.px4.start_offboard()
        except Px4Error as e:  # refused or unconfirmed: the loop tries again until the abort
            log.warning("offboard again refused: %s", e)
            await asyncio.sleep(0.5)
            return
        log.info("PX4 back in offboard: resuming the mission")
        self.systemd.status("flying: offboard again after a PX4 link loss")

    async def _land(self) -> None:
        t = self.clock.now_ns()
        self._put(ModeRequest(header=Header(stamp_ns=t, recv_ns=t, seq=1, source="service"),
                              request="land", reason=self.result or "end of flight"))
        with contextlib.suppress(Exception):
            if not self._took_control:  # PX4 flew (or stood) on its own: land it if armed,
                if self.px4.armed:  # and let its land detector disarm it, never in the air
                    await self.px4.land()
                for _ in range(25):  # the core takes the request within a tick or two
                    if self.pipeline.modes.mode == modes.LANDING:
                        break
                    await asyncio.sleep(0.02)
                if self.ground is not None:  # the ground's telemetry shows how it ended
                    await asyncio.sleep(min(1.0, 1.5 / self.cfg.live.ground.telemetry_hz))
                return
            await self.px4.land()
            await asyncio.sleep(self.cfg.live.land_wait_s)
            await self.px4.disarm()

    async def run(self) -> int:
        loop = asyncio.get_running_loop()
        hits = 0

        self._loop = loop

        def on_signal(sig: signal.Signals) -> None:
            nonlocal hits
            hits += 1
            self.stop.set()
            if hits == 1:
                log.warning("%s: ending the flight (land, arm to its safe pose, flush the log; "
                            "a second signal forces)", sig.name)
                self._event("stop_requested", f"{sig.name}: ending the flight")
            else:  # the second signal forces
                log.error("second signal (%s): exiting now", sig.name)
                self._event("forced_exit", f"{sig.name} again: exiting without landing")
                raise SystemExit(130)

        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, on_signal, sig)
        gc.freeze()  # setup is done: keep the collector off what will live forever
        # the servo bus and the log feeder run in threads: a 5 ms GIL switch interval (the
        # default) would let either hold up a tick that is due for that long
        sys.setswitchinterval(0.0005)
        if self.ground is not None:
            try:
                self.ground.open()  # refused credentials or endpoints: no flight
            except Exception:
                self.log.close()
                raise
        readers = [asyncio.create_task(self.px4.run(self._put), name="px4"),
                   asyncio.create_task(self.mocap.run(self._put), name="mocap")]
        if self.servo is not None:
            readers.append(asyncio.create_task(self.servo.run(self._put), name="servo"))
        if self.ground is not None:
            readers.append(asyncio.create_task(self.ground.run(self._put), name="ground"))
        ticker = asyncio.create_task(self.ticker.run(), name="tick")
        self.systemd.ready(f"flying {len(self.cfg.mission)} tasks; log {self.log_path}")
        code = 0
        try:
            flight = asyncio.create_task(self._fly(), name="flight")
            stopper = asyncio.create_task(self.stop.wait())
            done, _ = await asyncio.wait({flight, stopper, ticker},
                                         return_when=asyncio.FIRST_COMPLETED)
            if flight in done and flight.exception() is None:
                self.result = self.hold_result or "mission complete"
            else:
                flight.cancel()
                exc = flight.exception() if flight.done() and not flight.cancelled() else None
                if isinstance(exc, FlightAborted) and self.stop.is_set():
                    exc = None  # it saw the stop (a signal, the e-stop) first: no failure
                self.result = f"aborted: {exc}" if exc else (self._stop_reason
                                                            or "stopped by signal")
                code = 0 if exc is None else 1
                log.warning("flight %s", self.result)
                if self.ground is not None:
                    self.ground.report_error(self.clock.now_ns(), "service", self.result)
            stopper.cancel()
            self.systemd.stopping(self.result)
            await asyncio.wait_for(self._land(), self.cfg.live.shutdown_grace_s)
        except TimeoutError:
            log.error("shutdown grace period of %.0f s exceeded", self.cfg.live.shutdown_grace_s)
            code = code or 1
        finally:
            ticker.cancel()
            for t in readers:
                t.cancel()
            await asyncio.gather(ticker, *readers, return_exceptions=True)
            self.log.close()
            log.info("log %s; %d ticks, %d overruns; %s", self.log_path, self.ticks,
                     self.overruns, self.result)
        return code


def run_service(cfg: CompanionConfig, log_path: str | Path | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s "
                        "%(message)s")
    return asyncio.run(Service(cfg, log_path=log_path).run())
