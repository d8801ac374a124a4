"""Pure codecs: bytes in, (packet, bytes consumed) out. No I/O, no clocks."""

from . import dxl, sts, tables
from .errors import ChecksumError, EncodeError, MalformedPacket, ProtocolError
from .packets import BROADCAST_ID, Instruction, Status

__all__ = [
    "BROADCAST_ID", "ChecksumError", "EncodeError", "Instruction", "MalformedPacket",
    "ProtocolError", "Status", "dxl", "sts", "tables",
]
