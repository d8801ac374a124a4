"""MAVLink 2 encoding and decoding of the few high-rate messages, without pymavlink's objects.

Why. pymavlink's `decode` builds a header object, a message object and its fields for every
frame (about 18 us for a HIGHRES_IMU), and `pack` about as much again; at 250 Hz IMU, 250 Hz
attitude and 250 Hz setpoints that is a few percent of a core spent on objects we read five
fields of. Here the same frames go through one `struct` call each way, with the message
layouts (wire order, CRC extra, payload size) taken from pymavlink's own dialect classes so the
two cannot disagree; the contract tests check the bytes against pymavlink's. Every other
message still goes through pymavlink.

CRC: MAVLink's X.25 (CRC-16/MCRF4XX) is the bit-reflected form of CRC-CCITT with init 0xFFFF;
`binascii.crc_hqx` computes the non-reflected one in C, so reflecting each input byte and the
result gives MAVLink's CRC without a Python loop per byte.
"""

from __future__ import annotations

import binascii
import struct

from pymavlink.dialects.v20 import common as mavlink2

_REV8 = bytes(int(f"{i:08b}"[::-1], 2) for i in range(256))
_HEADER = struct.Struct("<BBBBBBBHB")  # magic, len, incompat, compat, seq, sys, comp, msgid


def x25crc(data: bytes | bytearray) -> int:
    r = binascii.crc_hqx(data.translate(_REV8), 0xFFFF)
    return (_REV8[r & 0xFF] << 8) | _REV8[r >> 8]


class Layout:
    """One message's wire layout, from its pymavlink class."""

    __slots__ = ("msgid", "name", "crc_extra", "struct", "size", "fields", "lengths", "extra")

    def __init__(self, cls):
        self.msgid = cls.id
        self.name = cls.msgname
        self.crc_extra = cls.crc_extra
        self.struct = cls.unpacker
        self.size = cls.unpacker.size
        self.fields = tuple(cls.ordered_fieldnames)  # wire order
        self.lengths = tuple(cls.array_lengths)  # in wire order too; 0: not an array
        self.extra = bytes((cls.crc_extra,))

    def index(self, field: str) -> int:
        """Position of `field`'s (first) value in the unpacked tuple (arrays are flattened)."""
        pos = 0
        for f, n in zip(self.fields, self.lengths, strict=True):
            if f == field:
                return pos
            pos += max(1, n)
        raise KeyError(field)


HIGHRES_IMU = Layout(mavlink2.MAVLink_highres_imu_message)
ATTITUDE_QUATERNION = Layout(mavlink2.MAVLink_attitude_quaternion_message)
SET_ATTITUDE_TARGET = Layout(mavlink2.MAVLink_set_attitude_target_message)
ODOMETRY = Layout(mavlink2.MAVLink_odometry_message)
#: decoded here on receive
FAST_RX: dict[int, Layout] = {HIGHRES_IMU.msgid: HIGHRES_IMU,
                              ATTITUDE_QUATERNION.msgid: ATTITUDE_QUATERNION}


def decode_payload(layout: Layout, frame, start: int, plen: int) -> tuple | None:
    """The unpacked payload of an unsigned MAVLink 2 frame at `frame[start:]` whose payload is
    `plen` bytes, or None if its CRC is wrong. The caller has checked the framing."""
    end = start + 10 + plen
    crc = frame[end] | (frame[end + 1] << 8)
    if x25crc(bytes(frame[start + 1:end]) + layout.extra) != crc:
        return None
    payload = bytes(frame[start + 10:end])
    if plen < layout.size:  # MAVLink 2 strips trailing zero bytes
        payload += bytes(layout.size - plen)
    elif plen > layout.size:  # a newer dialect's extensions: ignore them
        payload = payload[: layout.size]
    return layout.struct.unpack(payload)


def encode(layout: Layout, seq: int, sysid: int, compid: int, *values) -> bytes:
    """One unsigned MAVLink 2 frame of `values` in wire order (arrays flattened)."""
    payload = layout.struct.pack(*values)
    n = len(payload)
    while n > 1 and payload[n - 1] == 0:  # MAVLink 2 truncation, as pymavlink does
        n -= 1
    msgid = layout.msgid
    head = _HEADER.pack(0xFD, n, 0, 0, seq, sysid, compid, msgid & 0xFFFF, msgid >> 16)
    body = head + payload[:n]
    crc = x25crc(body[1:] + layout.extra)
    return body + bytes((crc & 0xFF, crc >> 8))
