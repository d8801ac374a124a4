"""The MCAP log end to end: written by McapLog, read by the mcap library itself and by ours,
deterministic, surviving truncation and kill -9, and harmless when the disk fails."""

from __future__ import annotations

import dataclasses
import errno
import io
import math
import os
import random
import signal
import subprocess
import sys
import threading
import time
import types
import typing
from pathlib import Path

import orjson
import pytest
from mcap.exceptions import EndOfFile
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader

from companion import msgs
from companion.config.params import LogConfig
from companion.logging import codec, reader, schemas
from companion.logging.writer import McapLog, rotated_paths

REPO = Path(__file__).resolve().parents[2]
META = {"seed": 7, "git_revision": "0123abc", "scenario": "nominal-hover",
        "config": {"tick_hz": 250.0, "log": {"flush_period_s": 1.0}}}


def _value(hint: typing.Any, rng: random.Random, i: int) -> typing.Any:
    """A plausible value of any msgs type hint (generic, so new fields need no test change)."""
    if hint is float:
        return rng.uniform(-10.0, 10.0)
    if hint is bool:
        return rng.random() < 0.8
    if hint is int:
        return i
    if hint is str:
        return rng.choice(("aerial", "approach", "failsafe", "px4.imu"))
    if dataclasses.is_dataclass(hint):
        hints = typing.get_type_hints(hint)
        return hint(**{f.name: _value(hints[f.name], rng, i) for f in dataclasses.fields(hint)})
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (types.UnionType, typing.Union):
        return _value(next(a for a in args if a is not type(None)), rng, i)
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_value(args[0], rng, i) for _ in range(5))
        return tuple(_value(a, rng, i) for a in args)
    raise TypeError(hint)


def workload(n_ticks: int, seed: int = 1) -> list[tuple[typing.Any, int]]:
    """(message, log_time_ns) of every logged type, interleaved as ticks of 4 ms would be."""
    rng = random.Random(seed)
    out = []
    for k in range(n_ticks):
        t = 1_000_000_000 + k * 4_000_000
        for cls in msgs.TOPIC:
            if cls is msgs.ModeEvent and k % 50:
                continue
            out.append((_value(cls, rng, k), t))
    # one non-finite value must survive the whole path too
    hdr = msgs.Header(stamp_ns=t, recv_ns=t, seq=0, source="px4.imu")
    out.append((msgs.ImuSample(header=hdr, gyro_b=(math.nan, math.inf, -0.0),
                               accel_b=(-math.inf, 1.0, 2.0)), t))
    return out


def write_log(path, items, cfg=None, **kw) -> McapLog:
    log = McapLog(path, META, cfg or LogConfig(), **kw)
    for msg, t in items:
        log.write(msg, t)
    log.close()
    return log


def same(a, b) -> bool:
    """Equal, with NaN equal to NaN (compared through the codec's exact JSON)."""
    if type(a) is not type(b):
        return False
    if type(a) is reader.RawMessage:
        return a == b
    return codec.encode(a) == codec.encode(b)


def expected_counts(items) -> dict[str, int]:
    counts: dict[str, int] = {}
    for msg, _ in items:
        topic = msgs.TOPIC[type(msg)]
        counts[topic] = counts.get(topic, 0) + 1
        viz = schemas.derived(msg)
        if viz:
            counts[viz[0]] = counts.get(viz[0], 0) + 1
    return counts


def content(path) -> list[tuple[str, int, int, bytes]]:
    with open(path, "rb") as f:
        return [(ch.topic, m.log_time, m.sequence, m.data)
                for _, ch, m in make_reader(f).iter_messages(log_time_order=False)]


@pytest.fixture(scope="module")
def items():
    return workload(300)  # 3300+ messages


@pytest.fixture(scope="module")
def logged(tmp_path_factory, items):
    path = tmp_path_factory.mktemp("log") / "run.mcap"
    log = write_log(path, items, LogConfig(chunk_size_bytes=16384))
    return path, log


def test_mcap_reader_sees_every_topic_with_the_logged_counts(logged, items):
    path, log = logged
    want = expected_counts(items)
    assert set(want) == set(msgs.TOPIC.values()) | set(schemas.VIZ_TOPICS)
    stats = log.stats()
    assert stats.messages == want and stats.dropped == 0 and not stats.failed
    assert stats.bytes == path.stat().st_size
    with open(path, "rb") as f:
        r = make_reader(f)
        summary = r.get_summary()
        by_id = {c.id: c.topic for c in summary.channels.values()}
        assert {by_id[c]: n for c, n in summary.statistics.channel_message_counts.items()} == want
        counted: dict[str, int] = {}
        for _, ch, _ in r.iter_messages():
            counted[ch.topic] = counted.get(ch.topic, 0) + 1
        assert counted == want
        for ch in summary.channels.values():
            sc = summary.schemas[ch.schema_id]
            assert ch.message_encoding == "json" and sc.encoding == "jsonschema"
            body = orjson.loads(sc.data)
            assert body["type"] == "object" and body["title"] == sc.name
        names = {summary.schemas[c.schema_id].name for c in summary.channels.values()}
        assert {"foxglove.PoseInFrame", "foxglove.Log", "companion.msgs.ImuSample"} <= names
        meta = {m.name: m.metadata for m in r.iter_metadata()}
    assert meta["run"] == {"seed": "7", "git_revision": "0123abc", "scenario": "nominal-hover"}
    assert orjson.loads(meta["config"]["log"]) == {"flush_period_s": 1.0}
    assert reader.read_metadata(path) == meta
    assert reader.topic_counts(path) == dict(sorted(want.items()))


def test_read_log_gives_back_the_exact_messages(logged, items):
    path, _ = logged
    got = list(reader.read_log(path))
    assert len(got) == len(items)
    for (topic, t, msg), (want, t_want) in zip(got, items, strict=True):
        assert topic == msgs.TOPIC[type(want)] and t == t_want and type(msg) is type(want)
        assert same(msg, want)
    last = got[-1][2]
    assert math.isnan(last.gyro_b[0]) and last.gyro_b[1] == math.inf
    assert math.copysign(1.0, last.gyro_b[2]) == -1.0


def test_viz_topics_are_derived_for_foxglove(logged, items):
    path, _ = logged
    viz = [(t, ts, m) for t, ts, m in reader.read_log(path, viz=True) if t.startswith("/viz/")]
    est = next(m for m, _ in items if type(m) is msgs.StateEstimate)
    pose = next(m.json() for t, _, m in viz if t == schemas.VIZ_ESTIMATE_POSE)
    assert pose["frame_id"] == "world"
    assert pose["timestamp"] == {"sec": est.header.stamp_ns // 10**9,
                                 "nsec": est.header.stamp_ns % 10**9}
    o = pose["pose"]["orientation"]
    assert (o["w"], o["x"], o["y"], o["z"]) == est.q_wb
    assert tuple(pose["pose"]["position"].values()) == est.p_w
    n_valid = sum(1 for m, _ in items if type(m) is msgs.MocapPose and m.valid)
    n_mocap = sum(1 for m, _ in items if type(m) is msgs.MocapPose)
    assert 0 < n_valid < n_mocap  # invalid mocap is not drawn
    assert sum(t == schemas.VIZ_MOCAP_POSE for t, _, _ in viz) == n_valid
    logs = [m.json() for t, _, m in viz if t == schemas.VIZ_MODE_LOG]
    events = [m for m, _ in items if type(m) is msgs.ModeEvent]
    assert len(logs) == len(events)
    for lg, ev in zip(logs, events, strict=True):
        assert lg["message"] == f"{ev.previous} -> {ev.mode}: {ev.reason}"
        assert lg["level"] == (3 if ev.mode == "failsafe" else 2)


def test_same_writes_give_identical_content_whatever_the_chunking(tmp_path, items):
    a = tmp_path / "a.mcap"
    b = tmp_path / "b.mcap"
    write_log(a, items, LogConfig())
    # other chunk size, other compression, flushes forced by a short period mid-run
    log = McapLog(b, META, LogConfig(chunk_size_bytes=4096, compression="lz4",
                                     flush_period_s=0.05))
    for i, (msg, t) in enumerate(items):
        log.write(msg, t)
        if i % 500 == 0:
            time.sleep(0.06)
    log.close()
    assert log.stats().flushes > 1
    ca, cb = content(a), content(b)
    assert len(ca) == sum(expected_counts(items).values())
    assert ca == cb
    assert reader.read_metadata(a) == reader.read_metadata(b)
    # our reader takes zstd and lz4 chunks alike
    ra, rb = list(reader.read_log(a, viz=True)), list(reader.read_log(b, viz=True))
    assert len(ra) == len(ca) and [x[:2] for x in ra] == [x[:2] for x in rb]
    assert all(same(x[2], y[2]) for x, y in zip(ra, rb, strict=True))


def test_outputs_are_logged_as_their_parts(tmp_path, items):
    parts = {}
    for m, _ in items:
        parts.setdefault(type(m), m)
    hints = typing.get_type_hints(msgs.Outputs)
    kw = {}
    for f in dataclasses.fields(msgs.Outputs):
        hint = hints[f.name]
        inner = [a for a in typing.get_args(hint) if a is not type(None)] or [hint]
        cls = inner[0]
        if typing.get_origin(cls) is tuple:
            kw[f.name] = (parts[typing.get_args(cls)[0]],)
        else:
            kw[f.name] = None if f.name == "debug" else parts[cls]
    out = msgs.Outputs(**kw)
    path = tmp_path / "o.mcap"
    write_log(path, [(out, 5)])
    got = [(t, m) for t, _, m in reader.read_log(path)]
    want = [m for m in (getattr(out, f.name) for f in dataclasses.fields(out)) if m is not None]
    want = [x for m in want for x in (m if isinstance(m, tuple) else (m,))]
    assert [m for _, m in got] == want
    assert msgs.TOPIC[msgs.ControlDebug] not in {t for t, _ in got}


# ---------------------------------------------------------------- truncation and recovery
def _chunk_extents(path) -> list[tuple[int, int, int]]:
    """(start, end, messages) of every chunk of a complete file, counted by decompressing it."""
    data = path.read_bytes()
    with open(path, "rb") as f:
        idx = make_reader(f).get_summary().chunk_indexes
    out = []
    for ci in idx:
        blob = data[ci.chunk_start_offset:ci.chunk_start_offset + ci.chunk_length]
        n = 0
        try:
            for r in StreamReader(io.BytesIO(blob), skip_magic=True).records:
                n += isinstance(r, Message)
        except EndOfFile:  # the blob is one chunk record with nothing after it
            pass
        out.append((ci.chunk_start_offset, ci.chunk_start_offset + ci.chunk_length, n))
    return out


@pytest.mark.parametrize("where", ["before_first_chunk", "mid_chunk", "at_chunk_end",
                                   "one_byte_short", "in_summary"])
def test_truncated_file_reads_every_complete_chunk_and_recovers(logged, tmp_path, where):
    path, _ = logged
    chunks = _chunk_extents(path)
    assert len(chunks) > 5
    k = len(chunks) // 2
    cut = {"before_first_chunk": chunks[0][0] + 3,
           "mid_chunk": (chunks[k][0] + chunks[k][1]) // 2,
           "at_chunk_end": chunks[k][1],
           "one_byte_short": chunks[k][1] - 1,
           "in_summary": path.stat().st_size - 40}[where]
    n_expected = sum(n for _, end, n in chunks if end <= cut)
    cut_path = tmp_path / "cut.mcap"
    cut_path.write_bytes(path.read_bytes()[:cut])
    assert not reader.is_complete(cut_path)

    full = list(reader.read_log(path, viz=True))
    got = list(reader.read_log(cut_path, viz=True))
    assert len(got) == n_expected
    assert [(t, ts) for t, ts, _ in got] == [(t, ts) for t, ts, _ in full[:n_expected]]
    assert all(same(a[2], b[2]) for a, b in zip(got, full, strict=False))
    assert reader.read_metadata(cut_path) == reader.read_metadata(path)

    fixed = tmp_path / "fixed.mcap"
    res = reader.recover(cut_path, fixed)
    assert res.messages == n_expected and not res.was_complete
    assert reader.is_complete(fixed)
    cut_content = content_stream(cut_path)
    assert content(fixed) == cut_content
    with open(fixed, "rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    assert meta == reader.read_metadata(path)


def content_stream(path) -> list[tuple[str, int, int, bytes]]:
    topic = {}
    out = []
    with open(path, "rb") as f:
        for rec in reader._records(f):
            if isinstance(rec, Message):
                out.append((topic[rec.channel_id], rec.log_time, rec.sequence, rec.data))
            elif type(rec).__name__ == "Channel":
                topic[rec.id] = rec.topic
    return out


def test_recover_of_a_complete_file_keeps_everything(logged, tmp_path):
    path, _ = logged
    res = reader.recover(path, tmp_path / "copy.mcap")
    assert res.was_complete and res.messages == sum(reader.topic_counts(path).values())
    assert content(tmp_path / "copy.mcap") == content(path)


CHILD = r"""
import sys, time
from companion import msgs
from companion.config.params import LogConfig
from companion.logging.writer import McapLog, rotated_paths
log = McapLog(sys.argv[1], {"seed": 1}, LogConfig(flush_period_s=1.0, chunk_size_bytes=4 << 20,
                                                  rotate_period_s=float(sys.argv[3])),
              backend=sys.argv[2])
t0 = time.monotonic_ns()
print(t0, flush=True)
k = 0
while True:
    t = time.monotonic_ns() - t0
    h = msgs.Header(stamp_ns=t, recv_ns=t, seq=k, source="px4.imu")
    for _ in range(4):
        log.write(msgs.ImuSample(header=h, gyro_b=(0.1, 0.2, 0.3), accel_b=(0.0, 0.0, 9.8)), t)
    log.write(msgs.TickRecord(header=h, tick=k, consumed=(("px4.imu", k),)), t)
    k += 1
    time.sleep(0.002)
"""


@pytest.mark.parametrize(("backend", "rotate_s"), [("thread", 0.0), ("process", 0.0),
                                                   ("thread", 0.7)])
def test_kill_9_loses_at_most_one_flush_period(tmp_path, backend, rotate_s):
    path = tmp_path / "killed.mcap"
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    # chunks of 4 MiB never fill here: only the periodic flush bounds what a kill loses
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(path), backend, str(rotate_s)],
                            stdout=subprocess.PIPE,
                            env=env, text=True)
    try:
        t0 = int(proc.stdout.readline())
        time.sleep(2.2)
        t_kill = time.monotonic_ns()
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait(10)
        proc.stdout.close()
    assert proc.returncode == -signal.SIGKILL
    parts = rotated_paths(path)
    if rotate_s:
        assert len(parts) >= 3  # 2.2 s of log in parts of 0.7 s: all but the last finished
        assert all(reader.is_complete(p) for p in parts[:-1])
    last = parts[-1]
    if backend == "thread":
        with open(last, "rb") as f, pytest.raises(Exception):  # noqa: B017 (no footer)
            make_reader(f).get_summary()
    else:
        # the log process outlives its parent: it sees the pipe close and finishes the file
        deadline = time.monotonic() + 10
        while not reader.is_complete(last) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert reader.is_complete(last)
    got = [x for p in parts for x in reader.read_log(p)]
    assert got, "nothing recovered"
    last_logged = t_kill - t0  # upper bound of the log time of the last write()
    lost_s = (last_logged - got[-1][1]) / 1e9
    print(f"kill -9 ({backend}, rotate {rotate_s} s): lost {lost_s:.3f} s of "
          f"{last_logged / 1e9:.2f} s")
    assert lost_s <= 1.0, f"lost {lost_s:.3f} s"
    assert got[-1][1] >= 1.5e9  # the run really logged for more than one flush period
    ticks = [m.tick for t, _, m in got if t == "/tick"]
    assert ticks == list(range(len(ticks)))  # a gapless prefix, across the parts too
    # what an operator does after the crash: the command line tool
    fixed = tmp_path / "fixed.mcap"
    r = subprocess.run([sys.executable, "-m", "companion.cli", "log", "recover", str(last),
                        str(fixed)], capture_output=True, text=True, env=env, timeout=60)
    assert r.returncode == 0, r.stderr
    n_last = sum(1 for _ in reader.read_log(last))
    with open(fixed, "rb") as f:
        assert sum(1 for _ in make_reader(f).iter_messages()) == n_last
    assert reader.read_metadata(fixed)["run"] == {"seed": "1"}


# ---------------------------------------------------------------- a failing or slow disk
class FailingFile(io.RawIOBase):
    """A binary file that runs out of space after `capacity` bytes, like a full disk."""

    def __init__(self, capacity: int, delay_s: float = 0.0) -> None:
        self.buf = bytearray()
        self.capacity = capacity
        self.delay_s = delay_s
        self.threads: set[int] = set()

    def writable(self) -> bool:
        return True

    def write(self, b) -> int:
        self.threads.add(threading.get_ident())
        if self.delay_s:
            time.sleep(self.delay_s)
        if len(self.buf) + len(b) > self.capacity:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self.buf += b
        return len(b)

    def tell(self) -> int:
        return len(self.buf)


def test_disk_full_sets_failed_and_never_raises_into_the_caller(items):
    f = FailingFile(capacity=30_000)
    errors = []
    log = McapLog(f, META, LogConfig(chunk_size_bytes=4096, flush_period_s=0.05),
                  on_error=errors.append)
    worst = 0.0
    deadline = time.monotonic() + 10
    i = 0
    while not log.failed and time.monotonic() < deadline:
        msg, t = items[i % len(items)]
        t0 = time.perf_counter()
        log.write(msg, t)
        worst = max(worst, time.perf_counter() - t0)
        i += 1
        if i % 200 == 0:
            time.sleep(0.01)
    assert log.failed and "No space left" in log.error
    assert errors == [log.error]
    for msg, t in items[:100]:  # the loop goes on; the log just counts what it drops
        log.write(msg, t)
    stats = log.close()
    assert stats.failed and stats.dropped >= 100
    assert len(f.buf) <= 30_000
    assert threading.get_ident() not in f.threads  # no I/O ever ran on the caller's thread
    assert worst < 0.05


def test_failure_at_open_is_also_contained():
    log = McapLog(FailingFile(capacity=16), META, LogConfig())
    log.write(workload(1)[0][0], 1)
    stats = log.close()
    assert stats.failed and "No space left" in stats.error


def test_a_slow_disk_never_slows_write_and_overflow_is_counted(items):
    f = FailingFile(capacity=1 << 30, delay_s=0.02)
    log = McapLog(f, META, LogConfig(chunk_size_bytes=4096, flush_period_s=0.05), max_queue=500)
    worst = 0.0
    for msg, t in items[:3000]:
        t0 = time.perf_counter()
        log.write(msg, t)
        worst = max(worst, time.perf_counter() - t0)
    stats = log.stats()
    assert stats.dropped > 0 and stats.queued <= 500
    assert worst < 0.01  # a blocked writer thread would show up as 20 ms here
    final = log.close()
    assert not final.failed
    assert sum(v for k, v in final.messages.items() if not k.startswith("/viz/")) == (
        3000 - final.dropped)


def test_unloggable_objects_are_dropped_not_fatal(tmp_path, items):
    path = tmp_path / "junk.mcap"
    log = McapLog(path, META, LogConfig())
    log.write("not a message", 1)
    log.write(items[0][0], items[0][1])
    stats = log.close()
    assert not stats.failed and stats.rejected == 1 and stats.dropped == 1
    assert [type(m) for _, _, m in reader.read_log(path)] == [type(items[0][0])]


def test_flushes_keep_their_period_while_the_queue_never_empties(items):
    # a producer faster than the (slowed) writer, as a lockstep sim is: the queue never drains,
    # and the periodic flush that bounds a crash's loss must still happen
    f = FailingFile(capacity=1 << 30, delay_s=0.002)
    log = McapLog(f, META, LogConfig(chunk_size_bytes=4096, flush_period_s=0.1))
    t_end = time.monotonic() + 0.6
    i = 0
    min_queued = None
    while time.monotonic() < t_end:
        for msg, t in items[i % len(items):i % len(items) + 20]:
            log.write(msg, t)
        i += 20
        time.sleep(0.001)
        if i > 1000:
            q = log.stats().queued
            min_queued = q if min_queued is None else min(min_queued, q)
    during = log.stats().flushes
    log.close()
    assert min_queued > 0  # the queue really never emptied
    assert during >= 3


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full")
@pytest.mark.parametrize("backend", ["thread", "process"])
def test_a_real_full_device_fails_the_log_not_the_caller(backend, items):
    # /dev/full accepts the open and fails every write with ENOSPC: a disk that is full
    log = McapLog("/dev/full", META, LogConfig(flush_period_s=0.05), backend=backend)
    deadline = time.monotonic() + 10
    while not log.failed and time.monotonic() < deadline:
        for msg, t in items[:200]:
            log.write(msg, t)
        time.sleep(0.02)
    assert log.failed and "No space left" in log.error
    log.write(items[0][0], 0)
    stats = log.close()
    assert stats.failed and stats.dropped > 0


def test_process_backend_writes_the_same_content_as_the_thread(tmp_path, items):
    a, b = tmp_path / "t.mcap", tmp_path / "p.mcap"
    write_log(a, items)
    log = write_log(b, items, backend="process")
    st = log.stats()
    assert not st.failed and st.bytes == b.stat().st_size and st.messages == expected_counts(items)
    assert content(a) == content(b)
    assert reader.read_metadata(a) == reader.read_metadata(b)


def test_process_backend_refuses_a_file_object():
    with pytest.raises(TypeError):
        McapLog(io.BytesIO(), META, LogConfig(), backend="process")
