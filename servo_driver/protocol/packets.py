"""Decoded frames, shared by both protocols."""

from dataclasses import dataclass

BROADCAST_ID = 0xFE


@dataclass(frozen=True, slots=True)
class Instruction:
    id: int
    inst: int
    params: bytes = b""


@dataclass(frozen=True, slots=True)
class Status:
    id: int
    error: int
    params: bytes = b""
