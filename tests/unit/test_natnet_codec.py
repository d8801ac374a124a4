"""NatNet codec: golden bytes written out from the documented layout (with struct, independent of
the simulator's encoder), round trips through the encoder, fuzzing, versions, axes."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.adapters.mocap.natnet import (
    NAT_FRAMEOFDATA,
    NAT_MODELDEF,
    NAT_SERVERINFO,
    FrameOfData,
    ModelDef,
    NatNetError,
    Request,
    Response,
    ServerInfo,
    connect_request,
    decode,
    motive_to_world,
)
from companion.dynamics.frames import qrotate
from sim.peers.natnet_server import (
    encode_frame,
    encode_model_def,
    encode_server_info,
    world_to_motive,
)


def pkt(msg_id: int, payload: bytes) -> bytes:
    return struct.pack("<HH", msg_id, len(payload)) + payload


def cstr(s: str) -> bytes:
    return s.encode() + b"\0"


def section(count: int, body: bytes, sized: bool) -> bytes:
    return struct.pack("<i", count) + (struct.pack("<i", len(body)) if sized else b"") + body


RB1 = (5, (0.5, 1.25, -2.0), (0.0, 0.0, 0.0, 1.0), 0.0005, 0x01)
RB2 = (9, (-1.0, 0.75, 3.5), (0.5, -0.5, 0.5, 0.5), 0.001, 0x00)


def rb_bytes(rb) -> bytes:
    i, p, q, err, params = rb
    return struct.pack("<i", i) + struct.pack("<3f", *p) + struct.pack("<4f", *q) + struct.pack(
        "<f", err) + struct.pack("<h", params)


def golden_frame(major: int, minor: int) -> bytes:
    """Every section populated, so that the walk (3.x, 4.0) and the sized skip (4.1+) both run."""
    sized = (major, minor) >= (4, 1)
    ms = cstr("drone") + struct.pack("<i", 2) + struct.pack("<6f", 1, 2, 3, 4, 5, 6)
    legacy = struct.pack("<3f", 7, 8, 9)
    rbs = rb_bytes(RB1) + rb_bytes(RB2)
    skel = struct.pack("<ii", 77, 1) + rb_bytes((78, (0, 0, 0), (0, 0, 0, 1), 0.0, 1))
    asset = (struct.pack("<ii", 3, 1) + rb_bytes((31, (1, 1, 1), (0, 0, 0, 1), 0.0, 1))
             + struct.pack("<i", 1) + struct.pack("<i3ffhf", 32, 0, 0, 0, 0.01, 0, 0.0))
    labeled = b"".join(struct.pack("<i3ffhf", k, 1.0 * k, 2.0, 3.0, 0.014, 0x04, 0.0001)
                       for k in (1, 2))
    plates = struct.pack("<ii", 1, 2) + struct.pack("<if", 1, 10.0) + struct.pack("<if", 1, 11.0)
    devices = struct.pack("<ii", 2, 1) + struct.pack("<iff", 2, 0.5, 0.6)
    body = struct.pack("<i", 123456)
    body += section(1, ms, sized) + section(1, legacy, sized) + section(2, rbs, sized)
    body += section(1, skel, sized)
    if sized:
        body += section(1, asset, sized)
    body += section(2, labeled, sized) + section(1, plates, sized) + section(1, devices, sized)
    body += struct.pack("<II", 0x01020304, 5) + struct.pack("<d", 12.5)
    body += struct.pack("<QQQ", 1_000_000_000_000, 1_000_000_030_000, 1_000_000_060_000)
    if major >= 4:
        body += struct.pack("<II", 1700000000, 123)
    body += struct.pack("<h", 0x02)
    return pkt(NAT_FRAMEOFDATA, body)


def f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


@pytest.mark.parametrize("version", [(3, 0), (3, 1), (4, 0), (4, 1), (4, 2)])
def test_golden_frame(version):
    f = decode(golden_frame(*version), version)
    assert isinstance(f, FrameOfData)
    assert f.frame_number == 123456
    assert [rb.id for rb in f.rigid_bodies] == [5, 9]  # skeleton bones are not top-level bodies
    a, b = f.rigid_bodies
    assert a.pos == (0.5, 1.25, -2.0) and a.quat_xyzw == (0.0, 0.0, 0.0, 1.0)
    assert a.mean_error == f32(0.0005) and a.tracking_valid and not b.tracking_valid
    assert b.quat_xyzw == (0.5, -0.5, 0.5, 0.5)
    assert (f.timecode, f.timecode_sub, f.timestamp_s) == (0x01020304, 5, 12.5)
    assert f.stamp_mid_exposure == 1_000_000_000_000
    assert f.stamp_data_received == 1_000_000_030_000
    assert f.stamp_transmit == 1_000_000_060_000
    assert (f.precision_s, f.precision_frac) == ((1700000000, 123) if version[0] == 4 else (0, 0))
    assert f.models_changed


def test_versions_differ_on_the_wire():
    """A 3.1 frame read as 4.1 (or the other way) must not pass as a frame."""
    for wrote, read in [((3, 1), (4, 1)), ((4, 1), (3, 1)), ((4, 0), (3, 1)), ((4, 1), (4, 0))]:
        with pytest.raises(NatNetError):
            decode(golden_frame(*wrote), read)


@pytest.mark.parametrize("version", [(2, 9), (5, 0), (1, 0)])
def test_unknown_versions_refused(version):
    with pytest.raises(NatNetError) as e:
        decode(golden_frame(4, 1), version)
    assert e.value.kind == "version"


def test_frame_needs_a_version():
    with pytest.raises(NatNetError) as e:
        decode(golden_frame(4, 1), None)
    assert e.value.kind == "version"


def test_encoder_matches_the_layout():
    """The simulator's encoder against bytes written from the layout."""
    for major, minor in [(3, 1), (4, 1)]:
        sized = (major, minor) >= (4, 1)
        body = struct.pack("<i", 42) + section(0, b"", sized) + section(0, b"", sized)
        body += section(1, rb_bytes(RB1), sized) + section(0, b"", sized)
        if sized:
            body += section(0, b"", sized)
        body += section(0, b"", sized) * 3
        body += struct.pack("<IIdQQQ", 0, 0, 2.0, 10, 15, 20)
        if major >= 4:
            body += struct.pack("<II", 0, 0)
        body += struct.pack("<h", 0)
        i, p, q, err, _ = RB1
        got = encode_frame(frame_number=42, bodies=[(i, p, q, err, True)],
                           version=(major, minor, 0, 0), timestamp_s=2.0,
                           stamp_mid_exposure=10, stamp_data_received=15, stamp_transmit=20)
        assert got == pkt(NAT_FRAMEOFDATA, body)


def test_golden_server_info():
    payload = (b"Motive".ljust(256, b"\0") + bytes((3, 1, 2, 0)) + bytes((4, 1, 0, 0))
               + struct.pack("<QHB", 3_312_000, 1511, 1) + bytes((239, 255, 42, 99)))
    info = decode(pkt(NAT_SERVERINFO, payload))
    assert info == ServerInfo("Motive", (3, 1, 2, 0), (4, 1, 0, 0), 3_312_000, 1511, True,
                              "239.255.42.99")
    assert decode(encode_server_info(app_version=(3, 1, 2, 0), clock_hz=3_312_000,
                                     multicast=True)) == info
    old = decode(pkt(NAT_SERVERINFO, payload[:264]))  # pre-3 servers stop after the versions
    assert old.clock_hz is None and old.natnet_version == (4, 1, 0, 0)
    for n in (0, 100, 263, 265, 278):
        with pytest.raises(NatNetError):
            decode(pkt(NAT_SERVERINFO, payload[:n]))


def rb_desc(name: str, i: int, markers: int, major: int) -> bytes:
    out = cstr(name) + struct.pack("<ii3f", i, -1, 0.1, 0.2, 0.3) + struct.pack("<i", markers)
    out += b"".join(struct.pack("<3f", k, k, k) for k in range(markers))
    out += b"".join(struct.pack("<i", k + 1) for k in range(markers))
    if major >= 4:
        out += b"".join(cstr(f"m{k}") for k in range(markers))
    return out


@pytest.mark.parametrize("version", [(3, 1), (4, 0), (4, 1)])
def test_golden_model_def(version):
    major = version[0]
    sized = version >= (4, 1)
    sets = [
        (0, cstr("all") + struct.pack("<i", 2) + cstr("a") + cstr("b")),
        (1, rb_desc("drone", 5, 3, major)),
        (2, cstr("walker") + struct.pack("<ii", 70, 1) + rb_desc("hip", 71, 0, major)),
        (5, cstr("cam1") + struct.pack("<3f4f", 0, 1, 2, 0, 0, 0, 1)),
        (4, struct.pack("<i", 3) + cstr("daq") + cstr("SN1") + struct.pack("<ii", 1, 2)
         + struct.pack("<i", 1) + cstr("ch0")),
        (3, struct.pack("<i", 4) + cstr("FP1") + struct.pack("<163f", *range(163))
         + struct.pack("<i", 2) + cstr("Fx") + cstr("Fy")),
        (1, rb_desc("box", 9, 0, major)),
    ]
    if sized:
        sets.insert(3, (6, b"\x01" * 17))  # an asset: skipped by its size
    body = struct.pack("<i", len(sets))
    for kind, data in sets:
        body += struct.pack("<i", kind) + (struct.pack("<i", len(data)) if sized else b"") + data
    md = decode(pkt(NAT_MODELDEF, body), version)
    assert isinstance(md, ModelDef) and md.complete
    assert [(d.name, d.id, d.parent_id) for d in md.rigid_bodies] == [("drone", 5, -1),
                                                                      ("box", 9, -1)]
    assert md.rigid_bodies[0].offset == (f32(0.1), f32(0.2), f32(0.3))


def test_model_def_stops_at_an_unknown_type_before_4_1():
    body = struct.pack("<i", 2) + struct.pack("<i", 1) + rb_desc("drone", 5, 0, 3)
    body += struct.pack("<i", 42) + b"????"
    md = decode(pkt(NAT_MODELDEF, body), (3, 1))
    assert not md.complete and [d.name for d in md.rigid_bodies] == ["drone"]


def test_encoder_model_def_round_trip():
    for v in [(3, 1, 0, 0), (4, 0, 0, 0), (4, 1, 0, 0)]:
        md = decode(encode_model_def({1: "drone", 2: "ground"}, v), v)
        assert [(d.id, d.name) for d in md.rigid_bodies] == [(1, "drone"), (2, "ground")]


def test_requests_decode():
    r = decode(connect_request((4, 1, 0, 0)))
    assert isinstance(r, Request) and r.payload[:4] == b"Ping" and r.payload[265:269] == bytes(
        (4, 1, 0, 0))


def test_header_checks():
    good = golden_frame(4, 1)
    with pytest.raises(NatNetError) as e:
        decode(struct.pack("<HH", 0x55AA, 0) + b"", (4, 1))
    assert e.value.kind == "foreign"
    with pytest.raises(NatNetError) as e:
        decode(good + b"\0", (4, 1))
    assert e.value.kind == "malformed"
    with pytest.raises(NatNetError) as e:
        decode(good[:3], (4, 1))
    assert e.value.kind == "truncated"


def test_counts_checked_before_looping():
    body = struct.pack("<i", 1) + struct.pack("<i", -1)
    with pytest.raises(NatNetError) as e:
        decode(pkt(NAT_FRAMEOFDATA, body + b"\0" * 64), (3, 1))
    assert e.value.kind == "malformed"
    body = struct.pack("<ii", 1, 0) + struct.pack("<ii", 0, 0) + struct.pack("<i", 2**31 - 1)
    with pytest.raises(NatNetError) as e:
        decode(pkt(NAT_FRAMEOFDATA, body + b"\0" * 64), (3, 1))
    assert e.value.kind == "truncated"


def test_rigid_body_section_size_checked():
    frame = bytearray(golden_frame(4, 1))
    # the rigid-body section's size field sits after the frame number and two sized sections
    ms_len = len(cstr("drone")) + 4 + 24
    off = 4 + 4 + 8 + ms_len + 8 + 12 + 4
    assert struct.unpack_from("<i", frame, off)[0] == 2 * 38
    struct.pack_into("<i", frame, off, 2 * 38 - 2)
    with pytest.raises(NatNetError) as e:
        decode(bytes(frame), (4, 1))
    assert e.value.kind == "malformed"


@pytest.mark.parametrize("version", [(3, 1), (4, 0), (4, 1)])
def test_every_truncation_rejected(version):
    frame = golden_frame(*version)
    for n in range(len(frame)):
        cut = frame[:n]
        with pytest.raises(NatNetError):
            decode(cut, version)  # the header's size no longer matches
        if n >= 4:  # and with the size field rewritten to match the cut
            with pytest.raises(NatNetError):
                decode(struct.pack("<HH", NAT_FRAMEOFDATA, n - 4) + cut[4:], version)


def only_natnet_error(data: bytes, version) -> None:
    try:
        msg = decode(data, version)
    except NatNetError as e:
        assert e.kind in ("truncated", "malformed", "version", "foreign")
        return
    assert isinstance(msg, ServerInfo | FrameOfData | ModelDef | Response | Request)


VERSIONS = st.sampled_from([None, (3, 0), (3, 1), (4, 0), (4, 1), (4, 2), (2, 6), (5, 0)])


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=600), VERSIONS)
def test_arbitrary_bytes_raise_only_natnet_error(data, version):
    only_natnet_error(data, version)


@settings(max_examples=600, deadline=None)
@given(st.sampled_from([NAT_FRAMEOFDATA, NAT_MODELDEF, NAT_SERVERINFO]),
       st.binary(max_size=400), VERSIONS)
def test_arbitrary_payloads_behind_a_valid_header(msg_id, payload, version):
    only_natnet_error(pkt(msg_id, payload), version)


@settings(max_examples=600, deadline=None)
@given(st.sampled_from([(3, 1), (4, 0), (4, 1)]), st.data())
def test_mutated_frames(version, data):
    frame = bytearray(golden_frame(*version))
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(4, len(frame) - 1))
        frame[i] = data.draw(st.integers(0, 255))
    only_natnet_error(bytes(frame), version)


floats = st.floats(-100.0, 100.0, allow_nan=False, width=32)
bodies = st.lists(st.tuples(st.integers(-2**31, 2**31 - 1), st.tuples(floats, floats, floats),
                            st.tuples(floats, floats, floats, floats),
                            st.floats(0.0, 0.0078125, width=32), st.booleans()), max_size=8)


@settings(max_examples=200, deadline=None)
@given(bodies, st.sampled_from([(3, 0, 0, 0), (3, 1, 0, 0), (4, 0, 0, 0), (4, 1, 0, 0)]),
       st.integers(0, 2**31 - 1), st.integers(0, 2**62), st.integers(0, 10**9))
def test_round_trip(rbs, version, fn, mid, lat):
    data = encode_frame(frame_number=fn, bodies=rbs, version=version, timestamp_s=mid * 1e-7,
                        stamp_mid_exposure=mid, stamp_data_received=mid + lat // 2,
                        stamp_transmit=mid + lat, marker_sets=[("x", [b[1] for b in rbs])])
    f = decode(data, version[:2])
    assert f.frame_number == fn and f.stamp_transmit - f.stamp_mid_exposure == lat
    assert [(r.id, r.pos, r.quat_xyzw, r.mean_error, r.tracking_valid) for r in f.rigid_bodies] \
        == [tuple(b) for b in rbs]


# ------------------------------------------------------------------------------------ axes
def qaxis(axis, angle):
    s = math.sin(angle / 2)
    return (math.cos(angle / 2), axis[0] * s, axis[1] * s, axis[2] * s)


def close(a, b, tol=1e-12):
    return all(abs(x - y) < tol for x, y in zip(a, b, strict=True))


def test_axes_closed_forms():
    up = motive_to_world((0.0, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0))
    assert close(up[0], (0.0, 0.0, 1.0))  # Motive's up is our up
    assert close(motive_to_world((0.0, 0.0, 1.0), (0, 0, 0, 1))[0], (0.0, -1.0, 0.0))
    assert close(motive_to_world((2.0, 0.0, 0.0), (0, 0, 0, 1))[0], (2.0, 0.0, 0.0))
    th = 0.7
    s, c = math.sin(th / 2), math.cos(th / 2)
    # a turn about Motive's up (y) is a yaw about our z, same sense
    assert close(motive_to_world((0, 0, 0), (0.0, s, 0.0, c))[1], (c, 0.0, 0.0, s))
    # about Motive's x: about our x; about Motive's z (toward the viewer): about our -y
    assert close(motive_to_world((0, 0, 0), (s, 0.0, 0.0, c))[1], (c, s, 0.0, 0.0))
    assert close(motive_to_world((0, 0, 0), (0.0, 0.0, s, c))[1], (c, 0.0, -s, 0.0))
    # z-up streaming: unchanged
    assert close(motive_to_world((1, 2, 3), (0, 0, s, c), "z")[0], (1, 2, 3))
    assert close(motive_to_world((1, 2, 3), (0, 0, s, c), "z")[1], (c, 0, 0, s))


def c_map(v):
    return (v[0], -v[2], v[1])


@settings(max_examples=100, deadline=None)
@given(st.tuples(*[st.floats(-1, 1)] * 3).filter(lambda a: sum(x * x for x in a) > 0.01),
       st.floats(-math.pi, math.pi), st.tuples(*[st.floats(-5, 5)] * 3))
def test_axes_conjugation(axis, angle, v):
    """C (R_m v) == R_w (C v): the same physical rotation seen in both frames."""
    n = math.sqrt(sum(x * x for x in axis))
    w, x, y, z = qaxis([a / n for a in axis], angle)
    q_w = motive_to_world((0.0, 0.0, 0.0), (x, y, z, w))[1]
    lhs = c_map(qrotate((w, x, y, z), v))
    rhs = qrotate(q_w, c_map(v))
    assert close(lhs, rhs, 1e-9)
    # and the server's inverse map brings it back
    for up in ("y", "z"):
        p_m, q_m = world_to_motive(v, q_w, up)
        p_w, q_back = motive_to_world(p_m, q_m, up)
        assert close(p_w, v, 1e-12) and close(q_back, q_w, 1e-12)


def test_degenerate_poses_refused():
    assert motive_to_world((0, 0, 0), (0.0, 0.0, 0.0, 0.0)) is None
    assert motive_to_world((math.nan, 0, 0), (0, 0, 0, 1)) is None
    assert motive_to_world((0, 0, 0), (math.inf, 0, 0, 1)) is None
