"""Reading the log back into message dataclasses, also from a file cut short by a crash.

Everything here walks the file front to back instead of using `make_reader`: the seeking reader
needs the summary and footer that a killed writer never wrote, and the non-seeking reader's
default log-time ordering reads to the end before yielding anything, so on a truncated file it
yields nothing (simlog.md 2.3). A linear walk returns every record of every complete chunk and
stops quietly where the file ends. The writer writes in `write()` order, which the driver keeps
in log-time order, so file order is the order replay wants.

The walk (`_scan`) is our own, on the MCAP record framing (opcode, u64 length, body): it seeks
over the index records and cuts messages out of a chunk with one struct call each, where the
mcap library's StreamReader parses every message index entry and builds a record object per
message (together about 5x the cost of decoding the messages). Non-message records are still
parsed by the mcap library's record classes, and the tests read our files with its readers.
"""

from __future__ import annotations

import dataclasses
import functools
import io
import os
import struct
import zlib
from collections.abc import Callable, Iterator
from typing import IO, Any

import orjson
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.records import Header as McapHeader
from mcap.stream_reader import CRCValidationError
from mcap.writer import CompressionType, Writer

from companion.logging import codec, schemas

Path = str | os.PathLike

# What a file cut short raises at its end. A short read gives partial bytes, not always
# EndOfFile, so the torn last record fails wherever its bytes run out: EndOfFile/struct.error in
# a length, a zstd (ZstdError) or lz4 (RuntimeError) frame that ends early, the chunk CRC
# (CRCValidationError is a ValueError), a string cut mid-character (UnicodeDecodeError).
_TAIL_ERRORS = (McapError, ValueError, struct.error, EOFError, IndexError, RuntimeError,
                zstandard.ZstdError)


_OP_LEN = struct.Struct("<BQ")
_MSG_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_MSG_CH_TIME = struct.Struct("<H4xQ")  # channel id, log time
_MSG_RECORD_HEAD = struct.Struct("<BQH4xQ")  # opcode, length, then a message's channel, log time
_CHUNK_HEAD = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression length
_U64 = struct.Struct("<Q")
MAGIC = b"\x89MCAP0\r\n"
# records a linear read has no use for: the indexes and the summary (seeked over, not parsed;
# parsing the message indexes with the mcap library cost more than decoding the messages)
_SKIP = frozenset((Opcode.MESSAGE_INDEX, Opcode.CHUNK_INDEX, Opcode.ATTACHMENT_INDEX,
                   Opcode.METADATA_INDEX, Opcode.STATISTICS, Opcode.SUMMARY_OFFSET))
_END = frozenset((Opcode.DATA_END, Opcode.FOOTER))


class _Torn(Exception):
    """The file ends inside a record."""


def _chunk_data(body: bytes) -> bytes:
    """The uncompressed records of a chunk record's body (CRC checked when there is one)."""
    _start, _end, size, crc, n = _CHUNK_HEAD.unpack_from(body, 0)
    compression = body[32:32 + n].decode()
    (length,) = _U64.unpack_from(body, 32 + n)
    pos = 40 + n
    if pos + length > len(body):
        raise _Torn
    blob = body[pos:pos + length]
    if compression == "zstd":
        data = zstandard.decompress(blob, size)
    elif compression == "lz4":
        import lz4.frame

        data = lz4.frame.decompress(blob)
    elif compression == "":
        data = blob
    else:
        raise McapError(f"unsupported chunk compression {compression!r}")
    if crc != 0 and zlib.crc32(data) != crc:
        raise CRCValidationError(expected=crc, actual=zlib.crc32(data), record=None)
    return data


def _inner(data: bytes, skip: set[int] | frozenset = frozenset()) -> list[tuple[int, Any]]:
    """(opcode, payload) of the records in a chunk: a message's payload is (channel, sequence,
    log time, publish time, data), cut out with one struct call (the mcap library's generic
    record reader costs about 7 us a message, which a 50x replay cannot pay); any other
    record's is its body. Messages on the channels in `skip` are left out."""
    out: list[tuple[int, Any]] = []
    append = out.append
    pos, end = 0, len(data)
    op_len, msg_head = _OP_LEN.unpack_from, _MSG_HEAD.unpack_from
    message = Opcode.MESSAGE
    while pos < end:
        opcode, length = op_len(data, pos)
        body = pos + 9
        pos = body + length
        if pos > end:
            raise _Torn
        if opcode == message:
            ch, seq, log_time, pub_time = msg_head(data, body)
            if ch not in skip:
                append((message, (ch, seq, log_time, pub_time, data[body + 22:pos])))
        else:
            append((opcode, data[body:pos]))
    return out


def _top(f: IO[bytes]) -> Iterator[tuple[int, bytes]]:
    """(opcode, body) of every top-level data-section record but the indexes and the summary,
    ending without an error where the file ends, even inside a record; stops at DataEnd (the
    summary after it repeats schemas and channels and holds no messages)."""
    if f.read(8) != MAGIC:
        return
    read, seek = f.read, f.seek
    unpack = _OP_LEN.unpack
    while True:
        head = read(9)
        if len(head) < 9:
            return
        opcode, length = unpack(head)
        if opcode in _END:
            return
        if opcode in _SKIP:
            seek(length, 1)
            continue
        body = read(length)
        if len(body) < length:
            return
        yield opcode, body


def _scan(f: IO[bytes], skip: set[int] | frozenset = frozenset()
          ) -> Iterator[tuple[int, Any]]:
    """(opcode, payload) of every data-section record, chunks opened (see `_inner`), ending
    without an error where the file ends, even inside a record (see `_top`).

    A chunk is read and checked whole before any of its records is yielded, so a torn chunk
    yields nothing. Messages on the channels in `skip` (a set the caller may grow as it
    reads channel records) are left out of the chunks read after it holds them.
    """
    chunk, message = Opcode.CHUNK, Opcode.MESSAGE
    for opcode, body in _top(f):
        if opcode == chunk:
            try:
                inner = _inner(_chunk_data(body), skip)
            except (_Torn, *_TAIL_ERRORS):
                # a torn or corrupt chunk: everything before it has been returned
                return
            yield from inner
        elif opcode == message:
            ch, seq, log_time, pub_time = _MSG_HEAD.unpack_from(body, 0)
            yield message, (ch, seq, log_time, pub_time, body[22:])
        else:
            yield opcode, body


def _chunk_messages(data: bytes, entries: dict[int, Any],
                    record: Callable[[int, bytes], None]) -> list[tuple[Any, int, bytes]]:
    """(entry, log time, data) of a chunk's messages on the channels `entries` holds (the
    others left out); any other record goes to `record(opcode, body)` when it comes (a
    channel record precedes its messages, in the same chunk or an earlier one)."""
    out: list[tuple[Any, int, bytes]] = []
    append = out.append
    get = entries.get
    pos, end = 0, len(data)
    # a message's opcode, length, channel and log time in one unpack (any record long enough
    # is read so; the fields past a shorter record's opcode and length are never used)
    op_len, head = _OP_LEN.unpack_from, _MSG_RECORD_HEAD.unpack_from
    last = end - _MSG_RECORD_HEAD.size
    message = Opcode.MESSAGE
    while pos < end:
        if pos <= last:
            opcode, length, ch, log_time = head(data, pos)
        else:
            (opcode, length), ch, log_time = op_len(data, pos), 0, 0
        body = pos + 9
        pos = body + length
        if pos > end:
            raise _Torn
        if opcode == message:
            e = get(ch)
            if e is not None:
                append((e, log_time, data[body + 22:pos]))
        else:
            record(opcode, data[body:pos])
    return out


def _parse(opcode: int, body: bytes) -> Any:
    """The mcap record object of a non-message record body (None for one we do not use)."""
    cls = _RECORD_TYPES.get(opcode)
    if cls is None:
        return None
    return cls.read(ReadDataStream(io.BytesIO(body)))


_RECORD_TYPES = {Opcode.HEADER: McapHeader, Opcode.SCHEMA: Schema, Opcode.CHANNEL: Channel,
                 Opcode.METADATA: Metadata, Opcode.ATTACHMENT: Attachment}


def _records(f: IO[bytes]) -> Iterator[Any]:
    """The data-section records of an MCAP stream as mcap record objects (Header, Schema,
    Channel, Message, Metadata, Attachment), ending without an error at a truncation."""
    message = Opcode.MESSAGE
    for opcode, payload in _scan(f):
        if opcode == message:
            ch, seq, log_time, pub_time, data = payload
            yield Message(channel_id=ch, sequence=seq, log_time=log_time,
                          publish_time=pub_time, data=data)
            continue
        try:
            rec = _parse(opcode, payload)
        except _TAIL_ERRORS:
            return
        if rec is not None:
            yield rec


@dataclasses.dataclass(frozen=True)
class RawMessage:
    """A message of a topic without a companion dataclass (the derived /viz topics)."""

    schema_name: str
    data: bytes

    def json(self) -> Any:
        return orjson.loads(self.data)


def read_log(path: Path, *, topics: set[str] | None = None,
             viz: bool = False) -> Iterator[tuple[str, int, Any]]:
    """(topic, log_time_ns, message) for every message, in file order.

    Messages on companion channels come back as their dataclasses. The derived Foxglove topics
    (`/viz/...`) are skipped unless `viz=True`, then they come back as `RawMessage`. Works on a
    complete file and on one cut short (it ends at the last complete chunk).
    """
    for topic, log_time, dec, data in read_raw(path, topics=topics, viz=viz):
        yield topic, log_time, dec(data)


def read_raw(path: Path, *, topics: set[str] | None = None, viz: bool = False
             ) -> Iterator[tuple[str, int, Callable[[bytes], Any], bytes]]:
    """(topic, log_time_ns, decoder, data) for every message, in file order, undecoded:
    `decoder(data)` gives what `read_log` yields. For readers that decode only some messages
    (replay compares logged outputs as bytes)."""
    with open(path, "rb") as f:
        yield from iter_raw(f, topics=topics, viz=viz)


def iter_raw(f: IO[bytes], *, topics: set[str] | None = None, viz: bool = False
             ) -> Iterator[tuple[str, int, Callable[[bytes], Any], bytes]]:
    """`read_raw` on an open binary file (whose `tell()` shows how far the walk has got)."""
    for batch in iter_chunks(f, topics=topics, viz=viz):
        for (topic, dec), log_time, data in batch:
            yield topic, log_time, dec, data


def iter_chunks(f: IO[bytes], *, topics: set[str] | None = None, viz: bool = False,
                entry: Callable[[str, Callable[[bytes], Any]], Any] | None = None
                ) -> Iterator[list[tuple[Any, int, bytes]]]:
    """`iter_raw`'s messages a chunk at a time, each a list of (entry, log_time, data) where
    a channel's entry is `entry(topic, decoder)`, made once per channel ((topic, decoder)
    if not given): a replay at 50x real time cannot pay a generator step and a new tuple per
    message per layer of the walk. A torn or corrupt chunk ends the walk (none of it given)."""
    entries: dict[int, Any] = {}
    schema_names: dict[int, str] = {}
    make = entry or (lambda topic, dec: (topic, dec))
    schema, channel, chunk, message = Opcode.SCHEMA, Opcode.CHANNEL, Opcode.CHUNK, \
        Opcode.MESSAGE

    def record(opcode: int, body: bytes) -> None:
        if opcode == schema:
            rec = _parse(opcode, body)
            schema_names[rec.id] = rec.name
        elif opcode == channel:
            rec = _parse(opcode, body)
            if topics is not None and rec.topic not in topics:
                return
            name = schema_names.get(rec.schema_id, "")
            cls = schemas.type_for_schema(name)
            if cls is None and name.startswith(schemas.SCHEMA_PREFIX):
                raise ValueError(f"{rec.topic}: unknown message type {name!r}; "
                                 "the log is newer than this code")
            if cls is None and not viz:
                return
            entries[rec.id] = make(rec.topic, codec.decoder(cls) if cls else
                                   functools.partial(RawMessage, name))

    for opcode, body in _top(f):
        if opcode == chunk:
            try:
                data = _chunk_data(body)
            except (_Torn, *_TAIL_ERRORS):
                return  # everything before it has been returned
            try:
                batch = _chunk_messages(data, entries, record)
            except (_Torn, struct.error):
                return
            if batch:
                yield batch
        elif opcode == message:
            ch, log_time = _MSG_CH_TIME.unpack_from(body, 0)
            e = entries.get(ch)
            if e is not None:
                yield [(e, log_time, body[22:])]
        else:
            record(opcode, body)


def read_metadata(path: Path) -> dict[str, dict[str, str]]:
    """Every metadata record, by name (the writer puts them at the head of the file)."""
    out: dict[str, dict[str, str]] = {}
    with open(path, "rb") as f:
        for rec in _metadata_records(f):
            out[rec.name] = dict(rec.metadata)
    return out


def _metadata_records(f: IO[bytes]) -> Iterator[Metadata]:
    """The Metadata records of the data section, without opening a chunk: our writer keeps
    metadata outside the chunks (at the head of the file)."""
    if f.read(8) != MAGIC:
        return
    while True:
        head = f.read(9)
        if len(head) < 9:
            return
        opcode, length = _OP_LEN.unpack(head)
        if opcode in _END:
            return
        if opcode != Opcode.METADATA:
            f.seek(length, 1)
            continue
        body = f.read(length)
        if len(body) < length:
            return
        try:
            yield _parse(opcode, body)
        except _TAIL_ERRORS:
            return


def topic_counts(path: Path) -> dict[str, int]:
    """Messages per topic (derived /viz topics included), counted by reading the file through.

    Counting rather than trusting the summary's statistics means a truncated file gives the
    counts of what is actually recoverable.
    """
    counts: dict[str, int] = {}
    topic_of: dict[int, str] = {}
    with open(path, "rb") as f:
        for rec in _records(f):
            if isinstance(rec, Message):
                t = topic_of[rec.channel_id]
                counts[t] = counts.get(t, 0) + 1
            elif isinstance(rec, Channel):
                topic_of[rec.id] = rec.topic
    return {t: counts[t] for t in sorted(counts)}


def is_complete(path: Path) -> bool:
    """True if the file ends in an MCAP footer and magic (i.e. it was closed properly)."""
    from mcap.reader import SeekingReader

    try:
        with open(path, "rb") as f:
            SeekingReader(f).get_summary()
        return True
    except Exception:
        return False


@dataclasses.dataclass(frozen=True)
class RecoverResult:
    messages: int
    channels: int
    metadata: int
    attachments: int
    first_log_time_ns: int | None
    last_log_time_ns: int | None
    was_complete: bool  # the source already had its footer: nothing was lost


def recover(src: Path, dst: Path, *, chunk_size: int = 256 * 1024,
            compression: str = "zstd") -> RecoverResult:
    """Rewrite a (possibly truncated) log into a complete, indexed one.

    Copies every schema, channel, metadata record, attachment and message that `src` still holds,
    keeping message order, log/publish times and sequence numbers, then writes the summary and
    footer. The tail past the last complete chunk is gone either way.
    """
    if os.path.abspath(src) == os.path.abspath(dst):
        raise ValueError("recover: dst must differ from src")
    complete = is_complete(src)
    comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
            "none": CompressionType.NONE}[compression]
    n_msgs = n_meta = n_att = 0
    first = last = None
    schema_map: dict[int, int] = {}
    channel_map: dict[int, int] = {}
    with open(src, "rb") as f, open(dst, "wb") as out:
        w = Writer(out, chunk_size=chunk_size, compression=comp)
        header_seen = False
        for rec in _records(f):
            if isinstance(rec, McapHeader):
                if not header_seen:
                    w.start(rec.profile, rec.library)
                    header_seen = True
                continue
            if not header_seen:
                w.start()  # a valid file begins with a header; give it a default one
                header_seen = True
            if isinstance(rec, Message):
                cid = channel_map.get(rec.channel_id)
                if cid is None:
                    continue  # its channel record was lost: nothing can decode it
                w.add_message(cid, rec.log_time, rec.data, rec.publish_time, rec.sequence)
                n_msgs += 1
                first = rec.log_time if first is None else min(first, rec.log_time)
                last = rec.log_time if last is None else max(last, rec.log_time)
            elif isinstance(rec, Schema):
                if rec.id not in schema_map:
                    schema_map[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
            elif isinstance(rec, Channel):
                if rec.id not in channel_map:
                    sid = schema_map.get(rec.schema_id, 0)
                    channel_map[rec.id] = w.register_channel(rec.topic, rec.message_encoding,
                                                             sid, dict(rec.metadata))
            elif isinstance(rec, Metadata):
                w.add_metadata(rec.name, dict(rec.metadata))
                n_meta += 1
            elif isinstance(rec, Attachment):
                w.add_attachment(rec.create_time, rec.log_time, rec.name, rec.media_type,
                                 rec.data)
                n_att += 1
        if not header_seen:
            w.start()
        w.finish()
    return RecoverResult(messages=n_msgs, channels=len(channel_map), metadata=n_meta,
                         attachments=n_att, first_log_time_ns=first, last_log_time_ns=last,
                         was_complete=complete)
