"""Feetech SCS/STS codec (the "FT-SCS" protocol used by STS3215): pure functions, no I/O.

Frame: ``FF FF ID LEN X P1..Pn CHK`` with LEN = n + 2, CHK = ~(ID + LEN + X + sum(P)) & 0xFF.
X is the instruction in a request and the error byte in a status; the two framings are
identical, which is why an echoed request parses as a valid status (see servo.md section 3.4).
"""

from collections.abc import Iterable, Mapping

from .errors import ChecksumError, EncodeError, MalformedPacket, ProtocolError
from .packets import BROADCAST_ID, Instruction, Status

PING, READ, WRITE, REG_WRITE, ACTION, RESET, REBOOT = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06, 0x08
SYNC_READ, SYNC_WRITE = 0x82, 0x83
HEADER = b"\xff\xff"
MAX_ID = 0xFD  # 0..253 address devices; 0xFE is broadcast; 0xFF cannot be an ID

# Status error byte, same bits as register 65 "Status" (bit 4 is not documented as a fault).
FAULT_BITS = {
    0x01: "input_voltage",
    0x02: "angle_sensor",
    0x04: "overheat",
    0x08: "overcurrent",
    0x20: "overload",
}


def checksum(body: bytes) -> int:
    return ~sum(body) & 0xFF


def _frame(dev_id: int, x: int, params: bytes) -> bytes:
    if not 0 <= dev_id <= BROADCAST_ID:
        raise EncodeError(f"ID {dev_id} outside 0..254")
    if not 0 <= x <= 0xFF:
        raise EncodeError(f"instruction/error byte {x} outside 0..255")
    if len(params) > 253:
        raise EncodeError(f"{len(params)} parameter bytes exceed the 8-bit LEN field")
    body = bytes((dev_id, len(params) + 2, x)) + params
    return HEADER + body + bytes((checksum(body),))


def encode_instruction(pkt: Instruction) -> bytes:
    return _frame(pkt.id, pkt.inst, bytes(pkt.params))


def encode_status(pkt: Status) -> bytes:
    return _frame(pkt.id, pkt.error, bytes(pkt.params))


def ping(dev_id: int) -> bytes:
    return _frame(dev_id, PING, b"")


def read(dev_id: int, addr: int, length: int) -> bytes:
    return _frame(dev_id, READ, _bytes(addr, length))


def write(dev_id: int, addr: int, data: bytes) -> bytes:
    return _frame(dev_id, WRITE, _bytes(addr) + bytes(data))


def sync_read(addr: int, length: int, ids: Iterable[int]) -> bytes:
    return _frame(BROADCAST_ID, SYNC_READ, _bytes(addr, length, *ids))


def sync_write(addr: int, length: int, items: Mapping[int, bytes]) -> bytes:
    params = bytearray(_bytes(addr, length))
    for dev_id, data in items.items():
        if len(data) != length:
            raise EncodeError(f"ID {dev_id}: {len(data)} data bytes, expected {length}")
        params += _bytes(dev_id) + bytes(data)
    return _frame(BROADCAST_ID, SYNC_WRITE, bytes(params))


def status_size(n_params: int) -> int:
    return 6 + n_params


def _bytes(*values: int) -> bytes:
    try:
        return bytes(values)
    except ValueError as exc:
        raise EncodeError(f"byte value out of range in {values}") from exc


def _decode(buf, max_params: int) -> tuple[tuple[int, int, bytes] | None, int]:
    data = bytes(buf) if isinstance(buf, memoryview) else buf
    i = data.find(HEADER)
    if i < 0:
        # keep a trailing FF: it may be the first half of the next header
        return None, len(data) - (1 if data[-1:] == b"\xff" else 0)
    if len(data) < i + 4:
        return None, i
    dev_id, length = data[i + 2], data[i + 3]
    if dev_id == 0xFF:
        return None, i + 1  # FF FF FF: the real header may start one byte later
    if length < 2 or length - 2 > max_params:
        raise MalformedPacket(f"LEN {length} outside 2..{max_params + 2}", i + 1)
    end = i + 4 + length
    if len(data) < end:
        # a false header (noise, a truncated frame) must not hide a complete frame behind it
        raw, used = _lookahead(data, i, max_params)
        return (raw, used) if raw else (None, i)
    body = data[i + 2 : end - 1]
    if checksum(body) != data[end - 1]:
        raise ChecksumError(f"checksum {data[end - 1]:02X} != {checksum(body):02X}", i + 1)
    return (dev_id, data[i + 4], bytes(data[i + 5 : end - 1])), end


def _lookahead(data, i: int, max_params: int):
    try:
        raw, used = _decode(data[i + 1 :], max_params)
    except ProtocolError:
        return None, 0
    return (raw, i + 1 + used) if raw else (None, 0)


def decode_status(buf: bytes | bytearray | memoryview,
                  max_params: int = 253) -> tuple[Status | None, int]:
    """Decode the first status frame in ``buf``: (packet or None if incomplete, bytes consumed).
    ``max_params`` bounds LEN, so noise that looks like a long frame is refused at once."""
    raw, used = _decode(buf, max_params)
    return (Status(*raw) if raw else None), used


def decode_instruction(buf: bytes | bytearray | memoryview,
                       max_params: int = 253) -> tuple[Instruction | None, int]:
    raw, used = _decode(buf, max_params)
    return (Instruction(*raw) if raw else None), used


def faults(error: int) -> frozenset[str]:
    names = {name for bit, name in FAULT_BITS.items() if error & bit}
    names |= {f"bit{b}" for b in range(8) if error & (1 << b) and (1 << b) not in FAULT_BITS}
    return frozenset(names)
