"""Reply deadlines from byte counts, so a missing reply costs one computed budget, not 34 ms.

A transaction occupies the wire for (tx + rx) bytes at 10 bits/byte (8N1), every replying
servo adds its Return Delay Time plus a processing turnaround, the USB adapter may hold the
last bytes for its latency timer, and the host needs scheduling slack.
"""

from dataclasses import dataclass

BITS_PER_BYTE = 10  # start + 8 data + stop


@dataclass(frozen=True, slots=True)
class LinkTiming:
    baud: int
    return_delay_s: float = 0.0  # per replying servo (Dynamixel factory default is 500 us)
    turnaround_s: float = 50e-6  # servo processing before it answers (AX ~20 us, MX ~50 us)
    adapter_latency_s: float = 1e-3  # FTDI latency_timer; 1 ms after the udev rule
    margin_s: float = 1e-3  # host scheduling slack

    def wire_s(self, n_bytes: int) -> float:
        return n_bytes * BITS_PER_BYTE / self.baud

    def budget_s(self, tx_bytes: int, rx_bytes: int, n_replies: int, slack: bool = True) -> float:
        """Deadline for the last reply; ``slack=False`` gives the expected completion time
        (no adapter latency, no host margin)."""
        per_servo = self.return_delay_s + self.turnaround_s
        t = self.wire_s(tx_bytes + rx_bytes) + n_replies * per_servo
        return t + (self.adapter_latency_s + self.margin_s if slack else 0.0)

    def budget_ns(self, tx_bytes: int, rx_bytes: int, n_replies: int, slack: bool = True) -> int:
        return int(self.budget_s(tx_bytes, rx_bytes, n_replies, slack) * 1e9)
