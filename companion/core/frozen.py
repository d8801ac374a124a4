"""Frozen, slotted dataclasses that are quick to build.

A frozen dataclass's generated `__init__` sets every field through `object.__setattr__` (to get
past `frozen`), a lookup and a call per field. Messages and reference samples are built several
times per tick and per sensor sample, so `frozen_slots` swaps in an `__init__` that sets each
slot through its member descriptor: the same object (same fields, `__eq__`, `__hash__`, repr,
pickling, still frozen afterwards) in about half the time.

`Cls.make(...)` builds the same object again faster, for the per-tick call sites: calling a class
with keyword arguments packs them into a dict for `type.__call__` (CPython 3.11 has no
vectorcall for classes), while `make` is a plain function, whose keywords are matched in place.
"""

from __future__ import annotations

from dataclasses import MISSING, dataclass, fields


def frozen_slots(cls: type | None = None, /, *, kw_only: bool = False):
    """`@dataclass(frozen=True, slots=True, kw_only=...)` with the fast `__init__`."""

    def wrap(c: type) -> type:
        return _fast_init(dataclass(frozen=True, slots=True, kw_only=kw_only)(c))

    return wrap if cls is None else wrap(cls)


def _fast_init(cls: type) -> type:
    env: dict[str, object] = {}
    pos: list[str] = []
    kw: list[str] = []
    body: list[str] = []
    for i, f in enumerate(fields(cls)):
        if f.default_factory is not MISSING or f.init is False:
            cls.make = cls  # not needed so far: keep the dataclass's own __init__
            return cls
        if f.default is MISSING:
            param = f.name
        else:
            env[f"_d{i}"] = f.default
            param = f"{f.name}=_d{i}"
        (kw if f.kw_only else pos).append(param)
        env[f"_s{i}"] = cls.__dict__[f.name].__set__
        body.append(f"    _s{i}(self, {f.name})\n")
    params = ", ".join(pos + (["*", *kw] if kw else []))
    env["_new"], env["_cls"] = object.__new__, cls
    src = (f"def __init__(self, {params}):\n{''.join(body) or '    pass'}\n"
           f"def make({params}):\n    self = _new(_cls)\n{''.join(body)}    return self\n")
    exec(compile(src, f"<{cls.__name__}.__init__>", "exec"), env)
    init = env["__init__"]
    init.__qualname__ = f"{cls.__qualname__}.__init__"
    init.__doc__ = cls.__init__.__doc__
    cls.__init__ = init
    make = env["make"]
    make.__qualname__ = f"{cls.__qualname__}.make"
    make.__doc__ = f"`{cls.__name__}(...)`, built without `type.__call__`'s keyword dict."
    cls.make = staticmethod(make)
    return cls
