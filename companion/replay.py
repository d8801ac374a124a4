"""Replay an MCAP log through the pipeline, at the logged ticks, with exactly the logged inputs.

Every tick's `TickRecord` names the inputs it consumed, as (source, seq) in the order they were
applied, and every input is in the log, so a replay hands a fresh `Pipeline` (built from the
config in the log's metadata, or another one) the same messages at the same `t_ns`:
- exact mode: each output (the tick record included) is re-encoded and compared byte for byte
  with the logged bytes, which are never decoded unless they differ; the first difference is
  reported (topic, tick, every differing field), so a code change shows up as a diff;
- counterfactual mode (`overrides`, another config): the same inputs, changed parameters; the
  report says how the outputs moved (setpoint attitude and thrust, estimate, reference).
The inputs are the logged ones whatever the outputs do, so a counterfactual run is open loop:
it answers "what would the core have commanded", not "where would the vehicle have gone".

The log is read as a stream, one tick at a time (memory does not grow with the log): the log
holds a tick's inputs before its record (they are logged on arrival), and its outputs, logged
at the tick time, either after the record (the lockstep engine) or just before it (the live
service logs an `Outputs` as its parts, record among them); a tick is compared when the next
record (or the end of the file) comes. A rotated log (`run.mcap`, `run.0001.mcap`, ...) is
replayed as one run: pass the files in order.

Where the time goes is measured per tick: `decode` (reading, decompressing, decoding the
inputs and the record, cutting out the logged outputs), `step` (`Pipeline.step`) and `compare`
(encoding the replayed outputs, comparing bytes).
"""

from __future__ import annotations

import dataclasses
import gc
import itertools
import json
import math
import operator
import os
import sys
import time
import warnings
from array import array
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import orjson

from companion.config.params import CompanionConfig
from companion.config.schema import apply_override, drop_unknown, load
from companion.core.pipeline import Pipeline
from companion.dynamics.frames import qangle
from companion.logging import codec
from companion.logging.reader import is_complete, iter_chunks, read_metadata
from companion.msgs import (
    TOPIC,
    AttitudeSetpoint,
    ControlDebug,
    Diagnostic,
    JointGoals,
    ModeEvent,
    Outputs,
    StateEstimate,
    TickRecord,
)

INPUT_TOPICS = {t for cls, t in TOPIC.items() if t.startswith("/in/")}
OUTPUT_TOPICS = {t for cls, t in TOPIC.items() if t.startswith("/out/")}
TICK_TOPIC = TOPIC[TickRecord]
_INPUT, _OUTPUT, _TICK = 1, 2, 3
_KIND = {**dict.fromkeys(INPUT_TOPICS, _INPUT), **dict.fromkeys(OUTPUT_TOPICS, _OUTPUT),
         TICK_TOPIC: _TICK}
_TYPE_OF = {t: cls for cls, t in TOPIC.items()}


def _entry(topic: str, dec: Callable[[bytes], Any]) -> tuple[int | None, str, Callable]:
    """A channel's (kind, topic, decoder) for the replay loop (kind None: not compared)."""
    return _KIND.get(topic), topic, dec


_COLLECT_EVERY = 256 * 40  # ticks (about 40 s of a 250 Hz log)
_KEEP_INPUTS_NS = 10_000_000_000  # an input no tick consumed within 10 s never will be


@dataclass
class Difference:
    """The first output that differs: where, and every field that does (`diffs`: dotted path,
    logged value, replayed value; a whole message missing on one side has path "<message>")."""

    tick: int
    t_ns: int
    topic: str
    field: str
    logged: object
    replayed: object
    diffs: list = field(default_factory=list)

    def describe(self, limit: int = 20) -> str:
        lines = [f"first difference at tick {self.tick} (t = {self.t_ns * 1e-9:.3f} s) on "
                 f"{self.topic}:"]
        for path, a, b in self.diffs[:limit]:
            lines.append(f"  {path}: logged {a!r}  replayed {b!r}")
        if len(self.diffs) > limit:
            lines.append(f"  ... and {len(self.diffs) - limit} more fields")
        return "\n".join(lines)


@dataclass
class ReplayReport:
    ticks: int = 0
    outputs_compared: int = 0
    mismatches: int = 0
    first: Difference | None = None
    # outputs that differ from the log only by float rounding (every differing field within
    # FLOAT_RTOL): another machine's or numpy's math kernels round the last bit differently,
    # so a log replays bit for bit only where it was recorded; not counted as mismatches
    float_drift: int = 0
    float_drift_max_rel: float = 0.0
    missing_inputs: int = 0
    unmatched_outputs: int = 0  # logged outputs at a time no tick record has (not the tail's)
    tail_cut: bool = False  # the log ends without its footer (a crash); see _Loop.finish
    unconsumed_inputs: int = 0  # logged inputs no tick consumed (dropped by the mailbox)
    wall_s: float = 0.0
    cpu_s: float = 0.0  # CPU time of the replay: what wall_s would be on an idle core
    log_span_s: float = 0.0
    # counterfactual: how far the replayed outputs moved from the logged ones
    setpoint_angle_max_deg: float = 0.0
    thrust_diff_max: float = 0.0
    estimate_pos_diff_max_m: float = 0.0
    per_topic: dict = field(default_factory=dict)
    # per tick, ns: reading + decoding, Pipeline.step, encoding + comparing
    decode_ns: array = field(default_factory=lambda: array("q"), repr=False)
    step_ns: array = field(default_factory=lambda: array("q"), repr=False)
    compare_ns: array = field(default_factory=lambda: array("q"), repr=False)
    setup_s: float = 0.0  # reading the config, building the pipeline (not in wall_s)
    trace: Trace | None = field(default=None, repr=False)

    @property
    def exact(self) -> bool:
        """Every output reproduced, up to float rounding (see `float_drift`)."""
        return self.mismatches == 0 and self.missing_inputs == 0

    @property
    def bit_exact(self) -> bool:
        return self.exact and self.float_drift == 0

    @property
    def replay_rtf(self) -> float:
        return self.log_span_s / self.wall_s if self.wall_s > 0 else math.inf

    @property
    def cpu_rtf(self) -> float:
        """Logged seconds per CPU second: the speed on a core of its own (a shared machine's
        other load slows `replay_rtf` but not this)."""
        return self.log_span_s / self.cpu_s if self.cpu_s > 0 else math.inf

    def timing(self) -> dict[str, float]:
        """Medians and p99s of the per-tick times (us) and the share of each part."""
        out: dict[str, float] = {}
        total = [d + s + c for d, s, c in zip(self.decode_ns, self.step_ns, self.compare_ns,
                                              strict=True)]
        for name, xs in (("tick", total), ("decode", self.decode_ns), ("step", self.step_ns),
                         ("compare", self.compare_ns)):
            out[f"{name}_p50_us"] = _pct(xs, 50) / 1e3
            out[f"{name}_p99_us"] = _pct(xs, 99) / 1e3
            out[f"{name}_total_s"] = sum(xs) / 1e9
        return out


def _pct(xs: Sequence[int], q: float) -> float:
    if not xs:
        return math.nan
    s = sorted(xs)
    return float(s[min(len(s) - 1, int(q / 100 * len(s)))])


@dataclass
class Trace:
    """What the summary plots: per kept tick (every `stride`-th, so an hour-long log stays a
    few MB) the replayed estimate, reference, setpoint and mode, the last mocap pose, the
    per-tick times; every mode event."""

    stride: int = 1
    limit: int = 20000
    t: list = field(default_factory=list)
    p_est: list = field(default_factory=list)
    v_est: list = field(default_factory=list)
    q_est: list = field(default_factory=list)
    pos_std: list = field(default_factory=list)
    p_ref: list = field(default_factory=list)
    p_mocap: list = field(default_factory=list)
    thrust: list = field(default_factory=list)
    mode: list = field(default_factory=list)
    decode_us: list = field(default_factory=list)
    step_us: list = field(default_factory=list)
    compare_us: list = field(default_factory=list)
    logged_thrust: list = field(default_factory=list)  # counterfactual: what the log had
    events: list = field(default_factory=list)  # (t_s, previous, mode, reason)
    _n: int = 0

    def keep(self) -> bool:
        self._n += 1
        if self._n % self.stride:
            return False
        if len(self.t) >= self.limit:  # halve what is kept, keep half as often from now on
            for f in fields(self):
                v = getattr(self, f.name)
                if isinstance(v, list) and f.name != "events":
                    del v[1::2]
            self.stride *= 2
        return True


def config_from_log(path: Path, overrides: Sequence[str] = ()) -> CompanionConfig:
    meta = read_metadata(path)
    raw = None
    for rec in meta.values():
        if "config" in rec:
            raw = json.loads(rec["config"])
    if raw is None:
        raise ValueError(f"{path}: no config in the log's metadata")
    dropped = drop_unknown(CompanionConfig, raw)
    if dropped:  # an older version's log: the parameters since removed cannot act any more
        warnings.warn(f"{path}: the log's config has parameters this version does not: "
                      f"{', '.join(dropped)} (ignored)", stacklevel=2)
    for ov in overrides:
        apply_override(raw, ov)
    return load(CompanionConfig, raw)


def log_files(path: str | Path) -> list[Path]:
    """The files of a (possibly rotated) log in order: `run.mcap` and then `run.0001.mcap`,
    `run.0002.mcap`, ... if the writer rotated it."""
    from companion.logging.writer import rotated_paths

    return rotated_paths(Path(path))


class Progress:
    """A progress bar on stderr for long logs: drawn only once a replay has taken `after_s`
    of wall time (short logs stay quiet), at most every `every_s`; on a terminal it redraws one
    line, otherwise it prints a line now and then."""

    def __init__(self, stream: Any = None, after_s: float = 1.0, every_s: float = 0.2,
                 width: int = 30) -> None:
        self.stream = stream or sys.stderr
        self.after_s, self.every_s, self.width = after_s, every_s, width
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        if not self.tty:
            self.every_s = max(self.every_s, 5.0)
        self.t0 = time.monotonic()
        self.next = self.t0 + after_s
        self.drawn = False

    def __call__(self, done: float, total: float, log_s: float) -> None:
        now = time.monotonic()
        if now < self.next:
            return
        self.next = now + self.every_s
        frac = 0.0 if total <= 0 else min(1.0, done / total)
        n = round(frac * self.width)
        wall = now - self.t0
        rate = log_s / wall if wall > 0 else 0.0
        eta = (wall / frac - wall) if frac > 0 else math.nan
        line = (f"replay [{'#' * n}{'.' * (self.width - n)}] {frac * 100:5.1f}%  "
                f"{log_s:7.1f} s of log  {rate:5.1f}x  eta {eta:4.0f} s")
        self.stream.write(("\r" + line) if self.tty else (line + "\n"))
        self.stream.flush()
        self.drawn = True

    def close(self) -> None:
        if self.drawn and self.tty:
            self.stream.write("\r" + " " * (self.width + 60) + "\r")
            self.stream.flush()


def replay(path: str | Path | Sequence[str | Path], overrides: Sequence[str] = (),
           cfg: CompanionConfig | None = None,
           progress: Callable[[float, float, float], None] | None = None, *,
           trace: bool = False, pause_gc: bool = True) -> ReplayReport:
    """Replay a log (one file, or the files of a rotated log in order; a single path of a
    rotated log picks up its parts itself). `progress(done_bytes, total_bytes, log_s)` is
    called every 256 ticks. `trace`: keep what `summary_plots` draws. `pause_gc`: no cyclic
    garbage collection during the replay (the pipeline makes no reference cycles worth
    collecting; a full collection every ~40 s of log), which takes 10-15 % off the replay;
    what exists when the replay starts is frozen (`gc.freeze`) meanwhile, so those
    collections walk only what the replay made, not the ~160k objects of the modules and
    the pipeline (~0.1 s a walk)."""
    setup0 = time.perf_counter()
    files = [Path(p) for p in path] if isinstance(path, list | tuple) else log_files(path)
    exact = cfg is None and not overrides
    cfg = cfg or config_from_log(files[0], list(overrides))
    pipe = Pipeline(cfg)
    rep = ReplayReport(trace=Trace() if trace else None)
    rep.setup_s = time.perf_counter() - setup0
    total_bytes = sum(os.path.getsize(p) for p in files)
    done_bytes = 0
    gc_was = gc.isenabled()
    froze = False
    if pause_gc:
        gc.collect()
        gc.disable()
        if gc.get_freeze_count() == 0:  # else the caller froze its own setup: leave it so
            gc.freeze()
            froze = True
    try:
        state = _Loop(rep, pipe, exact, collect=pause_gc)
        wall0, cpu0 = time.perf_counter(), time.process_time()
        state.last_end = time.perf_counter_ns()
        for p in files:
            with open(p, "rb") as f:
                state.run(iter_chunks(f, entry=_entry), progress and (
                    lambda f=f, base=done_bytes: progress(base + f.tell(), total_bytes,
                                                          state.log_s())))
            done_bytes += os.path.getsize(p)
        if progress is not None:
            progress(total_bytes, total_bytes, state.log_s())
        state.finish(cut=not is_complete(files[-1]))
        rep.wall_s = time.perf_counter() - wall0
        rep.cpu_s = time.process_time() - cpu0
        rep.log_span_s = state.log_s()
    finally:
        if froze:
            gc.unfreeze()
        if pause_gc and gc_was:
            gc.enable()
    return rep


class _Loop:
    """The replay's state across the files of a log."""

    def __init__(self, rep: ReplayReport, pipe: Pipeline, exact: bool,
                 collect: bool = False) -> None:
        self.rep, self.pipe, self.exact, self.collect = rep, pipe, exact, collect
        self.pending: dict[tuple[str, int], Any] = {}
        self.logged: dict[int, list[tuple[str, bytes]]] = {}
        # ticks whose outputs had these topics (sorted, repeated as often as each came)
        self.seen: dict[tuple[str, ...], int] = {}
        self.cur: tuple[Any, bytes, Outputs] | None = None  # the tick waiting for its outputs
        self.t_first: int | None = None
        self.t_last: int | None = None
        self.last_end = 0
        self.mocap_p = (math.nan,) * 3

    def log_s(self) -> float:
        return 0.0 if self.t_first is None else (self.t_last - self.t_first) * 1e-9

    def run(self, chunks: Iterable[list[tuple[tuple[int, str, Callable], int, bytes]]],
            progress: Callable[[], None] | None) -> None:
        """`chunks`: `iter_chunks` with `_entry`."""
        rep, pipe, pending, logged = self.rep, self.pipe, self.pending, self.logged
        clock = time.perf_counter_ns
        decode_ns, step_ns, compare_ns = rep.decode_ns.append, rep.step_ns.append, \
            rep.compare_ns.append
        tr = rep.trace
        pop = pending.pop
        n = 0
        for (kind, topic, dec), t, data in itertools.chain.from_iterable(chunks):
            if kind == _INPUT:
                m = dec(data)
                h = m.header
                pending[(h.source, h.seq)] = m
            elif kind == _OUTPUT:
                lst = logged.get(t)
                if lst is None:
                    logged[t] = [(topic, data)]
                else:
                    lst.append((topic, data))
            elif kind == _TICK:
                a = clock()
                if self.cur is not None:
                    self._close()
                b = clock()
                rec = dec(data)
                inputs = []
                for key in rec.consumed:
                    msg = pop(key, None)  # (source, seq): the decoder makes tuples
                    if msg is None:
                        rep.missing_inputs += 1
                    else:
                        inputs.append(msg)
                t_ns = rec.header.stamp_ns
                c = clock()
                out = pipe.step(t_ns, inputs)
                d = clock()
                self.cur = (rec, data, out)
                if self.t_first is None:
                    self.t_first = t_ns
                self.t_last = t_ns
                rep.ticks += 1
                # the record's decoding counts as decode; closing the last tick as compare
                dn, cn, sn = a - self.last_end + c - b, b - a, d - c
                decode_ns(dn)
                compare_ns(cn)
                step_ns(sn)
                self.last_end = d
                if tr is not None:
                    self._trace(tr, t_ns, inputs, out, dn, sn, cn)
                n += 1
                if n % 256 == 0:
                    if progress is not None:
                        progress()
                    if len(pending) > 64:
                        self._prune(t_ns)
                    if self.collect and n % _COLLECT_EVERY == 0:
                        # collection paused: reclaim any cycles now and then (a long log);
                        # counted in the next tick's decode time
                        gc.collect()
        if progress is not None:
            progress()

    def _prune(self, t_ns: int) -> None:
        """Forget inputs no tick consumed that arrived well before this one (the mailbox drops
        what overflows it; a tick takes everything that has arrived): a long log's memory
        stays flat."""
        old = t_ns - _KEEP_INPUTS_NS
        stale = [k for k, m in self.pending.items() if m.header.recv_ns < old]
        for k in stale:
            del self.pending[k]
        self.rep.unconsumed_inputs += len(stale)

    def finish(self, cut: bool = False) -> None:
        """Compare the last tick. `cut`: the file ends without its footer (a crash): the last
        tick's outputs may be partly lost with the tail, so only those the log holds count."""
        a = time.perf_counter_ns()
        if self.cur is not None:
            self._close(final=True, cut=cut)
            self.cur = None
        # outputs logged after the last record: a live log cut between a tick's outputs and its
        # record (they are written before it). Not a difference: the log just ends there.
        self.logged.clear()
        self.rep.unconsumed_inputs += len(self.pending)
        self.pending.clear()
        per_topic = self.rep.per_topic
        for topics, n in self.seen.items():
            self.rep.outputs_compared += n * len(topics)
            for topic in topics:
                per_topic[topic] = per_topic.get(topic, 0) + n
        self.seen.clear()
        if self.rep.compare_ns:
            self.rep.compare_ns[-1] += time.perf_counter_ns() - a

    # ------------------------------------------------------------------ comparison
    def _close(self, final: bool = False, cut: bool = False) -> None:
        rec, rec_bytes, out = self.cur
        rep = self.rep
        t = rec.header.stamp_ns
        logged = self.logged.pop(t, [])
        if cut:
            self.rep.tail_cut = True
            have = {topic for topic, _ in logged}
            out = dataclasses.replace(
                out, **{name: None for name, topic in _OUTPUT_FIELDS
                        if getattr(out, name) is not None and topic not in have},
                events=out.events if "/out/mode_event" in have else (),
                diagnostics=out.diagnostics if "/out/diag" in have else ())
        if len(self.logged) and not final:
            stale = [k for k in self.logged if k < t]
            for k in stale:
                for topic, data in self.logged.pop(k):
                    rep.unmatched_outputs += 1
                    self._differ(rec.tick, k, topic, data, None)
        mine = _parts(out)
        rep.outputs_compared += 1
        if len(logged) > 1:
            logged.sort(key=_first)
        topics = tuple([x[0] for x in mine])
        if topics == tuple([y[0] for y in logged]):
            # the same topics, as many of each: counted per tick, folded in by `finish`
            seen = self.seen
            seen[topics] = seen.get(topics, 0) + 1
            # all at once (one orjson call); one by one only to tell which differ
            if codec.encode_many([out.record, *[m for _, m in mine]]) == \
                    b"[" + b",".join([rec_bytes, *[d for _, d in logged]]) + b"]":
                return
            if codec.encode(out.record) != rec_bytes:
                self._differ(rec.tick, t, TICK_TOPIC, rec_bytes, out.record)
            for (topic, msg), (_, data) in zip(mine, logged, strict=True):
                if codec.encode(msg) != data:
                    self._differ(rec.tick, t, topic, data, msg)
        else:
            if codec.encode(out.record) != rec_bytes:
                self._differ(rec.tick, t, TICK_TOPIC, rec_bytes, out.record)
            self._align(rec.tick, t, mine, logged)

    def _align(self, tick: int, t: int, mine: list, logged: list) -> None:
        rep = self.rep
        a: dict[str, list] = {}
        b: dict[str, list] = {}
        for topic, data in logged:
            a.setdefault(topic, []).append(data)
        for topic, msg in mine:
            b.setdefault(topic, []).append(msg)
        for topic in sorted(set(a) | set(b)):
            la, lb = a.get(topic, []), b.get(topic, [])
            rep.per_topic[topic] = rep.per_topic.get(topic, 0) + len(lb)
            for k in range(max(len(la), len(lb))):
                rep.outputs_compared += 1
                x = la[k] if k < len(la) else None
                y = lb[k] if k < len(lb) else None
                if x is not None and y is not None and codec.encode(y) == x:
                    continue
                self._differ(tick, t, topic, x, y)

    def _differ(self, tick: int, t: int, topic: str, logged: bytes | None, mine: Any) -> None:
        rep = self.rep
        logged_json = None if logged is None else orjson.loads(logged)  # what the file holds
        if self.exact and logged_json is not None and mine is not None:
            rel = _rounding_only(logged_json, mine)
            if rel is not None:
                rep.float_drift += 1
                rep.float_drift_max_rel = max(rep.float_drift_max_rel, rel)
                return
        rep.mismatches += 1
        old = None
        if logged is not None and (rep.first is None or not self.exact):
            try:
                old = codec.decode(logged, _TYPE_OF[topic])
            except (KeyError, ValueError, TypeError):  # written by other code: JSON diff only
                old = logged_json
        if old is not None and mine is not None and not self.exact and \
                not isinstance(old, dict):
            _moved(rep, topic, old, mine)
        if rep.first is None:
            # the diff is of what the file holds (a field the log lacks shows as <absent>)
            rep.first = _first_difference(tick, t, topic, old, mine, logged_json)

    # ------------------------------------------------------------------ trace
    def _trace(self, tr: Trace, t: int, inputs: list, out: Outputs, dec: int, step: int,
               cmp: int) -> None:
        for m in inputs:
            if type(m).__name__ == "MocapPose" and m.valid:
                self.mocap_p = m.p_w
        for ev in out.events:
            tr.events.append((t * 1e-9, ev.previous, ev.mode, ev.reason))
        if not tr.keep():
            return
        nan3 = (math.nan,) * 3
        est, dbg, sp = out.estimate, out.debug, out.setpoint
        tr.t.append(t * 1e-9)
        tr.p_est.append(est.p_w if est else nan3)
        tr.v_est.append(est.v_w if est else nan3)
        tr.q_est.append(est.q_wb if est else (math.nan,) * 4)
        tr.pos_std.append(est.pos_std_m if est else math.nan)
        tr.p_ref.append(dbg.p_ref_w if dbg else nan3)
        tr.p_mocap.append(self.mocap_p)
        tr.thrust.append(sp.thrust if sp else math.nan)
        tr.mode.append(self.pipe.modes.mode)
        tr.decode_us.append(dec * 1e-3)
        tr.step_us.append(step * 1e-3)
        tr.compare_us.append(cmp * 1e-3)


_OUTPUT_FIELDS = (("estimate", "/out/estimate"), ("setpoint", "/out/setpoint"),
                  ("joint_goals", "/out/joint_goals"), ("debug", "/out/control"))


_first = operator.itemgetter(0)
_CONTROL, _DIAG, _ESTIMATE, _JOINT_GOALS, _MODE_EVENT, _SETPOINT = (
    TOPIC[ControlDebug], TOPIC[Diagnostic], TOPIC[StateEstimate], TOPIC[JointGoals],
    TOPIC[ModeEvent], TOPIC[AttitudeSetpoint])
assert sorted((_CONTROL, _DIAG, _ESTIMATE, _JOINT_GOALS, _MODE_EVENT, _SETPOINT)) == [
    _CONTROL, _DIAG, _ESTIMATE, _JOINT_GOALS, _MODE_EVENT, _SETPOINT]  # _parts' order


def _parts(out: Outputs) -> list[tuple[str, Any]]:
    """(topic, message) of an Outputs' logged parts but the record, sorted by topic (events
    and diagnostics in their order), as a stable sort by topic would give them."""
    items = []
    if out.debug is not None:
        items.append((_CONTROL, out.debug))
    if out.diagnostics:
        items.extend([(_DIAG, d) for d in out.diagnostics])
    if out.estimate is not None:
        items.append((_ESTIMATE, out.estimate))
    if out.joint_goals is not None:
        items.append((_JOINT_GOALS, out.joint_goals))
    if out.events:
        items.extend([(_MODE_EVENT, ev) for ev in out.events])
    if out.setpoint is not None:
        items.append((_SETPOINT, out.setpoint))
    return items


def _moved(rep: ReplayReport, topic: str, a, b) -> None:
    if topic == "/out/setpoint":
        rep.setpoint_angle_max_deg = max(rep.setpoint_angle_max_deg,
                                         math.degrees(qangle(a.q_wb, b.q_wb)))
        rep.thrust_diff_max = max(rep.thrust_diff_max, abs(a.thrust - b.thrust))
    elif topic == "/out/estimate":
        rep.estimate_pos_diff_max_m = max(rep.estimate_pos_diff_max_m, math.dist(a.p_w, b.p_w))


def field_diffs(a: Any, b: Any, prefix: str = "") -> list[tuple[str, Any, Any]]:
    """(dotted path, a's value, b's value) of every leaf where two messages differ, compared
    as the codec writes them (so -0.0 differs from 0.0 and NaN equals NaN)."""
    out: list[tuple[str, Any, Any]] = []
    _walk(codec.to_plain(a), codec.to_plain(b), prefix, out)
    return out


def _walk(x: Any, y: Any, path: str, out: list) -> None:
    if isinstance(x, dict) and isinstance(y, dict):
        for k in list(x) + [k for k in y if k not in x]:
            _walk(x.get(k, "<absent>"), y.get(k, "<absent>"), f"{path}.{k}" if path else k, out)
    elif isinstance(x, list) and isinstance(y, list) and len(x) == len(y):
        for i, (u, v) in enumerate(zip(x, y, strict=True)):
            _walk(u, v, f"{path}[{i}]", out)
    elif type(x) is not type(y) or repr(x) != repr(y):  # repr: exact for floats, -0.0 too
        out.append((path or "<value>", x, y))


FLOAT_RTOL = 1e-9  # float rounding, not behaviour: a last-bit difference grows to ~1e-14


def _rounding_only(logged_json: Any, mine: Any) -> float | None:
    """The largest relative difference if the message differs from what the log holds only in
    float fields and within FLOAT_RTOL, else None."""
    diffs: list[tuple[str, Any, Any]] = []
    _walk(logged_json, codec.to_plain(mine), "", diffs)
    if not diffs or not all(_rounding(x, y) for _, x, y in diffs):
        return None
    return max(abs(x - y) / max(abs(x), abs(y), 1e-6) for _, x, y in diffs)


def _rounding(x: Any, y: Any) -> bool:
    return (type(x) is float and type(y) is float and math.isfinite(x) and math.isfinite(y)
            and abs(x - y) <= FLOAT_RTOL * max(abs(x), abs(y)) + 1e-15)


def _first_difference(tick: int, t: int, topic: str, a, b, a_json: Any = None) -> Difference:
    if a is None or b is None:
        return Difference(tick, t, topic, "<message>", a, b,
                          [("<message>", "missing" if a is None else a,
                            "missing" if b is None else b)])
    diffs: list[tuple[str, Any, Any]] = []
    _walk(codec.to_plain(a) if a_json is None else a_json, codec.to_plain(b), "", diffs)
    diffs = [d for d in diffs if not _rounding(d[1], d[2])] or diffs  # the behaviour's
    if not diffs:
        return Difference(tick, t, topic, "<encoding>", a, b, [("<encoding>", a, b)])
    top = diffs[0][0].split(".")[0].split("[")[0]
    return Difference(tick, t, topic, top, getattr(a, top, a), getattr(b, top, b), diffs)


def summary(rep: ReplayReport) -> dict[str, Any]:
    """The report as one JSON-ready dict (what `companion replay --json` prints)."""
    out = {"ticks": rep.ticks, "outputs_compared": rep.outputs_compared,
           "mismatches": rep.mismatches, "missing_inputs": rep.missing_inputs,
           "float_drift": rep.float_drift, "float_drift_max_rel": rep.float_drift_max_rel,
           "unmatched_outputs": rep.unmatched_outputs, "tail_cut": rep.tail_cut,
           "unconsumed_inputs": rep.unconsumed_inputs,
           "exact": rep.exact, "bit_exact": rep.bit_exact,
           "log_span_s": rep.log_span_s, "wall_s": rep.wall_s, "replay_rtf": rep.replay_rtf,
           "cpu_s": rep.cpu_s, "cpu_rtf": rep.cpu_rtf,
           "setpoint_angle_max_deg": rep.setpoint_angle_max_deg,
           "thrust_diff_max": rep.thrust_diff_max,
           "estimate_pos_diff_max_m": rep.estimate_pos_diff_max_m,
           "per_topic": dict(sorted(rep.per_topic.items())),
           "first_difference": None}
    if rep.first is not None:
        d = dataclasses.asdict(rep.first)
        d["logged"], d["replayed"] = repr(rep.first.logged), repr(rep.first.replayed)
        d["diffs"] = [[p, repr(a), repr(b)] for p, a, b in rep.first.diffs[:50]]
        out["first_difference"] = d
    if rep.ticks:
        out.update({k: round(v, 3) for k, v in rep.timing().items()})
    return out


def summary_plots(rep: ReplayReport, path: str | Path, title: str = "") -> Path:
    """A PNG of a replay with `trace=True`: tracking (reference, estimate, mocap per axis and
    the error), estimates (velocity, position std), modes (and thrust), per-tick timings."""
    import matplotlib

    matplotlib.use("Agg")  # no screen on the robot or in CI
    import matplotlib.pyplot as plt
    import numpy as np

    tr = rep.trace
    if tr is None or not tr.t:
        raise ValueError("summary_plots needs a replay with trace=True and at least one tick")
    t = np.asarray(tr.t)
    p_est, p_ref, p_moc = (np.asarray(x, dtype=float) for x in (tr.p_est, tr.p_ref,
                                                                 tr.p_mocap))
    v_est = np.asarray(tr.v_est, dtype=float)
    fig, ax = plt.subplots(2, 2, figsize=(13, 8.5))
    verdict = ("exact" if rep.exact else f"{rep.mismatches} outputs differ"
               + (f", {rep.missing_inputs} inputs missing" if rep.missing_inputs else ""))
    fig.suptitle(f"{title}  {rep.ticks} ticks, {rep.log_span_s:.1f} s of log: {verdict}; "
                 f"{rep.replay_rtf:.1f}x real time")
    a = ax[0, 0]
    for i, (axis, col) in enumerate(zip("xyz", ("tab:blue", "tab:orange", "tab:green"),
                                        strict=True)):
        a.plot(t, p_ref[:, i], "--", color=col, lw=1, label=f"{axis} reference")
        a.plot(t, p_est[:, i], color=col, lw=1, label=f"{axis} estimate")
        a.plot(t, p_moc[:, i], ":", color="k", lw=0.6)
    a.set(xlabel="t [s]", ylabel="position [m]", title="tracking (dotted: mocap)")
    a.legend(fontsize=7, ncol=3)
    err = np.linalg.norm(p_est - p_ref, axis=1) * 1000
    a2 = a.twinx()
    a2.plot(t, err, color="tab:red", lw=0.6, alpha=0.6)
    a2.set_ylabel("|estimate - reference| [mm]", color="tab:red")
    a = ax[0, 1]
    for i, axis in enumerate("xyz"):
        a.plot(t, v_est[:, i], lw=0.8, label=f"v_{axis}")
    a.set(xlabel="t [s]", ylabel="velocity [m/s]", title="estimate")
    a.legend(fontsize=7)
    a2 = a.twinx()
    a2.plot(t, np.asarray(tr.pos_std, dtype=float) * 1000, color="gray", lw=0.8)
    a2.set_ylabel("position std [mm]", color="gray")
    a = ax[1, 0]
    names = list(dict.fromkeys(tr.mode))
    a.step(t, [names.index(m) for m in tr.mode], where="post", color="k", lw=1)
    a.set_yticks(range(len(names)), names)
    for ts, _prev, mode, reason in tr.events[:30]:
        a.axvline(ts, color="tab:purple", lw=0.5, alpha=0.5)
        a.annotate(f"{mode}: {reason}"[:40], (ts, names.index(mode) if mode in names else 0),
                   fontsize=6, rotation=20, color="tab:purple")
    a.set(xlabel="t [s]", title=f"modes ({len(tr.events)} changes)")
    a2 = a.twinx()
    a2.plot(t, np.asarray(tr.thrust, dtype=float), color="tab:blue", lw=0.6, alpha=0.7)
    a2.set_ylabel("thrust command [0-1]", color="tab:blue")
    a = ax[1, 1]
    tm = rep.timing()
    for key, xs, col in (("decode", tr.decode_us, "tab:blue"), ("step", tr.step_us, "tab:green"),
                         ("compare", tr.compare_us, "tab:orange")):
        a.plot(t, np.maximum(np.asarray(xs, dtype=float), 0.1), ".", ms=1, color=col,
               label=f"{key}: p50 {tm[key + '_p50_us']:.0f} us, p99 {tm[key + '_p99_us']:.0f}")
    a.set(xlabel="t [s]", ylabel="per tick [us]", yscale="log",
          title=f"replay time per tick (every {tr.stride}th)" if tr.stride > 1 else
          "replay time per tick")
    a.legend(fontsize=7, markerscale=8)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
