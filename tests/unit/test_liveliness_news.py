"""The environment's liveliness news (swarm.environment.bus.liveliness.TokenNews): in order
while there is room, bounded whatever is declared, folded without losing what the loop
acts on (who went, who is back)."""

from __future__ import annotations

import threading

from hypothesis import given
from hypothesis import strategies as st

from swarm.environment.bus.liveliness import TokenNews

news = st.lists(st.tuples(st.integers(0, 6), st.booleans()), max_size=200)


def _last(items) -> dict[int, bool]:
    return {robot: alive for robot, alive in items}


@given(items=news)
def test_with_room_the_news_is_every_item_in_order(items):
    box = TokenNews(most=len(items) + 1)
    for item in items:
        box.add(*item)
    assert box.take() == (items, 0)
    assert box.take() == ([], 0)


def test_a_flood_of_one_robots_token_folds_to_its_last_two_words():
    box = TokenNews(most=8)
    for _ in range(1000):
        box.add(3, False)
        box.add(3, True)
    taken, dropped = box.take()
    assert dropped == 0 and taken[:2] == [(3, False), (3, True)] and len(taken) <= 8


@given(items=news, most=st.integers(1, 20))
def test_a_flood_is_bounded_and_folded_to_what_the_loop_acts_on(items, most):
    box = TokenNews(most=most)
    for item in items:
        box.add(*item)
    taken, dropped = box.take()
    assert len(taken) <= most
    if dropped == 0:  # folded only: every robot's last word, and every leave, still there
        assert _last(taken) == _last(items)
        assert {r for r, alive in taken if not alive} == {r for r, alive in items if not alive}
    else:  # folding freed too little: the rest counted, never queued, till taken
        assert len(taken) > most // 2 and len(taken) + dropped <= len(items)
        assert box.take() == ([], 0)
        box.add(0, True)  # and then there is room again
        assert box.take() == ([(0, True)], 0)


def test_many_robots_joining_at_once_all_fit():
    box = TokenNews()
    for robot in range(5000):
        box.add(robot, True)
    taken, dropped = box.take()
    assert dropped == 0 and taken == [(robot, True) for robot in range(5000)]


def test_one_thread_adds_while_another_takes_and_nothing_is_lost():
    box, seen = TokenNews(most=10**6), []
    writer = threading.Thread(target=lambda: [box.add(i, True) for i in range(50_000)])
    writer.start()
    while writer.is_alive() or len(seen) < 50_000:
        seen += box.take()[0]
    writer.join()
    assert [robot for robot, _ in seen] == list(range(50_000))
