"""Px4Link against the simulator's PX4-like peer: real MAVLink 2 bytes on UDP loopback.

The peer runs the plant in real time in a thread; it records what it sent (sensor truth in
FLU) and what it applied to its Fcu (ENU), so each test compares the two ends of the wire.
Waits are bounded by deadlines; nothing asserts on how long something took.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import os
import random
import socket
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.adapters.px4 import (
    CommandDenied,
    CommandTimeout,
    FrameParser,
    LinkLost,
    Px4Link,
    SetpointsNotStreaming,
    fastmav,
    preflight,
)
from companion.adapters.px4.link import mavlink2
from companion.control.torque_ff import Px4LoopModel
from companion.dynamics.frames import qexp, qmul
from companion.msgs import AttitudeSample, AttitudeSetpoint, FcuStatus, Header, ImuSample, MocapPose
from sim.peers.realtime import run_px4_peer

HDR = Header(stamp_ns=0, recv_ns=0, seq=0, source="test")
YAW0 = math.radians(30.0)
F32 = 2e-6  # what survives MAVLink's float32 fields


async def until(pred, timeout_s: float = 5.0, what: str = "") -> None:
    deadline = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what or pred}")
        await asyncio.sleep(0.01)


@contextlib.asynccontextmanager
async def connected(link_kw: dict | None = None, **sim_kw):
    link = Px4Link("udpin:127.0.0.1:0", **(link_kw or {}))
    port = link.local_address[1]
    sim_kw.setdefault("yaw", YAW0)
    sim = run_px4_peer(f"udpout:127.0.0.1:{port}", **sim_kw)
    got: list = []
    task = asyncio.create_task(link.run(got.append))
    try:
        await link.wait_connected(5.0)
        yield sim, link, got
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        sim.stop()
        link.close()
        assert sim.error is None


class Streamer:
    """The tick's setpoint stream, at 250 Hz, while active."""

    def __init__(self, link: Px4Link, q, thrust: float):
        self.link, self.q, self.thrust = link, q, thrust
        self.task: asyncio.Task | None = None

    async def _run(self):
        while True:
            self.link.send_setpoint(AttitudeSetpoint(header=HDR, q_wb=self.q, thrust=self.thrust,
                                                     thrust_n=0.0))
            await asyncio.sleep(0.004)

    def start(self):
        self.task = asyncio.create_task(self._run())
        return self

    async def stop(self):
        self.task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await self.task


def qdist(a, b) -> float:
    """Largest component difference up to sign (acos of a dot product is ill-conditioned at
    float32 resolution)."""
    return min(max(abs(x - y) for x, y in zip(a, b, strict=True)),
               max(abs(x + y) for x, y in zip(a, b, strict=True)))


def run(coro):
    return asyncio.run(asyncio.wait_for(coro, 20.0))


# ------------------------------------------------------------------------------ connect/streams
def test_connect_requests_the_stream_rates_and_gets_them():
    async def main():
        async with connected() as (sim, link, got):
            await until(lambda: len(link.stream_results) == 5, what="stream acks")
            assert all(r == mavlink2.MAV_RESULT_ACCEPTED for r in link.stream_results.values())
            iv = sim.peer.intervals
            assert iv[mavlink2.MAVLINK_MSG_ID_HIGHRES_IMU] == 4000  # 250 Hz
            assert iv[mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION] == 4000
            assert iv[mavlink2.MAVLINK_MSG_ID_HEARTBEAT] == 1_000_000
            assert iv[mavlink2.MAVLINK_MSG_ID_SYS_STATUS] == 500_000
            assert iv[mavlink2.MAVLINK_MSG_ID_BATTERY_STATUS] == 1_000_000
            # delivered: what the peer streamed in a window, we decoded (loopback loses none)
            sent0 = sim.peer.sent_counts[mavlink2.MAVLINK_MSG_ID_HIGHRES_IMU]
            imu0 = link.counters()["imu"]
            await until(lambda: sim.peer.sent_counts[mavlink2.MAVLINK_MSG_ID_HIGHRES_IMU]
                        >= sent0 + 250, what="250 more IMU samples")
            await asyncio.sleep(0.05)  # let the last datagrams in
            sent = sim.peer.sent_counts[mavlink2.MAVLINK_MSG_ID_HIGHRES_IMU] - sent0
            recv = link.counters()["imu"] - imu0
            assert 0.95 * sent <= recv <= sent + 15
            # and at 250 Hz in simulation time
            tu = [t for t, _ in list(sim.peer.imu_sent)[-200:]]
            gaps = sorted(b - a for a, b in zip(tu, tu[1:], strict=False))
            assert gaps[len(gaps) // 2] == 4000
            st_ = link.status
            assert isinstance(st_, FcuStatus) and st_.link_ok and not st_.armed
            assert st_.battery_v is not None and 14.0 < st_.battery_v < 17.0
            c = link.counters()
            assert c["bad_crc"] == c["foreign_sysid"] == c["truncated"] == 0
            # our side of the handshake: heartbeats and TIMESYNC requests reached PX4
            assert sim.peer.counts.get("HEARTBEAT", 0) >= 1
            assert sim.peer.counts.get("TIMESYNC", 0) >= 5
            assert sim.peer.bad_frames == 0
    run(main())


def test_imu_and_attitude_arrive_in_flu_enu_with_stamps_on_our_clock():
    async def main():
        async with connected() as (sim, link, got):
            await link.arm()  # flying (level hover): body rates are not zero
            await until(lambda: link.sync.offset_ns is not None, what="timesync")
            n0 = len(got)
            await until(lambda: sum(isinstance(m, ImuSample) for m in got[n0:]) > 200,
                        what="IMU samples")
            t0 = sim.t0_ns
            # TIMESYNC both ways: our estimate of PX4's boot, and PX4's estimate of our clock
            assert abs(link.sync.offset_ns - t0) < 2_000_000
            assert abs(sim.peer.client_offset_ns - t0) < 2_000_000
            truth_imu = {tu * 1000 + t0: s for tu, s in sim.peer.imu_sent}
            truth_att = {ms * 1_000_000 + t0: s for ms, s in sim.peer.att_sent}
            imus = [m for m in got[n0:] if isinstance(m, ImuSample)]
            atts = [m for m in got[n0:] if isinstance(m, AttitudeSample)]
            matched = 0
            for m in imus:
                key = min(truth_imu, key=lambda k: abs(k - m.header.stamp_ns))
                assert abs(key - m.header.stamp_ns) < 2_000_000
                assert m.header.stamp_ns <= m.header.recv_ns
                s = truth_imu[key]
                for a, b in zip(m.gyro_b + m.accel_b, s.gyro_b + s.accel_b, strict=True):
                    assert abs(a - b) <= F32 * max(1.0, abs(b))
                matched += 1
            assert matched > 200
            assert sum(m.accel_b[2] for m in imus) / len(imus) > 9.0  # FLU: +g on z
            rates = 0.0
            for m in atts:
                key = min(truth_att, key=lambda k: abs(k - m.header.stamp_ns))
                assert abs(key - m.header.stamp_ns) < 2_000_000
                s = truth_att[key]
                assert qdist(m.q_wb, s.q_wb) < F32
                for a, b in zip(m.omega_b, s.omega_b, strict=True):
                    assert abs(a - b) <= F32 * max(1.0, abs(b))
                rates += sum(abs(w) for w in m.omega_b)
            assert rates > 0.0  # the sign checks above were not all on zeros
            # the yaw of the start pose came through: 30 deg about up in ENU
            q = atts[-1].q_wb
            yaw = math.atan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] ** 2 + q[3] ** 2))
            assert abs(yaw - YAW0) < math.radians(3.0)
    run(main())


# ------------------------------------------------------------------------------ arm/offboard
def test_arm_prestream_offboard_and_the_setpoint_reaches_the_fcu():
    async def main():
        async with connected() as (sim, link, got):
            await link.arm()
            assert link.armed and sim.peer.armed
            with pytest.raises(SetpointsNotStreaming):
                await link.start_offboard()
            # what PX4 answers when the pre-stream rule is bypassed: TEMPORARILY_REJECTED
            link.prestream_ns = 0
            link._sp_last_ns = link.clock.now_ns()
            link._sp_stream_start_ns = link._sp_last_ns
            with pytest.raises(CommandDenied) as e:
                await link.start_offboard()
            assert e.value.result == mavlink2.MAV_RESULT_TEMPORARILY_REJECTED
            link.prestream_ns = round(1e9)
            q = qmul((math.cos(YAW0 / 2), 0.0, 0.0, math.sin(YAW0 / 2)), qexp(0.08, -0.05, 0.0))
            thrust = sim.fcu.hover_thrust_param
            s = Streamer(link, q, thrust).start()
            await until(lambda: link.setpoint_stream_s() >= 1.05, what="pre-stream")
            assert not sim.peer.applied  # PX4 applies setpoints only in OFFBOARD
            await link.start_offboard()
            assert link.offboard and link.status.offboard
            assert sim.peer.main_mode == 6
            await until(lambda: len(sim.peer.applied) > 10, what="setpoints applied")
            _, q_fcu, thrust_fcu = sim.peer.applied[-1]
            assert qdist(q_fcu, q) < F32
            assert abs(thrust_fcu - thrust) < F32
            with sim.lock:
                assert qdist(sim.fcu.q_sp, q) < F32
            await s.stop()
            c = link.counters()
            assert c["setpoints_sent"] > 250 and c["setpoint_invalid"] == 0
            await link.land()
            assert sim.peer.main_mode == 4 and sim.peer.sub_mode == 6
            await link.disarm()
            assert not sim.peer.armed
    run(main())


def test_offboard_loss_failsafe_is_seen_in_the_heartbeat():
    async def main():
        async with connected() as (sim, link, got):
            await link.arm()
            s = Streamer(link, (math.cos(YAW0 / 2), 0.0, 0.0, math.sin(YAW0 / 2)),
                         sim.fcu.hover_thrust_param).start()
            await until(lambda: link.setpoint_stream_s() >= 1.05, what="pre-stream")
            await link.start_offboard()
            await s.stop()  # the companion stops streaming
            await until(lambda: not link.offboard, timeout_s=5.0, what="failsafe")
            assert sim.peer.failsafe and sim.peer.failsafe_count >= 1
            # PX4's default COM_OBL_RC_ACT (0): Position mode, holding where it was
            assert (link.main_mode, link.sub_mode) == (3, 0)
            assert link.status.link_ok and not link.status.offboard
    run(main())


def test_setpoints_that_are_not_a_rotation_or_a_thrust_are_not_sent():
    async def main():
        async with connected() as (sim, link, got):
            for q, t in (((0.0, 0.0, 0.0, 0.0), 0.5), ((1.0, 0.0, 0.0, 0.0), math.nan),
                         ((math.nan, 0.0, 0.0, 0.0), 0.5)):
                link.send_setpoint(AttitudeSetpoint(header=HDR, q_wb=q, thrust=t, thrust_n=0.0))
            assert link.counters()["setpoint_invalid"] == 3
            assert link.counters()["setpoints_sent"] == 0
    run(main())


# ------------------------------------------------------------------------------ link loss
def test_link_loss_is_reported_and_the_link_resumes_cleanly():
    async def main():
        async with connected() as (sim, link, got):
            await until(lambda: len(link.stream_results) == 5, what="stream acks")
            sim.peer.link_down = True
            await until(lambda: not link.link_ok, timeout_s=5.0, what="link lost")
            assert link.counters()["link_lost"] == 1
            lost = [m for m in got if isinstance(m, FcuStatus) and not m.link_ok]
            assert lost and not link.status.link_ok
            with pytest.raises(LinkLost):
                await link.arm()
            # PX4 comes back with default stream rates (as after a reboot)
            sim.peer.intervals = dict(sim.peer.DEFAULT_INTERVALS)
            link.stream_results.clear()
            sim.peer.link_down = False
            await until(lambda: link.link_ok, timeout_s=5.0, what="link back")
            assert link.counters()["link_restored"] == 1
            sts = [m for m in got if isinstance(m, FcuStatus)]
            i_lost = next(i for i, m in enumerate(sts) if not m.link_ok)
            assert any(m.link_ok for m in sts[i_lost:])  # "back" was reported as well
            await until(lambda: len(link.stream_results) == 5, what="streams re-requested")
            assert sim.peer.intervals[mavlink2.MAVLINK_MSG_ID_HIGHRES_IMU] == 4000
            await until(lambda: link.sync.offset_ns is not None, what="timesync again")
            n0 = len(got)
            await until(lambda: sum(isinstance(m, ImuSample) for m in got[n0:]) > 20)
            await link.arm()  # commands work again
            assert sim.peer.armed
    run(main())


def test_a_command_nobody_answers_times_out():
    async def main():
        sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sink.bind(("127.0.0.1", 0))
        link = Px4Link(f"udpout:127.0.0.1:{sink.getsockname()[1]}")
        task = asyncio.create_task(link.run(lambda m: None))
        try:
            with pytest.raises(CommandTimeout):
                await link.arm(timeout_s=1.2)
            assert link.counters()["command_retries"] >= 1
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
            link.close()
            sink.close()
    run(main())


# ------------------------------------------------------------------------------ bad input
def _frame(msg, sysid=1, compid=1, v1=False) -> bytes:
    m = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    return bytes(msg.pack(m, force_mavlink1=v1))


def _imu(marker: float):
    return mavlink2.MAVLink_highres_imu_message(1_000_000, marker, 0.0, -9.8, 0.0, 0.0, 0.0,
                                                0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0x3F, 0)


def test_foreign_and_malformed_packets_are_dropped_and_counted():
    async def main():
        # decoding, not timing: take the marker IMU frames whether or not TIMESYNC has converged
        async with connected(link_kw={"hold_imu_until_synced": False}) as (sim, link, got):
            addr = ("127.0.0.1", link.local_address[1])
            raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            before = link.counters()
            good = _frame(_imu(123.0))
            bad_crc = bytearray(_frame(_imu(456.0)))
            bad_crc[12] ^= 0x55
            packets = [
                _frame(_imu(111.0), sysid=42),  # another system
                bytes(bad_crc),
                good[:20],  # truncated datagram
                good,  # the next datagram is whole: must not be eaten by the cut one
                _frame(_imu(789.0), v1=True),  # MAVLink 1 where 2 is spoken
                b"\x00\x01garbage\xfd",  # junk, ending in a lone magic
                random.Random(7).randbytes(300),
            ]
            for p in packets:
                raw.sendto(p, addr)
            await until(lambda: link.counters()["wrong_version"] > before["wrong_version"],
                        what="packets processed")
            await asyncio.sleep(0.1)
            c = link.counters()
            assert c["foreign_sysid"] - before["foreign_sysid"] == 1
            assert c["bad_crc"] - before["bad_crc"] >= 1
            assert c["truncated"] - before["truncated"] >= 2  # the cut one and the junk's tail
            # >= : random bytes may hold a v1 magic and an unknown id, which has no CRC to check
            assert c["wrong_version"] - before["wrong_version"] >= 1
            assert c["junk_bytes"] > before["junk_bytes"]
            markers = [m.accel_b[0] for m in got if isinstance(m, ImuSample)]
            assert 123.0 in markers
            assert not {111.0, 456.0, 789.0} & set(markers)
            # the injected frame did not divert our stream away from PX4
            assert link._tx.remote[1] == sim.peer.address[1]
            hb = link.counters()["heartbeats"]
            await until(lambda: link.counters()["heartbeats"] > hb, what="still connected")
            raw.close()
    run(main())


def test_non_finite_or_absurd_imu_from_the_wire_is_counted_and_refused_by_the_core():
    """The parser counts a HIGHRES_IMU whose values are NaN or beyond the sensor's range per
    stream and hands it on (the log keeps what arrived); the core's entrance refuses it."""
    from companion.core.inputs import problem

    async def main():
        async with connected(link_kw={"hold_imu_until_synced": False}) as (sim, link, got):
            addr = ("127.0.0.1", link.local_address[1])
            raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            before = link.counters()["imu_invalid"]
            for marker in (math.nan, 5000.0, 321.0 / 4):
                raw.sendto(_frame(_imu(marker)), addr)
            await until(lambda: any(isinstance(m, ImuSample) and m.accel_b[0] == 80.25
                                    for m in got), what="the good marker")
            raw.close()
            assert link.counters()["imu_invalid"] - before == 2
            mine = [m for m in got if isinstance(m, ImuSample) and (
                m.accel_b[0] != m.accel_b[0] or m.accel_b[0] in (5000.0, 80.25))]
            assert [problem(m) is None for m in mine] == [False, False, True]
    run(main())


def _valid_frames() -> list[bytes]:
    return [_frame(_imu(float(i))) for i in range(3)] + [
        _frame(mavlink2.MAVLink_heartbeat_message(2, 12, 1, 0, 3, 3)),
        _frame(mavlink2.MAVLink_timesync_message(0, 5)),
    ]


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=600), st.booleans())
def test_parser_never_raises_on_arbitrary_bytes(data, datagram):
    c = dict.fromkeys(("bad_crc", "malformed", "truncated", "wrong_version", "junk_bytes",
                       "unknown_msgid"), 0)
    p = FrameParser(mavlink2.MAVLink(None), c)
    p.feed(data, datagram)
    p.feed(data[::-1], datagram)
    assert all(v >= 0 for v in c.values())


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(0, 4), max_size=8), st.lists(st.binary(max_size=30), max_size=8),
       st.lists(st.integers(0, 400), max_size=6))
def test_stream_parser_finds_every_frame_between_junk_however_it_is_split(order, junk, cuts):
    frames_ = _valid_frames()
    stream = b""
    want = []
    for i, k in enumerate(order):
        # junk without magic bytes: a junk 0xFD could legitimately eat a frame
        stream += junk[i % len(junk)].replace(b"\xfd", b"").replace(b"\xfe", b"") if junk else b""
        stream += frames_[k]
        want.append(k)
    c = dict.fromkeys(("bad_crc", "malformed", "truncated", "wrong_version", "junk_bytes",
                       "unknown_msgid"), 0)
    p = FrameParser(mavlink2.MAVLink(None), c)
    got = []
    pos = 0
    for cut in sorted(cuts) + [len(stream)]:
        cut = min(cut, len(stream))
        if cut >= pos:
            got += p.feed(stream[pos:cut], datagram=False)
            pos = cut
    kinds = []
    for m in got:
        if type(m) is tuple:  # the hot streams come out as (msgid, sysid, compid, values)
            assert m[0] == mavlink2.MAVLINK_MSG_ID_HIGHRES_IMU
            kinds.append(int(m[3][fastmav.HIGHRES_IMU.index("xacc")]))
            continue
        kinds.append(3 if m.get_type() == "HEARTBEAT" else 4)
    assert kinds == want
    assert c["bad_crc"] == c["malformed"] == 0


# ------------------------------------------------------------------------------ fastmav
_f32 = st.floats(-1e6, 1e6, width=32)


@settings(max_examples=200, deadline=None)
@given(st.binary(min_size=0, max_size=128), st.integers(0, 255))
def test_fast_crc_is_mavlinks_x25(data, extra):
    from pymavlink.generator.mavcrc import x25crc_slow  # the reference, byte by byte

    assert fastmav.x25crc(data + bytes((extra,))) == x25crc_slow(data + bytes((extra,))).crc


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**32 - 1), st.lists(_f32, min_size=8, max_size=8), st.integers(0, 255),
       st.integers(1, 255), st.integers(0, 255))
def test_fast_setpoint_and_odometry_frames_are_pymavlinks_bytes(t, v, seq, sysid, mask):
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=191)
    mav.seq = seq
    ref = mavlink2.MAVLink_set_attitude_target_message(t, 1, 1, mask, v[:4], v[4], v[5], v[6],
                                                      v[7]).pack(mav)
    assert fastmav.encode(fastmav.SET_ATTITUDE_TARGET, seq, sysid, 191, t, *v[:4], v[4], v[5],
                          v[6], v[7], 1, 1, mask) == ref
    cov = [float(i) * v[0] for i in range(21)]
    vcov = [math.nan] + [0.0] * 20
    ref = mavlink2.MAVLink_odometry_message(t, 1, 8, v[0], v[1], v[2], v[3:7], *([v[7]] * 6),
                                            cov, vcov, 2, 1, 100).pack(mav)
    got = fastmav.encode(fastmav.ODOMETRY, seq, sysid, 191, t, v[0], v[1], v[2], *v[3:7],
                         *([v[7]] * 6), *cov, *vcov, 1, 8, 2, 1, 100)
    assert got == ref


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**63), st.lists(_f32, min_size=13, max_size=13), st.integers(0, 0xFFFF))
def test_fast_imu_decode_is_pymavlinks(t, v, fields):
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    m = mavlink2.MAVLink_highres_imu_message(t, *v, fields, 0)
    frame = m.pack(mav)
    c = dict.fromkeys(("bad_crc", "malformed", "truncated", "wrong_version", "junk_bytes",
                       "unknown_msgid"), 0)
    (got,) = FrameParser(mavlink2.MAVLink(None), c).feed(frame)
    ref = mavlink2.MAVLink(None).decode(bytearray(frame))
    assert got[:3] == (105, 1, 1)
    assert got[3] == tuple(getattr(ref, f) for f in fastmav.HIGHRES_IMU.fields)
    bad = bytearray(frame)
    bad[12] ^= 0x40  # a flipped payload bit: the CRC must catch it
    assert FrameParser(mavlink2.MAVLink(None), c).feed(bytes(bad)) == []
    assert c["bad_crc"] >= 1  # (and the resync may try once more inside the frame)


# ------------------------------------------------------------------------------ mocap, params
def test_mocap_goes_out_as_vision_odometry_in_ned_with_our_stamp():
    async def main():
        # a 2 s mocap period: the second pose below is throttled however slow the host is
        async with connected(link_kw={"mocap_max_hz": 0.5}) as (sim, link, got):
            await until(lambda: len(sim.peer._ts_samples) >= 5, what="peer timesync")
            q = qmul((math.cos(0.4), 0.0, 0.0, math.sin(0.4)), qexp(0.05, 0.02, 0.0))
            stamp = link.clock.now_ns() - 6_000_000
            pose = MocapPose(header=Header(stamp_ns=stamp, recv_ns=stamp + 6_000_000, seq=1,
                                           source="mocap"),
                             body_id=1, p_w=(1.0, 2.0, 3.0), q_wb=q, valid=True)
            link.send_mocap(pose)
            link.send_mocap(pose)  # straight after: over the rate cap
            link.send_mocap(MocapPose(header=pose.header, body_id=1, p_w=(0.0, 0.0, 0.0),
                                      q_wb=(1.0, 0.0, 0.0, 0.0), valid=False))
            await until(lambda: len(sim.peer.odometry) >= 1, what="odometry")
            _, o = sim.peer.odometry[-1]
            assert o["estimator_type"] == mavlink2.MAV_ESTIMATOR_TYPE_VISION
            assert o["frame_id"] == mavlink2.MAV_FRAME_LOCAL_NED
            assert o["child_frame_id"] == mavlink2.MAV_FRAME_BODY_FRD
            assert all(abs(a - b) < 1e-6 for a, b in zip(o["p_w"], (1.0, 2.0, 3.0), strict=True))
            assert qdist(o["q_wb"], q) < F32
            # PX4 maps our time_usec through the offset it learnt from our TIMESYNC answers
            assert abs(o["stamp_ns"] - (stamp - sim.t0_ns)) < 2_000_000
            assert o["pose_covariance"][0] > 0.0 and o["pose_covariance"][15] > 0.0
            c = link.counters()
            assert (c["mocap_sent"], c["mocap_throttled"], c["mocap_invalid"]) == (1, 1, 1)
            assert len(sim.peer.odometry) == 1
    run(main())


def test_preflight_flags_each_parameter_that_is_wrong_and_says_the_fix():
    async def main():
        bad = {"MAV_TYPE": 0, "EKF2_HGT_REF": 0, "COM_OF_LOSS_T": 5.0, "MC_ROLL_P": 4.0,
               "EKF2_EV_CTRL": 15}
        async with connected(params=bad) as (sim, link, got):
            findings = await preflight(link, loop_model=Px4LoopModel(), ev_delay_ms=6.0)
            by = {f.param: f for f in findings}
            assert len(by) == 12
            warned = {p for p, f in by.items() if f.level == "warning"}
            assert warned == set(bad)
            assert "MAV_TYPE=2" in by["MAV_TYPE"].message
            assert "EKF2_HGT_REF=3" in by["EKF2_HGT_REF"].message
            assert "EKF2_EV_CTRL=11" in by["EKF2_EV_CTRL"].message
            assert by["MAV_TYPE"].value == 0  # an INT32 decoded from PX4's bytewise float
            assert by["IMU_GYRO_RATEMAX"].value == 400
            assert by["MC_PITCH_P"].level == "ok"
            assert link.vehicle_type == 0  # the heartbeat says GENERIC too
    run(main())


def test_serial_stream_over_a_pty_is_decoded():
    master, slave = os.openpty()
    name = os.ttyname(slave)

    async def main():
        link = Px4Link(f"serial:{name}:921600", hold_imu_until_synced=False)  # no TIMESYNC
        link.open()  # raw mode set before any byte arrives (a cooked tty would mangle them)
        got: list = []
        task = asyncio.create_task(link.run(got.append))
        try:
            hb = _frame(mavlink2.MAVLink_heartbeat_message(2, 12, 1, 0, 3, 3))
            data = b"\x00junk" + hb + _frame(_imu(7.0)) + b"\xfd\x05" + _frame(_imu(8.0))
            for i in range(0, len(data), 7):  # dribbled in, as a UART delivers it
                os.write(master, data[i:i + 7])
                await asyncio.sleep(0.002)
            await until(lambda: sum(isinstance(m, ImuSample) for m in got) == 2,
                        what="serial IMU")
            assert [m.accel_b[0] for m in got if isinstance(m, ImuSample)] == [7.0, 8.0]
            assert link.link_ok
            c = link.counters()
            assert c["bad_crc"] + c["malformed"] >= 1  # the stray 0xFD 0x05: resynchronised
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
            link.close()

    try:
        run(main())
    finally:
        os.close(master)
        os.close(slave)
