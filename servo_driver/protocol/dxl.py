"""DYNAMIXEL Protocol 2.0 codec: pure functions, no I/O.

Frame: ``FF FF FD 00 ID LEN_L LEN_H INST P1..Pn CRC_L CRC_H``; LEN = stuffed(INST..Pn) + 2.
Status: INST = 0x55 and P1 is the error byte. CRC-16 (poly 0x8005, init 0, unreflected) runs
over the stuffed frame. Stuffing: every ``FF FF FD`` inside INST..Pn is sent as ``FF FF FD FD``,
so the header ``FF FF FD 00`` can never appear inside a valid frame.
"""

from collections.abc import Iterable, Mapping, Sequence

from .errors import ChecksumError, EncodeError, MalformedPacket, ProtocolError
from .packets import BROADCAST_ID, Instruction, Status

PING, READ, WRITE, REG_WRITE, ACTION, FACTORY_RESET, REBOOT, CLEAR = (
    0x01, 0x02, 0x03, 0x04, 0x05, 0x06, 0x08, 0x10,
)
STATUS, SYNC_READ, SYNC_WRITE, FAST_SYNC_READ, BULK_READ, BULK_WRITE = (
    0x55, 0x82, 0x83, 0x8A, 0x92, 0x93,
)
HEADER = b"\xff\xff\xfd\x00"
MAX_ID = 0xFC  # 0..252; 0xFD would collide with the header, 0xFE is broadcast
MAX_LEN = 1024  # receive guard; X-series buffers are far smaller
_PATTERN, _STUFFED = b"\xff\xff\xfd", b"\xff\xff\xfd\xfd"

# Error byte: bit 7 = Alert (read Hardware Error Status @70); bits 0..6 hold an error *number*.
ERROR_NUMBERS = {
    1: "result_fail",
    2: "instruction",
    3: "crc",
    4: "data_range",
    5: "data_length",
    6: "data_limit",
    7: "access",
}
ALERT = 0x80
HARDWARE_ERROR_BITS = {
    0x01: "input_voltage",
    0x04: "overheating",
    0x08: "motor_encoder",
    0x10: "electrical_shock",
    0x20: "overload",
}


def _crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else crc << 1
        table.append(crc & 0xFFFF)
    return tuple(table)


_TABLE = _crc_table()


def crc16(data: bytes, crc: int = 0) -> int:
    table = _TABLE
    for b in data:
        crc = ((crc << 8) & 0xFFFF) ^ table[((crc >> 8) ^ b) & 0xFF]
    return crc


def stuff(body: bytes) -> bytes:
    # FF FF FD cannot overlap itself, so a single left-to-right replace is exact
    return body.replace(_PATTERN, _STUFFED) if _PATTERN in body else body


def unstuff(body: bytes) -> bytes:
    if _PATTERN not in body:
        return body
    plain = body.replace(_STUFFED, _PATTERN)
    if stuff(plain) != body:
        raise ValueError("FF FF FD not followed by the stuffing byte FD")
    return plain


def _frame(dev_id: int, inst: int, params: bytes, stuffed: bool = True) -> bytes:
    if not (0 <= dev_id <= MAX_ID or dev_id == BROADCAST_ID):
        raise EncodeError(f"ID {dev_id} outside 0..252 and not broadcast")
    if not 0 <= inst <= 0xFF:
        raise EncodeError(f"instruction {inst} outside 0..255")
    body = bytes((inst,)) + params
    if stuffed:
        body = stuff(body)
    length = len(body) + 2
    if length > 0xFFFF:
        raise EncodeError("frame too long for the 16-bit LEN field")
    head = HEADER + bytes((dev_id, length & 0xFF, length >> 8)) + body
    crc = crc16(head)
    return head + bytes((crc & 0xFF, crc >> 8))


def encode_instruction(pkt: Instruction) -> bytes:
    return _frame(pkt.id, pkt.inst, bytes(pkt.params))


def encode_status(pkt: Status) -> bytes:
    if not 0 <= pkt.error <= 0xFF:
        raise EncodeError(f"error byte {pkt.error} outside 0..255")
    return _frame(pkt.id, STATUS, bytes((pkt.error,)) + bytes(pkt.params))


def _u16(*values: int) -> bytes:
    out = bytearray()
    for v in values:
        if not 0 <= v <= 0xFFFF:
            raise EncodeError(f"{v} does not fit 16 bits")
        out += bytes((v & 0xFF, v >> 8))
    return bytes(out)


def _ids(ids: Iterable[int]) -> bytes:
    ids = bytes(ids) if not isinstance(ids, bytes) else ids
    if any(i > MAX_ID for i in ids):
        raise EncodeError(f"IDs {list(ids)} include one above 252")
    return ids


def ping(dev_id: int) -> bytes:
    return _frame(dev_id, PING, b"")


def read(dev_id: int, addr: int, length: int) -> bytes:
    return _frame(dev_id, READ, _u16(addr, length))


def write(dev_id: int, addr: int, data: bytes) -> bytes:
    return _frame(dev_id, WRITE, _u16(addr) + bytes(data))


def reboot(dev_id: int) -> bytes:
    return _frame(dev_id, REBOOT, b"")


def sync_read(addr: int, length: int, ids: Iterable[int]) -> bytes:
    return _frame(BROADCAST_ID, SYNC_READ, _u16(addr, length) + _ids(ids))


def fast_sync_read(addr: int, length: int, ids: Iterable[int]) -> bytes:
    return _frame(BROADCAST_ID, FAST_SYNC_READ, _u16(addr, length) + _ids(ids))


def sync_write(addr: int, length: int, items: Mapping[int, bytes]) -> bytes:
    params = bytearray(_u16(addr, length))
    for dev_id, data in items.items():
        if len(data) != length:
            raise EncodeError(f"ID {dev_id}: {len(data)} data bytes, expected {length}")
        params += _ids((dev_id,)) + bytes(data)
    return _frame(BROADCAST_ID, SYNC_WRITE, bytes(params))


def bulk_read(items: Sequence[tuple[int, int, int]]) -> bytes:
    """items: (id, address, length) per servo; each may read a different block."""
    params = bytearray()
    for dev_id, addr, length in items:
        params += _ids((dev_id,)) + _u16(addr, length)
    return _frame(BROADCAST_ID, BULK_READ, bytes(params))


def fast_sync_status(entries: Sequence[tuple[int, int, bytes]]) -> bytes:
    """The single combined reply to FAST_SYNC_READ: (id, error, data) per servo, in order.

    Layout ``HDR FE LEN 55 [ERR ID DATA CRC]*N`` where each CRC covers the frame so far and the
    last one is the frame CRC. The e-Manual does not say how stuffing interacts with the
    per-device CRCs, so this frame is sent unstuffed and decoded without unstuffing.
    """
    if not entries:
        raise EncodeError("fast sync status needs at least one entry")
    size = sum(4 + len(d) for _, _, d in entries) + 1
    out = bytearray(HEADER + bytes((BROADCAST_ID, size & 0xFF, size >> 8, STATUS)))
    for k, (dev_id, err, data) in enumerate(entries):
        out += bytes((err, dev_id)) + bytes(data)
        crc = crc16(bytes(out))
        if k < len(entries) - 1:
            out += bytes((crc & 0xFF, crc >> 8))
    return bytes(out + bytes((crc & 0xFF, crc >> 8)))


def split_fast_sync(status: Status, length: int) -> list[Status]:
    """Per-servo statuses from a decoded FAST_SYNC_READ reply (the frame CRC covered them all)."""
    blob = bytes((status.error,)) + status.params + b"\x00\x00"  # pad the frame CRC back
    step = length + 4
    if len(blob) % step:
        raise ValueError(f"fast sync payload of {len(blob)} bytes is not a multiple of {step}")
    return [
        Status(blob[k + 1], blob[k], blob[k + 2 : k + 2 + length])
        for k in range(0, len(blob), step)
    ]


def status_size(n_params: int) -> int:
    """Unstuffed size of a status with ``n_params`` data bytes (stuffing may add more)."""
    return 11 + n_params


def fast_status_size(n_servos: int, length: int) -> int:
    return 8 + n_servos * (length + 4)


def decode(buf: bytes | bytearray | memoryview,
           max_len: int = MAX_LEN) -> tuple[Instruction | Status | None, int]:
    """Decode the first frame in ``buf``: (packet or None if incomplete, bytes consumed).
    ``max_len`` bounds the LEN field, so noise that looks like a long frame is refused."""
    data = bytes(buf) if isinstance(buf, memoryview) else buf
    i = data.find(HEADER)
    if i < 0:
        tail = 3 if data.endswith(_PATTERN) else 2 if data.endswith(b"\xff\xff") else (
            1 if data.endswith(b"\xff") else 0
        )
        return None, len(data) - tail
    if len(data) < i + 8:
        return None, i
    dev_id = data[i + 4]
    length = data[i + 5] | data[i + 6] << 8
    if not (dev_id <= MAX_ID or dev_id == BROADCAST_ID):
        raise MalformedPacket(f"ID {dev_id}", i + 1)
    if not 3 <= length <= max_len:
        raise MalformedPacket(f"LEN {length} outside 3..{max_len}", i + 1)
    end = i + 7 + length
    if len(data) < end:
        # a false header must not hide a complete frame behind it
        try:
            pkt, used = decode(data[i + 1 :], max_len)
        except ProtocolError:
            return None, i
        return (pkt, i + 1 + used) if pkt is not None else (None, i)
    crc = crc16(data[i : end - 2])
    if crc != (data[end - 2] | data[end - 1] << 8):
        raise ChecksumError(f"CRC {data[end - 2]:02X}{data[end - 1]:02X} != {crc:04X}", i + 1)
    inst = data[i + 7]
    body = bytes(data[i + 8 : end - 2])
    if inst != STATUS:
        try:
            return Instruction(dev_id, inst, unstuff(body)), end
        except ValueError as exc:
            raise MalformedPacket(str(exc), i + 1) from exc
    if not body:
        raise MalformedPacket("status without error byte", i + 1)
    if dev_id != BROADCAST_ID:
        try:
            body = unstuff(body)
        except ValueError as exc:
            raise MalformedPacket(str(exc), i + 1) from exc
    return Status(dev_id, body[0], body[1:]), end


def decode_status(buf: bytes | bytearray | memoryview,
                  max_params: int = MAX_LEN - 4) -> tuple[Status | None, int]:
    """Like ``decode`` but an instruction frame (an echo) is skipped, returned as None.
    ``max_params`` bounds the data bytes (stuffing may add up to a third more)."""
    pkt, used = decode(buf, min(MAX_LEN, 4 + max_params + max_params // 3 + 1))
    return (pkt if isinstance(pkt, Status) else None), used


def decode_instruction(buf: bytes | bytearray | memoryview,
                       max_params: int = MAX_LEN - 3) -> tuple[Instruction | None, int]:
    pkt, used = decode(buf, min(MAX_LEN, 3 + max_params + max_params // 3 + 1))
    return (pkt if isinstance(pkt, Instruction) else None), used


def faults(error: int) -> frozenset[str]:
    names = set()
    if error & ALERT:
        names.add("alert")
    number = error & 0x7F
    if number:
        names.add(ERROR_NUMBERS.get(number, f"error_{number}"))
    return frozenset(names)


def hardware_faults(value: int) -> frozenset[str]:
    return frozenset(name for bit, name in HARDWARE_ERROR_BITS.items() if value & bit)
