"""Byte-level emulator of N servos (Feetech STS or Dynamixel 2.0) on a pseudo-terminal."""

from .core import Emulator
from .faults import Faults, FaultStats
from .servo import EmulatedServo

__all__ = ["EmulatedServo", "Emulator", "FaultStats", "Faults"]
