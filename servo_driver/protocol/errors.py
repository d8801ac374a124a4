"""Codec error types. Each carries how many bytes the caller should drop before retrying."""


class ProtocolError(Exception):
    """Base of every error a decoder may raise."""

    def __init__(self, message: str, consumed: int) -> None:
        super().__init__(message)
        self.consumed = consumed  # bytes to discard so the next decode makes progress


class ChecksumError(ProtocolError):
    """A complete frame whose checksum (STS) or CRC-16 (Dynamixel) does not match."""


class MalformedPacket(ProtocolError):
    """A header followed by an impossible ID, length or stuffing sequence."""


class EncodeError(ValueError):
    """Arguments that no valid frame can carry (ID, address or payload out of range)."""
