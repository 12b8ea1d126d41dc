"""The run's liveliness tokens as the environment sees them: who came, who went, in order.

A Zenoh liveliness subscriber (``history=True``: tokens alive already come first)
whose callback only queues the news and wakes the environment's loop; the loop
takes it with :meth:`Tokens.poll`. Tokens that are not a robot's of this run's
key space (the environment's own, a stranger's key) are passed over as they come.

The news is bounded whatever strangers declare (`TokenNews`): past ``NEWS_MAX``
waiting items, each robot's news is folded to what the loop acts on (it went, if
it did; and it is back, if it is); when that does not free half of them, what
comes until the loop takes the news is counted, not queued (and the hub logs it as
a ``rejected`` fault).
"""

from __future__ import annotations

import collections
import threading

import zenoh

from swarm.environment.wire import protocol as wire

NEWS_MAX = 65536  # waiting (robot, alive) items: room for every robot of any run joining at once


class TokenNews:
    """(robot, alive) news in arrival order, at most ``most`` items waiting. Pure bookkeeping,
    safe between one thread that adds (Zenoh's) and one that takes (the loop's)."""

    def __init__(self, most: int = NEWS_MAX) -> None:
        self.most = most
        self.dropped = 0  # items that did not fit even folded (counted until taken)
        self._items: collections.deque = collections.deque()
        self._full = False  # folded, and still more than half full: drop till taken
        self._lock = threading.Lock()

    def add(self, robot: int, alive: bool) -> None:
        with self._lock:
            if self._full:
                self.dropped += 1
                return
            if len(self._items) >= self.most:
                # folding costs a pass over the items: worth it only if it frees half of them,
                # else the news is full until it is taken (a flood must not cost a pass each)
                self._items = _folded(self._items)
                if len(self._items) > self.most // 2:
                    self._full = True
                    self.dropped += 1
                    return
            self._items.append((robot, alive))

    def take(self) -> tuple[list[tuple[int, bool]], int]:
        """Everything waiting, and how many items were dropped since the last take."""
        with self._lock:
            items, self._items = self._items, collections.deque()
            dropped, self.dropped, self._full = self.dropped, 0, False
        return list(items), dropped


def _folded(items) -> collections.deque:
    """Each robot's news as the loop would act on it: gone (if it ever went), then back (if
    its last word is alive); robots in the order of their first item."""
    went: dict[int, bool] = {}
    last: dict[int, bool] = {}
    for robot, alive in items:
        went[robot] = went.get(robot, False) or not alive
        last[robot] = alive
    out = collections.deque()
    for robot, gone in went.items():
        if gone:
            out.append((robot, False))
        if last[robot]:
            out.append((robot, True))
    return out


class Tokens:
    def __init__(self, session, run_id: str, wake, most: int = NEWS_MAX) -> None:
        self.run_id, self._wake = run_id, wake
        self.news = TokenNews(most)
        self.dropped = 0  # items the last poll lost to a flood (TokenNews.dropped)
        self.subscriber = session.liveliness().declare_subscriber(
            f"{wire.PREFIX}/{run_id}/alive/*", self._on_sample, history=True
        )

    def _on_sample(self, sample) -> None:  # a Zenoh callback: queue it and wake the loop
        try:
            robot, _ = wire.parse_robot_key(str(sample.key_expr))
        except wire.ProtocolError:
            return  # the environment's own token, or a stranger's
        self.news.add(robot, sample.kind != zenoh.SampleKind.DELETE)
        self._wake()

    def poll(self) -> list[tuple[int, bool]]:
        """(robot, alive) for every token that appeared or went since the last poll."""
        news, self.dropped = self.news.take()
        return news

    def undeclare(self) -> None:
        self.subscriber.undeclare()
