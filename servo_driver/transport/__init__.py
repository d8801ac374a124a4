"""Byte transport: a serial port with deadline-bounded reads, and the timing model."""

from .serial_port import PortGone, SerialPort
from .timing import BITS_PER_BYTE, LinkTiming

__all__ = ["BITS_PER_BYTE", "LinkTiming", "PortGone", "SerialPort"]
