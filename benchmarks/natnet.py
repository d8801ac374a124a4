"""NatNet frame parse cost: our codec against peers on the same bytes, in the same run.

    python benchmarks/natnet.py [--json] [--frames N] [--bodies K] [--version 4.1]

The frame is what Motive sends for K rigid bodies of 4 markers: a marker set per body plus "all",
the labeled markers, the rigid bodies, NatNet 4.1 section sizes, the suffix with its stamps.
Peers, each timed per frame over the same datagram:
- `ours`: `decode` (bytes -> FrameOfData), and `pose`: the adapter's whole datagram path
  (filter, decode, latency, axes, one MocapPose per body);
- `naive`: the struct-by-struct parse of the vendor's sample client (a slice and an
  int.from_bytes or struct.unpack per field, objects per item), written out here;
- `natnet_pypi`: `natnet` 0.3.0 from PyPI (`DataFrame.read_from_buffer`), if installed;
  `natnet_pypi_correct` says whether it got the stamps and params right on this version.
Timings vary with the load of the shared box; the JSON carries the load average.
"""

from __future__ import annotations

import argparse
import struct
import sys
import time
from pathlib import Path

# this script's own directory goes off the path: its name would shadow PyPI's `natnet`
_HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]
sys.path.insert(0, str(_HERE.parent))

from benchmarks._common import emit, pct  # noqa: E402
from companion.adapters.mocap.natnet import NatNetSource, ServerInfo, decode  # noqa: E402
from companion.core.clock import ManualClock  # noqa: E402

MID, RCV, TX = 7_000_000_000, 7_000_030_000, 7_000_060_000
PARAMS = 0x01  # recording


def build_frame(version: tuple[int, int], n_bodies: int) -> bytes:
    sized = version >= (4, 1)

    def sec(count, body):
        return struct.pack("<i", count) + (struct.pack("<i", len(body)) if sized else b"") + body

    markers = [(0.1 * k, 1.0 + 0.01 * k, -0.2 * k) for k in range(4)]
    pts = b"".join(struct.pack("<3f", *m) for m in markers)
    sets = [(f"body{i}", pts) for i in range(n_bodies)] + [("all", pts * n_bodies)]
    ms = b"".join(n.encode() + b"\0" + struct.pack("<i", len(p) // 12) + p for n, p in sets)
    rbs = b"".join(struct.pack("<i3f4ffh", i + 1, 0.1 * i, 1.0, -0.5, 0.0, 0.38, 0.0, 0.92,
                               0.0004, 1) for i in range(n_bodies))
    lm = b"".join(struct.pack("<i3ffhf", ((i + 1) << 16) | k, *markers[k], 0.014, 0x04, 1e-4)
                  for i in range(n_bodies) for k in range(4))
    body = struct.pack("<i", 4242) + sec(len(sets), ms) + sec(0, b"") + sec(n_bodies, rbs)
    body += sec(0, b"")
    if sized:
        body += sec(0, b"")
    body += sec(4 * n_bodies, lm) + sec(0, b"") + sec(0, b"")
    body += struct.pack("<IIdQQQ", 0, 0, 17.25, MID, RCV, TX)
    if version[0] >= 4:
        body += struct.pack("<II", 1_700_000_000, 5)  # a PTP-synchronised system's stamp
    body += struct.pack("<h", PARAMS)
    return struct.pack("<HH", 7, len(body)) + body


def naive_parse(data: bytes, major: int, minor: int) -> dict:
    """The vendor sample's style: re-slice the packet for every field."""
    sized = (major, minor) >= (4, 1)

    def i32(d, o):
        return int.from_bytes(d[o:o + 4], byteorder="little", signed=True)

    d = data[4:]
    o = 0
    frame = {"frame_number": i32(d, o), "rigid_bodies": []}
    o += 4
    n = i32(d, o)
    o += 8 if sized else 4
    for _ in range(n):
        name, _, _ = bytes(d[o:]).partition(b"\0")
        o += len(name) + 1
        nm = i32(d, o)
        o += 4
        for _ in range(nm):
            struct.unpack("<fff", d[o:o + 12])
            o += 12
    n = i32(d, o)
    o += 8 if sized else 4
    for _ in range(n):
        struct.unpack("<fff", d[o:o + 12])
        o += 12
    n = i32(d, o)
    o += 8 if sized else 4
    for _ in range(n):
        rb_id = i32(d, o)
        pos = struct.unpack("<fff", d[o + 4:o + 16])
        rot = struct.unpack("<ffff", d[o + 16:o + 32])
        (err,) = struct.unpack("<f", d[o + 32:o + 36])
        (param,) = struct.unpack("h", d[o + 36:o + 38])
        frame["rigid_bodies"].append({"id": rb_id, "pos": pos, "rot": rot, "error": err,
                                      "valid": bool(param & 1)})
        o += 38
    for _ in range(2 if sized else 1):  # skeletons (and assets): empty in this frame
        o += 8 if sized else 4
    n = i32(d, o)
    o += 8 if sized else 4
    for _ in range(n):
        i32(d, o)
        struct.unpack("<fff", d[o + 4:o + 16])
        struct.unpack("<f", d[o + 16:o + 20])
        struct.unpack("h", d[o + 20:o + 22])
        struct.unpack("<f", d[o + 22:o + 26])
        o += 26
    o += 16 if sized else 8  # force plates, devices: empty
    frame["timecode"] = i32(d, o)
    frame["timecode_sub"] = i32(d, o + 4)
    (frame["timestamp"],) = struct.unpack("<d", d[o + 8:o + 16])
    o += 16
    for k in ("mid", "received", "transmit"):
        frame[k] = int.from_bytes(d[o:o + 8], byteorder="little", signed=True)
        o += 8
    if major >= 4:
        o += 8
    (frame["params"],) = struct.unpack("h", d[o:o + 2])
    return frame


def timed(fn, n: int) -> list[int]:
    for _ in range(200):
        fn()
    out = []
    clock = time.perf_counter_ns
    for _ in range(n):
        t = clock()
        fn()
        out.append(clock() - t)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--frames", type=int, default=20000)
    ap.add_argument("--bodies", type=int, default=1)
    ap.add_argument("--version", default="4.1")
    a = ap.parse_args()
    version = tuple(int(x) for x in a.version.split("."))[:2]
    data = build_frame(version, a.bodies)
    res: dict = {"natnet_version": a.version, "bodies": a.bodies, "frame_bytes": len(data),
                 "frames": a.frames}

    def record(name, samples):
        res[f"{name}_p50_us"] = pct(samples, 50) / 1e3
        res[f"{name}_p99_us"] = pct(samples, 99) / 1e3

    f = decode(data, version)
    assert f.stamp_transmit == TX and f.params == PARAMS and len(f.rigid_bodies) == a.bodies
    record("ours", timed(lambda: decode(data, version), a.frames))

    src = NatNetSource(server="127.0.0.1", bodies=None, clock=ManualClock(0))
    src._server_ip = "127.0.0.1"
    src._on_server_info(ServerInfo("bench", (3, 1, 0, 0), (*version, 0, 0), 10_000_000, 1511,
                                   False, "0.0.0.0"))
    sink = []
    src._put = sink.append
    addr = ("127.0.0.1", 1511)

    def pose_path():
        src._last_frame = None  # the same frame number each time must not count as stale
        src.on_datagram(data, addr)
        sink.clear()

    record("pose", timed(pose_path, a.frames))

    g = naive_parse(data, *version)
    assert g["transmit"] == TX and g["params"] == PARAMS and len(g["rigid_bodies"]) == a.bodies
    record("naive", timed(lambda: naive_parse(data, *version), a.frames))

    try:
        from natnet.data_frame import DataFrame
        from natnet.packet_buffer import PacketBuffer
        from natnet.version import Version
    except ImportError:
        res["natnet_pypi"] = "not installed"
    else:
        v = Version(*version)
        h = DataFrame.read_from_buffer(PacketBuffer(data[4:]), v)
        res["natnet_pypi_correct"] = bool(
            h.suffix.stamp_transmit == TX and h.suffix.param == PARAMS
            and len(h.rigid_bodies) == a.bodies)
        record("natnet_pypi", timed(lambda: DataFrame.read_from_buffer(PacketBuffer(data[4:]), v),
                                    a.frames))
    emit(res, a.json)


if __name__ == "__main__":
    main()
