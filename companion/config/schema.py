"""A small typed-parameter framework: frozen dataclasses whose fields carry unit, bounds and a
one-line description, loaded from YAML with every problem reported by its dotted name.

    @config
    class Gains:
        kp: float = param(2.0, "1/s", 0.0, 50.0, "position gain")

`load(Gains, {"kp": -1})` raises `ConfigError("kp: -1 is below the minimum 0.0 (1/s) -- position
gain")`. Unknown keys, wrong types and out-of-range values are all refused, and all problems of a
file are listed at once so a user fixes them in one go.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import yaml

config = dataclasses.dataclass(frozen=True, slots=True, kw_only=True)


class ConfigError(ValueError):
    def __init__(self, problems: list[str], source: str = ""):
        self.problems = problems
        where = f"{source}: " if source else ""
        super().__init__(where + ("; ".join(problems) if len(problems) < 2 else
                                  "\n  " + "\n  ".join(problems)))


def param(default: Any, unit: str, lo: float | None = None, hi: float | None = None,
          desc: str = "", choices: tuple[str, ...] | None = None) -> Any:
    """A leaf parameter. Bounds apply to a number or to every element of a tuple of numbers."""
    meta = {"unit": unit, "lo": lo, "hi": hi, "desc": desc, "choices": choices}
    return dataclasses.field(default=default, metadata=meta)


def section(cls: type, desc: str = "") -> Any:
    """A nested group of parameters with its own defaults."""
    return dataclasses.field(default_factory=cls, metadata={"desc": desc, "section": True})


def items(cls: type, default: tuple = (), desc: str = "") -> Any:
    """A list of sub-objects (e.g. mission tasks), each a config dataclass `cls`."""
    return dataclasses.field(default=default, metadata={"desc": desc, "items": cls})


# ------------------------------------------------------------------------------------ loading
def load(cls: type, data: Mapping[str, Any] | None, prefix: str = "") -> Any:
    problems: list[str] = []
    obj = _load(cls, data or {}, prefix, problems)
    if problems:
        raise ConfigError(problems)
    return obj


def load_file(cls: type, path: str | Path, overrides: list[str] = ()) -> Any:
    data = read_yaml(path)
    for ov in overrides:
        apply_override(data, ov)
    try:
        return load(cls, data)
    except ConfigError as e:
        raise ConfigError(e.problems, str(path)) from None


def read_yaml(path: str | Path) -> dict:
    try:
        text = Path(path).read_text()
    except OSError as e:
        raise ConfigError([f"cannot read the file: {e.strerror}"], str(path)) from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise ConfigError([f"not valid YAML: {e}"], str(path)) from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(["the top level must be a mapping"], str(path))
    return data


def apply_override(data: dict, assignment: str) -> None:
    """Apply `a.b.c=VALUE` (VALUE parsed as YAML) to the raw mapping, before validation."""
    key, sep, raw = assignment.partition("=")
    if not sep or not key:
        raise ConfigError([f"override {assignment!r}: expected KEY=VALUE"])
    node = data
    *parents, leaf = key.strip().split(".")
    for p in parents:
        node = node.setdefault(p, {})
        if not isinstance(node, dict):
            raise ConfigError([f"override {key}: {p} is not a section"])
    node[leaf] = yaml.safe_load(raw)


def drop_unknown(cls: type, data: Any, prefix: str = "") -> list[str]:
    """Remove from `data` (in place) the keys `cls` does not have, through its sections and
    lists; returns their dotted names. For a log's config written by another version (a
    parameter since removed): the rest still loads, and what was dropped can be said."""
    if not isinstance(data, dict):
        return []
    hints = _hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    dropped = []
    for key in list(data):
        f = fields.get(key)
        path = _join(prefix, key)
        if f is None:
            del data[key]
            dropped.append(path)
        elif f.metadata.get("section"):
            dropped += drop_unknown(hints[key], data[key], path)
        elif "items" in f.metadata and isinstance(data[key], list):
            for i, v in enumerate(data[key]):
                dropped += drop_unknown(f.metadata["items"], v, f"{path}[{i}]")
    return dropped


def _load(cls: type, data: Any, prefix: str, problems: list[str]) -> Any:
    if not isinstance(data, Mapping):
        problems.append(f"{prefix or '<root>'}: expected a mapping, got {_show(data)}")
        return None
    hints = _hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key in data:
        if key not in fields:
            known = ", ".join(sorted(fields))
            problems.append(f"{_join(prefix, key)}: unknown key (known here: {known})")
    kwargs = {}
    for name, f in fields.items():
        if name not in data:
            continue
        path = _join(prefix, name)
        value = data[name]
        if f.metadata.get("section"):
            kwargs[name] = _load(hints[name], value, path, problems)
        elif "items" in f.metadata:
            if not isinstance(value, list | tuple):
                problems.append(f"{path}: expected a list, got {_show(value)}")
                continue
            kwargs[name] = tuple(_load(f.metadata["items"], v, f"{path}[{i}]", problems)
                                 for i, v in enumerate(value))
        else:
            kwargs[name] = _leaf(hints[name], value, f.metadata, path, problems)
    try:
        obj = cls(**kwargs)
    except (TypeError, ValueError) as e:  # a __post_init__ cross-check of the class
        problems.append(f"{prefix or '<root>'}: {e}")
        return None
    check = getattr(obj, "check", None)
    if check is not None:
        problems.extend(f"{prefix or '<root>'}: {msg}" for msg in check())
    return obj


def _leaf(tp: Any, value: Any, meta: Mapping, path: str, problems: list[str]) -> Any:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return None
        tp = args[0]
        origin = typing.get_origin(tp)
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list | tuple):
            problems.append(f"{path}: expected a list, got {_show(value)}{_ctx(meta)}")
            return value
        if len(args) == 2 and args[1] is Ellipsis:
            elem_types = [args[0]] * len(value)
        else:
            elem_types = list(args)
            if len(value) != len(args):
                problems.append(f"{path}: expected {len(args)} values, got {len(value)}"
                                f"{_ctx(meta)}")
                return value
        return tuple(_leaf(t, v, meta, f"{path}[{i}]", problems)
                     for i, (t, v) in enumerate(zip(elem_types, value, strict=True)))
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            problems.append(f"{path}: expected a number, got {_show(value)}{_ctx(meta)}")
            return value
        value = float(value)
        if value != value:
            problems.append(f"{path}: NaN is not allowed{_ctx(meta)}")
    elif tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            problems.append(f"{path}: expected an integer, got {_show(value)}{_ctx(meta)}")
            return value
    elif tp is bool:
        if not isinstance(value, bool):
            problems.append(f"{path}: expected true or false, got {_show(value)}{_ctx(meta)}")
        return value
    elif tp is str:
        if not isinstance(value, str):
            problems.append(f"{path}: expected a string, got {_show(value)}{_ctx(meta)}")
            return value
        choices = meta.get("choices")
        if choices and value not in choices:
            problems.append(f"{path}: {value!r} is not one of {', '.join(choices)}{_ctx(meta)}")
        return value
    lo, hi = meta.get("lo"), meta.get("hi")
    if isinstance(value, int | float):
        if lo is not None and value < lo:
            problems.append(f"{path}: {value} is below the minimum {lo}{_ctx(meta)}")
        if hi is not None and value > hi:
            problems.append(f"{path}: {value} is above the maximum {hi}{_ctx(meta)}")
    return value


# ------------------------------------------------------------------------------ introspection
def describe(cls: type, prefix: str = "") -> Iterator[dict]:
    """Every leaf parameter: name, type, unit, bounds, default and description."""
    hints = _hints(cls)
    for f in dataclasses.fields(cls):
        path = _join(prefix, f.name)
        if f.metadata.get("section"):
            yield from describe(hints[f.name], path)
        elif "items" in f.metadata:
            yield {"name": path + "[]", "type": f.metadata["items"].__name__, "unit": "",
                   "lo": None, "hi": None, "default": f.default, "desc": f.metadata["desc"]}
        else:
            m = f.metadata
            yield {"name": path, "type": _type_name(hints[f.name]), "unit": m.get("unit", ""),
                   "lo": m.get("lo"), "hi": m.get("hi"), "default": f.default,
                   "desc": m.get("desc", "")}


def to_dict(obj: Any) -> Any:
    """Plain data (for the log's metadata and for `--set` round trips)."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple):
        return [to_dict(v) for v in obj]
    return obj


def replace(obj: Any, assignments: Mapping[str, Any]) -> Any:
    """A validated copy of `obj` with dotted-name values changed."""
    data = to_dict(obj)
    for key, value in assignments.items():
        apply_override(data, f"{key}=null")  # creates the path
        node = data
        *parents, leaf = key.split(".")
        for p in parents:
            node = node[p]
        node[leaf] = to_dict(value)
    return load(type(obj), data)


_HINTS: dict[type, dict[str, Any]] = {}


def _hints(cls: type) -> dict[str, Any]:
    if cls not in _HINTS:
        _HINTS[cls] = typing.get_type_hints(cls)
    return _HINTS[cls]


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def _join(prefix: str, key: Any) -> str:
    return f"{prefix}.{key}" if prefix else str(key)


def _ctx(meta: Mapping) -> str:
    unit = meta.get("unit")
    desc = meta.get("desc")
    out = f" ({unit})" if unit else ""
    return out + (f" -- {desc}" if desc else "")


def _show(value: Any) -> str:
    return f"{type(value).__name__} {value!r}"
