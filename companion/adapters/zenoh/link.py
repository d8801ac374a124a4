"""The robot's end of the Zenoh ground link: telemetry out, checked commands in.

Keys (PREFIX/ROBOT from `live.ground`):

    PREFIX/ROBOT/telemetry/state    the EKF estimate             at telemetry_hz
    PREFIX/ROBOT/telemetry/mode     mode, since when, last event at telemetry_hz
    PREFIX/ROBOT/telemetry/health   the service's counters       at telemetry_hz
    PREFIX/ROBOT/telemetry/errors   recent errors (failsafes, rejected commands, aborts)
    PREFIX/ROBOT/cmd/mission        queryable: tasks            -> reply {accepted, reason, ...}
    PREFIX/ROBOT/cmd/mode           queryable: land | hold | resume -> reply
    PREFIX/ROBOT/cmd/estop          queryable: e-stop           -> reply

Commands are Zenoh queries, so each gets its answer on the same exchange; who may send which is
the ACL's business (a denied query is dropped by Zenoh before it reaches us, and the sender gets
no reply). The check runs on Zenoh's callback thread (it is pure and short); an accepted message
crosses to the service's event loop with `call_soon_threadsafe`, because the mailbox is not
thread-safe. Telemetry is published from the tick, on the ticks where floor(k * rate / tick_hz)
steps up (integers), so the rate is exact in ticks; it costs a publishing tick four small JSON
encodes and non-blocking puts, about 7 us (congestion control DROP: a slow ground link drops
samples and never stalls the control loop).
"""

from __future__ import annotations

import asyncio
import collections
import logging
import threading
from collections.abc import Callable
from typing import Any

import orjson
import zenoh

from companion.adapters.ports import Put
from companion.adapters.zenoh.commands import KINDS, Envelope, refuse
from companion.adapters.zenoh.session import build_config, open_session
from companion.config.params import CompanionConfig
from companion.config.schema import ConfigError
from companion.core.clock import Clock
from companion.logging import codec
from companion.msgs import Header, Outputs

log = logging.getLogger("companion.ground")
TELEMETRY = ("state", "mode", "health", "errors")
ERRORS_KEPT = 20


def keys(prefix: str, robot: str) -> dict[str, str]:
    base = f"{prefix}/{robot}"
    return {**{t: f"{base}/telemetry/{t}" for t in TELEMETRY},
            **{f"cmd/{k}": f"{base}/cmd/{k}" for k in KINDS}}


class GroundLink:
    """`on_estop(reason)` is called on the event loop after an accepted e-stop was put."""

    def __init__(self, cfg: CompanionConfig, clock: Clock, *,
                 on_estop: Callable[[str], None] | None = None):
        g = cfg.live.ground
        if g.telemetry_hz > cfg.tick_hz:
            raise ConfigError([f"live.ground.telemetry_hz: {g.telemetry_hz} is above tick_hz "
                               f"{cfg.tick_hz} (telemetry is published from the tick)"])
        self.cfg = g
        self.clock = clock
        self.on_estop = on_estop
        self.envelope = Envelope(cfg)
        self.keys = keys(g.prefix, g.robot)
        # telemetry on tick k when floor(k * rate / tick_hz) steps up (in mHz, exact integers)
        self._rate_mhz = round(g.telemetry_hz * 1000)
        self._tick_mhz = round(cfg.tick_hz * 1000)
        self._ticks = 0
        self._lock = threading.Lock()
        self._c = dict.fromkeys(("published", "accepted", "rejected", "estops",
                                 "publish_errors", "undelivered"), 0)
        self._seq = 0
        self._errors: collections.deque[dict[str, Any]] = collections.deque(maxlen=ERRORS_KEPT)
        self._error_count = 0
        self._mode: str | None = None
        self._resume_why: str | None = "nothing to resume: the service has not ticked yet"
        self._last_event: dict[str, Any] | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._put: Put | None = None
        self.session: zenoh.Session | None = None
        self._pubs: dict[str, zenoh.Publisher] = {}
        self._queryables: list[zenoh.Queryable] = []
        self._conf = build_config(g.zenoh_config, listen=g.listen, scouting=g.scouting,
                                  require_auth=g.require_auth, require_acl=g.require_acl)

    # ------------------------------------------------------------------------------ lifecycle
    def open(self) -> None:
        if self.session is not None:
            return
        self.session = open_session(self._conf, f"ground link ({self.cfg.zenoh_config})")
        s = self.session
        for t in TELEMETRY:
            self._pubs[t] = s.declare_publisher(
                self.keys[t], encoding=zenoh.Encoding.APPLICATION_JSON,
                congestion_control=zenoh.CongestionControl.DROP)
        for kind in KINDS:
            self._queryables.append(s.declare_queryable(
                self.keys[f"cmd/{kind}"], lambda q, kind=kind: self._on_query(kind, q)))
        log.info("ground link up: %s/%s/{telemetry,cmd}/**, %.4g Hz telemetry",
                 self.cfg.prefix, self.cfg.robot, self.cfg.telemetry_hz)

    def close(self) -> None:
        s, self.session = self.session, None
        if s is None:
            return
        for q in self._queryables:
            q.undeclare()
        for p in self._pubs.values():
            p.undeclare()
        self._queryables.clear()
        self._pubs.clear()
        s.close()  # explicitly: a session left open can hang the interpreter at exit

    async def run(self, put: Put) -> None:
        """Serve commands until cancelled; accepted ones go to `put` on this event loop."""
        self._loop, self._put = asyncio.get_running_loop(), put
        self.open()
        try:
            await asyncio.Event().wait()
        finally:
            self._put = None
            self.close()

    def counters(self) -> dict[str, int]:
        with self._lock:
            return dict(self._c)

    # ------------------------------------------------------------------------------ commands
    def _on_query(self, kind: str, query: zenoh.Query) -> None:
        """On a Zenoh thread. Never raises into Zenoh; always replies."""
        try:
            payload = query.payload.to_bytes() if query.payload is not None else None
            now = self.clock.now_ns()
            with self._lock:
                self._seq += 1
                seq = self._seq
            hdr = Header(stamp_ns=now, recv_ns=now, seq=seq, source="ground")
            verdict = self.envelope.check(kind, payload, hdr, self._mode, self._resume_why)
            if verdict.accepted:
                # "accepted" means checked and queued for the next tick on the service's loop
                loop = self._loop
                if loop is None or self._put is None:
                    verdict = refuse(verdict, "the service is not running")
                else:
                    try:
                        loop.call_soon_threadsafe(self._deliver, verdict)
                    except RuntimeError:  # the loop closed since
                        verdict = refuse(verdict, "the service is stopping")
            with self._lock:
                self._c["accepted" if verdict.accepted else "rejected"] += 1
            if verdict.accepted:
                log.info("ground %s accepted: %s", kind, verdict.reason)
            else:
                log.warning("ground %s rejected: %s", kind, verdict.reason)
                self.report_error(now, f"cmd/{kind}", f"rejected: {verdict.reason}")
            query.reply(query.key_expr, verdict.reply(kind),
                        encoding=zenoh.Encoding.APPLICATION_JSON)
        except Exception:
            log.exception("ground %s: failed to handle a query", kind)

    def _deliver(self, verdict) -> None:
        put = self._put
        if put is None:
            with self._lock:
                self._c["undelivered"] += 1
            return
        put(verdict.msg)
        if verdict.estop:
            with self._lock:
                self._c["estops"] += 1
            if self.on_estop is not None:
                self.on_estop(verdict.msg.reason)

    # ------------------------------------------------------------------------------ telemetry
    def report_error(self, t_ns: int, source: str, text: str) -> None:
        with self._lock:
            self._error_count += 1
            self._errors.append({"t_ns": t_ns, "source": source, "text": text})

    def on_tick(self, t_ns: int, out: Outputs, mode: str, mode_since_ns: int,
                health: Callable[[], dict[str, Any]], resume_refusal: str | None = None) -> bool:
        """Called once per control tick; publishes when the rate says so. `health` is called
        only then. `resume_refusal`: why the core would refuse a resume now (None: it would
        take one), what the link checks a resume against. True if it published."""
        for ev in out.events:
            self._last_event = {"t_ns": ev.header.stamp_ns, "previous": ev.previous,
                                "mode": ev.mode, "reason": ev.reason}
            if ev.mode.startswith("failsafe"):  # failsafe_descend, _hold, _attached
                self.report_error(t_ns, "modes", f"{ev.previous} -> {ev.mode}: {ev.reason}")
        for d in out.diagnostics:  # the core's refusals and faults (a mission it would not take)
            if d.kind not in ("mission_accepted", "resume_accepted", "imu_back"):
                self.report_error(t_ns, f"core/{d.source}", f"{d.kind}: {d.detail}")
        self._mode = mode
        self._resume_why = resume_refusal
        self._ticks += 1
        k = self._ticks
        if (k * self._rate_mhz) // self._tick_mhz == ((k - 1) * self._rate_mhz) // self._tick_mhz:
            return False
        if not self._pubs:
            return False
        with self._lock:
            errors = {"t_ns": t_ns, "count": self._error_count, "recent": list(self._errors)}
        payloads = {
            "state": codec.encode(out.estimate) if out.estimate is not None
            else orjson.dumps({"t_ns": t_ns, "estimate": None}),
            "mode": orjson.dumps({"t_ns": t_ns, "mode": mode, "since_ns": mode_since_ns,
                                  "last_event": self._last_event,
                                  "resumable": resume_refusal is None}),
            "health": orjson.dumps({"t_ns": t_ns, **health(), "ground": self.counters()}),
            "errors": orjson.dumps(errors),
        }
        try:
            for topic, data in payloads.items():
                self._pubs[topic].put(data)
        except zenoh.ZError as e:  # never into the tick
            with self._lock:
                self._c["publish_errors"] += 1
            log.warning("ground telemetry: %s", e)
            return False
        with self._lock:
            self._c["published"] += 1
        return True
