"""The MCAP log: `write()` only enqueues; a writer thread encodes, chunks, compresses and flushes.

Why a thread: the mcap writer stalls for milliseconds whenever it compresses a finished chunk
(simlog.md 2.2), which a 250 Hz tick cannot afford. `write()` is a bounds check and a
`deque.append` (atomic under the GIL, so any thread may call it); all I/O, encoding and the
derived Foxglove topics happen on the writer thread.

Crash safety: the writer thread calls `Writer.flush()` (ends the chunk in progress and flushes the
file) at least every `cfg.flush_period_s` of wall time, so a kill -9 loses at most that much; the
truncated file is read by `reader.read_log` and repaired by `reader.recover`. No fsync: a power
cut can lose what the OS still caches.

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
import dataclasses
import logging
import os
import threading
import time
from collections.abc import Callable, Mapping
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
    messages: dict[str, int]  # messages written per topic (derived /viz topics included)
    bytes: int  # bytes handed to the file so far
    dropped: int  # write() calls whose message will not be in the file
    queued: int  # messages waiting for the writer thread
    rejected: int  # of the dropped: not a loggable message (a caller bug)
    flushes: int
    failed: bool
    error: str | None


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


class McapLog:
    """An MCAP log file written from its own thread.

    `path` may also be a binary file object (tests use one that fails). Messages are the types of
    `msgs.TOPIC`; an `Outputs` is written as its parts. `max_queue` bounds the memory used when
    the disk is slower than the messages: beyond it messages are dropped and counted.
    """

    def __init__(self, path: str | os.PathLike | IO[bytes], metadata: Mapping[str, Any],
                 cfg: LogConfig, *, max_queue: int = 200_000,
                 on_error: Callable[[str], None] | None = None) -> None:
        if cfg.compression not in _COMPRESSION:
            raise ValueError(f"log.compression: unknown {cfg.compression!r}")
        self.cfg = cfg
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
        if isinstance(path, str | os.PathLike):
            self._file: IO[bytes] = open(path, "wb")  # noqa: SIM115 (closed by the thread)
            self._owns_file = True
        else:
            self._file = path
            self._owns_file = False
        self._thread = threading.Thread(target=self._run, name="mcap-log", daemon=True)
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
                        flushes=self._flushes, failed=self._failed, error=self._error)

    def close(self, timeout: float | None = None) -> LogStats:
        """Write everything queued, finish the file (summary, index, footer) and join the thread.
        Idempotent. After a failure it only closes what it can."""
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

    # ------------------------------------------------------------ writer thread
    def _fail(self, exc: BaseException) -> None:
        self._error = f"{type(exc).__name__}: {exc}"
        self._failed = True
        # what was queued will never be written
        self._dropped += len(self._queue)
        self._queue.clear()
        _log.error("MCAP log stopped, nothing more will be logged: %s", self._error)
        if self._on_error is not None:
            try:
                self._on_error(self._error)
            except Exception:  # a broken callback must not hide the original failure
                _log.exception("log on_error callback failed")

    def _open(self) -> tuple[Writer, dict[str, int]]:
        w = Writer(self._file, chunk_size=self.cfg.chunk_size_bytes,
                   compression=_COMPRESSION[self.cfg.compression])
        w.start(PROFILE, LIBRARY)
        # metadata first: it is written outside chunks, so even a file cut after a few bytes
        # says which config, seed and revision it came from
        for name, data in self._records.items():
            w.add_metadata(name, data)
        channels = {}
        for spec in schemas.message_channels() + schemas.viz_channels():
            sid = w.register_schema(spec.schema_name, schemas.SCHEMA_ENCODING, spec.schema_bytes)
            channels[spec.topic] = w.register_channel(spec.topic, schemas.MESSAGE_ENCODING, sid)
        return w, channels

    def _run(self) -> None:
        try:
            writer, channels = self._open()
        except Exception as exc:
            self._fail(exc)
            self._close_file()
            return
        topic_of = {cls: topic for cls, topic in msgs.TOPIC.items()}
        seq = dict.fromkeys(channels, 0)
        counts = self._counts
        queue = self._queue
        derived = schemas.derived
        encode = codec.encode
        # flush a bit early so that queueing delay + write time still stay within the period
        period = max(self.cfg.flush_period_s * 0.9 - _POLL_S, _POLL_S)
        next_flush = time.monotonic() + period
        unflushed = False

        def put(topic: str, data: bytes, log_time: int) -> None:
            s = seq[topic] = seq[topic] + 1
            writer.add_message(channels[topic], log_time, data, log_time, s)
            counts[topic] = counts.get(topic, 0) + 1

        def flush() -> None:
            writer.flush()
            self._flushes += 1
            self._bytes = self._file.tell()

        try:
            while True:
                stopping = self._stopping
                n = 0
                while queue:
                    msg, log_time = queue.popleft()
                    items = _parts(msg) if type(msg) is msgs.Outputs else (msg,)
                    for m in items:
                        if m is None:
                            continue
                        try:
                            topic = topic_of[type(m)]
                            data = encode(m)
                            viz = derived(m)
                        except (KeyError, TypeError, ValueError) as exc:
                            # the caller's bug (not a message, or unencodable): drop it, go on
                            self._rejected += 1
                            self._dropped += 1
                            if self._rejected == 1:
                                _log.error("MCAP log: dropped unloggable %s: %r",
                                           type(m).__name__, exc)
                            continue
                        put(topic, data, log_time)
                        if viz is not None:
                            put(viz[0], viz[1], log_time)
                    unflushed = True
                    n += 1
                    if n % _YIELD_EVERY == 0:
                        time.sleep(_YIELD_S)  # let the control thread have the GIL
                        # a producer faster than this thread (lockstep sim) never empties the
                        # queue: the flush deadline must be kept inside the drain too
                        if time.monotonic() >= next_flush:
                            flush()
                            unflushed = False
                            next_flush = time.monotonic() + period
                now = time.monotonic()
                if unflushed and now >= next_flush:
                    flush()
                    unflushed = False
                    next_flush = now + period
                elif not unflushed:
                    next_flush = now + period  # the period runs from the first unflushed message
                if stopping and not queue:
                    break
                self._wake.wait(min(_POLL_S, max(next_flush - now, 0.0)))
                self._wake.clear()
            writer.finish()
            self._file.flush()
            self._bytes = self._file.tell()
        except Exception as exc:  # OSError (ENOSPC, EIO) above all; anything else is as fatal
            self._fail(exc)
        finally:
            self._close_file()

    def _close_file(self) -> None:
        if self._owns_file:
            try:
                self._file.close()
            except Exception as exc:
                if not self._failed:
                    self._fail(exc)
