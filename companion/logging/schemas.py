"""JSON Schemas for the log: one generated from each message dataclass, plus Foxglove's well-known
`foxglove.PoseInFrame` and `foxglove.Log` for the 3D and Log panels.

Generated, not hand written, so a field added to a message shows up in Foxglove without anyone
touching this file. Field descriptions come from the trailing comment of the field in
`companion/msgs/__init__.py` (that is where the units are written) or, failing that, from the
naming convention (`_s`, `_m`, `_ns`, ... suffixes; `q_` quaternions).

Foxglove reads `"type"` as a single string (its schema parser does not take type arrays and it
refuses a root without `"type": "object"`), so a float field is `"type": "number"` even though the
codec may write "NaN"/"Infinity"/"-Infinity" there, and an optional field keeps its value's type;
the descriptions say so.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import re
import types
import typing
from typing import Any

import orjson

from companion import msgs
from companion.logging.codec import MESSAGE_TYPES, NAN_TEXT, NEG_INF_TEXT, POS_INF_TEXT

SCHEMA_ENCODING = "jsonschema"
MESSAGE_ENCODING = "json"
SCHEMA_PREFIX = "companion.msgs."

# derived topics for Foxglove's panels
VIZ_ESTIMATE_POSE = "/viz/estimate_pose"
VIZ_MOCAP_POSE = "/viz/mocap_pose"
VIZ_MODE_LOG = "/viz/mode_log"
VIZ_TOPICS = (VIZ_ESTIMATE_POSE, VIZ_MOCAP_POSE, VIZ_MODE_LOG)
WORLD_FRAME = "world"

_NONFINITE_NOTE = (f'non-finite values are written as the strings "{NAN_TEXT}", "{POS_INF_TEXT}",'
                   f' "{NEG_INF_TEXT}"')

# unit from the name when the field has no comment; first match wins
_SUFFIX_UNITS = (
    ("_ns", "ns"), ("_mps2", "m/s^2"), ("_mps", "m/s"), ("_deg", "deg"), ("_rad", "rad"),
    ("_m", "m"), ("_s", "s"), ("_n", "N"), ("_v", "V"),
)
_FIELD_COMMENT = re.compile(r"^\s+(\w+)\s*:[^#]*#\s*(.+?)\s*$")


def _field_comments(cls: type) -> dict[str, str]:
    try:
        src = inspect.getsource(cls)
    except (OSError, TypeError):
        return {}
    out = {}
    for line in src.splitlines():
        m = _FIELD_COMMENT.match(line)
        if m:
            out[m.group(1)] = m.group(2)
    return out


def _describe(name: str, comment: str | None) -> str | None:
    if comment:
        return comment
    if name.startswith("q_") and len(name) > 2:
        frames = name[2:]
        if len(frames) == 2:
            return f"unit quaternion (w, x, y, z), frame {frames[0]} -> {frames[1]}"
        return "unit quaternion (w, x, y, z)"
    for suffix, unit in _SUFFIX_UNITS:
        if name.endswith(suffix):
            return unit
    return None


def _type_schema(hint: Any) -> dict[str, Any]:
    if hint is bool:
        return {"type": "boolean"}
    if hint is int:
        return {"type": "integer"}
    if hint is float:
        return {"type": "number"}
    if hint is str:
        return {"type": "string"}
    if dataclasses.is_dataclass(hint):
        return dataclass_schema(hint, root=False)
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (types.UnionType, typing.Union):
        inner = [a for a in args if a is not type(None)]
        return _type_schema(inner[0])
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return {"type": "array", "items": _type_schema(args[0])}
        if len(set(args)) == 1:
            return {"type": "array", "items": _type_schema(args[0]),
                    "minItems": len(args), "maxItems": len(args)}
        return {"type": "array", "prefixItems": [_type_schema(a) for a in args],
                "minItems": len(args), "maxItems": len(args)}
    raise TypeError(f"no schema for type hint {hint!r}")


def _has_float(hint: Any) -> bool:
    if hint is float:
        return True
    if dataclasses.is_dataclass(hint):
        return False
    return any(_has_float(a) for a in typing.get_args(hint) if a is not Ellipsis)


def dataclass_schema(cls: type, *, root: bool = True) -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of a message dataclass, nested dataclasses inlined."""
    hints = typing.get_type_hints(cls)
    comments = _field_comments(cls)
    props: dict[str, Any] = {}
    required = []
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        s = _type_schema(hint)
        notes = [d] if (d := _describe(f.name, comments.get(f.name))) else []
        optional = type(None) in typing.get_args(hint)
        if optional:
            notes.append("null when not available / not commanded")
        if _has_float(hint):
            notes.append(_NONFINITE_NOTE)
        if notes and not dataclasses.is_dataclass(hint):
            s["description"] = "; ".join(notes)
        props[f.name] = s
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            required.append(f.name)
    schema: dict[str, Any] = {}
    if root:
        schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema.update({"title": SCHEMA_PREFIX + cls.__name__, "type": "object"})
    doc = inspect.getdoc(cls)
    # dataclass() invents a signature docstring when there is none: not worth showing
    if doc and not doc.startswith(cls.__name__ + "("):
        schema["description"] = doc
    schema.update({"properties": props, "required": required, "additionalProperties": False})
    return schema


def _time_schema() -> dict[str, Any]:
    return {"type": "object", "title": "time",
            "properties": {"sec": {"type": "integer", "minimum": 0},
                           "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}}}


def _xyz(title: str, names: str) -> dict[str, Any]:
    return {"type": "object", "title": title,
            "properties": {n: {"type": "number"} for n in names}}


POSE_IN_FRAME_SCHEMA: dict[str, Any] = {
    "title": "foxglove.PoseInFrame",
    "description": "A timestamped pose for an object or reference frame in 3D space",
    "type": "object",
    "properties": {
        "timestamp": _time_schema(),
        "frame_id": {"type": "string", "description": "Frame of reference for pose position "
                                                      "and orientation"},
        "pose": {
            "type": "object", "title": "foxglove.Pose",
            "properties": {"position": _xyz("foxglove.Vector3", "xyz"),
                           "orientation": _xyz("foxglove.Quaternion", "xyzw")},
        },
    },
}

LOG_SCHEMA: dict[str, Any] = {
    "title": "foxglove.Log",
    "description": "A log message",
    "type": "object",
    "properties": {
        "timestamp": _time_schema(),
        "level": {"type": "integer", "description": "Log level: 0 unknown, 1 debug, 2 info, "
                                                    "3 warning, 4 error, 5 fatal"},
        "message": {"type": "string"},
        "name": {"type": "string", "description": "Process or node name"},
        "file": {"type": "string"},
        "line": {"type": "integer", "minimum": 0},
    },
}


@dataclasses.dataclass(frozen=True)
class ChannelSpec:
    topic: str
    schema_name: str
    schema: dict[str, Any]

    @property
    def schema_bytes(self) -> bytes:
        return orjson.dumps(self.schema)


def message_channels() -> list[ChannelSpec]:
    """One channel per logged message type, in the order of `msgs.TOPIC`."""
    return list(_message_channels())


@functools.cache
def _message_channels() -> tuple[ChannelSpec, ...]:
    # built once per process: generating them (field comments read from the source) takes
    # ~0.1 s, which every rotated part paid while opening, a kill -9 window and a log stall
    return tuple(ChannelSpec(topic, SCHEMA_PREFIX + cls.__name__, dataclass_schema(cls))
                 for cls, topic in msgs.TOPIC.items())


def viz_channels() -> list[ChannelSpec]:
    return [ChannelSpec(VIZ_ESTIMATE_POSE, "foxglove.PoseInFrame", POSE_IN_FRAME_SCHEMA),
            ChannelSpec(VIZ_MOCAP_POSE, "foxglove.PoseInFrame", POSE_IN_FRAME_SCHEMA),
            ChannelSpec(VIZ_MODE_LOG, "foxglove.Log", LOG_SCHEMA)]


def type_for_schema(schema_name: str) -> type | None:
    """The message dataclass a channel's schema name stands for (None for foxglove.* schemas)."""
    if schema_name.startswith(SCHEMA_PREFIX):
        return MESSAGE_TYPES.get(schema_name[len(SCHEMA_PREFIX):])
    return None


# ---------------------------------------------------------------- derived viz messages
def _stamp(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _finite(*vecs: tuple[float, ...]) -> bool:
    # x - x is 0.0 for finite x and NaN for NaN/inf: one comparison per value, no import
    return all(x - x == 0.0 for v in vecs for x in v)


def pose_in_frame(stamp_ns: int, p_w: tuple[float, ...], q_wb: tuple[float, ...]) -> bytes | None:
    """foxglove.PoseInFrame JSON of a world pose; None if it is not finite (nothing to draw)."""
    if not _finite(p_w, q_wb):
        return None
    w, x, y, z = q_wb
    return orjson.dumps({
        "timestamp": _stamp(stamp_ns),
        "frame_id": WORLD_FRAME,
        "pose": {"position": {"x": p_w[0], "y": p_w[1], "z": p_w[2]},
                 "orientation": {"x": x, "y": y, "z": z, "w": w}},
    })


def mode_log(ev: msgs.ModeEvent) -> bytes:
    """foxglove.Log JSON of a mode change; a change into failsafe is a warning."""
    level = 3 if "failsafe" in ev.mode.lower() else 2
    return orjson.dumps({
        "timestamp": _stamp(ev.header.stamp_ns),
        "level": level,
        "message": f"{ev.previous} -> {ev.mode}: {ev.reason}",
        "name": "companion.modes",
        "file": "",
        "line": 0,
    })


def derived(msg: Any) -> tuple[str, bytes] | None:
    """The viz message derived from a primary message, as (topic, JSON bytes), if any."""
    t = type(msg)
    if t is msgs.StateEstimate:
        data = pose_in_frame(msg.header.stamp_ns, msg.p_w, msg.q_wb)
        return None if data is None else (VIZ_ESTIMATE_POSE, data)
    if t is msgs.MocapPose:
        if not msg.valid:
            return None  # a pose the mocap itself flags invalid is not worth drawing
        data = pose_in_frame(msg.header.stamp_ns, msg.p_w, msg.q_wb)
        return None if data is None else (VIZ_MOCAP_POSE, data)
    if t is msgs.ModeEvent:
        return VIZ_MODE_LOG, mode_log(msg)
    return None
