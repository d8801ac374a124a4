"""The MCAP log: `write()` only enqueues; encoding, chunking, compression and I/O happen elsewhere.

Why: the mcap writer stalls for milliseconds whenever it finishes a chunk (simlog.md 2.2), which a
250 Hz tick cannot afford. `write()` is a bounds check and a `deque.append` (atomic under the GIL,
so any thread may call it). Everything else runs on a writer thread (backend "thread") or, with
a feeder thread that only encodes, in a separate log process (backend "process"; see McapLog).

Crash safety: the writer calls `Writer.flush()` (ends the chunk in progress and flushes the
file) at least every `cfg.flush_period_s` of wall time, so a kill -9 loses at most that much; the
truncated file is read by `reader.read_log` and repaired by `reader.recover`. No fsync: a power
cut can lose what the OS still caches.

Rotation (`cfg.rotate_size_bytes`, `cfg.rotate_period_s` of log time): the file is finished and
the log goes on in NAME.0001.mcap, NAME.0002.mcap, ..., each a complete log with the metadata;
`rotated_paths` lists them and replay takes them as one run. The free-space guard
(`cfg.min_free_bytes`, checked at every flush) finishes the file while there is still room for
its summary and stops the log, so a disk filling up leaves a valid file.

Failure: any exception while writing the file (typically `OSError` ENOSPC) stops the log for good:
`failed` turns true, `error` holds the reason, it is reported once through the standard `logging`
module and the optional `on_error` callback, and `write()` keeps returning (counting the message
as dropped). The control loop must never die because of its log.

Determinism: the message content (topics, log times, sequence numbers, bytes) depends only on the
sequence of `write` calls; wall time only decides where chunks end, never what is in them.
"""

from __future__ import annotations

import atexit
import collections
import contextlib
import dataclasses
import errno
import logging
import os
import re
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import IO, Any

import orjson
from mcap.writer import CompressionType, Writer

from companion import msgs
from companion.config.params import LogConfig
from companion.logging import codec, schemas

_log = logging.getLogger("companion.log")

PROFILE = ""  # no MCAP profile: plain JSON channels
LIBRARY = "companion.logging"
FORMAT_VERSION = "1"
RUN_RECORD = "run"  # metadata record that collects the scalar metadata entries
STOPPED_RECORD = "companion.log.stopped"  # written when the free-space guard ends the log
_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                "none": CompressionType.NONE}
_POLL_S = 0.01  # the writer thread drains the queue at least this often
# The writer thread gives up the GIL every few messages with a real (if short) sleep. A
# sleep(0) does not do it: the GIL is free for a moment, but this thread takes it back before the
# woken control thread is scheduled, and that one then waits out the 5 ms switch interval.
_YIELD_EVERY = 16  # messages (about 0.15 ms of work)
_YIELD_S = 50e-6


@dataclasses.dataclass(frozen=True)
class LogStats:
    messages: dict[str, int]  # messages handed to the file writer per topic (/viz included)
    bytes: int  # bytes handed to the file so far
    dropped: int  # write() calls whose message will not be in the file
    queued: int  # messages waiting for the writer thread
    rejected: int  # of the dropped: not a loggable message (a caller bug)
    flushes: int
    failed: bool
    error: str | None
    parts: int = 1  # files written (more than one when the log rotated)


def _text(value: Any) -> str:
    if isinstance(value, str):
        return value
    return orjson.dumps(value, option=orjson.OPT_SORT_KEYS | orjson.OPT_NON_STR_KEYS,
                        default=str).decode()


def metadata_records(metadata: Mapping[str, Any]) -> dict[str, dict[str, str]]:
    """MCAP metadata records from the caller's mapping.

    A dict value becomes a record of that name, its entries as text (strings kept, anything else
    as canonical JSON); every other value goes into the record "run" as text. So
    `{"seed": 3, "git_revision": "ab12", "scenario": "nominal-hover", "config": cfg_dict}` gives
    "run" = {seed: "3", git_revision: "ab12", scenario: "nominal-hover"} and "config" =
    {section: JSON text, ...}; pass `"config": json_text` to keep the config as one JSON string.
    A record "companion.log" says how the file was written, for replay to check.
    """
    records: dict[str, dict[str, str]] = {
        "companion.log": {"format_version": FORMAT_VERSION,
                          "message_encoding": schemas.MESSAGE_ENCODING,
                          "nonfinite_floats": f"{codec.NAN_TEXT}, {codec.POS_INF_TEXT}, "
                                              f"{codec.NEG_INF_TEXT} as JSON strings"}}
    run: dict[str, str] = {}
    for key, value in metadata.items():
        if isinstance(value, Mapping):
            records[str(key)] = {str(k): _text(v) for k, v in value.items()}
        else:
            run[str(key)] = _text(value)
    if run:
        records[RUN_RECORD] = run
    return records


def _parts(out: msgs.Outputs) -> list[Any]:
    """The messages inside an Outputs, in field order (generic: Outputs grows with the core)."""
    items: list[Any] = []
    for f in dataclasses.fields(out):
        v = getattr(out, f.name)
        if isinstance(v, tuple):
            items.extend(v)
        elif v is not None:
            items.append(v)
    return items


def part_path(path: str | os.PathLike, index: int) -> Path:
    """The file of part `index` of a rotated log: part 0 is `path` itself, then
    NAME.0001.mcap, NAME.0002.mcap, ..."""
    p = Path(path)
    return p if index == 0 else p.with_name(f"{p.stem}.{index:04d}{p.suffix}")


def rotated_paths(path: str | os.PathLike) -> list[Path]:
    """The files of a log in order: `path`, then the parts the writer rotated to (if any)."""
    p = Path(path)
    pat = re.compile(re.escape(p.stem) + r"\.(\d{4,})" + re.escape(p.suffix) + "$")
    parts = sorted((int(m.group(1)), q) for q in p.parent.glob(f"{p.stem}.*{p.suffix}")
                   if (m := pat.match(q.name)))
    return [p] + [q for _, q in parts]


class LowDiskSpace(OSError):
    """The disk is nearly full: the log was finished (a valid file) and stopped."""


_INPUT_TOPICS = frozenset(t for t in msgs.TOPIC.values() if t.startswith("/in/"))
_CHECK_SIZE_EVERY = 64  # messages


class _Sink:
    """Owns the mcap Writer: encoded messages in; chunks, periodic flushes, rotation to the next
    file and the free-space guard out. Runs on the writer thread, or in the log process.

    Rotation (`rotate_size`, `rotate_period_ns` of log time) finishes the current file (summary,
    footer: each part is a complete log with the metadata, schemas and channels) and goes on in
    the next part, before the next input message, so a tick's record and outputs stay in one
    part; sequence numbers go on across parts. The part boundary depends on the log's content
    (log time) or on where chunks ended (size), never on the order of threads.
    """

    def __init__(self, file: IO[bytes], records: dict[str, dict[str, str]], chunk_size: int,
                 flush_period_s: float, compression: str, *, path: str | None = None,
                 rotate_size: int = 0, rotate_period_s: float = 0.0,
                 min_free_bytes: int = 0) -> None:
        self.file = file
        self.records = records
        self.chunk_size, self.compression = chunk_size, compression
        self.path = path
        self.rotate_size = rotate_size if path else 0
        self.rotate_period_ns = round(rotate_period_s * 1e9) if path else 0
        # the guard needs a directory on a real file system (not /dev/full, not a file object)
        self.min_free = min_free_bytes if path and _on_disk(path) else 0
        self.part = 0
        self.part_t0: int | None = None
        self.done_bytes = 0  # bytes of the parts already finished
        self.n = 0
        self.seq: dict[str, int] = {}
        if path:
            for old in rotated_paths(path)[1:]:  # parts of an earlier run of the same name
                with contextlib.suppress(OSError):
                    old.unlink()
        self._open_part()
        # flush a bit early so that queueing delay + write time still stay within the period
        self.period = max(flush_period_s * 0.9 - _POLL_S, _POLL_S)
        self.next_flush = time.monotonic() + self.period
        self.unflushed = False
        self.flushes = 0
        self.bytes = 0

    def _open_part(self) -> None:
        w = self.writer = Writer(self.file, chunk_size=self.chunk_size,
                                 compression=_COMPRESSION[self.compression])
        w.start(PROFILE, LIBRARY)
        # metadata first: it is written outside chunks, so even a file cut after a few bytes
        # says which config, seed and revision it came from
        for name, data in self.records.items():
            if name == "companion.log" and self.part:
                data = {**data, "part": str(self.part)}
            w.add_metadata(name, data)
        self.channels: dict[str, int] = {}
        for spec in schemas.message_channels() + schemas.viz_channels():
            sid = w.register_schema(spec.schema_name, schemas.SCHEMA_ENCODING, spec.schema_bytes)
            self.channels[spec.topic] = w.register_channel(spec.topic, schemas.MESSAGE_ENCODING,
                                                           sid)
            self.seq.setdefault(spec.topic, 0)
        self.part_t0 = None
        self.file.flush()  # the head on disk now: a file cut at once still says what it is

    def _rotate(self) -> None:
        self.writer.finish()
        self.file.flush()
        self.done_bytes += self.file.tell()
        self.file.close()
        self.part += 1
        self.file = open(part_path(self.path, self.part), "wb")  # noqa: SIM115
        self._open_part()
        self.unflushed = False

    def _want_rotation(self, topic: str, log_time: int) -> bool:
        period, size = self.rotate_period_ns, self.rotate_size
        over = 0.0
        if period:
            if self.part_t0 is None:
                self.part_t0 = log_time
            over = (log_time - self.part_t0) / period
        if size and self.n % _CHECK_SIZE_EVERY == 0:
            over = max(over, self.file.tell() / size)
        # at a tick boundary (before an input), or anywhere once well past the limit
        return over >= 2.0 or (over >= 1.0 and topic in _INPUT_TOPICS)

    def put(self, topic: str, data: bytes, log_time: int) -> None:
        self.n += 1
        if (self.rotate_period_ns or self.rotate_size) and self._want_rotation(topic, log_time):
            self._rotate()
            self.part_t0 = log_time
        s = self.seq[topic] = self.seq[topic] + 1
        self.writer.add_message(self.channels[topic], log_time, data, log_time, s)
        self.unflushed = True

    def keep_time(self) -> bool:
        """Flush if the period is up; otherwise, with nothing pending, restart the period (it
        runs from the first unflushed message). True if it flushed. Raises LowDiskSpace (the
        file finished first) when the disk runs low."""
        now = time.monotonic()
        if not self.unflushed:
            self.next_flush = now + self.period
            return False
        if now < self.next_flush:
            return False
        self.writer.flush()
        self.flushes += 1
        self.unflushed = False
        self.next_flush = now + self.period
        self.bytes = self.done_bytes + self.file.tell()
        if self.min_free:
            self._check_space()
        return True

    def _check_space(self) -> None:
        st = os.statvfs(os.path.dirname(os.path.abspath(self.path)))
        free = st.f_bavail * st.f_frsize
        if free < self.min_free:
            reason = (f"only {free / 1e6:.1f} MB free for {self.path} (log.min_free_bytes = "
                      f"{self.min_free / 1e6:.1f} MB): the log file was finished and logging "
                      "stopped")
            # the log itself says why it ends (Foxglove shows metadata; read_metadata too)
            self.writer.add_metadata(STOPPED_RECORD, {"reason": reason,
                                                      "free_bytes": str(free)})
            self.finish()
            raise LowDiskSpace(errno.ENOSPC, reason)

    def wait_s(self) -> float:
        return min(_POLL_S, max(self.next_flush - time.monotonic(), 0.0))

    def finish(self) -> None:
        self.writer.finish()
        self.file.flush()
        self.bytes = self.done_bytes + self.file.tell()


def _on_disk(path: str) -> bool:
    """A regular file (or one still to be made) on a file system that reports its size."""
    if os.path.exists(path) and not os.path.isfile(path):
        return False
    try:
        st = os.statvfs(os.path.dirname(os.path.abspath(path)))
    except OSError:
        return False
    return st.f_blocks > 0


def _encoded(msg: Any, topic_of: dict[type, str]) -> list[tuple[str, bytes]]:
    """(topic, bytes) of a message, its derived viz message and, for an Outputs, its parts.
    Raises KeyError/TypeError/ValueError for what cannot be logged."""
    out = []
    for m in _parts(msg) if type(msg) is msgs.Outputs else (msg,):
        out.append((topic_of[type(m)], codec.encode(m)))
        viz = schemas.derived(m)
        if viz is not None:
            out.append(viz)
    return out


_FRAME = struct.Struct("<I")


def _read_exact(stream: IO[bytes], n: int) -> bytes | None:
    buf = b""
    while len(buf) < n:
        part = stream.read(n - len(buf))
        if not part:
            return None
        buf += part
    return buf


def _log_process_main() -> None:
    """Body of the log process (`python -m companion.logging.writer`).

    stdin: a JSON setup frame, then frames of pickled [(topic, log_time, data), ...]; an empty
    frame or EOF (the parent is gone, even by kill -9) means "finish the file". stdout: one JSON
    line per flush and a last one when done or failed. Ctrl-C and SIGTERM go to the whole process
    group: ignored here, the parent decides when logging ends.
    """
    import pickle
    import select
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    inp, out = sys.stdin.buffer, sys.stdout

    def report(kind: str, **kw: Any) -> None:
        with contextlib.suppress(OSError):
            out.write(orjson.dumps({"kind": kind, **kw}).decode() + "\n")
            out.flush()

    f = None
    try:
        head = _read_exact(inp, _FRAME.size)
        if head is None:
            return
        setup = orjson.loads(_read_exact(inp, _FRAME.unpack(head)[0]) or b"{}")
        f = open(setup["path"], "wb")  # noqa: SIM115
        sink = _Sink(f, setup["records"], setup["chunk_size"], setup["flush_period_s"],
                     setup["compression"], path=setup["path"],
                     rotate_size=setup["rotate_size_bytes"],
                     rotate_period_s=setup["rotate_period_s"],
                     min_free_bytes=setup["min_free_bytes"])
        while True:
            ready, _, _ = select.select([inp], [], [], sink.wait_s())
            if ready:
                head = _read_exact(inp, _FRAME.size)
                size = _FRAME.unpack(head)[0] if head else 0
                if size == 0:
                    break
                body = _read_exact(inp, size)
                if body is None:
                    break  # the parent died mid-frame: keep what came whole
                for topic, log_time, data in pickle.loads(body):
                    sink.put(topic, data, log_time)
                    f = sink.file  # rotation opens the next part
            if sink.keep_time():
                report("stats", bytes=sink.bytes, flushes=sink.flushes, parts=sink.part + 1)
        sink.finish()
        f = sink.file
        f.close()
        f = None
        report("done", bytes=sink.bytes, flushes=sink.flushes, parts=sink.part + 1)
    except Exception as exc:
        report("error", error=f"{type(exc).__name__}: {exc}")
        if f is not None:
            with contextlib.suppress(Exception):
                f.close()


class McapLog:
    """An MCAP log file written off the caller's thread.

    backend "thread": a writer thread encodes and writes. Cheapest, but it shares the GIL: the
    mcap library writes each chunk's message index in pure Python (about 7 ms for a 256 KiB
    chunk), and a control thread waking up meanwhile waits for the GIL.
    backend "process": a feeder thread only encodes (about 2 us a message) and pipes batches to
    a log process that does the mcap writing, compression and I/O with its own GIL. Use it where
    tick latency matters (live, HIL). It also finishes the file when the parent dies.

    `path` may also be a binary file object (thread backend only; tests use one that fails).
    Messages are the types of `msgs.TOPIC`; an `Outputs` is written as its parts. `max_queue`
    bounds the memory used when the disk is slower than the messages: beyond it messages are
    dropped and counted.
    """

    def __init__(self, path: str | os.PathLike | IO[bytes], metadata: Mapping[str, Any],
                 cfg: LogConfig, *, backend: str = "thread", max_queue: int = 200_000,
                 on_error: Callable[[str], None] | None = None) -> None:
        if cfg.compression not in _COMPRESSION:
            raise ValueError(f"log.compression: unknown {cfg.compression!r}")
        if backend not in ("thread", "process"):
            raise ValueError(f"backend: 'thread' or 'process', not {backend!r}")
        self.cfg = cfg
        self.backend = backend
        self._max_queue = max_queue
        self._on_error = on_error
        self._queue: collections.deque[tuple[Any, int]] = collections.deque()
        self._wake = threading.Event()
        self._stopping = False
        self._closed = False
        self._dropped = 0
        self._rejected = 0
        self._counts: dict[str, int] = {}
        self._bytes = 0
        self._flushes = 0
        self._error: str | None = None
        self._failed = False
        self._records = metadata_records(metadata)
        self._topic_of = dict(msgs.TOPIC)
        self._file: IO[bytes] | None = None
        self._owns_file = False
        self._sink: _Sink | None = None
        self._parts = 1
        self._path = os.fspath(path) if isinstance(path, str | os.PathLike) else None
        if backend == "process":
            if not isinstance(path, str | os.PathLike):
                raise TypeError("the process backend needs a path, not a file object")
            self._start_process(os.fspath(path))
            target = self._run_feeder
        else:
            if isinstance(path, str | os.PathLike):
                self._file = open(path, "wb")  # noqa: SIM115 (closed by the thread)
                self._owns_file = True
            else:
                self._file = path
            target = self._run_thread
        self._thread = threading.Thread(target=target, name="mcap-log", daemon=True)
        # daemon, so a forgotten close() cannot hang the interpreter; atexit still finishes it
        atexit.register(self.close)
        self._thread.start()

    # ------------------------------------------------------------ caller side (any thread)
    def write(self, msg: Any, log_time_ns: int) -> None:
        """Queue one message for the log. Never blocks, never raises, never touches the file."""
        if self._failed or self._stopping or len(self._queue) >= self._max_queue:
            self._dropped += 1
            return
        self._queue.append((msg, log_time_ns))

    @property
    def failed(self) -> bool:
        return self._failed

    @property
    def error(self) -> str | None:
        return self._error

    def stats(self) -> LogStats:
        return LogStats(messages=dict(self._counts), bytes=self._bytes, dropped=self._dropped,
                        queued=len(self._queue), rejected=self._rejected,
                        flushes=self._flushes, failed=self._failed, error=self._error,
                        parts=self._parts)

    def close(self, timeout: float | None = None) -> LogStats:
        """Write everything queued, finish the file (summary, index, footer) and join the
        thread (and the log process). Idempotent. After a failure it only closes what it can."""
        if not self._closed:
            self._closed = True
            self._stopping = True
            self._wake.set()
            self._thread.join(timeout)
            atexit.unregister(self.close)
        return self.stats()

    def __enter__(self) -> McapLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------ off the caller's thread
    def _fail(self, error: str) -> None:
        if self._failed:
            return
        self._error = error
        self._failed = True
        # what was queued will never be written
        self._dropped += len(self._queue)
        self._queue.clear()
        _log.error("MCAP log stopped, nothing more will be logged: %s", error)
        if self._on_error is not None:
            try:
                self._on_error(error)
            except Exception:  # a broken callback must not hide the original failure
                _log.exception("log on_error callback failed")

    def _take(self, batch: list[tuple[str, int, bytes]]) -> int:
        """Encode the queue into `batch` (up to _YIELD_EVERY messages); the number taken."""
        queue, counts, n = self._queue, self._counts, 0
        while queue and n < _YIELD_EVERY:
            msg, log_time = queue.popleft()
            n += 1
            try:
                items = _encoded(msg, self._topic_of)
            except (KeyError, TypeError, ValueError) as exc:
                # the caller's bug (not a message, or unencodable): drop it, go on
                self._rejected += 1
                self._dropped += 1
                if self._rejected == 1:
                    _log.error("MCAP log: dropped unloggable %s: %r", type(msg).__name__, exc)
                continue
            for topic, data in items:
                batch.append((topic, log_time, data))
                counts[topic] = counts.get(topic, 0) + 1
        return n

    def _run_thread(self) -> None:
        assert self._file is not None
        try:
            cfg = self.cfg
            sink = self._sink = _Sink(
                self._file, self._records, cfg.chunk_size_bytes, cfg.flush_period_s,
                cfg.compression, path=self._path, rotate_size=cfg.rotate_size_bytes,
                rotate_period_s=cfg.rotate_period_s, min_free_bytes=cfg.min_free_bytes)
            while True:
                stopping = self._stopping
                while self._queue:
                    batch: list[tuple[str, int, bytes]] = []
                    self._take(batch)
                    for topic, log_time, data in batch:
                        sink.put(topic, data, log_time)
                    # a producer faster than this thread (lockstep sim) never empties the
                    # queue: the flush deadline must be kept inside the drain too
                    if sink.keep_time():
                        self._flushes, self._bytes = sink.flushes, sink.bytes
                    self._parts = sink.part + 1
                    time.sleep(_YIELD_S)  # let the control thread have the GIL
                if sink.keep_time():
                    self._flushes, self._bytes = sink.flushes, sink.bytes
                if stopping and not self._queue:
                    break
                self._wake.wait(sink.wait_s())
                self._wake.clear()
            sink.finish()
            self._flushes, self._bytes = sink.flushes, sink.bytes
        except Exception as exc:  # OSError (ENOSPC, EIO) above all; anything else is as fatal
            self._fail(f"{type(exc).__name__}: {exc}")
        finally:
            if self._sink is not None:
                self._parts = self._sink.part + 1
            if self._owns_file:
                try:
                    # rotation closed the earlier parts; this is the last one
                    (self._file if self._sink is None else self._sink.file).close()
                except Exception as exc:
                    self._fail(f"{type(exc).__name__}: {exc}")

    # ------------------------------------------------------------ process backend
    def _start_process(self, path: str) -> None:
        # a plain subprocess, not multiprocessing: spawn re-imports the caller's __main__ (and
        # fails without a main guard), fork is unsafe in a process with threads
        root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
        env = dict(os.environ)
        env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH")
                                    else "")
        self._proc = subprocess.Popen([sys.executable, "-m", "companion.logging.writer"],
                                      stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env)
        setup = orjson.dumps({"path": os.path.abspath(path), "records": self._records,
                              "chunk_size": self.cfg.chunk_size_bytes,
                              "flush_period_s": self.cfg.flush_period_s,
                              "compression": self.cfg.compression,
                              "rotate_size_bytes": self.cfg.rotate_size_bytes,
                              "rotate_period_s": self.cfg.rotate_period_s,
                              "min_free_bytes": self.cfg.min_free_bytes})
        self._pipe = self._proc.stdin
        self._pipe.write(_FRAME.pack(len(setup)) + setup)
        self._pipe.flush()
        self._done = threading.Event()
        threading.Thread(target=self._read_status, name="mcap-log-status", daemon=True).start()

    def _read_status(self) -> None:
        finished = False
        for line in self._proc.stdout:
            rep = orjson.loads(line)
            if rep["kind"] == "error":
                self._fail(rep["error"])
                finished = True
            else:
                self._bytes, self._flushes = rep["bytes"], rep["flushes"]
                self._parts = rep.get("parts", self._parts)
                finished = finished or rep["kind"] == "done"
        if not finished:
            self._fail(f"the log process ended ({self._proc.wait()}) without finishing the file")
        self._done.set()

    def _run_feeder(self) -> None:
        import pickle

        pipe = self._pipe
        try:
            while True:
                stopping = self._stopping
                while self._queue and not self._failed:
                    batch: list[tuple[str, int, bytes]] = []
                    while self._queue and len(batch) < 512:
                        self._take(batch)
                        time.sleep(_YIELD_S)  # encoding holds the GIL too: let the tick in
                    if batch:
                        body = pickle.dumps(batch, protocol=pickle.HIGHEST_PROTOCOL)
                        # blocks this thread only (and without the GIL) when the process lags
                        pipe.write(_FRAME.pack(len(body)) + body)
                        pipe.flush()
                if self._failed or (stopping and not self._queue):
                    break
                self._wake.wait(_POLL_S)
                self._wake.clear()
            if not self._failed:
                pipe.write(_FRAME.pack(0))  # "finish the file"
                pipe.flush()
        except (OSError, ValueError) as exc:  # the pipe broke: the process died
            # it may have died reporting why (a full disk): let that reason be the error
            self._done.wait(5.0)
            self._fail(f"log process lost: {type(exc).__name__}: {exc}")
        finally:
            with contextlib.suppress(OSError, ValueError):
                pipe.close()
            if not self._done.wait(30.0):
                self._fail("the log process did not finish the file within 30 s")
                self._proc.kill()
            self._proc.wait()


if __name__ == "__main__":
    _log_process_main()
