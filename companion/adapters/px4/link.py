"""PX4 over MAVLink 2: the live `FcuLink`.

Telemetry in (HIGHRES_IMU -> ImuSample, ATTITUDE_QUATERNION -> AttitudeSample, HEARTBEAT and
SYS_STATUS -> FcuStatus), setpoints (SET_ATTITUDE_TARGET, type mask 7), mocap (ODOMETRY,
estimator VISION) and commands out. Every NED/FRD <-> ENU/FLU conversion of the companion
happens here (through `frames`), and PX4's boot-time stamps are mapped onto our clock with an
offset estimated from TIMESYNC.

Reader: the socket (or serial fd) is non-blocking and watched with `loop.add_reader`, so
parsing, handlers, sends and the command futures all run on the event loop's thread. A reader
thread would buy nothing here: a datagram costs ~10 us to decode, the loop is idle between
ticks, and pymavlink's MAVLink object (sequence counter, parser) is not thread-safe, so a
thread would need a lock on every send from the tick. Consequently every public method must be
called from the loop's thread.

Framing is ours, in front of pymavlink's `decode` (which checks the CRC and unpacks): it lets
us count truncated frames (UDP datagram ends inside a frame), MAVLink 1 frames (we speak 2 only)
and resynchronise a serial stream one byte after a bad CRC, which pymavlink's robust parser
does not (it drops a whole claimed length).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import os
import socket
import struct
from collections import deque
from collections.abc import Callable

# pymavlink's mavutil reads MAVLINK20 at import and otherwise talks MAVLink 1; we import the v2
# dialect directly, and set the variable for any mavutil user in the same process.
os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

from companion.adapters.ports import Put  # noqa: E402
from companion.adapters.px4 import fastmav, frames  # noqa: E402
from companion.core.clock import Clock, MonotonicClock  # noqa: E402
from companion.core.inputs import problem  # noqa: E402
from companion.msgs import (  # noqa: E402
    AttitudeSample,
    AttitudeSetpoint,
    FcuStatus,
    Header,
    ImuSample,
    MocapPose,
)

# PX4 custom mode: main mode in bits 16..23, sub mode in bits 24..31
PX4_MAIN_OFFBOARD = 6
PX4_MAIN_AUTO = 4
PX4_SUB_AUTO_LAND = 6

_V1, _V2 = 0xFE, 0xFD
_MSG_HIGHRES_IMU = mavlink2.MAVLINK_MSG_ID_HIGHRES_IMU
_FAST_RX = fastmav.FAST_RX
_NAMES = {lay.msgid: lay.name for lay in _FAST_RX.values()}
_VEL_COV_UNKNOWN = (math.nan,) + (0.0,) * 20
_MSG_ATTITUDE_QUATERNION = mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION

#: stream -> rate we ask PX4 for (Hz)
DEFAULT_STREAMS: dict[int, float] = {
    _MSG_HIGHRES_IMU: 250.0,
    _MSG_ATTITUDE_QUATERNION: 250.0,
    mavlink2.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    mavlink2.MAVLINK_MSG_ID_SYS_STATUS: 2.0,
    mavlink2.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
}


class Px4Error(Exception):
    """Base of the typed errors of the PX4 link."""


class CommandDenied(Px4Error):
    def __init__(self, command: int, result: int, what: str = ""):
        self.command, self.result = command, result
        name = mavlink2.enums["MAV_RESULT"].get(result)
        super().__init__(f"{what or command}: PX4 answered {name.name if name else result}")


class CommandTimeout(Px4Error):
    pass


class LinkLost(Px4Error):
    pass


class SetpointsNotStreaming(Px4Error):
    """Offboard asked for before the setpoint stream has run long enough (PX4 would refuse it,
    or accept and fail safe at once)."""


# ---------------------------------------------------------------------------------- framing
class FrameParser:
    """Bytes -> messages, dropping and counting what is not a good MAVLink 2 frame. The hot
    streams (`fastmav.FAST_RX`) come out as tuples (msgid, sysid, compid, payload values in wire
    order), everything else as pymavlink messages.

    `feed(data, datagram=True)`: `data` is a whole datagram; a frame cut at its end is counted
    as truncated and discarded (MAVLink over UDP never splits a frame across datagrams), so it
    cannot swallow the start of the next datagram. `datagram=False`: a byte stream; an
    incomplete tail is kept for the next call. Never raises on any input.
    """

    def __init__(self, mav: mavlink2.MAVLink, counters: dict[str, int]):
        self._mav = mav
        self._c = counters
        self._buf = bytearray()

    def feed(self, data: bytes, datagram: bool = True) -> list:
        c = self._c
        if datagram:
            buf = data
        else:
            self._buf += data
            buf = self._buf
        out = []
        n = len(buf)
        i = 0
        decode = self._mav.decode
        while i < n:
            b = buf[i]
            if b == _V2:
                if n - i < 10:
                    break
                iflags = buf[i + 2]
                total = 12 + buf[i + 1] + (13 if iflags & 1 else 0)
                if n - i < total:
                    break
                if iflags & ~1:  # an incompatibility flag we do not know: cannot be parsed
                    c["malformed"] += 1
                    i += 1
                    continue
                fast = _FAST_RX.get(buf[i + 7] | (buf[i + 8] << 8) | (buf[i + 9] << 16))
                if fast is not None and not iflags:  # the hot streams: one struct call
                    vals = fastmav.decode_payload(fast, buf, i, buf[i + 1])
                    if vals is None:
                        c["bad_crc"] += 1
                        i += 1
                        continue
                    out.append((fast.msgid, buf[i + 5], buf[i + 6], vals))
                    i += total
                    continue
            elif b == _V1:
                if n - i < 8:
                    break
                total = 8 + buf[i + 1]
                if n - i < total:
                    break
            else:
                j = _next_magic(buf, i + 1)
                c["junk_bytes"] += j - i
                i = j
                continue
            try:
                m = decode(bytearray(buf[i:i + total]))
            except Exception as e:  # MAVError on CRC/length, anything else on garbage
                c["bad_crc" if "CRC" in str(e) else "malformed"] += 1
                i += 1  # resync one byte on: the magic may have been payload
                continue
            i += total
            if b == _V1:
                c["wrong_version"] += 1
            elif isinstance(m, mavlink2.MAVLink_unknown):
                c["unknown_msgid"] += 1
            elif m.id in _FAST_RX:  # signed: pymavlink checked it, hand on the same tuple
                fast = _FAST_RX[m.id]
                payload = bytes(m.get_payload()).ljust(fast.size, b"\0")[: fast.size]
                h = m.get_header()
                out.append((m.id, h.srcSystem, h.srcComponent, fast.struct.unpack(payload)))
            else:
                out.append(m)
        if datagram:
            if i < n:
                c["truncated"] += 1
        else:
            del self._buf[:i]
        return out


def _next_magic(buf, start: int) -> int:
    a = buf.find(b"\xfd", start)
    b = buf.find(b"\xfe", start)
    if a < 0:
        return len(buf) if b < 0 else b
    return a if b < 0 else min(a, b)


# ---------------------------------------------------------------------------------- transport
class _Udp:
    datagram = True

    def __init__(self, mode: str, host: str, port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        # 250 + 250 Hz telemetry is ~30 kB/s; a big buffer rides out a stalled loop
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.remote: tuple[str, int] | None = None
        if mode == "udpin":
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.sock.bind((host, port))
        else:
            self.sock.bind(("0.0.0.0", 0))
            self.remote = (host, port)
        self.fixed_remote = mode == "udpout"

    def fileno(self) -> int:
        return self.sock.fileno()

    @property
    def local_address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    def read(self, max_chunks: int = 64):
        out = []
        for _ in range(max_chunks):
            try:
                out.append(self.sock.recvfrom(2048))
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # ICMP port unreachable from a previous send: not fatal on UDP
                break
        return out

    def write(self, data: bytes) -> str | None:
        if self.remote is None:
            return "tx_no_peer"
        try:
            self.sock.sendto(data, self.remote)
        except (BlockingIOError, InterruptedError):
            return "tx_dropped"
        except OSError:
            return "tx_error"
        return None

    def close(self) -> None:
        self.sock.close()


class _Serial:
    datagram = False
    fixed_remote = True

    def __init__(self, device: str, baud: int):
        import serial  # pyserial, only needed for serial links

        self.port = serial.Serial(device, baud, timeout=0, write_timeout=0)
        with contextlib.suppress(ValueError, AttributeError, OSError):
            # FTDI's 16 ms latency timer would ruin the control loop; a pty refuses this
            self.port.set_low_latency_mode(True)
        self.fd = self.port.fileno()
        os.set_blocking(self.fd, False)
        self.backlog = bytearray()
        self.local_address = (device, baud)

    def fileno(self) -> int:
        return self.fd

    def read(self, max_chunks: int = 64):
        try:
            data = os.read(self.fd, 4096)
        except (BlockingIOError, InterruptedError):
            return []
        return [(data, None)] if data else []

    def write(self, data: bytes) -> str | None:
        # a frame half written would corrupt the stream: finish the backlog first, keep it small;
        # the backlog goes out with the next write (the tick writes at 250 Hz), no writer task
        if self.backlog:
            if len(self.backlog) > 4096:
                return "tx_dropped"
            self.backlog += data
            data = bytes(self.backlog)
            self.backlog.clear()
        try:
            n = os.write(self.fd, data)
        except (BlockingIOError, InterruptedError):
            n = 0
        except OSError:
            return "tx_error"
        if n < len(data):
            self.backlog += data[n:]
        return None

    def close(self) -> None:
        self.port.close()


def open_transport(url: str):
    """`udpin:HOST:PORT` (listen; answer whoever PX4 is), `udpout:HOST:PORT` (send there),
    `serial:/dev/ttyX:BAUD` or `/dev/ttyX:BAUD`. `udpin://` and `serial://` spellings too."""
    scheme, sep, rest = url.partition(":")
    if not sep:
        raise ValueError(f"bad MAVLink URL {url!r}")
    rest = rest.removeprefix("//")
    if scheme in ("udpin", "udpout", "udp"):
        host, _, port = rest.rpartition(":")
        return _Udp("udpout" if scheme == "udpout" else "udpin", host or "0.0.0.0", int(port))
    if scheme == "serial":
        device, _, baud = rest.rpartition(":")
    elif url.startswith("/dev/"):
        device, _, baud = url.rpartition(":")
    else:
        raise ValueError(f"bad MAVLink URL {url!r}")
    if not device or not baud.isdigit():
        raise ValueError(f"serial URL needs an explicit baud rate: {url!r}")
    return _Serial(device, int(baud))


# ---------------------------------------------------------------------------------- TIMESYNC
class OffsetEstimator:
    """Clock offset from TIMESYNC round trips: `ours = theirs + offset_ns`.

    Each round trip bounds the offset to within RTT/2 of the midpoint estimate; the median of
    the lowest-RTT samples of a window rejects the ones delayed by a stalled host. Round trips
    over `max_rtt_ns` are discarded (as PX4's Timesync does at 10 ms). Three consecutive samples
    far from the estimate mean the other side rebooted: start over.
    """

    def __init__(self, window: int = 64, best: int = 8, max_rtt_ns: int = 10_000_000,
                 jump_ns: int = 50_000_000):
        self.samples: deque[tuple[int, int]] = deque(maxlen=window)
        self.best = best
        self.max_rtt_ns = max_rtt_ns
        self.jump_ns = jump_ns
        self.offset_ns: int | None = None
        self.rtt_ns: int | None = None
        self.rejected = 0
        self._far = 0

    def reset(self) -> None:
        self.samples.clear()
        self.offset_ns = None
        self.rtt_ns = None
        self._far = 0

    def add(self, sent_ours: int, remote: int, recv_ours: int) -> bool:
        rtt = recv_ours - sent_ours
        if rtt < 0 or rtt > self.max_rtt_ns:
            self.rejected += 1
            return False
        off = (sent_ours + recv_ours) // 2 - remote
        if self.offset_ns is not None and abs(off - self.offset_ns) > self.jump_ns:
            self._far += 1
            if self._far < 3:
                self.rejected += 1
                return False
            self.samples.clear()
        self._far = 0
        self.samples.append((rtt, off))
        good = sorted(self.samples)[: self.best]
        offs = sorted(o for _, o in good)
        self.offset_ns = offs[len(offs) // 2]
        self.rtt_ns = good[0][0]
        return True


# ---------------------------------------------------------------------------------- the link
_COUNTERS = (
    "rx_datagrams", "rx_bytes", "rx_frames", "foreign_sysid", "other_component", "bad_crc",
    "malformed", "truncated", "wrong_version", "junk_bytes", "unknown_msgid", "tx_frames",
    "tx_dropped", "tx_no_peer", "tx_error", "heartbeats", "imu", "attitude", "link_lost",
    "link_restored", "timesync_answered", "timesync_samples", "timesync_rejected",
    "timesync_foreign", "stamp_unsynced", "stamp_clamped", "setpoints_sent", "setpoint_invalid",
    "mocap_sent", "mocap_invalid", "mocap_throttled", "command_retries", "stream_requests_failed",
    "ack_unmatched", "handler_errors", "imu_invalid", "attitude_invalid", "status_invalid",
    "imu_unsynced_dropped", "px4_reboots", "stream_silent",
)
_INVALID = {ImuSample: "imu_invalid", AttitudeSample: "attitude_invalid"}


class _Batch:
    __slots__ = ("link",)

    def __init__(self, link: Px4Link):
        self.link = link

    def __enter__(self) -> None:
        self.link._batch_depth += 1

    def __exit__(self, *exc) -> None:
        link = self.link
        link._batch_depth -= 1
        if link._batch_depth == 0:
            link._flush()


class Px4Link:
    """`FcuLink` on pymavlink. `await link.run(put)` must be running for anything to arrive;
    commands and sends are called from the same event loop.

    url: see `open_transport`. px4_sysid/px4_compid: whom we talk to (anything from another
    system id is dropped and counted). sysid/compid: our identity (1/191, onboard computer).
    """

    def __init__(self, url: str, *, clock: Clock | None = None, px4_sysid: int = 1,
                 px4_compid: int = 1, sysid: int = 1, compid: int = 191,
                 link_timeout_s: float = 2.0, stream_timeout_s: float = 0.5,
                 heartbeat_hz: float = 1.0,
                 timesync_hz: float = 10.0, streams: dict[int, float] | None = None,
                 prestream_s: float = 1.0, mocap_frame: str = "ned", mocap_max_hz: float = 50.0,
                 mocap_pos_sigma_m: float = 0.001, mocap_att_sigma_rad: float = 0.01,
                 hold_imu_until_synced: bool = True):
        """`hold_imu_until_synced`: drop IMU samples until TIMESYNC gives PX4's clock offset
        (see `_on_imu`); off only to decode a stream from something that never syncs."""
        if mocap_frame not in ("ned", "frd"):
            raise ValueError("mocap_frame must be 'ned' or 'frd'")
        self.hold_imu_until_synced = hold_imu_until_synced
        self.url = url
        self.clock = clock or MonotonicClock()
        self.px4_sysid, self.px4_compid = px4_sysid, px4_compid
        self.sysid, self.compid = sysid, compid
        # lost: no heartbeat for link_timeout_s, or, once the IMU stream flows, no frame at all
        # for stream_timeout_s (125 IMU samples at 250 Hz: a silence, not dropped frames)
        self.link_timeout_ns = round(link_timeout_s * 1e9)
        self.stream_timeout_ns = round(stream_timeout_s * 1e9)
        self.last_rx_ns: int | None = None  # the last frame from PX4
        self._streaming = False  # IMU received since the link came up
        self._last_imu_us: int | None = None
        self.heartbeat_period_ns = round(1e9 / heartbeat_hz)
        self.timesync_period_ns = round(1e9 / timesync_hz)
        self.streams = dict(DEFAULT_STREAMS if streams is None else streams)
        self.prestream_ns = round(prestream_s * 1e9)
        # LOCAL_NED by default: our setpoints treat world x as east, so PX4's north must be our
        # y; with EV yaw fused, a LOCAL_NED stream makes EKF2's heading exactly that.
        self.mocap_frame = mocap_frame
        self.mocap_min_period_ns = round(1e9 / mocap_max_hz) if mocap_max_hz > 0 else 0
        self._pos_var = mocap_pos_sigma_m ** 2
        self._att_var = mocap_att_sigma_rad ** 2

        self._c: dict[str, int] = dict.fromkeys(_COUNTERS, 0)
        self._mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self._parser = FrameParser(self._mav, self._c)
        self._tx = None
        self._put: Put | None = None
        self._fast_handlers: dict[int, Callable] = {  # payload tuples, wire order
            _MSG_HIGHRES_IMU: self._on_imu, _MSG_ATTITUDE_QUATERNION: self._on_attitude}
        self._handlers: dict[type, Callable] = {
            mavlink2.MAVLink_heartbeat_message: self._on_heartbeat,
            mavlink2.MAVLink_sys_status_message: self._on_sys_status,
            mavlink2.MAVLink_battery_status_message: self._on_battery,
            mavlink2.MAVLink_timesync_message: self._on_timesync,
            mavlink2.MAVLink_command_ack_message: self._on_ack,
            mavlink2.MAVLink_param_value_message: self._on_param,
        }
        self.sync = OffsetEstimator()
        self._ts_pending: dict[int, None] = {}  # our outstanding TIMESYNC ts1 values
        # link state
        self.link_ok = False
        self.ever_connected = False
        self.last_heartbeat_ns: int | None = None
        self.armed = False
        self.base_mode = 0
        self.custom_mode = 0
        self.system_status = mavlink2.MAV_STATE_UNINIT  # HEARTBEAT's: PX4's failsafe shows here
        self.vehicle_type: int | None = None
        self.battery_v: float | None = None
        self._status: FcuStatus | None = None
        self._hb_waiters: list[asyncio.Future] = []
        self._acks: dict[int, asyncio.Future] = {}
        self._params: dict[str, list[asyncio.Future]] = {}
        self.stream_results: dict[int, int] = {}  # msgid -> MAV_RESULT of our interval request
        self._stream_task: asyncio.Task | None = None
        self._seq = {"imu": 0, "att": 0, "status": 0}
        # setpoint stream bookkeeping (for the offboard pre-stream rule)
        self._sp_last_ns: int | None = None
        self._sp_stream_start_ns: int | None = None
        self._mocap_last_ns: int | None = None
        self.rx_counts: dict[str, int] = {}
        self._hb_in_chunk = False
        self._batch_depth = 0
        self._pending = bytearray()
        self._pending_frames = 0
        self._batcher = _Batch(self)

    # ------------------------------------------------------------------ lifecycle
    def open(self) -> None:
        if self._tx is None:
            self._tx = open_transport(self.url)

    @property
    def local_address(self):
        self.open()
        return self._tx.local_address

    def close(self) -> None:
        if self._tx is not None:
            self._tx.close()
            self._tx = None

    async def run(self, put: Put) -> None:
        self.open()
        loop = asyncio.get_running_loop()
        self._put = put
        fd = self._tx.fileno()
        loop.add_reader(fd, self._on_readable)
        try:
            await self._housekeeping()
        finally:
            loop.remove_reader(fd)
            self._put = None
            if self._stream_task is not None:
                self._stream_task.cancel()

    async def wait_connected(self, timeout_s: float = 5.0) -> None:
        """Until PX4's heartbeat is seen (link up)."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while not self.link_ok:
            left = deadline - loop.time()
            if left <= 0:
                raise LinkLost(f"no heartbeat from PX4 (sysid {self.px4_sysid}) in {timeout_s} s")
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._next_heartbeat(), left)

    def counters(self) -> dict[str, int]:
        out = dict(self._c)
        out["timesync_rejected"] = self.sync.rejected
        return out

    @property
    def status(self) -> FcuStatus | None:
        return self._status

    @property
    def main_mode(self) -> int:
        return (self.custom_mode >> 16) & 0xFF

    @property
    def sub_mode(self) -> int:
        return (self.custom_mode >> 24) & 0xFF

    @property
    def failsafe(self) -> bool:
        """PX4 says a failsafe is active (its heartbeat's system status CRITICAL or worse)."""
        return self.system_status in (mavlink2.MAV_STATE_CRITICAL, mavlink2.MAV_STATE_EMERGENCY)

    @property
    def offboard(self) -> bool:
        return bool(self.base_mode & 1) and self.main_mode == PX4_MAIN_OFFBOARD

    # ------------------------------------------------------------------ rx
    def _on_readable(self) -> None:
        tx = self._tx
        if tx is None:
            return
        for data, addr in tx.read():
            self.feed(data, self.clock.now_ns(), addr)

    def feed(self, data: bytes, recv_ns: int, addr=None, put: Put | None = None) -> None:
        """Handle one datagram (or serial chunk) received at `recv_ns`: what the reader does
        with each read. Public for benchmarks and for replaying captured bytes, with `put`
        receiving the messages when `run()` is not running."""
        if put is not None and self._put is None:
            self._put = put
            try:
                self.feed(data, recv_ns, addr)
            finally:
                self._put = None
            return
        tx = self._tx
        c = self._c
        c["rx_datagrams"] += 1
        c["rx_bytes"] += len(data)
        self._hb_in_chunk = False
        for m in self._parser.feed(data, tx is None or tx.datagram):
            if type(m) is tuple:  # a hot stream, decoded by fastmav
                msgid, sysid, compid, vals = m
                if sysid != self.px4_sysid:
                    c["foreign_sysid"] += 1
                    continue
                c["rx_frames"] += 1
                self.last_rx_ns = recv_ns
                name = _NAMES[msgid]
                self.rx_counts[name] = self.rx_counts.get(name, 0) + 1
                if compid != self.px4_compid:
                    c["other_component"] += 1
                    continue
                try:
                    self._fast_handlers[msgid](vals, recv_ns)
                except Exception:  # a handler bug must not kill the reader; counted
                    c["handler_errors"] += 1
                continue
            h = m._header
            if h.srcSystem != self.px4_sysid:
                c["foreign_sysid"] += 1
                continue
            c["rx_frames"] += 1
            self.last_rx_ns = recv_ns
            name = m._type
            self.rx_counts[name] = self.rx_counts.get(name, 0) + 1
            handler = self._handlers.get(type(m))
            if handler is None:
                continue
            if h.srcComponent != self.px4_compid and handler is not self._on_timesync:
                c["other_component"] += 1
                continue
            try:
                handler(m, recv_ns)
            except Exception:  # a handler bug must not kill the reader; counted
                c["handler_errors"] += 1
        if self._hb_in_chunk and addr is not None and tx is not None and not tx.fixed_remote:
            # udpin: answer wherever PX4's heartbeat comes from (not any frame claiming
            # sysid 1, so one spoofed datagram cannot divert our stream for long)
            tx.remote = addr

    def _stamp(self, px4_ns: int, recv_ns: int) -> int:
        off = self.sync.offset_ns
        if off is None:
            self._c["stamp_unsynced"] += 1
            return recv_ns
        s = px4_ns + off
        if s > recv_ns:  # offset error or jitter would put the sample in the future
            self._c["stamp_clamped"] += 1
            return recv_ns
        return s

    def _emit(self, msg) -> None:
        if problem(msg) is not None:
            # counted per stream here; still handed on, so the log holds what arrived and the
            # core's entrance refuses it (with a logged Diagnostic) in flight and in replay
            self._c[_INVALID.get(type(msg), "status_invalid")] += 1
        if self._put is not None:
            self._put(msg)

    def _on_imu(self, v: tuple, recv_ns: int) -> None:
        """HIGHRES_IMU, wire order: time_usec, xacc, yacc, zacc, xgyro, ygyro, zgyro, ..."""
        self._c["imu"] += 1
        self._streaming = self.link_ok
        last, self._last_imu_us = self._last_imu_us, v[0]
        if last is not None and v[0] < last - 1_000_000:  # PX4's boot clock went back: rebooted
            self._c["px4_reboots"] += 1
            self.sync.reset()
            self._ts_pending.clear()
        if self.sync.offset_ns is None and self.hold_imu_until_synced:
            # without PX4's clock offset the stamp would be the arrival time, a link latency
            # later than the sample, and then jump back when the offset arrives: the estimator
            # would mix two timebases. Hold the IMU back until TIMESYNC has converged.
            self._c["imu_unsynced_dropped"] += 1
            return
        self._seq["imu"] += 1
        stamp = self._stamp(v[0] * 1000, recv_ns)
        self._emit(ImuSample(
            header=Header(stamp_ns=stamp, recv_ns=recv_ns, seq=self._seq["imu"],
                          source="px4.imu"),
            gyro_b=(v[4], -v[5], -v[6]),  # FRD -> FLU
            accel_b=(v[1], -v[2], -v[3])))

    def _on_attitude(self, v: tuple, recv_ns: int) -> None:
        """ATTITUDE_QUATERNION, wire order: time_boot_ms, q1..q4, roll/pitch/yawspeed, ..."""
        self._c["attitude"] += 1
        self._seq["att"] += 1
        stamp = self._stamp(v[0] * 1_000_000, recv_ns)  # PX4 sends ms here
        q = frames.q_enu_flu_from_ned_frd((v[1], v[2], v[3], v[4]))
        self._emit(AttitudeSample(
            header=Header(stamp_ns=stamp, recv_ns=recv_ns, seq=self._seq["att"],
                          source="px4.attitude"),
            q_wb=q, omega_b=(v[5], -v[6], -v[7])))

    def _on_heartbeat(self, m, recv_ns: int) -> None:
        if m.autopilot == mavlink2.MAV_AUTOPILOT_INVALID:
            return  # a GCS or companion on the vehicle's system id, not the autopilot
        self._c["heartbeats"] += 1
        self._hb_in_chunk = True
        self.last_heartbeat_ns = recv_ns
        self.base_mode, self.custom_mode = m.base_mode, m.custom_mode
        self.system_status = m.system_status
        self.armed = bool(m.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)
        self.vehicle_type = m.type
        if not self.link_ok:
            self.link_ok = True
            if self.ever_connected:
                self._c["link_restored"] += 1
            self.ever_connected = True
            self._on_link_up()
        self._publish_status(recv_ns)
        waiters, self._hb_waiters = self._hb_waiters, []
        for f in waiters:
            if not f.done():
                f.set_result(None)

    def _on_sys_status(self, m, recv_ns: int) -> None:
        if m.voltage_battery != 0xFFFF:
            self.battery_v = m.voltage_battery * 1e-3

    def _on_battery(self, m, recv_ns: int) -> None:
        cells = [v for v in m.voltages if v != 0xFFFF]
        if cells and self.battery_v is None:
            self.battery_v = sum(cells) * 1e-3

    def _on_timesync(self, m, recv_ns: int) -> None:
        if m.tc1 == 0:  # PX4 asks: answer with our clock, so it can use our stamps
            self._send(mavlink2.MAVLink_timesync_message(self.clock.now_ns(), m.ts1))
            self._c["timesync_answered"] += 1
        elif m.ts1 in self._ts_pending:  # the answer to one of ours
            del self._ts_pending[m.ts1]
            if self.sync.add(m.ts1, m.tc1, recv_ns):
                self._c["timesync_samples"] += 1
        else:
            self._c["timesync_foreign"] += 1

    def _on_ack(self, m, recv_ns: int) -> None:
        if m.target_system not in (0, self.sysid) or m.target_component not in (0, self.compid):
            return
        f = self._acks.get(m.command)
        if f is None or f.done():
            self._c["ack_unmatched"] += 1
            return
        if m.result == mavlink2.MAV_RESULT_IN_PROGRESS:
            return
        f.set_result(m.result)

    def _on_param(self, m, recv_ns: int) -> None:
        name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode(errors="replace")
        futs = self._params.pop(name, None)
        if not futs:
            return
        value = decode_param(m.param_value, m.param_type)
        for f in futs:
            if not f.done():
                f.set_result(value)

    def _publish_status(self, now_ns: int) -> None:
        self._seq["status"] += 1
        self._status = FcuStatus(
            header=Header(stamp_ns=now_ns, recv_ns=now_ns, seq=self._seq["status"],
                          source="px4.status"),
            armed=self.armed, offboard=self.offboard, link_ok=self.link_ok,
            battery_v=self.battery_v)
        self._emit(self._status)

    # ------------------------------------------------------------------ housekeeping
    async def _housekeeping(self) -> None:
        next_hb = next_ts = 0
        while True:
            now = self.clock.now_ns()
            if now >= next_hb:
                self._send(mavlink2.MAVLink_heartbeat_message(
                    mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0,
                    mavlink2.MAV_STATE_ACTIVE, 3))
                next_hb = now + self.heartbeat_period_ns
            if now >= next_ts:
                self._ts_pending[now] = None
                while len(self._ts_pending) > 32:
                    del self._ts_pending[next(iter(self._ts_pending))]
                self._send(mavlink2.MAVLink_timesync_message(0, now))
                next_ts = now + self.timesync_period_ns
            if self.link_ok and self.last_heartbeat_ns is not None and (
                    now - self.last_heartbeat_ns > self.link_timeout_ns or (
                        self._streaming and now - self.last_rx_ns > self.stream_timeout_ns)):
                if now - self.last_heartbeat_ns <= self.link_timeout_ns:
                    self._c["stream_silent"] += 1
                self.link_ok = False
                self._streaming = False
                self._c["link_lost"] += 1
                self._publish_status(now)
            await asyncio.sleep(0.02)

    def _on_link_up(self) -> None:
        # PX4 may have rebooted while we did not hear it: default streams, so ask again (a new
        # boot clock shows in the IMU's stamps, see `_on_imu`; a short drop keeps the offset)
        if self.streams and (self._stream_task is None or self._stream_task.done()):
            self._stream_task = asyncio.get_running_loop().create_task(self._request_streams())

    async def _request_streams(self) -> None:
        for msgid, hz in self.streams.items():
            interval_us = -1 if hz <= 0 else round(1e6 / hz)
            try:
                await self._command(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, msgid, interval_us,
                                    timeout_s=2.0)
                self.stream_results[msgid] = mavlink2.MAV_RESULT_ACCEPTED
            except CommandDenied as e:
                self.stream_results[msgid] = e.result
                self._c["stream_requests_failed"] += 1
            except Px4Error:
                self._c["stream_requests_failed"] += 1

    # ------------------------------------------------------------------ tx
    def _send(self, msg) -> None:
        if self._tx is None:
            self._c["tx_no_peer"] += 1
            return
        mav = self._mav
        buf = msg.pack(mav)
        mav.seq = (mav.seq + 1) & 0xFF
        self._write(buf)

    def _send_fast(self, layout: fastmav.Layout, *values) -> None:
        """A hot message encoded by fastmav (values in wire order), sequenced as `_send`."""
        if self._tx is None:
            self._c["tx_no_peer"] += 1
            return
        mav = self._mav
        buf = fastmav.encode(layout, mav.seq, mav.srcSystem, mav.srcComponent, *values)
        mav.seq = (mav.seq + 1) & 0xFF
        self._write(buf)

    def _write(self, frame: bytes, frames: int = 1) -> None:
        if self._batch_depth:
            self._pending += frame
            self._pending_frames += frames
            return
        err = self._tx.write(frame)
        if err is None:
            self._c["tx_frames"] += frames
        else:
            self._c[err] += frames

    def batch(self) -> _Batch:
        """`with link.batch():` what is sent inside goes out as one write (one datagram: PX4
        parses every frame of a datagram, and a sendto costs more than a frame's encoding)."""
        return self._batcher

    def _flush(self) -> None:
        if self._pending and self._tx is not None:
            data, n = bytes(self._pending), self._pending_frames
            self._pending.clear()
            self._pending_frames = 0
            self._write(data, n)

    def send_setpoint(self, sp: AttitudeSetpoint) -> None:
        w, x, y, z = sp.q_wb
        n = math.sqrt(w * w + x * x + y * y + z * z)
        thrust = sp.thrust
        if not (0.5 < n < 1.5) or not math.isfinite(thrust):  # NaN fails both
            self._c["setpoint_invalid"] += 1
            return
        thrust = 0.0 if thrust < 0.0 else (1.0 if thrust > 1.0 else thrust)
        q = frames.q_ned_frd_from_enu_flu((w / n, x / n, y / n, z / n))
        now = self.clock.now_ns()
        self._send_fast(fastmav.SET_ATTITUDE_TARGET, (now // 1_000_000) & 0xFFFFFFFF,
                        q[0], q[1], q[2], q[3], 0.0, 0.0, 0.0, thrust, self.px4_sysid,
                        self.px4_compid, 7)
        self._c["setpoints_sent"] += 1
        if self._sp_last_ns is None or now - self._sp_last_ns > 500_000_000:
            self._sp_stream_start_ns = now  # a gap PX4 would notice: the pre-stream restarts
        self._sp_last_ns = now

    def send_mocap(self, pose: MocapPose) -> None:
        if not pose.valid:
            self._c["mocap_invalid"] += 1  # never feed EKF2 a pose the tracker disowns
            return
        now = self.clock.now_ns()
        if (self._mocap_last_ns is not None
                and now - self._mocap_last_ns < self.mocap_min_period_ns):
            self._c["mocap_throttled"] += 1
            return
        self._mocap_last_ns = now
        if self.mocap_frame == "ned":
            p = frames.ned_from_enu(pose.p_w)
            q = frames.q_ned_frd_from_enu_flu(pose.q_wb)
            frame_id = mavlink2.MAV_FRAME_LOCAL_NED
        else:
            p = frames.frd_local(pose.p_w)
            q = frames.q_enu_flu_frd_frd(pose.q_wb)
            frame_id = mavlink2.MAV_FRAME_LOCAL_FRD
        pv, av = self._pos_var, self._att_var
        # pose covariance: the upper triangle of 6x6, row-major; x, y, z, roll, pitch, yaw
        # variances at 0, 6, 11, 15, 18, 20; velocity unknown (NaN first)
        nan = math.nan
        # time_usec on OUR clock: PX4 maps it through the offset it learns from our answers
        self._send_fast(
            fastmav.ODOMETRY, pose.header.stamp_ns // 1000, p[0], p[1], p[2],
            q[0], q[1], q[2], q[3], nan, nan, nan, nan, nan, nan,
            pv, 0.0, 0.0, 0.0, 0.0, 0.0, pv, 0.0, 0.0, 0.0, 0.0, pv, 0.0, 0.0, 0.0,
            av, 0.0, 0.0, av, 0.0, av, *_VEL_COV_UNKNOWN, frame_id, mavlink2.MAV_FRAME_BODY_FRD,
            0, mavlink2.MAV_ESTIMATOR_TYPE_VISION, 100)
        self._c["mocap_sent"] += 1

    # ------------------------------------------------------------------ commands
    def _next_heartbeat(self) -> asyncio.Future:
        f = asyncio.get_running_loop().create_future()
        self._hb_waiters.append(f)
        return f

    async def _command(self, command: int, *params: float, timeout_s: float = 3.0,
                       what: str = "") -> None:
        """COMMAND_LONG until ACCEPTED; resent every 0.5 s (PX4 drops duplicates by the
        confirmation field); IN_PROGRESS keeps waiting."""
        if self.ever_connected and not self.link_ok:
            raise LinkLost(f"{what or command}: PX4 link is down")
        loop = asyncio.get_running_loop()
        p = list(params) + [0.0] * (7 - len(params))
        deadline = loop.time() + timeout_s
        old = self._acks.get(command)
        if old is not None and not old.done():
            old.cancel()
        fut = loop.create_future()
        self._acks[command] = fut
        confirmation = 0
        try:
            while True:
                self._send(mavlink2.MAVLink_command_long_message(
                    self.px4_sysid, self.px4_compid, command, confirmation, *p))
                left = deadline - loop.time()
                if left <= 0:
                    break
                try:
                    result = await asyncio.wait_for(asyncio.shield(fut), min(0.5, left))
                except TimeoutError:
                    if self.ever_connected and not self.link_ok:
                        raise LinkLost(f"{what or command}: PX4 link lost") from None
                    if loop.time() >= deadline:
                        break
                    confirmation = min(confirmation + 1, 255)
                    self._c["command_retries"] += 1
                    continue
                if result != mavlink2.MAV_RESULT_ACCEPTED:
                    raise CommandDenied(command, result, what)
                return
        finally:
            if self._acks.get(command) is fut:
                del self._acks[command]
        raise CommandTimeout(f"{what or command}: no COMMAND_ACK in {timeout_s} s")

    async def _confirm(self, pred: Callable[[], bool], deadline: float, what: str) -> None:
        loop = asyncio.get_running_loop()
        while not pred():
            left = deadline - loop.time()
            if left <= 0:
                raise CommandTimeout(f"{what}: accepted but not confirmed in the heartbeat")
            if self.ever_connected and not self.link_ok:
                raise LinkLost(f"{what}: PX4 link lost")
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._next_heartbeat(), min(left, 0.5))

    async def arm(self, timeout_s: float = 3.0) -> None:
        deadline = asyncio.get_running_loop().time() + timeout_s
        await self._command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, timeout_s=timeout_s,
                            what="arm")
        await self._confirm(lambda: self.armed, deadline, "arm")

    async def disarm(self, timeout_s: float = 3.0) -> None:
        deadline = asyncio.get_running_loop().time() + timeout_s
        await self._command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, timeout_s=timeout_s,
                            what="disarm")
        await self._confirm(lambda: not self.armed, deadline, "disarm")

    def setpoint_stream_s(self) -> float:
        """How long the setpoint stream has run without a gap PX4 would notice (0: not now)."""
        now = self.clock.now_ns()
        if self._sp_last_ns is None or now - self._sp_last_ns > 200_000_000:
            return 0.0
        return (now - self._sp_stream_start_ns) * 1e-9

    async def start_offboard(self, timeout_s: float = 3.0) -> None:
        streamed = self.setpoint_stream_s()
        if streamed * 1e9 < self.prestream_ns:
            raise SetpointsNotStreaming(
                f"setpoints streamed for {streamed:.2f} s; PX4 needs "
                f"{self.prestream_ns * 1e-9:.1f} s before offboard")
        deadline = asyncio.get_running_loop().time() + timeout_s
        await self._command(mavlink2.MAV_CMD_DO_SET_MODE,
                            mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_MAIN_OFFBOARD, 0,
                            timeout_s=timeout_s, what="offboard")
        await self._confirm(lambda: self.offboard, deadline, "offboard")

    async def land(self, timeout_s: float = 3.0) -> None:
        deadline = asyncio.get_running_loop().time() + timeout_s
        nan = math.nan
        await self._command(mavlink2.MAV_CMD_NAV_LAND, 0.0, 0.0, 0.0, nan, nan, nan, nan,
                            timeout_s=timeout_s, what="land")
        await self._confirm(
            lambda: self.main_mode == PX4_MAIN_AUTO and self.sub_mode == PX4_SUB_AUTO_LAND,
            deadline, "land")

    async def read_param(self, name: str, timeout_s: float = 1.0) -> float | int:
        """One parameter by name (PARAM_REQUEST_READ, resent every 0.3 s)."""
        loop = asyncio.get_running_loop()
        fut = loop.create_future()
        self._params.setdefault(name, []).append(fut)
        deadline = loop.time() + timeout_s
        try:
            while True:
                self._send(mavlink2.MAVLink_param_request_read_message(
                    self.px4_sysid, self.px4_compid, name.encode(), -1))
                left = deadline - loop.time()
                if left <= 0:
                    break
                try:
                    return await asyncio.wait_for(asyncio.shield(fut), min(0.3, left))
                except TimeoutError:
                    if loop.time() >= deadline:
                        break
        finally:
            futs = self._params.get(name)
            if futs and fut in futs:
                futs.remove(fut)
                if not futs:
                    del self._params[name]
        raise CommandTimeout(f"parameter {name}: no PARAM_VALUE in {timeout_s} s")


_INT_TYPES = {
    mavlink2.MAV_PARAM_TYPE_UINT8: "<B", mavlink2.MAV_PARAM_TYPE_INT8: "<b",
    mavlink2.MAV_PARAM_TYPE_UINT16: "<H", mavlink2.MAV_PARAM_TYPE_INT16: "<h",
    mavlink2.MAV_PARAM_TYPE_UINT32: "<I", mavlink2.MAV_PARAM_TYPE_INT32: "<i",
}


def decode_param(value: float, ptype: int) -> float | int:
    """PX4 encodes integer parameters bytewise in the float field (not as a cast)."""
    fmt = _INT_TYPES.get(ptype)
    if fmt is None:
        return value
    raw = struct.pack("<f", value)
    return struct.unpack(fmt, raw[: struct.calcsize(fmt)])[0]


def encode_param(value: float | int, ptype: int) -> float:
    fmt = _INT_TYPES.get(ptype)
    if fmt is None:
        return float(value)
    raw = struct.pack(fmt, int(value)).ljust(4, b"\0")
    return struct.unpack("<f", raw)[0]
