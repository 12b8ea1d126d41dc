"""Messages a robot holds back for their injected delivery delay, released when due.

A heap of (due time, order, kind, item); the robot's loop waits at most until
the first is due. Standard library only.
"""

from __future__ import annotations

import heapq
import time


class DelayQueue:
    def __init__(self) -> None:
        self._heap: list[tuple[float, int, str, object]] = []
        self._seq = 0

    def __bool__(self) -> bool:
        return bool(self._heap)

    def hold(self, delay_ms: float, kind: str, item) -> None:
        self._seq += 1
        heapq.heappush(self._heap, (time.monotonic() + delay_ms / 1000.0, self._seq, kind, item))

    def wait_s(self) -> float | None:
        """How long until the first one is due (None: nothing held)."""
        if not self._heap:
            return None
        return max(0.0, self._heap[0][0] - time.monotonic())

    def due(self):
        """(kind, item) of every held message that is due now, in order."""
        now = time.monotonic()
        while self._heap and self._heap[0][0] <= now:
            _, _, kind, item = heapq.heappop(self._heap)
            yield kind, item
