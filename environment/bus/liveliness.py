"""The run's liveliness tokens as the environment sees them: who came, who went, in order.

A Zenoh liveliness subscriber (``history=True``: tokens alive already come first)
whose callback only queues the news and wakes the environment's loop; the loop
takes it with :meth:`Tokens.poll`. Tokens that are not a robot's of this run's
key space (the environment's own, a stranger's key) are passed over.
"""

from __future__ import annotations

import collections

import zenoh

from swarm.environment.wire import protocol as wire


class Tokens:
    def __init__(self, session, run_id: str, wake) -> None:
        self.run_id, self._wake = run_id, wake
        self._news: collections.deque = collections.deque()
        self.subscriber = session.liveliness().declare_subscriber(
            f"{wire.PREFIX}/{run_id}/alive/*", self._on_sample, history=True
        )

    def _on_sample(self, sample) -> None:  # a Zenoh callback: queue it and wake the loop
        self._news.append(sample)
        self._wake()

    def poll(self) -> list[tuple[int, bool]]:
        """(robot, alive) for every token that appeared or went since the last poll."""
        news = []
        while self._news:
            sample = self._news.popleft()
            try:
                robot, _ = wire.parse_robot_key(str(sample.key_expr))
            except wire.ProtocolError:
                continue  # the environment's own token, or a stranger's
            news.append((robot, sample.kind != zenoh.SampleKind.DELETE))
        return news

    def undeclare(self) -> None:
        self.subscriber.undeclare()
