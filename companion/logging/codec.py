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
    `null` in the output means a `None` field, a non-finite float, or those four letters inside
    a string. When the message's `None` fields account for every `null` there is no non-finite
    float and the fast bytes are the answer (a message with an optional field left `None`, like
    `JointGoals.gripper`, stays on the fast path); otherwise it is redone through the type's
    generated `_plainer` (or `_plain`), which spells non-finite floats out and keeps `None` as
    `null`. A type seen once with a non-finite float (a field not in use, NaN) goes straight
    to its plainer from then on; the bytes are the same either way.
    """
    cls = type(msg)
    if cls in _NONFINITE_SEEN:
        return orjson.dumps(_PLAINERS[cls](msg))
    to_dict = _DICTERS.get(cls)
    data = orjson.dumps(msg if to_dict is None else to_dict(msg))
    if b"null" in data:
        count = _NONE_COUNTERS.get(cls)
        if count is None or data.count(b"null") != count(msg):
            plain = _PLAINERS.get(cls)
            if plain is None:
                return orjson.dumps(_plain(msg))
            # a type that holds NaN once (a field not in use) mostly does: skip the first try
            _NONFINITE_SEEN.add(cls)
            _PART[cls] = plain
            data = orjson.dumps(plain(msg))
    return data


_NONFINITE_SEEN: set[type] = set()


def encode_many(msgs: list) -> bytes:
    """`b"[" + b",".join(encode(m) for m in msgs) + b"]"`: the messages written by one orjson
    call (the replay compares a tick's outputs at once), on `encode`'s fast path with the
    `null`s counted over all of them; if they do not add up, each is encoded on its own."""
    try:
        data = orjson.dumps([_PART[type(m)](m) for m in msgs])
    except KeyError:  # not a message type
        return b"[" + b",".join([encode(m) for m in msgs]) + b"]"
    if b"null" in data:
        nulls = 0
        for m in msgs:
            count = _NONE_COUNTERS.get(type(m))
            if count is None:
                nulls = -1
                break
            if count is not _no_nones:
                nulls += count(m)
        if data.count(b"null") != nulls:
            return b"[" + b",".join([encode(m) for m in msgs]) + b"]"
    return data


def _same(m: Any) -> Any:
    return m


def _nonfinite_text(x: float) -> str:
    return NAN_TEXT if x != x else (POS_INF_TEXT if x > 0 else NEG_INF_TEXT)


def _plainer(cls: type) -> Callable[[Any], Any]:
    """A generated `_plain` for one message type: a dict of its fields in order (orjson writes
    nested messages without floats and the tuples itself) with non-finite floats spelt out,
    the finiteness tests inlined; about 4x faster than the generic walk. Fields of a type it
    does not know take `_plain`."""
    hints = typing.get_type_hints(cls)
    env: dict[str, Any] = {"_nf": _nonfinite_text, "_NAN": NAN_TEXT, "_plain": _plain}
    items = []
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        opt = _optional(hint)
        inner = [a for a in typing.get_args(hint) if a is not type(None)] if opt else [hint]
        h = inner[0] if len(inner) == 1 else None
        v = f"m.{f.name}"
        if h is float:
            # x - x is 0.0 for a finite float (or an int) and NaN for NaN/inf
            # (NaN, the common non-finite value of an unused field, spelt inline: no call)
            expr = f"(x if (x := {v}) - x == 0.0 else (_NAN if x != x else _nf(x)))"
        elif h is not None and _float_tuple_hint(h):
            # all finite if their sum is (an overflow only costs the slower branch)
            expr = (f"(x if (s := sum(x := {v})) - s == 0.0 else "
                    f"[y if y - y == 0.0 else (_NAN if y != y else _nf(y)) for y in x])")
        elif h is not None and dataclasses.is_dataclass(h) and _has_float_hint(h, top=True):
            env[f"_p_{f.name}"] = _plainer(h)
            expr = f"_p_{f.name}({v})"
        elif h is not None and dataclasses.is_dataclass(h) and (sub := _dicter(h)) is not None:
            env[f"_d_{f.name}"] = sub  # a message without floats (the header): as a dict
            expr = f"_d_{f.name}({v})"
        elif h is not None and not _has_float_hint(h, top=True):
            expr = v  # ints, strings, bools, tuples and messages of them: orjson writes them
        else:
            expr = f"_plain({v})"
            opt = False
        if opt:
            expr = f"(None if (x := {v}) is None else {expr})"
        items.append(f"{f.name!r}: {expr}")
    src = "def plain(m):\n    return {" + ", ".join(items) + "}\n"
    exec(compile(src, f"<plain {cls.__name__}>", "exec"), env)
    return env["plain"]


def _dicter(cls: type) -> Callable[[Any], dict] | None:
    """A generated message -> dict of its fields in order, nested messages as dicts, for
    orjson: it writes a dict about ten times faster than a slotted dataclass (which it reads
    field by field through the descriptors), and the bytes are the same. None for a type
    with a field it would not handle the same way (a tuple of messages): orjson takes those."""
    hints = typing.get_type_hints(cls)
    env: dict[str, Any] = {}
    items = []
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        opt = _optional(hint)
        inner = [a for a in typing.get_args(hint) if a is not type(None)] if opt else [hint]
        if len(inner) != 1:
            return None
        h = inner[0]
        v = f"m.{f.name}"
        if dataclasses.is_dataclass(h):
            sub = _dicter(h)
            if sub is None:
                return None
            env[f"_d_{f.name}"] = sub
            expr = f"_d_{f.name}({v})"
            if opt:
                expr = f"(None if (x := {v}) is None else _d_{f.name}(x))"
        elif _holds_message(h):  # a message inside a tuple: not needed so far
            return None
        else:
            expr = v  # numbers, strings, tuples of them, None: orjson writes them as they are
        items.append(f"{f.name!r}: {expr}")
    src = "def to_dict(m):\n    return {" + ", ".join(items) + "}\n"
    exec(compile(src, f"<dict {cls.__name__}>", "exec"), env)
    return env["to_dict"]


def _float_tuple_hint(hint: Any) -> bool:
    if typing.get_origin(hint) is not tuple:
        return False
    args = [a for a in typing.get_args(hint) if a is not Ellipsis]
    return bool(args) and all(a is float for a in args)


def _has_float_hint(hint: Any, top: bool = False) -> bool:
    """True if a value of this hint may hold a float (inside nested messages too)."""
    if hint is float:
        return True
    if dataclasses.is_dataclass(hint):
        return any(_has_float_hint(h) for h in typing.get_type_hints(hint).values())
    return any(_has_float_hint(a) for a in typing.get_args(hint) if a is not Ellipsis)


def _optional(hint: Any) -> bool:
    return (typing.get_origin(hint) in (types.UnionType, typing.Union)
            and type(None) in typing.get_args(hint))


def _holds_none_or_message(hint: Any) -> bool:
    """True if a value of this hint may hold a None or a dataclass inside a container."""
    if hint is type(None) or dataclasses.is_dataclass(hint):
        return True
    return any(_holds_none_or_message(a) for a in typing.get_args(hint) if a is not Ellipsis)


def _holds_message(hint: Any) -> bool:
    return any(dataclasses.is_dataclass(a) or _holds_message(a)
               for a in typing.get_args(hint) if a is not Ellipsis)


def _none_counter(cls: type) -> Callable[[Any], int] | None:
    """A function counting the `None` values a `cls` message holds (nested messages included),
    or None when they cannot be counted from the fields alone (a None or a message inside a
    tuple): such messages always take `encode`'s slow path."""
    hints = typing.get_type_hints(cls)
    terms: list[str] = []
    env: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        inner = [a for a in typing.get_args(hint) if a is not type(None)] if _optional(hint) \
            else [hint]
        if len(inner) != 1:
            return None
        h = inner[0]
        if dataclasses.is_dataclass(h):
            sub = _none_counter(h)
            if sub is None:
                return None
            env[f"_n_{f.name}"] = sub
            if sub is _no_nones:  # a message that holds no None (the header)
                if _optional(hint):
                    terms.append(f"(m.{f.name} is None)")
            elif _optional(hint):
                terms.append(f"(1 if (v := m.{f.name}) is None else _n_{f.name}(v))")
            else:
                terms.append(f"_n_{f.name}(m.{f.name})")
        elif _holds_none_or_message(h):
            return None
        elif _optional(hint):
            terms.append(f"(m.{f.name} is None)")
    if not terms:
        return _no_nones
    src = "def count(m):\n    return " + " + ".join(terms) + "\n"
    exec(compile(src, f"<none counter {cls.__name__}>", "exec"), env)
    return env["count"]


def _no_nones(m: Any) -> int:
    """The None count of a type that cannot hold one (callers may skip the call)."""
    return 0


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
            n = getattr(conv, "plain_len", None)
            if n is not None:
                # tuples of ints and strings (TickRecord.consumed): unpacked in a comprehension,
                # which checks the length (ValueError) without a call per element
                names = ", ".join(f"x{i}" for i in range(n)) + ("," if n == 1 else "")
                env: dict[str, Any] = {}
                exec(f"def plain_tuples(xs):\n    return tuple([({names}) for {names} in xs])\n",
                     env)
                return env["plain_tuples"]
            return lambda xs: tuple(map(conv, xs))
        convs = [_converter(a) for a in args]
        n = len(convs)
        if all(c is _float for c in convs):

            def fixed_floats(xs: list) -> tuple:
                if len(xs) != n:
                    raise ValueError(f"expected {n} values, got {len(xs)}")
                return _float_tuple(xs)

            return fixed_floats

        if all(c is None for c in convs):

            def fixed_plain(xs: list) -> tuple:
                if len(xs) != n:
                    raise ValueError(f"expected {n} values, got {len(xs)}")
                return tuple(xs)

            fixed_plain.plain_len = n
            return fixed_plain

        def fixed(xs: list) -> tuple:
            if len(xs) != n:
                raise ValueError(f"expected {n} values, got {len(xs)}")
            return tuple([x if c is None else c(x) for c, x in zip(convs, xs, strict=True)])

        return fixed
    raise TypeError(f"unsupported type hint {hint!r}")


_DECODERS: dict[type, Callable[[dict], Any]] = {}


def _fast_constructible(cls: type) -> bool:
    """A slotted dataclass without __post_init__ can be built by setting its slots directly:
    the same object as its __init__ gives, in less than half the time (a frozen dataclass's
    __init__ goes through object.__setattr__ for every field)."""
    return ("__slots__" in cls.__dict__ and not hasattr(cls, "__post_init__")
            and all(isinstance(cls.__dict__.get(f.name), types.MemberDescriptorType)
                    for f in dataclasses.fields(cls)))


def _emit(cls: type, src: str, env: dict[str, Any], lines: list[str], counter: list[int]) -> str:
    """Append statements that build a `cls` from the dict expression `src`; the variable name."""
    k = counter[0]
    counter[0] += 1
    d, o = f"d{k}", f"o{k}"
    env[f"_cls{k}"] = cls
    lines.append(f"{d} = {src}")
    hints = typing.get_type_hints(cls)
    fast = _fast_constructible(cls)
    kwargs = []
    if fast:
        lines.append(f"{o} = _new(_cls{k})")
    for i, f in enumerate(dataclasses.fields(cls)):
        hint = hints[f.name]
        required = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        if required and dataclasses.is_dataclass(hint):
            expr = _emit(hint, f"{d}[{f.name!r}]", env, lines, counter)
        else:
            conv = _converter(hint)
            tmpl = "{v}" if conv is None else f"_c{k}_{i}({{v}})"
            if conv is not None:
                env[f"_c{k}_{i}"] = conv
            n = _fixed_float_len(hint)
            if required and hint is float:
                # the common case inlined: a float is a float (ints and "NaN" take _float)
                expr = f"(x if type(x := {d}[{f.name!r}]) is _F else _float(x))"
            elif required and n:
                checks = " and ".join(f"type(x[{j}]) is _F" for j in range(n))
                expr = (f"(x if len(x := tuple({d}[{f.name!r}])) == {n} and {checks} "
                        f"else _c{k}_{i}({d}[{f.name!r}]))")
            elif required:
                expr = tmpl.format(v=f"{d}[{f.name!r}]")
            else:
                # fields with a default may be missing in logs written before they existed
                if f.default is not dataclasses.MISSING:
                    env[f"_d{k}_{i}"] = f.default
                    default = f"_d{k}_{i}"
                else:
                    env[f"_d{k}_{i}"] = f.default_factory
                    default = f"_d{k}_{i}()"
                expr = (f"({default} if (v := {d}.get({f.name!r}, _missing)) is _missing"
                        f" else {tmpl.format(v='v')})")
        if fast:
            env[f"_s{k}_{i}"] = cls.__dict__[f.name].__set__
            lines.append(f"_s{k}_{i}({o}, {expr})")
        else:
            kwargs.append(f"{f.name}={expr}")
    if not fast:
        lines.append(f"{o} = _cls{k}({', '.join(kwargs)})")
    return o


def _fixed_float_len(hint: Any) -> int:
    """n for tuple[float, ... n times], else 0."""
    if typing.get_origin(hint) is not tuple:
        return 0
    args = typing.get_args(hint)
    return len(args) if args and Ellipsis not in args and all(a is float for a in args) else 0


def _dataclass_decoder(cls: type) -> Callable[[dict], Any]:
    """dict -> `cls`, generated as straight-line source: nested messages inlined, slots set
    directly (about 3x faster than a generic loop, which matters for replay at many times real
    time)."""
    if cls not in _DECODERS:
        _DECODERS[cls], _BYTES_DECODERS[cls] = _generate_decoders(cls)
    return _DECODERS[cls]


def _generate_decoders(cls: type) -> tuple[Callable[[dict], Any], Callable[[bytes], Any]]:
    """dict -> `cls` and bytes -> `cls`: the same body, the second parsing the JSON first (one
    call less per message in a replay)."""
    env: dict[str, Any] = {"_float": _float, "_float_tuple": _float_tuple, "_missing": object(),
                           "_new": object.__new__, "_F": float, "_loads": orjson.loads}
    lines: list[str] = []
    out = _emit(cls, "d", env, lines, [0])
    body = "".join(f"    {ln}\n" for ln in lines) + f"    return {out}\n"
    src = f"def decode_obj(d):\n{body}\ndef decode_bytes(data):\n    d = _loads(data)\n{body}"
    exec(compile(src, f"<decoder {cls.__name__}>", "exec"), env)
    return env["decode_obj"], env["decode_bytes"]


_BYTES_DECODERS: dict[type, Callable[[bytes], Any]] = {}


def decoder(cls: type) -> Callable[[bytes], Any]:
    """A bytes -> `cls` function (built once per type; use it in loops)."""
    _dataclass_decoder(cls)
    return _BYTES_DECODERS[cls]


def decode(data: bytes | bytearray | memoryview | str, cls: type) -> Any:
    """The `cls` message whose `encode` gave `data`. Raises ValueError/KeyError on a mismatch."""
    return _dataclass_decoder(cls)(orjson.loads(data))


def to_plain(msg: Any) -> Any:
    """The JSON-ready structure of a message (dicts and lists; non-finite floats as strings)."""
    return _plain(msg)


# build every decoder at import: a bad hint in msgs fails here, not in the middle of a replay
_NONE_COUNTERS: dict[type, Callable[[Any], int]] = {}
_PLAINERS: dict[type, Callable[[Any], Any]] = {}
_DICTERS: dict[type, Callable[[Any], dict]] = {}
_PART: dict[type, Callable[[Any], Any]] = {}
for _cls in MESSAGE_TYPES.values():
    _dataclass_decoder(_cls)
    _PLAINERS[_cls] = _plainer(_cls)
    if (_to_dict := _dicter(_cls)) is not None:
        _DICTERS[_cls] = _to_dict
    # what encode_many hands orjson for a message: its plain form once the type has held a
    # non-finite float (set by encode), else its dict, else the message itself
    _PART[_cls] = _to_dict or _same
    if (_counter := _none_counter(_cls)) is not None:
        _NONE_COUNTERS[_cls] = _counter
