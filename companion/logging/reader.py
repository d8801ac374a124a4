"""Reading the log back into message dataclasses, also from a file cut short by a crash.

Everything here walks the file front to back with `mcap.stream_reader.StreamReader` instead of
`make_reader`: the seeking reader needs the summary and footer that a killed writer never wrote,
and the non-seeking reader's default log-time ordering reads to the end before yielding anything,
so on a truncated file it yields nothing (simlog.md 2.3). A linear walk returns every record of
every complete chunk and stops quietly where the file ends. The writer writes in `write()` order,
which the driver keeps in log-time order, so file order is the order replay wants.
"""

from __future__ import annotations

import dataclasses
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
from mcap.records import Attachment, Channel, Chunk, DataEnd, Message, Metadata, Schema
from mcap.records import Header as McapHeader
from mcap.stream_reader import CRCValidationError, StreamReader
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


def _chunk_records(chunk: Chunk) -> Iterator[Any]:
    """The records inside a chunk. Messages are cut out with one struct call each: the mcap
    library's generic record reader costs about 7 us a message, which a 50x replay cannot pay."""
    if chunk.compression == "zstd":
        data = zstandard.decompress(chunk.data, chunk.uncompressed_size)
    elif chunk.compression == "lz4":
        import lz4.frame

        data = lz4.frame.decompress(chunk.data)
    elif chunk.compression == "":
        data = chunk.data
    else:
        raise McapError(f"unsupported chunk compression {chunk.compression!r}")
    if chunk.uncompressed_crc != 0 and zlib.crc32(data) != chunk.uncompressed_crc:
        raise CRCValidationError(expected=chunk.uncompressed_crc, actual=zlib.crc32(data),
                                 record=chunk)
    pos, end = 0, len(data)
    op_len, msg_head = _OP_LEN.unpack_from, _MSG_HEAD.unpack_from
    while pos < end:
        opcode, length = op_len(data, pos)
        body = pos + 9
        pos = body + length
        if opcode == Opcode.MESSAGE:
            ch, seq, log_time, pub_time = msg_head(data, body)
            yield Message(channel_id=ch, sequence=seq, log_time=log_time, publish_time=pub_time,
                          data=data[body + 22:pos])
        elif opcode == Opcode.CHANNEL:
            yield Channel.read(ReadDataStream(io.BytesIO(data[body:pos])))
        elif opcode == Opcode.SCHEMA:
            yield Schema.read(ReadDataStream(io.BytesIO(data[body:pos])))


def _records(f: IO[bytes], *, emit_chunks: bool = False) -> Iterator[Any]:
    """The data-section records of an MCAP stream, ending without an error at a truncation.

    Stops at DataEnd: the summary after it repeats schemas and channels and holds no messages.
    A chunk is read whole before any of its records is yielded, so a torn chunk yields nothing.
    """
    it = iter(StreamReader(f, emit_chunks=True, validate_crcs=True).records)
    while True:
        try:
            rec = next(it)
            if isinstance(rec, Chunk) and not emit_chunks:
                inner = list(_chunk_records(rec))
            else:
                inner = None
        except StopIteration:
            return
        except _TAIL_ERRORS:
            # a truncated or torn tail: everything before it has been returned
            return
        if isinstance(rec, DataEnd):
            return
        if inner is None:
            yield rec
        else:
            yield from inner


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
    with open(path, "rb") as f:
        decoders: dict[int, tuple[str, Callable[[bytes], Any] | None, str]] = {}
        schema_names: dict[int, str] = {}
        for rec in _records(f):
            if isinstance(rec, Message):
                entry = decoders.get(rec.channel_id)
                if entry is None:
                    continue  # a channel we chose to skip (or never saw)
                topic, dec, schema_name = entry
                msg = dec(rec.data) if dec is not None else RawMessage(schema_name, rec.data)
                yield topic, rec.log_time, msg
            elif isinstance(rec, Schema):
                schema_names[rec.id] = rec.name
            elif isinstance(rec, Channel):
                if topics is not None and rec.topic not in topics:
                    continue
                name = schema_names.get(rec.schema_id, "")
                cls = schemas.type_for_schema(name)
                if cls is None and name.startswith(schemas.SCHEMA_PREFIX):
                    raise ValueError(f"{rec.topic}: unknown message type {name!r}; "
                                     "the log is newer than this code")
                if cls is None and not viz:
                    continue
                decoders[rec.id] = (rec.topic, codec.decoder(cls) if cls else None, name)


def read_metadata(path: Path) -> dict[str, dict[str, str]]:
    """Every metadata record, by name (the writer puts them at the head of the file)."""
    out: dict[str, dict[str, str]] = {}
    with open(path, "rb") as f:
        # chunks hold messages only, so they need not be decompressed to find the metadata
        for rec in _records(f, emit_chunks=True):
            if isinstance(rec, Metadata):
                out[rec.name] = dict(rec.metadata)
    return out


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
