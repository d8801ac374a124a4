"""One transaction in flight on a half-duplex servo bus, and the control cycle built on it.

A control cycle is SYNC_WRITE(goals) + SYNC_READ(position, velocity) sent in ONE write, then
reads bounded by a deadline computed from byte counts. There is no retry inside the period.

Neither protocol carries a sequence number, so a late reply looks exactly like the next cycle's
answer. Defence, relying only on the bus being FIFO (servos speak only when asked, the adapter
delivers in order):

* every reply we asked for is an entry (cycle, id, length) in a FIFO of *owed* replies, kept
  across cycles until answered or older than ``horizon_s``;
* a received status is matched to the OLDEST owed entry with its id and length; owed entries
  ahead of it can no longer arrive (FIFO) and are dropped; the reply counts as fresh only if
  the matched entry belongs to the current cycle, otherwise it is rejected as stale;
* the read length alternates between cycles (``phases``), so last cycle's reply cannot even
  match this cycle's entry; bytes waiting before a send are parsed (not discarded) so that
  late replies retire their own entries.

Misattribution can only go toward older entries, i.e. a fresh reply may be rejected, never a
stale one accepted (as long as no reply is later than ``horizon_s``, and no corrupted frame
passes its checksum: one that does, with a wrong length, can retire the entries ahead of its
match and shift a backlog's matching by the phase count; at the fault test's 2 % corruption
rates this shows as a rare stale reading reported fresh).

A host that wakes after a cycle's deadline (a loaded scheduler) first takes what has arrived:
replies that came in time are this cycle's, not missing. A servo is *lost* after ``lost_after``
consecutive cycles without a fresh reading spanning ``lost_after_s`` of requests (a few late
cycles on a loaded host are not a dead servo; a dead one is still reported within that time),
and *back* after ``back_after`` fresh readings in a row (no lost/back pair per stray answer).
"""

import logging
import threading
import time
from collections import deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from types import ModuleType

from .protocol import ChecksumError, ProtocolError, Status, dxl, sts
from .protocol.tables import ControlTable
from .transport import LinkTiming, PortGone, SerialPort

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class Reading:
    position: int  # raw ticks as the servo reports them
    velocity: int  # raw velocity units
    t_ns: int  # host time the reply was parsed
    request_ns: int  # host time the request was sent (the sample is later than this)
    error: int  # status error byte (faults, not a communication failure)


@dataclass(frozen=True, slots=True)
class CycleResult:
    seq: int
    t_send_ns: int
    t_done_ns: int
    fresh: Mapping[int, Reading]  # answers to THIS cycle only
    missing: tuple[int, ...]
    lost: tuple[int, ...]  # silent for lost_after cycles and lost_after_s (see Bus)
    age_ns: Mapping[int, int | None]  # age of the last good reading (None: never read)
    error: str | None = None  # port failure, if any


@dataclass
class Counters:
    cycles: int = 0
    complete: int = 0
    timeouts: int = 0  # cycles that hit the deadline with replies missing
    missing: int = 0  # replies missing from their own cycle
    checksum_errors: int = 0
    malformed: int = 0
    stale_rejected: int = 0  # replies that arrived after their cycle: never reported fresh
    unexpected: int = 0  # statuses nobody asked for (echoes, foreign traffic)
    echo_mismatch: int = 0
    port_errors: int = 0
    reconnects: int = 0


@dataclass(slots=True)
class _Owed:
    seq: int
    id: int
    length: int
    t_ns: int


@dataclass
class _Health:
    last: Reading | None = None
    misses: int = 0  # consecutive cycles without a fresh reading
    miss_since_ns: int | None = None  # request time of the first of them
    answers: int = 0  # consecutive cycles with one
    lost: bool = False
    faults: frozenset = field(default_factory=frozenset)


DIALECTS: dict[str, ModuleType] = {"sts": sts, "dxl": dxl}


class Bus:
    def __init__(
        self,
        port: SerialPort,
        table: ControlTable,
        ids: Iterable[int],
        *,
        timing: LinkTiming | None = None,
        phases: int = 2,
        lost_after: int = 2,
        lost_after_s: float = 0.0,
        back_after: int = 1,
        horizon_s: float = 0.5,
        echo: bool = False,
        reconnect_interval_s: float = 0.2,
        setup_slack_s: float = 0.01,
        clock=time.monotonic_ns,
    ) -> None:
        self.port, self.table, self.ids = port, table, tuple(ids)
        self.codec = DIALECTS[table.protocol]
        self.timing = timing or LinkTiming(port.baud)
        self.phases, self.lost_after, self.echo = max(1, phases), lost_after, echo
        # lost: silent for lost_after consecutive cycles spanning lost_after_s of requests (a
        # loaded host's late cycles are not a dead servo); back: back_after fresh in a row
        self.lost_after_ns, self.back_after = int(lost_after_s * 1e9), max(1, back_after)
        self.horizon_ns = int(horizon_s * 1e9)
        self.reconnect_interval_ns = int(reconnect_interval_s * 1e9)
        self.clock = clock
        self.setup_slack_ns = int(setup_slack_s * 1e9)  # setup is not real-time: be patient
        self.counters = Counters()
        self.last_error: str | None = None
        first, last = table.extra["feedback"]
        self._fb_addr, self._fb_len = table.block(first, last)
        self._pos, self._vel = table["present_position"], table["present_velocity"]
        self._goal = table["goal_position"]
        self._owed: deque[_Owed] = deque()
        self._rx = bytearray()
        self._health = {i: _Health() for i in self.ids}
        self._seq = 0
        self._lock = threading.Lock()  # one transaction in flight, whoever calls
        self._was_open = port.is_open
        self._last_attempt_ns: int | None = None

    # ---- the control cycle -----------------------------------------------------------
    def cycle(self, goals: Mapping[int, int] | None = None) -> CycleResult:
        """Send goals (raw ticks) and read position + velocity of every servo. Never raises
        for bus or port trouble: the result says what is fresh, missing, lost or failed."""
        with self._lock:
            self.counters.cycles += 1
            length = self._fb_len + ((self._seq + 1) % self.phases)  # _transact bumps _seq
            tx = b""
            if goals:
                g = self._goal
                data = {i: g.encode(v) for i, v in goals.items()}
                tx = self.codec.sync_write(g.addr, g.size, data)
            tx += self.codec.sync_read(self._fb_addr, length, self.ids)
            try:
                self._ensure_open()
                t_send, got = self._transact(tx, [(i, length) for i in self.ids])
            except PortGone as exc:
                return self._port_failed(exc)
            return self._finish(t_send, got)

    def cycle_budget_s(self, with_goals: bool = True) -> float:
        """Worst-case duration of one cycle by the timing model (what a missing reply costs)."""
        n, length = len(self.ids), self._fb_len + self.phases - 1
        tx = len(self.codec.sync_read(self._fb_addr, length, self.ids))
        if with_goals:
            g = self._goal
            tx += len(self.codec.sync_write(g.addr, g.size, {i: bytes(g.size) for i in self.ids}))
        return self.timing.budget_s(tx, n * self.codec.status_size(length), n)

    # ---- single transactions (setup, CLI) --------------------------------------------
    def ping(self, dev_id: int) -> Status | None:
        return self.request(self.codec.ping(dev_id), dev_id, 3 if self.codec is dxl else 0)

    def read(self, dev_id: int, addr: int, length: int) -> Status | None:
        return self.request(self.codec.read(dev_id, addr, length), dev_id, length)

    def write(self, dev_id: int, addr: int, data: bytes, ack: bool = True,
              attempts: int = 3) -> Status | None:
        frame = self.codec.write(dev_id, addr, data)
        if not ack:
            with self._lock:
                self._ensure_open()
                self.port.write(frame)
            return None
        return self.request(frame, dev_id, 0, attempts)

    def request(self, frame: bytes, dev_id: int, length: int, attempts: int = 1) -> Status | None:
        """Request one status of ``length`` data bytes, outside the control loop (so it may
        retry, with a patient deadline); None if every attempt timed out. Raises PortGone if
        the port fails: setup code should see that."""
        for _ in range(max(1, attempts)):
            with self._lock:
                self._ensure_open()
                _, got = self._transact(frame, [(dev_id, length)], self.setup_slack_ns)
            if dev_id in got:
                return got[dev_id]
        return None

    # ---- machinery -------------------------------------------------------------------
    def _transact(self, tx: bytes, expect: list[tuple[int, int]],
                  slack_ns: int = 0) -> tuple[int, dict[int, Status]]:
        self._absorb(self.port.take_waiting(), seq=None, got={})  # late bytes retire entries
        now = self.clock()
        while self._owed and now - self._owed[0].t_ns > self.horizon_ns:
            self._owed.popleft()
        self._seq += 1
        seq = self._seq
        t_send = self.clock()
        self._owed.extend(_Owed(seq, i, n, t_send) for i, n in expect)
        self.port.write(tx)
        rx_bytes = sum(self.codec.status_size(n) for _, n in expect)
        deadline = t_send + self.timing.budget_ns(len(tx), rx_bytes, len(expect)) + slack_ns
        got: dict[int, Status] = {}
        # the replies cannot be complete before their bytes crossed the wire and each servo
        # turned around: one sleep to that point replaces a wake-up per reply
        floor = t_send + self.timing.budget_ns(len(tx), rx_bytes, len(expect), slack=False)
        pause = floor - self.clock() - 100_000  # wake a little early: sleeps overshoot ~60 us
        if pause > 0:
            time.sleep(pause * 1e-9)
        if self.echo:
            self._strip_echo(tx, deadline, got)
        waiting = {i: n for i, n in expect}
        while len(got) < len(waiting):
            left = deadline - self.clock()
            if left <= 0:
                break
            want = sum(self.codec.status_size(n) for i, n in waiting.items() if i not in got)
            chunk = self.port.read(max(1, want - len(self._rx)), left * 1e-9)
            if not chunk:
                break
            self._absorb(chunk, seq, got)
        if len(got) < len(waiting) and self._owed and self._owed[0].seq == seq:
            # woken after the deadline (a loaded host) with no older reply outstanding: what
            # has arrived by now answers this request. With a backlog owed, bytes this late
            # are left to the next cycle's stale check (a corrupted frame that passed its
            # checksum can shift the matching of a backlog by the phase count)
            self._absorb(self.port.take_waiting(), seq, got)
        return t_send, got

    def _strip_echo(self, tx: bytes, deadline: int, got: dict) -> None:
        # an adapter without echo suppression hands our own frame back, possibly behind late
        # bytes of an earlier cycle: remove the echo wherever it sits, parse the rest
        data = b""
        while tx not in data:
            left = deadline - self.clock()
            chunk = self.port.read(len(tx) - len(data) if len(data) < len(tx) else 1,
                                   left * 1e-9) if left > 0 else b""
            if not chunk:
                self.counters.echo_mismatch += 1
                break
            data += chunk
        else:
            k = data.index(tx)
            data = data[:k] + data[k + len(tx) :]
        self._absorb(data, self._seq, got)

    def _absorb(self, data: bytes, seq: int | None, got: dict[int, Status]) -> None:
        if not data:
            return
        rx = self._rx
        rx += data
        decode = self.codec.decode_status
        # nothing longer than what is owed can be a reply: refuse long false headers at once
        limit = max((e.length for e in self._owed), default=self._fb_len + self.phases)
        while rx:
            try:
                status, used = decode(rx, limit)
            except ChecksumError as exc:
                self.counters.checksum_errors += 1
                del rx[: exc.consumed]
                continue
            except ProtocolError as exc:
                self.counters.malformed += 1
                del rx[: exc.consumed]
                continue
            if used:
                del rx[:used]
            if status is not None:
                self._match(status, seq, got)
            elif not used:
                break

    def _match(self, status: Status, seq: int | None, got: dict[int, Status]) -> None:
        owed, n = self._owed, len(status.params)
        k = next((k for k, e in enumerate(owed) if e.id == status.id and e.length == n), -1)
        if k < 0:
            self.counters.unexpected += 1
            return
        for _ in range(k):  # FIFO: whatever was owed before this reply will never come
            owed.popleft()
        entry = owed.popleft()
        if entry.seq == seq:
            got[status.id] = status
        else:
            self.counters.stale_rejected += 1

    def _finish(self, t_send: int, got: dict[int, Status]) -> CycleResult:
        t_done = self.clock()
        fresh: dict[int, Reading] = {}
        off_p, off_v = self._pos.addr - self._fb_addr, self._vel.addr - self._fb_addr
        for dev_id, st in got.items():
            p = st.params
            fresh[dev_id] = Reading(
                self._pos.decode(p[off_p : off_p + self._pos.size]),
                self._vel.decode(p[off_v : off_v + self._vel.size]),
                t_done, t_send, st.error,
            )
        missing = tuple(i for i in self.ids if i not in fresh)
        self.counters.missing += len(missing)
        if missing:
            self.counters.timeouts += 1
        else:
            self.counters.complete += 1
        return self._report(t_send, t_done, fresh, missing, None)

    def _report(self, t_send, t_done, fresh, missing, error) -> CycleResult:
        ages: dict[int, int | None] = {}
        lost = []
        for dev_id in self.ids:
            h = self._health[dev_id]
            if dev_id in fresh:
                h.last, h.misses, h.miss_since_ns = fresh[dev_id], 0, None
                h.answers += 1
                h.faults = self.codec.faults(h.last.error)
            else:
                h.misses += 1
                h.answers = 0
                if h.miss_since_ns is None:
                    h.miss_since_ns = t_send
            if h.lost:
                now_lost = h.answers < self.back_after
            else:
                now_lost = (h.misses >= self.lost_after
                            and t_send - h.miss_since_ns >= self.lost_after_ns)
            if now_lost and not h.lost:
                log.warning("servo %d: no fresh reading for %d cycles (%.0f ms)", dev_id,
                            h.misses, (t_send - h.miss_since_ns) * 1e-6)
            h.lost = now_lost
            if now_lost:
                lost.append(dev_id)
            ages[dev_id] = None if h.last is None else t_done - h.last.t_ns
        return CycleResult(self._seq, t_send, t_done, fresh, missing, tuple(lost), ages, error)

    def _port_failed(self, exc: PortGone) -> CycleResult:
        self.counters.port_errors += 1
        if str(exc) != self.last_error:
            log.error("servo bus: %s", exc)
        self.last_error = str(exc)
        self.port.close()
        now = self.clock()
        self.counters.missing += len(self.ids)
        return self._report(now, now, {}, self.ids, str(exc))

    def _ensure_open(self) -> None:
        if self.port.is_open:
            return
        now = self.clock()
        if (self._last_attempt_ns is not None
                and now - self._last_attempt_ns < self.reconnect_interval_ns):
            raise PortGone(self.last_error or f"{self.port.path} is closed")
        self._last_attempt_ns = now
        self.port.open()  # raises PortGone while the device is absent
        self._owed.clear()  # a new connection owes us nothing: its buffers are new
        self._rx.clear()
        if self._was_open:
            self.counters.reconnects += 1
            log.warning("servo bus: reconnected to %s", self.port.path)
        self._was_open = True
        self.last_error = None

    def health(self, dev_id: int) -> _Health:
        return self._health[dev_id]
