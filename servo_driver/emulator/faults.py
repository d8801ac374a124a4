"""Injectable faults and the emulator's record of what it actually injected."""

from dataclasses import dataclass, field


@dataclass
class Faults:
    p_drop_reply: float = 0.0  # a servo stays silent for one request
    p_drop_byte: float = 0.0  # one byte of a reply is lost
    p_flip: float = 0.0  # one bit of a reply is flipped
    p_late: float = 0.0  # the adapter stalls for late_s before this reply (FIFO: all behind wait)
    late_s: float = 0.02
    late_every: int = 0  # every n-th reply is late by late_s (a peer starved at a steady rate)
    echo: bool = False  # adapter without echo suppression: our instructions come back
    dead_ids: set[int] = field(default_factory=set)  # servos that never answer


@dataclass
class FaultStats:
    instructions: int = 0
    bad_instructions: int = 0
    replies: int = 0
    dropped_replies: int = 0
    dropped_bytes: int = 0
    flipped: int = 0
    late: int = 0
    echoed: int = 0
