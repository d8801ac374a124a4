"""NatNetSource against the simulator's NatNet server on UDP loopback (ephemeral ports).

The source's clock is a ManualClock, so stamps are checked exactly (recv - reported latency)
without any wall-clock assertion; waits are bounded polls."""

from __future__ import annotations

import asyncio
import math
import socket
import struct
from types import SimpleNamespace

import numpy as np
import pytest

from companion.adapters.mocap.natnet import NatNetSource
from companion.core.clock import ManualClock
from companion.msgs import Header, MocapPose
from sim.noise import Normals, Uniforms
from sim.peers.natnet_server import (
    MocapStreamer,
    NatNetServer,
    encode_frame,
    encode_server_info,
    packet,
)
from sim.profile import MocapProfile
from sim.sensors import Mocap

T0 = 1_000_000_000_000
GROUP = "239.255.42.99"


def pose(body_id, p=(0.3, -1.2, 1.5), q=(0.9238795325, 0.0, 0.0, 0.3826834324), valid=True):
    return MocapPose(header=Header(stamp_ns=0, recv_ns=0, seq=0, source="sim"), body_id=body_id,
                     p_w=p, q_wb=q, valid=valid)


async def until(pred, timeout_s=5.0):
    """Poll until pred() holds; the bound only keeps a broken test from hanging."""
    for _ in range(int(timeout_s / 0.005)):
        if pred():
            return
        await asyncio.sleep(0.005)
    raise AssertionError("condition not reached")


class Rig:
    def __init__(self, server, source, got, task):
        self.server, self.source, self.got, self.task = server, source, got, task

    async def frame(self, poses, latency_s=0.006, t_ns=5_000_000_000, n=1):
        """Send a frame and wait until the source has taken it in."""
        before = self.source.c["frames"]
        self.server.send_frame(t_ns, poses, latency_s)
        await until(lambda: self.source.c["frames"] >= before + n)


async def rig(bodies=None, server_bodies=None, version=(4, 1, 0, 0), multicast=False,
              up_axis="y", **kw):
    data_port = 0
    if multicast:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        data_port = s.getsockname()[1]
        s.close()
    server = NatNetServer(server_bodies or {1: "drone", 2: "ground"}, host="127.0.0.1",
                          command_port=0, data_port=data_port, natnet_version=version,
                          multicast_group=GROUP if multicast else None, up_axis=up_axis)
    await server.start()
    got: list[MocapPose] = []
    source = NatNetSource(server="127.0.0.1", local="127.0.0.1", command_port=server.command_port,
                          data_port=server.data_port, multicast=multicast, bodies=bodies,
                          clock=ManualClock(T0), up_axis=up_axis, keepalive_s=0.05,
                          retry_s=0.05, **kw)
    task = asyncio.create_task(source.run(got.append))
    return Rig(server, source, got, task)


async def stop(r: Rig):
    assert not r.task.done(), "the source died"
    r.task.cancel()
    with pytest.raises(asyncio.CancelledError):
        await r.task
    r.server.close()


def close(a, b, tol):
    return all(abs(x - y) < tol for x, y in zip(a, b, strict=True))


@pytest.mark.timeout(15)
@pytest.mark.parametrize("version", [(3, 1, 0, 0), (4, 0, 0, 0), (4, 1, 0, 0), (4, 2, 0, 0)])
def test_unicast_by_id_valid_flag_and_latency(version):
    async def main():
        r = await rig(bodies=[1], version=version)
        await until(lambda: r.source.server_info is not None)
        assert r.source.version == version[:2] and r.source.server_info.clock_hz == 10_000_000
        await r.frame([pose(1), pose(2)], latency_s=0.006)
        assert [m.body_id for m in r.got] == [1]  # body 2 not selected
        m = r.got[0]
        assert m.valid and close(m.p_w, (0.3, -1.2, 1.5), 1e-6)
        assert close(m.q_wb, (0.9238795325, 0.0, 0.0, 0.3826834324), 1e-6)
        # stamp = arrival on our clock - (transmit - mid-exposure) / clock frequency
        assert m.header.recv_ns == T0 and m.header.stamp_ns == T0 - 6_000_000
        assert m.header.source == "mocap" and m.header.seq == 1
        await r.frame([pose(1, valid=False)], latency_s=0.0042)
        m = r.got[-1]
        assert not m.valid and m.header.stamp_ns == T0 - 4_200_000 and m.header.seq == 2
        await until(lambda: r.server.c["keepalives"] >= 1)  # unicast keeps the stream alive
        c = r.source.counters()
        assert c["frames"] == 2 and c["poses"] == 2
        assert c["malformed"] == c["truncated"] == c["foreign"] == c["bad_timestamps"] == 0
        await stop(r)

    asyncio.run(main())


@pytest.mark.timeout(15)
def test_by_name_from_model_definitions():
    async def main():
        r = await rig(bodies=["ground", 7], server_bodies={1: "drone", 2: "ground", 7: "arm"})
        await until(lambda: r.source.c["modeldefs"] >= 1)
        assert r.source.names == {"drone": 1, "ground": 2, "arm": 7}
        await r.frame([pose(1), pose(2, p=(5.0, 6.0, 7.0)), pose(7)])
        assert sorted(m.body_id for m in r.got) == [2, 7]
        assert close(next(m for m in r.got if m.body_id == 2).p_w, (5.0, 6.0, 7.0), 1e-6)
        assert r.source.c["unresolved"] == 0
        await stop(r)

    asyncio.run(main())


@pytest.mark.timeout(15)
def test_renamed_bodies_followed_when_the_frame_says_models_changed():
    async def main():
        r = await rig(bodies=["ground"])
        await until(lambda: r.source.c["modeldefs"] >= 1)
        await r.frame([pose(1), pose(2)])
        assert [m.body_id for m in r.got] == [2]
        r.server.set_bodies({1: "ground", 2: "drone"})  # the names swap ids in Motive
        await r.frame([pose(1), pose(2)])  # still by the old map: the new one is not known yet
        await until(lambda: r.source.c["modeldefs"] >= 2)
        await r.frame([pose(1), pose(2)])
        assert [m.body_id for m in r.got] == [2, 2, 1]
        await stop(r)

    asyncio.run(main())


@pytest.mark.timeout(15)
def test_unknown_name_stays_unresolved_and_counted():
    async def main():
        r = await rig(bodies=["nothing"])
        await until(lambda: r.source.c["modeldefs"] >= 1)
        await r.frame([pose(1), pose(2)])
        assert r.got == [] and r.source.c["unresolved"] == 1
        await until(lambda: r.server.c["modeldefs"] >= 2)  # and it keeps asking
        await stop(r)

    asyncio.run(main())


@pytest.mark.timeout(15)
def test_z_up_streaming():
    async def main():
        r = await rig(up_axis="z")
        await until(lambda: r.source.server_info is not None)
        await r.frame([pose(1)])
        assert close(r.got[0].p_w, (0.3, -1.2, 1.5), 1e-6)
        await stop(r)

    asyncio.run(main())


@pytest.mark.timeout(15)
def test_malformed_and_foreign_dropped_and_counted():
    async def main():
        r = await rig()
        await until(lambda: r.source.server_info is not None and r.server.clients)
        good = encode_frame(frame_number=100, bodies=[(1, (0, 1, 0), (0, 0, 0, 1), 0.0, True)],
                            stamp_mid_exposure=1, stamp_transmit=60_001)
        bad = {
            "truncated": [good[:-1], good[:3], b"", struct.pack("<HH", 7, 4) + good[4:8]],
            "malformed": [good + b"\0", packet(7, struct.pack("<ii", 1, -5) + bytes(60))],
            "foreign": [struct.pack("<HH", 0xFEFD, 0) + b"\x00" * 12,
                        bytes.fromhex("fd09000000ff01000000")],  # a MAVLink 2 frame start
        }
        for packets in bad.values():
            for p in packets:
                r.server.send_raw(p)
        # a valid frame from another host (127.0.0.2 is loopback too) is foreign
        other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        other.bind(("127.0.0.2", 0))
        client_addr = next(iter(r.server.clients))
        other.sendto(good, client_addr)
        other.close()
        # a server info announcing NatNet 2.9 must not change the version in use
        r.server.send_raw(encode_server_info(natnet_version=(2, 9, 0, 0)))
        await until(lambda: r.source.c["packets"] >= 1 + 8 + 1 + 1)
        await r.frame([pose(1)])  # and the stream still works
        c = r.source.counters()
        assert c["truncated"] == len(bad["truncated"]) and c["malformed"] == len(bad["malformed"])
        assert c["foreign"] == len(bad["foreign"]) + 1
        assert c["version"] == 1 and r.source.version == (4, 1)
        assert c["frames"] == 1 and [m.body_id for m in r.got] == [1]
        await stop(r)

    asyncio.run(main())


@pytest.mark.timeout(15)
def test_unsupported_server_version_never_decoded():
    async def main():
        r = await rig(version=(2, 9, 0, 0))
        await until(lambda: r.source.c["version"] >= 2)  # it keeps trying to connect
        r.server.send_frame(1_000, [pose(1)], 0.006)
        await until(lambda: r.source.c["no_server_info"] >= 1)
        assert r.got == [] and r.source.server_info is None
        await stop(r)

    asyncio.run(main())


@pytest.mark.timeout(15)
def test_stale_and_lost_frames():
    async def main():
        r = await rig()
        await until(lambda: r.source.server_info is not None and r.server.clients)
        for fn in (10, 11, 11, 9, 15):
            r.server.send_frame(1_000, [pose(1)], 0.006, frame_number=fn)
        await until(lambda: r.source.c["packets"] >= 6)
        c = r.source.counters()
        assert c["frames"] == 3 and c["stale"] == 2 and c["frames_lost"] == 3
        await stop(r)

    asyncio.run(main())


@pytest.mark.timeout(15)
def test_bad_timestamps_fall_back_to_the_configured_latency():
    async def main():
        r = await rig(default_latency_s=0.01)
        await until(lambda: r.source.server_info is not None and r.server.clients)
        r.server.send_raw(encode_frame(frame_number=1, bodies=[(1, (0, 1, 0), (0, 0, 0, 1),
                                                                0.0, True)],
                                       stamp_mid_exposure=500, stamp_transmit=100))
        await until(lambda: r.got)
        assert r.got[0].header.stamp_ns == T0 - 10_000_000
        assert r.source.c["bad_timestamps"] == 1
        await stop(r)

    asyncio.run(main())


def multicast_works() -> bool:
    try:
        r = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        r.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        r.bind(("", 0))
        r.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                     socket.inet_aton(GROUP) + socket.inet_aton("127.0.0.1"))
        r.settimeout(1.0)
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton("127.0.0.1"))
        s.sendto(b"probe", (GROUP, r.getsockname()[1]))
        ok = r.recvfrom(16)[0] == b"probe"
        r.close()
        s.close()
        return ok
    except OSError:
        return False


@pytest.mark.timeout(15)
@pytest.mark.skipif(not multicast_works(), reason="no multicast on loopback here")
def test_multicast():
    async def main():
        r = await rig(bodies=["drone"], multicast=True)
        await until(lambda: r.source.c["modeldefs"] >= 1)
        assert r.source.server_info.multicast
        await r.frame([pose(1), pose(2)])
        assert [m.body_id for m in r.got] == [1] and r.got[0].valid
        assert r.server.c["keepalives"] == 0  # multicast needs no subscription
        await stop(r)

    asyncio.run(main())


@pytest.mark.timeout(15)
def test_streamer_rate_loss_occlusion_latency():
    """The sim's Mocap model through the server: the profile's rate, its losses as frame-number
    gaps, its occlusions as valid=False, its latency in the stamps."""

    async def main():
        prof = MocapProfile(loss_frac=0.1, occlusions_per_min=30.0, occlusion_s=0.2)
        rng = np.random.default_rng(7)
        mocap = Mocap(prof, Normals(rng), Uniforms(rng), duration_s=2.0, body_id=1)
        r = await rig()
        await until(lambda: r.source.server_info is not None and r.server.clients)
        sent = []
        send = r.server.send_frame

        def record(t_ns, poses, latency_s, frame_number=None):
            sent.append((frame_number, poses[0].valid, latency_s))
            return send(t_ns, poses, latency_s, frame_number)

        r.server.send_frame = record
        streamer = MocapStreamer(r.server, mocap)
        veh = SimpleNamespace(q=(1.0, 0.0, 0.0, 0.0), body_origin_w=lambda: (1.0, 2.0, 3.0))
        for k in range(2000):  # 2 s of a 1 kHz physics loop
            streamer.step(k * 1_000_000, veh)
            await asyncio.sleep(0)  # the reader takes one datagram per loop pass
        streamer.flush(3_000_000_000)
        await until(lambda: r.source.c["frames"] == len(sent))
        assert mocap.frame == math.ceil(2.0 * prof.rate_hz)  # 240 Hz on the 1 kHz grid
        lost = mocap.frame - len(sent)
        assert 0 < lost < 0.25 * mocap.frame
        fns = [s[0] for s in sent]
        assert r.source.c["frames_lost"] == fns[-1] - fns[0] + 1 - len(fns)
        invalid = [m for m in r.got if not m.valid]
        assert len(invalid) == sum(not s[1] for s in sent) > 0
        for m, (_, _, lat) in zip(r.got, sent, strict=True):
            assert abs((T0 - m.header.stamp_ns) - lat * 1e9) <= 100  # one 10 MHz tick
            assert 0.005 - 1e-9 <= lat <= 0.007 + 1e-9
        assert all(close(m.p_w, (1.0, 2.0, 3.0), 0.01) for m in r.got if m.valid)
        await stop(r)

    asyncio.run(main())
