"""Message <-> bytes for the log: JSON written by orjson, read back into the exact dataclass.

Why orjson: it serialises the frozen slotted dataclasses natively (no `asdict` copy) and writes the
shortest repr that round-trips every float, so `decode(encode(m)) == m` bit for bit and a replay
sees exactly the logged numbers.

Non-finite floats. JSON has no NaN or infinity and orjson writes them as `null`, which would lose
them (and collide with `None`). We write them as the strings "NaN", "Infinity" and "-Infinity"
(the spellings of JavaScript and of Python's `json`), in any float position, and map them back on
decode. Every NaN decodes to the canonical `float("nan")`: the sign and payload bits of a NaN are
not kept. `-0.0` is kept. The schemas (schemas.py) say so in each float field's description.

Ints written into a float field (e.g. `thrust=0`) decode as floats, so the decoded message has the
types the hints promise.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Callable
from typing import Any

import orjson

from companion import msgs

NAN_TEXT = "NaN"
POS_INF_TEXT = "Infinity"
NEG_INF_TEXT = "-Infinity"
_NONFINITE = {NAN_TEXT: math.nan, POS_INF_TEXT: math.inf, NEG_INF_TEXT: -math.inf}

#: every dataclass in companion.msgs, by name (Header and Outputs included)
MESSAGE_TYPES: dict[str, type] = {
    name: obj
    for name, obj in vars(msgs).items()
    if isinstance(obj, type) and dataclasses.is_dataclass(obj) and obj.__module__ == msgs.__name__
}
TYPE_BY_TOPIC: dict[str, type] = {topic: cls for cls, topic in msgs.TOPIC.items()}


# ---------------------------------------------------------------- encode
def _plain(value: Any) -> Any:
    """Slow path: a JSON-ready copy with non-finite floats spelt out."""
    if type(value) is float:
        if math.isfinite(value):
            return value
        return NAN_TEXT if value != value else (POS_INF_TEXT if value > 0 else NEG_INF_TEXT)
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    return value


def encode(msg: Any) -> bytes:
    """JSON bytes of a message (field order = dataclass order, so equal messages give equal bytes).

    The fast path lets orjson write the dataclass directly. orjson writes NaN/inf as `null`, so a
    `null` anywhere in the output means either a `None` field or a non-finite float; only then we
    redo it through `_plain`, which spells non-finite floats out and keeps `None` as `null`.
    """
    data = orjson.dumps(msg)
    if b"null" in data:
        data = orjson.dumps(_plain(msg))
    return data


# ---------------------------------------------------------------- decode
Conv = Callable[[Any], Any] | None  # None: the JSON value is already the Python value


def _float(x: Any) -> float:
    if type(x) is float:
        return x
    if type(x) is str:
        try:
            return _NONFINITE[x]
        except KeyError:
            raise ValueError(f"not a float: {x!r}") from None
    if type(x) is int:
        return float(x)
    raise ValueError(f"not a float: {x!r}")


def _float_tuple(xs: list) -> tuple:
    t = tuple(xs)
    for x in t:
        if type(x) is not float:
            return tuple(map(_float, t))
    return t


def _converter(hint: Any) -> Conv:
    """A function JSON value -> Python value for one type hint, or None for identity."""
    if hint is float:
        return _float
    if hint in (int, str, bool):
        return None
    if dataclasses.is_dataclass(hint):
        return _dataclass_decoder(hint)
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (types.UnionType, typing.Union):
        inner = [a for a in args if a is not type(None)]
        if len(inner) != 1:
            raise TypeError(f"unsupported union {hint}")
        conv = _converter(inner[0])
        if conv is None:
            return None
        return lambda x: None if x is None else conv(x)
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            conv = _converter(args[0])
            if conv is _float:
                return _float_tuple
            if conv is None:
                return tuple
            return lambda xs: tuple([conv(x) for x in xs])
        convs = [_converter(a) for a in args]
        n = len(convs)
        if all(c is _float for c in convs):

            def fixed_floats(xs: list) -> tuple:
                if len(xs) != n:
                    raise ValueError(f"expected {n} values, got {len(xs)}")
                return _float_tuple(xs)

            return fixed_floats

        def fixed(xs: list) -> tuple:
            if len(xs) != n:
                raise ValueError(f"expected {n} values, got {len(xs)}")
            return tuple([x if c is None else c(x) for c, x in zip(convs, xs, strict=True)])

        return fixed
    raise TypeError(f"unsupported type hint {hint!r}")


_DECODERS: dict[type, Callable[[dict], Any]] = {}


def _dataclass_decoder(cls: type) -> Callable[[dict], Any]:
    """dict -> `cls`, generated as straight-line source (about 1.5x faster than a generic loop,
    which matters for replay at many times real time)."""
    if cls in _DECODERS:
        return _DECODERS[cls]
    hints = typing.get_type_hints(cls)
    env: dict[str, Any] = {"_cls": cls, "_float": _float, "_float_tuple": _float_tuple}
    args = []
    for i, f in enumerate(dataclasses.fields(cls)):
        conv = _converter(hints[f.name])
        if conv is None:
            expr = "{v}"
        else:
            env[f"_c{i}"] = conv
            expr = f"_c{i}({{v}})"
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            args.append(f"{f.name}=" + expr.format(v=f"d[{f.name!r}]"))
        else:
            # fields with a default may be missing in logs written before they existed
            if f.default is not dataclasses.MISSING:
                env[f"_d{i}"] = f.default
                default = f"_d{i}"
            else:
                env[f"_d{i}"] = f.default_factory
                default = f"_d{i}()"
            args.append(f"{f.name}=({default} if (v := d.get({f.name!r}, _missing)) is _missing"
                        f" else {expr.format(v='v')})")
    env["_missing"] = object()
    src = "def decode_obj(d):\n    return _cls(" + ", ".join(args) + ")\n"
    exec(compile(src, f"<decoder {cls.__name__}>", "exec"), env)
    _DECODERS[cls] = env["decode_obj"]
    return env["decode_obj"]


def decoder(cls: type) -> Callable[[bytes], Any]:
    """A bytes -> `cls` function (built once per type; use it in loops)."""
    obj = _dataclass_decoder(cls)
    loads = orjson.loads
    return lambda data: obj(loads(data))


def decode(data: bytes | bytearray | memoryview | str, cls: type) -> Any:
    """The `cls` message whose `encode` gave `data`. Raises ValueError/KeyError on a mismatch."""
    return _dataclass_decoder(cls)(orjson.loads(data))


def to_plain(msg: Any) -> Any:
    """The JSON-ready structure of a message (dicts and lists; non-finite floats as strings)."""
    return _plain(msg)


# build every decoder at import: a bad hint in msgs fails here, not in the middle of a replay
for _cls in MESSAGE_TYPES.values():
    _dataclass_decoder(_cls)
