"""The codec's fast paths give the bytes of its slow, generic one: the None count that keeps
messages with None fields on orjson's direct path, the generated plainers for non-finite
floats, the generated message -> dict functions orjson writes fast, the decoders that set
slots directly."""

from __future__ import annotations

import dataclasses
import math
import typing

import orjson
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion import msgs
from companion.logging import codec

# the logged types (Outputs is logged as its parts)
TYPES = sorted(msgs.TOPIC, key=lambda c: c.__name__)
HDR = msgs.Header(stamp_ns=5, recv_ns=6, seq=7, source="t")


def _strategy(hint: typing.Any) -> st.SearchStrategy:
    if hint is float:
        return st.one_of(st.floats(), st.sampled_from([math.nan, math.inf, -math.inf, -0.0,
                                                       1e308]))
    if hint is bool:
        return st.booleans()
    if hint is int:
        return st.integers(-(2**63), 2**63 - 1)
    if hint is str:  # "null" and "NaN" inside strings must not fool the byte checks
        return st.one_of(st.text(max_size=8), st.sampled_from(["null", "NaN", "a null b"]))
    if dataclasses.is_dataclass(hint):
        hints = typing.get_type_hints(hint)
        return st.builds(hint, **{f.name: _strategy(hints[f.name])
                                  for f in dataclasses.fields(hint)})
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, __import__("types").UnionType):
        return st.one_of(*[st.none() if a is type(None) else _strategy(a) for a in args])
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return st.lists(_strategy(args[0]), max_size=5).map(tuple)
        return st.tuples(*[_strategy(a) for a in args])
    raise TypeError(hint)


def slow(msg) -> bytes:
    return orjson.dumps(codec._plain(msg))


@pytest.mark.parametrize("cls", TYPES, ids=lambda c: c.__name__)
@settings(max_examples=25, deadline=None)
@given(data=st.data())
def test_encode_equals_the_generic_slow_path(cls, data):
    msg = data.draw(_strategy(cls))
    assert codec.encode(msg) == slow(msg)
    if cls in codec._PLAINERS:
        assert orjson.dumps(codec._PLAINERS[cls](msg)) == slow(msg)
    if cls in codec._DICTERS:  # the dict orjson writes fast: its own dataclass bytes
        assert orjson.dumps(codec._DICTERS[cls](msg)) == orjson.dumps(msg)
    if cls in codec._NONE_COUNTERS:
        plain = orjson.dumps(msg)
        # a None count equal to the nulls means no non-finite float hides behind a null
        if plain.count(b"null") == codec._NONE_COUNTERS[cls](msg):
            assert plain == slow(msg)


def test_none_and_nan_and_null_strings_are_told_apart():
    a = msgs.FcuStatus(header=HDR, armed=True, offboard=False, link_ok=True)  # battery None
    b = dataclasses.replace(a, battery_v=math.nan)
    c = dataclasses.replace(a, header=dataclasses.replace(HDR, source="null"))
    assert b'"battery_v":null' in codec.encode(a)
    assert b'"battery_v":"NaN"' in codec.encode(b)
    assert codec.encode(c) == slow(c) and b'"battery_v":null' in codec.encode(c)
    jg = msgs.JointGoals(header=HDR, q=(1.0, math.inf), qd=(0.0, -0.0), gripper=None)
    assert codec.encode(jg).endswith(b'"q":[1.0,"Infinity"],"qd":[0.0,-0.0],"gripper":null}')


def test_a_type_seen_with_nan_keeps_encoding_finite_messages_exactly():
    nan = msgs.AttitudeSample(header=HDR, q_wb=(1.0, 0.0, 0.0, 0.0),
                              omega_b=(math.nan, 0.0, 0.0))
    codec.encode(nan)
    assert msgs.AttitudeSample in codec._NONFINITE_SEEN
    ok = dataclasses.replace(nan, omega_b=(0.1, -0.0, 2))  # an int in a float field, too
    assert codec.encode(ok) == orjson.dumps(ok)
    big = dataclasses.replace(nan, omega_b=(1e308, 1e308, -1e308))  # the sum overflows
    assert codec.encode(big) == orjson.dumps(big)



@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_encode_many_equals_the_messages_encoded_one_by_one(data):
    """A tick's outputs at once (replay): NaN, infinities, None and "null" strings anywhere
    among them, in types seen with NaN before or not."""
    batch = data.draw(st.lists(st.sampled_from(TYPES).flatmap(_strategy), max_size=6))
    joined = b"[" + b",".join([slow(m) for m in batch]) + b"]"
    assert codec.encode_many(batch) == joined
    assert codec.encode_many(batch) == joined  # again, with the types now seen

@pytest.mark.parametrize("cls", TYPES, ids=lambda c: c.__name__)
@settings(max_examples=10, deadline=None)
@given(data=st.data())
def test_fast_decoders_build_the_same_object_as_init(cls, data):
    msg = data.draw(_strategy(cls))
    back = codec.decode(codec.encode(msg), cls)
    assert type(back) is cls and codec.encode(back) == codec.encode(msg)
    # the object is a normal frozen instance: hashable where the fields are, immutable
    with pytest.raises(dataclasses.FrozenInstanceError):
        back.header = HDR


ALL_MSGS = sorted((c for c in vars(msgs).values()
                   if isinstance(c, type) and dataclasses.is_dataclass(c)),
                  key=lambda c: c.__name__)


@pytest.mark.parametrize("cls", ALL_MSGS, ids=lambda c: c.__name__)
@settings(max_examples=10, deadline=None)
@given(data=st.data())
def test_make_builds_the_same_object_as_the_class_call(cls, data):
    """`cls.make(...)`, the per-tick constructor without the class call's keyword dict, gives
    the object `cls(...)` gives (defaults included), frozen like it."""
    msg = data.draw(_strategy(cls))
    every = {f.name: getattr(msg, f.name) for f in dataclasses.fields(cls)}
    made = cls.make(**every)
    assert type(made) is cls and made == msg and codec.encode(made) == codec.encode(msg)
    required = {f.name: every[f.name] for f in dataclasses.fields(cls)
                if f.default is dataclasses.MISSING}
    assert cls.make(**required) == cls(**required)
    first = dataclasses.fields(cls)[0].name
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(made, first, every[first])
