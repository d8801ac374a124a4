"""Golden bytes: our encoders against the vendor SDKs' transmit bytes (test-only dependencies).

The SDKs are driven through a capture port that records what they would write, so no tty is
involved. Where dynamixel-sdk is wrong (it computes byte stuffing and then sends the unstuffed
packet), a test pins the bug down instead of copying it.
"""

import random

import pytest

from servo_driver.protocol import MalformedPacket, dxl, sts

scs = pytest.importorskip("scservo_sdk", reason="feetech-servo-sdk is a test dependency")
dx = pytest.importorskip("dynamixel_sdk", reason="dynamixel-sdk is a test dependency")


class CapturePort:
    """Duck-typed PortHandler: records writes, never answers (reads time out at once)."""

    def __init__(self):
        self.is_using, self.sent, self.baudrate = False, [], 1_000_000
        self.tx_time_per_byte = 0.01

    def clearPort(self):  # noqa: N802 - SDK API
        pass

    def writePort(self, packet):  # noqa: N802
        self.sent.append(bytes(packet))
        self.is_using = False  # the SDK clears it only in rxPacket
        return len(packet)

    def readPort(self, length):  # noqa: N802
        return []

    def setPacketTimeout(self, *_):  # noqa: N802
        pass

    def setPacketTimeoutMillis(self, *_):  # noqa: N802
        pass

    def isPacketTimeout(self):  # noqa: N802
        return True

    def getBaudRate(self):  # noqa: N802
        return self.baudrate


def last(port):
    return port.sent[-1]


def test_feetech_sdk_bytes_equal_ours():
    ph, port, rng = scs.PacketHandler(0), CapturePort(), random.Random(7)
    ph.ping(port, 1)
    assert last(port) == sts.ping(1)
    for _ in range(200):
        i, addr = rng.randrange(0, 253), rng.randrange(0, 70)
        n = rng.choice([1, 2, 4])
        ph.readTx(port, i, addr, n)
        assert last(port) == sts.read(i, addr, n)
        data = [rng.randrange(256) for _ in range(n)]
        ph.writeTxOnly(port, i, addr, n, data)
        assert last(port) == sts.write(i, addr, bytes(data))
        ids = rng.sample(range(253), rng.randrange(1, 8))
        gr = scs.GroupSyncRead(port, ph, addr, n)
        for j in ids:
            gr.addParam(j)
        gr.txPacket()
        assert last(port) == sts.sync_read(addr, n, ids)
        gw = scs.GroupSyncWrite(port, ph, addr, n)
        items = {j: bytes(rng.randrange(256) for _ in range(n)) for j in ids}
        for j, d in items.items():
            gw.addParam(j, list(d))
        gw.txPacket()
        assert last(port) == sts.sync_write(addr, n, items)


def _needs_stuffing(frame: bytes) -> bool:
    return b"\xff\xff\xfd" in frame[7:-2]


def test_dynamixel_sdk_bytes_equal_ours_when_no_stuffing_is_needed():
    ph, port, rng = dx.PacketHandler(2.0), CapturePort(), random.Random(11)
    ph.ping(port, 1)
    assert last(port) == dxl.ping(1)
    compared = 0
    for _ in range(300):
        i, addr, n = rng.randrange(0, 253), rng.randrange(0, 200), rng.choice([1, 2, 4, 8])
        ph.readTx(port, i, addr, n)
        assert last(port) == dxl.read(i, addr, n)
        data = bytes(rng.choice([0x00, 0x12, 0xFD, 0xFF]) for _ in range(n))
        ph.writeTxOnly(port, i, addr, n, list(data))
        if not _needs_stuffing(dxl.write(i, addr, data)):
            assert last(port) == dxl.write(i, addr, data)
            compared += 1
        ids = rng.sample(range(253), rng.randrange(1, 6))
        for fast in (False, True):
            gr = dx.GroupSyncRead(port, ph, addr, n)
            for j in ids:
                gr.addParam(j)
            gr.fastSyncReadTxPacket() if fast else gr.txPacket()
            ours = (dxl.fast_sync_read if fast else dxl.sync_read)(addr, n, ids)
            assert last(port) == ours
        br = dx.GroupBulkRead(port, ph)
        for j in ids:
            br.addParam(j, addr, n)
        br.txPacket()
        assert last(port) == dxl.bulk_read([(j, addr, n) for j in ids])
        gw = dx.GroupSyncWrite(port, ph, addr, n)
        items = {j: bytes(rng.randrange(256) for _ in range(n)) for j in ids}
        for j, d in items.items():
            gw.addParam(j, list(d))
        gw.txPacket()
        if not _needs_stuffing(dxl.sync_write(addr, n, items)):
            assert last(port) == dxl.sync_write(addr, n, items)
    assert compared > 100
    for a, b in [(0, 0), (1, 0x1234), (0xBEEF, 7)]:
        assert ph.updateCRC(0, list(bytes([a & 0xFF, b & 0xFF])), 2) == dxl.crc16(
            bytes([a & 0xFF, b & 0xFF]))


def test_dynamixel_sdk_stuffing_bug_is_documented():
    """dynamixel-sdk 4.1 calls addStuffing() in txPacket() and discards its result, so a
    payload containing FF FF FD goes out unstuffed (LEN 9 instead of 10). A servo - and our
    decoder - see an illegal FF FF FD 00 inside the frame; our encoder follows the e-Manual."""
    ph, port = dx.PacketHandler(2.0), CapturePort()
    ph.writeTxOnly(port, 1, 116, 4, [0xFF, 0xFF, 0xFD, 0x00])
    sdk = last(port)
    assert sdk == bytes.fromhex("FFFFFD0001090003740" "0FFFFFD00C907")
    ours = dxl.write(1, 116, bytes.fromhex("FFFFFD00"))
    assert ours == bytes.fromhex("FFFFFD00010A00037400FFFFFDFD0021E7")
    with pytest.raises(MalformedPacket):
        dxl.decode(sdk)
    # the stuffed list that addStuffing() returns (and the SDK drops) agrees with ours
    stuffed = ph.addStuffing(list(sdk))
    assert bytes(stuffed[: len(ours) - 2]) == ours[:-2]
