"""OptiTrack NatNet 3.x / 4.x: a pure codec (bytes -> typed messages) and `NatNetSource`.

Why our own parser. PyPI has `natnet` 0.3.0 (TimSchneider42/python-natnet-client),
`new-natnet-client` 4.1.2, `natnetsdk` 4.1.1 (the vendor's sample client repackaged),
`NatNetClient` 0.8.3 (2018), `optirx` 0.3 (2016) and `optitrack` (a C++ wrapper for Python 3.12
only). We read them: all run
their own threads and print; all raise `struct.error` / `UnicodeDecodeError` out of their reader on
malformed input (python-natnet-client issue 6 and PR 5: crashes against Motive 3.3 / NatNet 4.2,
"fixed" by swallowing exceptions); none keeps the SERVERINFO high-resolution clock frequency, which
the latency needs; `natnet` reads uint64 as native "L" (4 bytes on Windows) and skips NatNet 4's
precision timestamp, so its 4.x frame params are read from the wrong bytes; `new-natnet-client`
re-slices the packet per field. None is async, counts drops or is tested against malformed input.
So the codec is ours, from the documented layout (NatNetTypes.h and the SDK's sample clients).

Wire format (little endian). Packet: uint16 message id, uint16 payload size, payload.
- SERVERINFO: char[256] app name, uint8[4] app version, uint8[4] NatNet version, then (NatNet 3+)
  uint64 high-res clock frequency (ticks/s), uint16 data port, uint8 multicast, uint8[4] group.
- FRAMEOFDATA: int32 frame number; sections, each an int32 count followed (NatNet >= 4.1) by an
  int32 byte size of the section's data: marker sets (name, count, xyz...), legacy markers (xyz),
  rigid bodies (int32 id, float xyz, float qx qy qz qw, float mean marker error, int16 params:
  0x01 = tracking valid), skeletons (id, rigid bodies), assets (4.1+), labeled markers (id, xyz,
  size, params, residual), force plates and devices (id, channels of float frames); suffix:
  uint32 timecode, uint32 subframe, double timestamp, uint64 camera mid-exposure, camera data
  received and transmit stamps (high-res ticks), then (4.x) uint32 precision seconds and fraction,
  int16 frame params (0x02 = tracked models changed).
- MODELDEF: int32 dataset count; each an int32 type (0 marker set, 1 rigid body, 2 skeleton,
  3 force plate, 4 device, 5 camera, 6 asset) and (4.1+) an int32 byte size. Rigid body: name,
  int32 id, int32 parent id, float xyz offset, int32 marker count, marker offsets, active labels,
  (4.0+) marker names.
Sections we do not need are skipped by their byte size in 4.1+ (what the sizes are for); in 3.x
and 4.0 they are walked. Every read is bounds-checked: `decode` raises only `NatNetError`, whose
`kind` is "truncated", "malformed", "version" or "foreign". A packet whose size field disagrees
with the datagram, or that has bytes left after its last field, is refused: a misparse must not
pass as a pose. Supported NatNet versions: 3.x (Motive 2.x) and 4.x (Motive 3.x).

Axes. Motive streams y-up by default: right-handed, x, y up, z toward the viewer. Our world is z
up; the map is the rotation of +90 deg about x: x_w = x_m, y_w = -z_m, z_w = y_m. The rigid body's
own axes are taken to follow the same map (define the body in Motive with the vehicle level, nose
along Motive's +x), so R_wb = C R_mb C^T, and for the quaternion that is (w, v) -> (w, C v):
q_wb = (qw, qx, -qz, qy). With Motive's "Up Axis: Z" streaming (`up_axis="z"`) the map is the
identity.

Time. stamp_ns = recv_ns - (transmit - mid-exposure) / clock frequency: the capture-to-send
latency the frame itself reports (the network leg on top of it is not known and not included).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import socket
import struct
from collections.abc import Sequence
from dataclasses import dataclass

from companion.adapters.ports import Put
from companion.core.clock import Clock, MonotonicClock
from companion.msgs import Header, MocapPose

NAT_CONNECT = 0
NAT_SERVERINFO = 1
NAT_REQUEST = 2
NAT_RESPONSE = 3
NAT_REQUEST_MODELDEF = 4
NAT_MODELDEF = 5
NAT_REQUEST_FRAMEOFDATA = 6
NAT_FRAMEOFDATA = 7
NAT_MESSAGESTRING = 8
NAT_DISCONNECT = 9
NAT_KEEPALIVE = 10
NAT_UNRECOGNIZED_REQUEST = 100
KNOWN_IDS = frozenset(range(11)) | {NAT_UNRECOGNIZED_REQUEST}
_REQUEST_IDS = frozenset({NAT_CONNECT, NAT_REQUEST, NAT_REQUEST_MODELDEF, NAT_REQUEST_FRAMEOFDATA,
                          NAT_DISCONNECT, NAT_KEEPALIVE})

MULTICAST_GROUP = "239.255.42.99"
COMMAND_PORT = 1510
DATA_PORT = 1511
SUPPORTED_MAJOR = (3, 4)

Vec3 = tuple[float, float, float]

_HDR = struct.Struct("<HH")
_I32 = struct.Struct("<i")
_I32X2 = struct.Struct("<ii")
_RB = struct.Struct("<i3f4ffH")  # id, xyz, qx qy qz qw, mean error, params: 38 bytes
_SUFFIX3 = struct.Struct("<IIdQQQH")
_SUFFIX4 = struct.Struct("<IIdQQQIIH")
_SERVER_TAIL = struct.Struct("<QHB4B")
_RB_DESC = struct.Struct("<ii3f")
_XYZ = 12
_LABELED_MARKER = 26  # id, xyz, size, params, residual (NatNet 3+)
_ASSET_MARKER = 26
_SERVERINFO_OLD = 264
_SERVERINFO_FULL = 264 + _SERVER_TAIL.size


class NatNetError(Exception):
    """The only exception `decode` raises. `kind`: truncated | malformed | version | foreign."""

    def __init__(self, kind: str, detail: str):
        super().__init__(f"{kind}: {detail}")
        self.kind = kind


# ------------------------------------------------------------------------------------ messages
@dataclass(frozen=True, slots=True)
class ServerInfo:
    app_name: str
    app_version: tuple[int, int, int, int]
    natnet_version: tuple[int, int, int, int]
    clock_hz: int | None  # high-res clock ticks per second; None from a pre-3 server
    data_port: int | None
    multicast: bool | None
    multicast_group: str | None


@dataclass(frozen=True, slots=True)
class RigidBody:
    id: int
    pos: Vec3  # as streamed (Motive axes, metres)
    quat_xyzw: tuple[float, float, float, float]  # as streamed, x y z w
    mean_error: float  # m
    params: int

    @property
    def tracking_valid(self) -> bool:
        return bool(self.params & 0x01)


@dataclass(frozen=True, slots=True)
class FrameOfData:
    frame_number: int
    rigid_bodies: tuple[RigidBody, ...]
    timecode: int
    timecode_sub: int
    timestamp_s: float
    stamp_mid_exposure: int  # high-res clock ticks
    stamp_data_received: int
    stamp_transmit: int
    precision_s: int  # NatNet 4.x PTP time, 0 when not used
    precision_frac: int
    params: int

    @property
    def models_changed(self) -> bool:
        return bool(self.params & 0x02)


@dataclass(frozen=True, slots=True)
class RigidBodyDesc:
    name: str
    id: int
    parent_id: int
    offset: Vec3


@dataclass(frozen=True, slots=True)
class ModelDef:
    rigid_bodies: tuple[RigidBodyDesc, ...]
    complete: bool  # False: a pre-4.1 dataset type we cannot size stopped the walk


@dataclass(frozen=True, slots=True)
class Response:
    msg_id: int  # NAT_RESPONSE, NAT_MESSAGESTRING or NAT_UNRECOGNIZED_REQUEST
    payload: bytes


@dataclass(frozen=True, slots=True)
class Request:
    """A client -> server message (what the server side decodes)."""

    msg_id: int
    payload: bytes


Message = ServerInfo | FrameOfData | ModelDef | Response | Request


# -------------------------------------------------------------------------------------- decode
def decode_header(data: bytes) -> tuple[int, int]:
    """(message id, payload size) after checking them against the datagram."""
    n = len(data)
    if n < 4:
        raise NatNetError("truncated", f"{n} bytes, no header")
    msg_id, size = _HDR.unpack_from(data)
    if msg_id not in KNOWN_IDS:
        raise NatNetError("foreign", f"message id {msg_id}")
    if n < 4 + size:
        raise NatNetError("truncated", f"payload {n - 4} of {size} bytes")
    if n > 4 + size:
        raise NatNetError("malformed", f"{n - 4 - size} bytes after the payload")
    return msg_id, size


def check_version(version: tuple[int, ...]) -> tuple[int, int]:
    if len(version) < 2 or version[0] not in SUPPORTED_MAJOR:
        raise NatNetError("version", f"NatNet {'.'.join(map(str, version))} not supported")
    return version[0], version[1]


def decode(data: bytes, version: tuple[int, ...] | None = None) -> Message:
    """Decode one datagram. Frames and model definitions need the server's NatNet version."""
    if not isinstance(data, bytes):
        data = bytes(data)
    msg_id, _ = decode_header(data)
    try:
        if msg_id == NAT_FRAMEOFDATA:
            return _frame(data, *_need(version))
        if msg_id == NAT_SERVERINFO:
            return _server_info(data)
        if msg_id == NAT_MODELDEF:
            return _model_def(data, *_need(version))
    except struct.error as e:  # a fixed-size read past the end
        raise NatNetError("truncated", str(e)) from None
    if msg_id in _REQUEST_IDS:
        return Request(msg_id, data[4:])
    return Response(msg_id, data[4:])


def _need(version: tuple[int, ...] | None) -> tuple[int, int]:
    if version is None:
        raise NatNetError("version", "unknown until the server's SERVERINFO arrives")
    return check_version(version)


def _count(data: bytes, o: int, min_item: int) -> tuple[int, int]:
    (n,) = _I32.unpack_from(data, o)
    o += 4
    if n < 0:
        raise NatNetError("malformed", f"count {n} at {o - 4}")
    if n * min_item > len(data) - o:  # refuse absurd counts before looping over them
        raise NatNetError("truncated", f"count {n} of {min_item}-byte items at {o - 4}")
    return n, o


def _size(data: bytes, o: int) -> tuple[int, int]:
    (n,) = _I32.unpack_from(data, o)
    o += 4
    if n < 0 or n > len(data) - o:
        raise NatNetError("truncated" if n > 0 else "malformed", f"section size {n} at {o - 4}")
    return n, o


def _cstr(data: bytes, o: int) -> tuple[str, int]:
    end = data.find(b"\0", o)
    if end < 0:
        raise NatNetError("truncated", f"unterminated string at {o}")
    return data[o:end].decode("utf-8", "replace"), end + 1


def _skip_cstr(data: bytes, o: int) -> int:
    end = data.find(b"\0", o)
    if end < 0:
        raise NatNetError("truncated", f"unterminated string at {o}")
    return end + 1


def _section(data: bytes, o: int, sized: bool, min_item: int) -> tuple[int, int, int]:
    """count, offset of the items, and the section end if sized (else -1)."""
    n, o = _count(data, o, min_item)
    if not sized:
        return n, o, -1
    size, o = _size(data, o)
    return n, o, o + size


def _rigid_bodies(data: bytes, o: int, n: int) -> tuple[list[RigidBody], int]:
    out = []
    unpack = _RB.unpack_from
    for _ in range(n):
        i, x, y, z, qx, qy, qz, qw, err, params = unpack(data, o)
        out.append(RigidBody(i, (x, y, z), (qx, qy, qz, qw), err, params))
        o += 38
    return out, o


def _channels(data: bytes, o: int) -> int:
    """Skip force plates or devices: id, channel count, per channel a frame count and floats."""
    n, o = _count(data, o, 8)
    for _ in range(n):
        o += 4  # id
        nch, o = _count(data, o, 4)
        for _ in range(nch):
            nf, o = _count(data, o, 4)
            o += 4 * nf
    return o


def _frame(data: bytes, major: int, minor: int) -> FrameOfData:
    sized = (major, minor) >= (4, 1)
    (frame_number,) = _I32.unpack_from(data, 4)
    o = 8

    # marker sets
    n, o, end = _section(data, o, sized, 5)
    if sized:
        o = end
    else:
        for _ in range(n):
            o = _skip_cstr(data, o)
            nm, o = _count(data, o, _XYZ)
            o += _XYZ * nm
    # legacy unlabeled markers
    n, o, end = _section(data, o, sized, _XYZ)
    o = end if sized else o + _XYZ * n
    # rigid bodies
    n, o, end = _section(data, o, sized, 38)
    start = o
    bodies, o = _rigid_bodies(data, o, n)
    if sized and o != end:
        raise NatNetError("malformed", f"rigid-body section of {end - start} bytes, {n} bodies")
    # skeletons
    n, o, end = _section(data, o, sized, 8)
    if sized:
        o = end
    else:
        for _ in range(n):
            nrb, o = _count(data, o + 4, 38)
            o += 38 * nrb
    # assets (4.1+ only, always sized)
    if sized:
        _, o, end = _section(data, o, True, 12)
        o = end
    # labeled markers
    n, o, end = _section(data, o, sized, _LABELED_MARKER)
    o = end if sized else o + _LABELED_MARKER * n
    # force plates, devices
    for _ in range(2):
        if sized:
            _, o, end = _section(data, o, True, 8)
            o = end
        else:
            o = _channels(data, o)
    # suffix
    sfx = _SUFFIX4 if major >= 4 else _SUFFIX3
    v = sfx.unpack_from(data, o)
    o += sfx.size
    if o != len(data):
        raise NatNetError("malformed", f"{len(data) - o} bytes after the frame suffix")
    if major >= 4:
        tc, tcs, ts, mid, rcv, tx, ps, pf, params = v
    else:
        tc, tcs, ts, mid, rcv, tx, params = v
        ps = pf = 0
    return FrameOfData(frame_number, tuple(bodies), tc, tcs, ts, mid, rcv, tx, ps, pf, params)


def _server_info(data: bytes) -> ServerInfo:
    n = len(data) - 4
    if n != _SERVERINFO_OLD and n < _SERVERINFO_FULL:
        raise NatNetError("truncated", f"server info of {n} bytes")
    name = data[4:260].split(b"\0", 1)[0].decode("utf-8", "replace")
    app = tuple(data[260:264])
    nn = tuple(data[264:268])
    if n == _SERVERINFO_OLD:
        return ServerInfo(name, app, nn, None, None, None, None)
    hz, port, mc, g0, g1, g2, g3 = _SERVER_TAIL.unpack_from(data, 268)
    return ServerInfo(name, app, nn, hz or None, port, bool(mc), f"{g0}.{g1}.{g2}.{g3}")


def _rb_desc(data: bytes, o: int, major: int) -> tuple[RigidBodyDesc, int]:
    name, o = _cstr(data, o)
    i, parent, x, y, z = _RB_DESC.unpack_from(data, o)
    o += _RB_DESC.size
    nm, o = _count(data, o, 16)
    o += 16 * nm  # offsets and active labels
    if major >= 4:
        for _ in range(nm):
            o = _skip_cstr(data, o)
    return RigidBodyDesc(name, i, parent, (x, y, z)), o


def _model_def(data: bytes, major: int, minor: int) -> ModelDef:
    sized = (major, minor) >= (4, 1)
    n, o = _count(data, 4, 8 if sized else 4)
    bodies: list[RigidBodyDesc] = []
    for _ in range(n):
        (kind,) = _I32.unpack_from(data, o)
        o += 4
        if sized:
            size, o = _size(data, o)
            end = o + size
            if kind == 1:
                desc, o = _rb_desc(data, o, major)
                if o > end:
                    raise NatNetError("malformed", "rigid-body description overruns its size")
                bodies.append(desc)
            o = end
            continue
        if kind == 0:  # marker set: name, marker names
            o = _skip_cstr(data, o)
            nm, o = _count(data, o, 1)
            for _ in range(nm):
                o = _skip_cstr(data, o)
        elif kind == 1:
            desc, o = _rb_desc(data, o, major)
            bodies.append(desc)
        elif kind == 2:  # skeleton: name, id, bone descriptions (not top-level bodies)
            o = _skip_cstr(data, o) + 4
            nb, o = _count(data, o, 21)
            for _ in range(nb):
                _, o = _rb_desc(data, o, major)
        elif kind == 3:  # force plate: id, serial, w, l, origin, 12x12 cal, 4x3 corners, ...
            o = _skip_cstr(data, o + 4) + 4 * (2 + 3 + 144 + 12 + 2)
            nch, o = _count(data, o, 1)
            for _ in range(nch):
                o = _skip_cstr(data, o)
        elif kind == 4:  # device: id, name, serial, type, channel type, channel names
            o = _skip_cstr(data, _skip_cstr(data, o + 4)) + 8
            nch, o = _count(data, o, 1)
            for _ in range(nch):
                o = _skip_cstr(data, o)
        elif kind == 5:  # camera: name, xyz, quaternion
            o = _skip_cstr(data, o) + 28
        else:
            return ModelDef(tuple(bodies), False)
        if o > len(data):
            raise NatNetError("truncated", "model definition runs past the packet")
    if o != len(data):
        raise NatNetError("malformed", f"{len(data) - o} bytes after the model definitions")
    return ModelDef(tuple(bodies), True)


# -------------------------------------------------------------------------------------- encode
def encode_request(msg_id: int, payload: bytes = b"") -> bytes:
    return _HDR.pack(msg_id, len(payload)) + payload


def connect_request(version: tuple[int, int, int, int] = (4, 1, 0, 0)) -> bytes:
    """NAT_CONNECT as the SDK sends it: "Ping", padding, the wanted NatNet version at 265."""
    body = bytearray(270)
    body[0:4] = b"Ping"
    body[265:269] = bytes(version)
    return encode_request(NAT_CONNECT, bytes(body) + b"\0")


# ------------------------------------------------------------------------------------------ axes
def motive_to_world(pos: Vec3, quat_xyzw: tuple[float, float, float, float],
                    up_axis: str = "y") -> tuple[Vec3, tuple[float, float, float, float]] | None:
    """Motive's streamed pose -> (p_w, q_wb w-first, unit). None if not finite or zero."""
    x, y, z = pos
    qx, qy, qz, qw = quat_xyzw
    if up_axis == "y":
        p = (x, -z, y)
        q = (qw, qx, -qz, qy)
    else:
        p = (x, y, z)
        q = (qw, qx, qy, qz)
    nq = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if not (nq > 1e-6 and math.isfinite(nq) and math.isfinite(x + y + z)):
        return None
    return p, (q[0] / nq, q[1] / nq, q[2] / nq, q[3] / nq)


# ------------------------------------------------------------------------------------- adapter
_COUNTERS = ("packets", "frames", "poses", "truncated", "malformed", "version", "foreign",
             "no_server_info", "server_info", "modeldefs", "responses", "stale", "frames_lost",
             "unresolved", "bad_value", "bad_timestamps", "send_errors")


class _Endpoint(asyncio.DatagramProtocol):
    def __init__(self, owner: NatNetSource):
        self.owner = owner

    def datagram_received(self, data: bytes, addr) -> None:
        self.owner.on_datagram(data, addr)

    def error_received(self, exc: Exception) -> None:  # e.g. ICMP port unreachable: keep going
        self.owner.c["send_errors"] += 1


class NatNetSource:
    """`MocapSource` over NatNet: one `MocapPose` per selected rigid body and frame.

    Unicast: CONNECT, REQUEST_MODELDEF and keep-alives go from one socket to the server's command
    port; Motive answers there and streams frames back to that socket. Multicast: frames arrive on
    `data_port` of `multicast_group` (joined on `local`); the command socket is still used to
    learn the NatNet version and the clock frequency. Only packets from the server's address are
    accepted. `bodies`: ids and/or names (resolved from the model definitions; re-requested when a
    frame says the tracked models changed); None selects every rigid body.
    """

    def __init__(self, *, server: str = "127.0.0.1", local: str = "0.0.0.0",
                 command_port: int = COMMAND_PORT, data_port: int = DATA_PORT,
                 multicast: bool = False, multicast_group: str = MULTICAST_GROUP,
                 bodies: Sequence[int | str] | None = None, up_axis: str = "y",
                 clock: Clock | None = None, natnet_version: tuple[int, int] | None = None,
                 keepalive_s: float = 1.0, retry_s: float = 0.5,
                 default_latency_s: float = 0.0, source: str = "mocap"):
        if up_axis not in ("y", "z"):
            raise ValueError(f"up_axis must be 'y' or 'z', not {up_axis!r}")
        if natnet_version is not None:
            check_version(natnet_version)
        self.server, self.local = server, local
        self.command_port, self.data_port = command_port, data_port
        self.multicast, self.multicast_group = multicast, multicast_group
        self.up_axis = up_axis
        self.clock = clock or MonotonicClock()
        self.keepalive_s, self.retry_s = keepalive_s, retry_s
        self.default_latency_ns = round(default_latency_s * 1e9)
        self.source = source
        self.version: tuple[int, int] | None = (
            tuple(natnet_version[:2]) if natnet_version else None)
        self.server_info: ServerInfo | None = None
        self.names: dict[str, int] = {}  # rigid-body name -> streaming id
        self.last_latency_s: float | None = None
        self.c = dict.fromkeys(_COUNTERS, 0)
        ids = [b for b in bodies or () if isinstance(b, int)]
        self._want_ids = frozenset(ids)
        self._want_names = tuple(b for b in bodies or () if isinstance(b, str))
        self._select: frozenset[int] | None = None if bodies is None else self._want_ids
        self._unresolved = bool(self._want_names)
        self._need_modeldef = bool(self._want_names)
        self._server_ip: str | None = None
        self._last_frame: int | None = None
        self._seq = 0
        self._put: Put | None = None
        self._cmd: asyncio.DatagramTransport | None = None

    def counters(self) -> dict[str, int]:
        return dict(self.c)

    # ---------------------------------------------------------------- reading
    async def run(self, put: Put) -> None:
        loop = asyncio.get_running_loop()
        self._put = put
        info = await loop.getaddrinfo(self.server, None, family=socket.AF_INET,
                                      type=socket.SOCK_DGRAM)
        self._server_ip = info[0][4][0]
        transports = []
        try:
            cmd = self._socket()
            cmd.bind((self.local, 0))
            self._cmd, _ = await loop.create_datagram_endpoint(lambda: _Endpoint(self), sock=cmd)
            transports.append(self._cmd)
            if self.multicast:
                data_t, _ = await loop.create_datagram_endpoint(
                    lambda: _Endpoint(self), sock=self._multicast_socket())
                transports.append(data_t)
            await self._command_loop(loop)
        finally:
            for t in transports:
                t.close()
            self._cmd = None

    @staticmethod
    def _socket() -> socket.socket:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        with contextlib.suppress(OSError):  # room for many frames if the loop stalls (GC, a tick)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        return s

    def _multicast_socket(self) -> socket.socket:
        s = self._socket()
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # several clients on one host
        s.bind(("", self.data_port))
        s.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                     socket.inet_aton(self.multicast_group) + socket.inet_aton(self.local))
        return s

    async def _command_loop(self, loop: asyncio.AbstractEventLoop) -> None:
        next_connect = next_keepalive = next_modeldef = loop.time()
        while True:
            now = loop.time()
            if self.server_info is None and now >= next_connect:
                self._send(connect_request())  # also subscribes us in unicast
                next_connect = now + self.retry_s
            elif self.server_info is not None and not self.multicast and now >= next_keepalive:
                self._send(encode_request(NAT_KEEPALIVE))
                next_keepalive = now + self.keepalive_s
            if self._need_modeldef and self.server_info is not None and now >= next_modeldef:
                self._send(encode_request(NAT_REQUEST_MODELDEF))
                next_modeldef = now + self.retry_s
            await asyncio.sleep(min(self.retry_s, self.keepalive_s) / 2)

    def _send(self, data: bytes) -> None:
        if self._cmd is not None:
            self._cmd.sendto(data, (self._server_ip, self.command_port))

    # ---------------------------------------------------------------- decoding
    def on_datagram(self, data: bytes, addr) -> None:
        recv_ns = self.clock.now_ns()
        c = self.c
        c["packets"] += 1
        if addr[0] != self._server_ip:
            c["foreign"] += 1
            return
        try:
            msg = decode(data, self.version)
        except NatNetError as e:
            if e.kind == "version" and self.version is None:
                c["no_server_info"] += 1
            else:
                c[e.kind] += 1
            return
        if isinstance(msg, FrameOfData):
            self._on_frame(msg, recv_ns)
        elif isinstance(msg, ServerInfo):
            self._on_server_info(msg)
        elif isinstance(msg, ModelDef):
            self._on_model_def(msg)
        elif isinstance(msg, Response):
            c["responses"] += 1
        else:  # a request: another client's traffic, not for us
            c["foreign"] += 1

    def _on_server_info(self, info: ServerInfo) -> None:
        try:
            version = check_version(info.natnet_version)
        except NatNetError:
            self.c["version"] += 1
            return
        self.c["server_info"] += 1
        self.server_info = info
        self.version = version

    def _on_model_def(self, md: ModelDef) -> None:
        self.c["modeldefs"] += 1
        self.names = {d.name: d.id for d in md.rigid_bodies}
        if self._select is not None:
            found = [self.names[n] for n in self._want_names if n in self.names]
            self._select = self._want_ids | frozenset(found)
            self._unresolved = len(found) < len(self._want_names)
        self._need_modeldef = self._unresolved

    def _latency_ns(self, f: FrameOfData) -> int:
        hz = self.server_info.clock_hz if self.server_info else None
        if hz and f.stamp_transmit > 0 and f.stamp_mid_exposure <= f.stamp_transmit:
            lat = round((f.stamp_transmit - f.stamp_mid_exposure) * 1e9 / hz)
            if lat < 1_000_000_000:  # a second of latency is a broken clock, not a frame
                self.last_latency_s = lat * 1e-9
                return lat
        self.c["bad_timestamps"] += 1
        return self.default_latency_ns

    def _on_frame(self, f: FrameOfData, recv_ns: int) -> None:
        c = self.c
        last = self._last_frame
        if last is not None:
            d = f.frame_number - last
            if -1000 < d <= 0:  # duplicate or reordered; a big jump back is a Motive restart
                c["stale"] += 1
                return
            if d > 1:
                c["frames_lost"] += d - 1
        self._last_frame = f.frame_number
        c["frames"] += 1
        if f.models_changed:
            self._need_modeldef = True
        if self._unresolved:
            c["unresolved"] += 1
        stamp = recv_ns - self._latency_ns(f)
        select, put = self._select, self._put
        for rb in f.rigid_bodies:
            if select is not None and rb.id not in select:
                continue
            valid = rb.tracking_valid
            pose = motive_to_world(rb.pos, rb.quat_xyzw, self.up_axis)
            if pose is None:
                if valid:
                    c["bad_value"] += 1
                valid = False
                pose = ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))
            self._seq += 1
            c["poses"] += 1
            put(MocapPose(header=Header(stamp_ns=stamp, recv_ns=recv_ns, seq=self._seq,
                                        source=self.source),
                          body_id=rb.id, p_w=pose[0], q_wb=pose[1], valid=valid))
