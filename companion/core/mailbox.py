"""The input mailbox: sources put messages in, each tick takes those that have arrived.

Messages are handed out in arrival order (`recv_ns`, then insertion order), and only once their
`recv_ns` is not after the tick time, so a simulator can post a message before its modelled
arrival and the core still sees it exactly when a live system would.
"""

from __future__ import annotations

import heapq
import itertools

from companion.msgs import InputMsg


class Mailbox:
    def __init__(self, capacity: int = 10_000):
        self._heap: list[tuple[int, int, InputMsg]] = []
        self._count = itertools.count()
        self.capacity = capacity
        self.dropped = 0  # overflow: the oldest message is dropped, and counted

    def put(self, msg: InputMsg) -> None:
        if len(self._heap) >= self.capacity:
            heapq.heappop(self._heap)
            self.dropped += 1
        heapq.heappush(self._heap, (msg.header.recv_ns, next(self._count), msg))

    def drain(self, t_ns: int) -> list[InputMsg]:
        out = []
        heap = self._heap
        while heap and heap[0][0] <= t_ns:
            out.append(heapq.heappop(heap)[2])
        return out

    def __len__(self) -> int:
        return len(self._heap)
