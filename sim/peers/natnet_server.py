"""A NatNet server for the HIL dry run: Motive as a NatNet client sees it, fed by the simulator.

The encoder here is written from the protocol's layout on its own (the simulator imports only
`companion.msgs` and `companion.dynamics`), so the client's parser and this encoder check each
other in the round-trip tests rather than sharing one misreading.

- Command port: answers NAT_CONNECT with SERVERINFO (NatNet version, the high-res clock frequency),
  NAT_REQUEST_MODELDEF with MODELDEF (a marker set and a rigid-body description per body),
  NAT_REQUEST_FRAMEOFDATA with the last frame, NAT_KEEPALIVE by refreshing the client, and anything
  else with NAT_UNRECOGNIZED_REQUEST. Unicast clients are the addresses that sent CONNECT or
  KEEPALIVE, forgotten after `client_timeout_s` of silence.
- Data: `send_frame(t_ns, poses, latency_s)` encodes one frame and sends it from the data socket,
  to every unicast client or to the multicast group. Stamps are on the server's high-res clock,
  whose time base is `t_ns` (the simulation's): mid-exposure = t_ns, transmit = t_ns + latency.
- Axes: poses come in our world (z up, w-first q_wb) and go out in Motive's y-up convention
  (x_m = x_w, y_m = z_w, z_m = -y_w; q -> (qx, qz, -qy, qw)), or unchanged for z-up streaming.

`MocapStreamer` drives it from the simulator's `Mocap` sensor model: sampled on the physics grid
at the profile's rate, each frame held back until its modelled arrival time, lost frames leaving a
gap in the frame numbers, occluded ones sent with tracking-valid off.
"""

from __future__ import annotations

import asyncio
import heapq
import socket
import struct
import time
from collections.abc import Callable, Mapping, Sequence

from companion.msgs import MocapPose
from sim.sensors import Mocap

NAT_CONNECT, NAT_SERVERINFO, NAT_REQUEST, NAT_RESPONSE = 0, 1, 2, 3
NAT_REQUEST_MODELDEF, NAT_MODELDEF, NAT_REQUEST_FRAMEOFDATA, NAT_FRAMEOFDATA = 4, 5, 6, 7
NAT_DISCONNECT, NAT_KEEPALIVE, NAT_UNRECOGNIZED_REQUEST = 9, 10, 100

Vec3 = tuple[float, float, float]
Quat4 = tuple[float, float, float, float]


# ------------------------------------------------------------------------------------ encoders
def packet(msg_id: int, payload: bytes) -> bytes:
    if len(payload) > 0xFFFF:
        raise ValueError(f"payload of {len(payload)} bytes does not fit a NatNet packet")
    return struct.pack("<HH", msg_id, len(payload)) + payload


def _sized(version: tuple[int, ...]) -> bool:
    return tuple(version[:2]) >= (4, 1)


def _section(version: tuple[int, ...], count: int, body: bytes) -> bytes:
    head = struct.pack("<i", count)
    if _sized(version):
        head += struct.pack("<i", len(body))
    return head + body


def encode_server_info(*, app_name: str = "Motive", app_version=(3, 1, 0, 0),
                       natnet_version=(4, 1, 0, 0), clock_hz: int = 10_000_000,
                       data_port: int = 1511, multicast: bool = False,
                       multicast_group: str = "239.255.42.99") -> bytes:
    name = app_name.encode()[:255].ljust(256, b"\0")
    tail = struct.pack("<QHB", clock_hz, data_port, int(multicast)) + socket.inet_aton(
        multicast_group)
    return packet(NAT_SERVERINFO, name + bytes(app_version) + bytes(natnet_version) + tail)


def encode_model_def(bodies: Mapping[int, str], version=(4, 1, 0, 0)) -> bytes:
    """One marker set (no marker names) and one rigid-body description (no markers) per body."""
    items = []
    for rb_id, name in bodies.items():
        n = name.encode() + b"\0"
        items.append((0, n + struct.pack("<i", 0)))
        items.append((1, n + struct.pack("<ii3fi", rb_id, -1, 0.0, 0.0, 0.0, 0)))
    out = [struct.pack("<i", len(items))]
    for kind, body in items:
        out.append(struct.pack("<i", kind))
        if _sized(version):
            out.append(struct.pack("<i", len(body)))
        out.append(body)
    return packet(NAT_MODELDEF, b"".join(out))


def encode_frame(*, frame_number: int, bodies: Sequence[tuple[int, Vec3, Quat4, float, bool]],
                 version=(4, 1, 0, 0), marker_sets: Sequence[tuple[str, Sequence[Vec3]]] = (),
                 timestamp_s: float = 0.0, stamp_mid_exposure: int = 0,
                 stamp_data_received: int = 0, stamp_transmit: int = 0, params: int = 0,
                 timecode: int = 0, timecode_sub: int = 0) -> bytes:
    """`bodies`: (id, xyz, quaternion x y z w, mean marker error, tracking valid), Motive axes."""
    ms = b"".join(name.encode() + b"\0" + struct.pack("<i", len(pts))
                  + b"".join(struct.pack("<3f", *p) for p in pts) for name, pts in marker_sets)
    rbs = b"".join(struct.pack("<i3f4ffh", i, *p, *q, err, 1 if ok else 0)
                   for i, p, q, err, ok in bodies)
    parts = [struct.pack("<i", frame_number),
             _section(version, len(marker_sets), ms),
             _section(version, 0, b""),  # legacy unlabeled markers
             _section(version, len(bodies), rbs),
             _section(version, 0, b"")]  # skeletons
    if _sized(version):
        parts.append(_section(version, 0, b""))  # assets
    parts += [_section(version, 0, b""),  # labeled markers
              _section(version, 0, b""),  # force plates
              _section(version, 0, b"")]  # devices
    parts.append(struct.pack("<IIdQQQ", timecode, timecode_sub, timestamp_s, stamp_mid_exposure,
                             stamp_data_received, stamp_transmit))
    if version[0] >= 4:
        parts.append(struct.pack("<II", 0, 0))  # precision (PTP) timestamp unused
    parts.append(struct.pack("<h", params))
    return packet(NAT_FRAMEOFDATA, b"".join(parts))


def world_to_motive(p: Vec3, q_wb: Quat4, up_axis: str = "y") -> tuple[Vec3, Quat4]:
    """Our (p_w, q_wb w-first) -> Motive's streamed (xyz, quaternion x y z w)."""
    w, x, y, z = q_wb
    if up_axis == "y":
        return (p[0], p[2], -p[1]), (x, z, -y, w)
    return (p[0], p[1], p[2]), (x, y, z, w)


# --------------------------------------------------------------------------------------- server
class _Command(asyncio.DatagramProtocol):
    def __init__(self, server: NatNetServer):
        self.server = server

    def datagram_received(self, data: bytes, addr) -> None:
        self.server._on_command(data, addr)

    def error_received(self, exc: Exception) -> None:
        self.server.c["send_errors"] += 1


class NatNetServer:
    def __init__(self, bodies: Mapping[int, str], *, host: str = "127.0.0.1",
                 command_port: int = 1510, data_port: int = 1511,
                 multicast_group: str | None = None, natnet_version=(4, 1, 0, 0),
                 up_axis: str = "y", clock_hz: int = 10_000_000, app_name: str = "Motive",
                 app_version=(3, 1, 0, 0), client_timeout_s: float = 10.0,
                 wall_ns: Callable[[], int] = time.monotonic_ns):
        if up_axis not in ("y", "z"):
            raise ValueError(f"up_axis must be 'y' or 'z', not {up_axis!r}")
        self.bodies = dict(bodies)
        self.host = host
        self.command_port, self.data_port = command_port, data_port
        self.multicast_group = multicast_group
        self.version = tuple(natnet_version)
        self.up_axis = up_axis
        self.clock_hz = clock_hz
        self.app_name, self.app_version = app_name, tuple(app_version)
        self.client_timeout_ns = round(client_timeout_s * 1e9)
        self.wall_ns = wall_ns
        self.clients: dict[tuple[str, int], int] = {}  # address -> last heard, wall ns
        self.frame_number = 0
        self.last_frame: bytes | None = None
        self._models_changed = False
        self.c = {"requests": 0, "connects": 0, "modeldefs": 0, "keepalives": 0, "frames": 0,
                  "datagrams": 0, "unrecognized": 0, "malformed": 0, "send_errors": 0}
        self._cmd: asyncio.DatagramTransport | None = None
        self._data: socket.socket | None = None

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        self._cmd, _ = await loop.create_datagram_endpoint(
            lambda: _Command(self), local_addr=(self.host, self.command_port))
        self.command_port = self._cmd.get_extra_info("sockname")[1]
        d = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        d.setblocking(False)  # send_frame is called from the physics loop: never block it
        if self.multicast_group is None:
            d.bind((self.host, self.data_port))
            self.data_port = d.getsockname()[1]
        else:
            d.bind((self.host, 0))  # the group's data_port is the clients' to bind
            d.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton(self.host))
            d.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
            d.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
        self._data = d

    def close(self) -> None:
        if self._cmd is not None:
            self._cmd.close()
            self._cmd = None
        if self._data is not None:
            self._data.close()
            self._data = None

    def counters(self) -> dict[str, int]:
        return dict(self.c)

    # ---------------------------------------------------------------- command port
    def server_info(self) -> bytes:
        return encode_server_info(
            app_name=self.app_name, app_version=self.app_version, natnet_version=self.version,
            clock_hz=self.clock_hz, data_port=self.data_port,
            multicast=self.multicast_group is not None,
            multicast_group=self.multicast_group or "0.0.0.0")

    def _on_command(self, data: bytes, addr) -> None:
        c = self.c
        c["requests"] += 1
        if len(data) < 4 or struct.unpack_from("<H", data, 2)[0] != len(data) - 4:
            c["malformed"] += 1
            return
        msg_id = struct.unpack_from("<H", data)[0]
        reply = None
        if msg_id == NAT_CONNECT:
            c["connects"] += 1
            self.clients[addr] = self.wall_ns()
            reply = self.server_info()
        elif msg_id == NAT_KEEPALIVE:
            c["keepalives"] += 1
            self.clients[addr] = self.wall_ns()
        elif msg_id == NAT_REQUEST_MODELDEF:
            c["modeldefs"] += 1
            reply = encode_model_def(self.bodies, self.version)
        elif msg_id == NAT_REQUEST_FRAMEOFDATA and self.last_frame is not None:
            reply = self.last_frame
        elif msg_id == NAT_DISCONNECT:
            self.clients.pop(addr, None)
        else:
            c["unrecognized"] += 1
            reply = packet(NAT_UNRECOGNIZED_REQUEST, b"")
        if reply is not None and self._cmd is not None:
            self._cmd.sendto(reply, addr)

    def set_bodies(self, bodies: Mapping[int, str]) -> None:
        """Change the rigid-body list; the next frame says so (params 0x02), as Motive's do."""
        self.bodies = dict(bodies)
        self._models_changed = True

    # ---------------------------------------------------------------- data
    def send_frame(self, t_ns: int, poses: Sequence[MocapPose], latency_s: float,
                   frame_number: int | None = None) -> int:
        """Encode and send one frame sampled at t_ns; returns the datagrams sent."""
        self.frame_number = self.frame_number + 1 if frame_number is None else frame_number
        mid = t_ns * self.clock_hz // 1_000_000_000
        lat = round(latency_s * self.clock_hz)
        bodies = []
        for m in poses:
            p, q = world_to_motive(m.p_w, m.q_wb, self.up_axis)
            bodies.append((m.body_id, p, q, 0.0002 if m.valid else 0.0, m.valid))
        marker_sets = [(self.bodies.get(m.body_id, str(m.body_id)), [b[1]])
                       for m, b in zip(poses, bodies, strict=True) if m.valid]
        data = encode_frame(frame_number=self.frame_number, bodies=bodies, version=self.version,
                            marker_sets=marker_sets, timestamp_s=t_ns * 1e-9,
                            stamp_mid_exposure=mid, stamp_data_received=mid + lat // 2,
                            stamp_transmit=mid + lat, params=0x02 if self._models_changed else 0)
        self._models_changed = False
        self.last_frame = data
        self.c["frames"] += 1
        return self.send_raw(data)

    def send_raw(self, data: bytes) -> int:
        """Send bytes as frame data (to the clients or the group): tests use it for bad packets."""
        if self._data is None:
            return 0
        if self.multicast_group is not None:
            targets = [(self.multicast_group, self.data_port)]
        else:
            now = self.wall_ns()
            for a in [a for a, t in self.clients.items() if now - t > self.client_timeout_ns]:
                del self.clients[a]
            targets = list(self.clients)
        sent = 0
        for a in targets:
            try:
                self._data.sendto(data, a)
                sent += 1
            except OSError:  # full buffer or unreachable peer: a lost frame, as on a real LAN
                self.c["send_errors"] += 1
        self.c["datagrams"] += sent
        return sent


class MocapStreamer:
    """The simulator's `Mocap` model on the wire: call `step(t_ns, veh)` every physics step, with
    t_ns the simulation time kept in step with the wall clock by the real-time loop."""

    def __init__(self, server: NatNetServer, mocap: Mocap):
        self.server = server
        self.mocap = mocap
        self._pending: list[tuple[int, int, MocapPose]] = []  # (arrival ns, frame number, pose)
        self.dark = False  # fault injection: Motive stops streaming (frames numbered on)
        self.dark_frames = 0

    def step(self, t_ns: int, veh) -> None:
        m = self.mocap
        if t_ns >= m.next_ns:
            pose = m.sample(t_ns, veh)  # advances m.frame; None when the frame is lost
            if pose is not None and self.dark:
                self.dark_frames += 1
            elif pose is not None:
                heapq.heappush(self._pending, (pose.header.recv_ns, m.frame, pose))
        self.flush(t_ns)

    def flush(self, now_ns: int) -> None:
        q = self._pending
        while q and q[0][0] <= now_ns:
            recv, frame, pose = heapq.heappop(q)
            self.server.send_frame(pose.header.stamp_ns, [pose],
                                   (recv - pose.header.stamp_ns) * 1e-9, frame_number=frame)
