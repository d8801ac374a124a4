"""The MCAP log of a run: every input, tick record, output and mode event, readable in Foxglove
and replayable bit for bit.

- `codec`: message dataclass <-> JSON bytes (orjson; NaN/inf kept as "NaN"/"Infinity"/"-Infinity").
- `schemas`: JSON Schemas generated from the dataclasses; derived Foxglove topics (/viz/...).
- `writer.McapLog`: `write()` only enqueues; a thread encodes, chunks, compresses, flushes.
- `reader`: `read_log`, `read_metadata`, `topic_counts`, `recover`; all work on truncated files.

Nothing is imported here, so `import companion.logging.codec` does not pull in mcap.
"""
