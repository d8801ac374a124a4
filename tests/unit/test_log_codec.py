"""The log codec: every message type round-trips bit exactly, NaN and infinities included."""

from __future__ import annotations

import dataclasses
import math
import struct
import types
import typing

import orjson
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion import msgs
from companion.logging import codec, schemas


def _strategy(hint: typing.Any, finite: bool = False) -> st.SearchStrategy:
    """Random values of any type hint used in companion.msgs."""
    if hint is float:
        return st.floats(allow_nan=not finite, allow_infinity=not finite)
    if hint is bool:
        return st.booleans()
    if hint is int:
        return st.integers(-(2**63), 2**63 - 1)
    if hint is str:
        return st.text(max_size=12)
    if dataclasses.is_dataclass(hint):
        hints = typing.get_type_hints(hint)
        return st.builds(hint, **{f.name: _strategy(hints[f.name], finite)
                                  for f in dataclasses.fields(hint)})
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (types.UnionType, typing.Union):
        # finite=True also leaves None out: the schemas describe the value type (see schemas.py)
        return st.one_of(*[st.none() if a is type(None) else _strategy(a, finite)
                           for a in args if not (finite and a is type(None))])
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return st.lists(_strategy(args[0], finite), max_size=6).map(tuple)
        return st.tuples(*[_strategy(a, finite) for a in args])
    raise TypeError(hint)


def same(a: typing.Any, b: typing.Any) -> bool:
    """Equality that is exact for floats: same type, same bits (all NaNs equal), -0.0 != 0.0."""
    if type(a) is not type(b):
        return False
    if type(a) is float:
        if math.isnan(a):
            return math.isnan(b)
        return struct.pack("<d", a) == struct.pack("<d", b)
    if isinstance(a, tuple):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    if dataclasses.is_dataclass(a):
        return all(same(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a))
    return a == b


ALL_TYPES = sorted(codec.MESSAGE_TYPES.values(), key=lambda c: c.__name__)


def test_every_logged_type_is_known_to_the_codec():
    assert set(msgs.TOPIC) <= set(codec.MESSAGE_TYPES.values())
    assert {"Header", "Outputs", "ImuSample", "TickRecord"} <= set(codec.MESSAGE_TYPES)


@pytest.mark.parametrize("cls", ALL_TYPES, ids=lambda c: c.__name__)
@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_round_trip_is_exact(cls, data):
    msg = data.draw(_strategy(cls))
    encoded = codec.encode(msg)
    back = codec.decode(encoded, cls)
    assert same(back, msg), (msg, back)
    # equal messages give equal bytes: what the determinism of the log rests on
    assert codec.encode(back) == encoded


@settings(max_examples=300, deadline=None)
@given(x=st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True))
def test_any_float_round_trips_in_every_float_position(x):
    h = msgs.Header(stamp_ns=1, recv_ns=2, seq=3, source="t")
    msg = msgs.FcuStatus(header=h, armed=True, offboard=False, link_ok=True, battery_v=x)
    assert same(codec.decode(codec.encode(msg), msgs.FcuStatus).battery_v, x)
    imu = msgs.ImuSample(header=h, gyro_b=(x, -x, 0.0), accel_b=(1.0, x, x))
    assert same(codec.decode(codec.encode(imu), msgs.ImuSample), imu)


HDR = msgs.Header(stamp_ns=1_000_000_007, recv_ns=1_000_500_000, seq=42, source="px4.imu")


def test_golden_bytes_and_nonfinite_spelling():
    imu = msgs.ImuSample(header=HDR, gyro_b=(0.1, math.nan, -0.0),
                         accel_b=(math.inf, -math.inf, 9.80665))
    assert codec.encode(imu) == (
        b'{"header":{"stamp_ns":1000000007,"recv_ns":1000500000,"seq":42,"source":"px4.imu"},'
        b'"gyro_b":[0.1,"NaN",-0.0],"accel_b":["Infinity","-Infinity",9.80665]}'
    )


def test_none_stays_null_and_is_not_confused_with_nan():
    none = msgs.FcuStatus(header=HDR, armed=False, offboard=False, link_ok=True)
    nan = dataclasses.replace(none, battery_v=math.nan)
    assert orjson.loads(codec.encode(none))["battery_v"] is None
    assert orjson.loads(codec.encode(nan))["battery_v"] == "NaN"
    assert codec.decode(codec.encode(none), msgs.FcuStatus).battery_v is None
    assert math.isnan(codec.decode(codec.encode(nan), msgs.FcuStatus).battery_v)


def test_ints_in_float_fields_decode_as_floats():
    sp = msgs.AttitudeSetpoint(header=HDR, q_wb=(1, 0, 0, 0), thrust=0, thrust_n=12)
    back = codec.decode(codec.encode(sp), msgs.AttitudeSetpoint)
    assert back == sp
    assert all(type(v) is float for v in (*back.q_wb, back.thrust, back.thrust_n))


def test_nested_types_come_back_as_dataclasses_and_tuples():
    tick = msgs.TickRecord(header=HDR, tick=7, consumed=(("px4.imu", 41), ("mocap", 3)))
    back = codec.decode(codec.encode(tick), msgs.TickRecord)
    assert back == tick and type(back.header) is msgs.Header
    assert back.consumed == (("px4.imu", 41), ("mocap", 3)) and type(back.consumed[0]) is tuple
    servo = msgs.ServoState(header=HDR, q=(0.1, 0.2), qd=(0.0, -1.5), fresh=(True, False))
    back_s = codec.decode(codec.encode(servo), msgs.ServoState)
    assert back_s == servo and type(back_s.fresh) is tuple


def test_missing_defaulted_field_takes_its_default():
    # a log written before an optional field existed still decodes
    st_ = msgs.FcuStatus(header=HDR, armed=True, offboard=True, link_ok=True, battery_v=15.2)
    d = orjson.loads(codec.encode(st_))
    del d["battery_v"]
    assert codec.decode(orjson.dumps(d), msgs.FcuStatus).battery_v is None


@pytest.mark.parametrize("bad", [
    b'{"header":{"stamp_ns":1,"recv_ns":2,"seq":3,"source":"s"},"gyro_b":[1.0,"nan",0.0],'
    b'"accel_b":[0.0,0.0,0.0]}',  # only the exact spellings are accepted
    b'{"header":{"stamp_ns":1,"recv_ns":2,"seq":3,"source":"s"},"gyro_b":[1.0,0.0],'
    b'"accel_b":[0.0,0.0,0.0]}',  # a Vec3 with two values
    b'{"header":{"stamp_ns":1,"recv_ns":2,"seq":3,"source":"s"},"gyro_b":[1.0,0.0,0.0]}',
])
def test_malformed_input_is_refused(bad):
    with pytest.raises((ValueError, KeyError)):
        codec.decode(bad, msgs.ImuSample)


@pytest.mark.parametrize("cls", ALL_TYPES, ids=lambda c: c.__name__)
@settings(max_examples=15, deadline=None)
@given(data=st.data())
def test_encoded_messages_validate_against_their_schema(cls, data):
    jsonschema = pytest.importorskip("jsonschema")
    # the schema says "number" for floats and optionals (see schemas.py): check finite values
    msg = data.draw(_strategy(cls, finite=True))
    schema = schemas.dataclass_schema(cls)
    assert schema["type"] == "object" and schema["title"] == "companion.msgs." + cls.__name__
    jsonschema.validate(orjson.loads(codec.encode(msg)), schema)


def test_schema_covers_every_field_with_units():
    imu = schemas.dataclass_schema(msgs.ImuSample)
    assert set(imu["properties"]) == {"header", "gyro_b", "accel_b"}
    assert imu["properties"]["gyro_b"]["description"].startswith("rad/s")
    assert imu["properties"]["gyro_b"]["minItems"] == 3
    est = schemas.dataclass_schema(msgs.StateEstimate)["properties"]
    assert est["mocap_age_s"]["description"].startswith("time since")
    assert est["q_wb"]["description"].startswith("unit quaternion (w, x, y, z)")
    assert "NaN" in est["pos_std_m"]["description"]
    for cls in msgs.TOPIC:
        s = schemas.dataclass_schema(cls)
        assert list(s["properties"]) == [f.name for f in dataclasses.fields(cls)]
