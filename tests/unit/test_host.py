"""The host's verdict (swarm.environment.hub.host): figures, thresholds, suggestions."""

from __future__ import annotations

import collections

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from swarm.environment.hub import host
from swarm.environment.hub.host import HostClock, in_words


def _clock(periods_ms, ages=(), tick_ms=20.0, lockstep=False, lags=0, delay_ms=0.0):
    clock, now, cpu = HostClock(tick_ms, lockstep, lags), 100.0, 0.0
    clock.tick(now, cpu)
    for period in periods_ms:
        now, cpu = now + period / 1000, cpu + period / 4000  # a quarter of it busy
        clock.tick(now, cpu)
    for age in ages:
        clock.decision(age, delay_ms)
    return clock, now


@given(st.lists(st.integers(0, 10_000), min_size=1, max_size=300), st.sampled_from([50, 95, 100]))
def test_percentiles_are_the_nearest_rank(values, q):
    expected = np.percentile(values, q, method="inverted_cdf")
    assert host._rank(collections.Counter(values), q) == expected


def test_a_run_at_the_asked_period_kept_up():
    clock, now = _clock([20.0] * 200, ages=[0] * 1000 + [1] * 50)
    v = clock.verdict(now, obs_sent=1000, answered=990)
    assert v["kept_up"] is True and v["missed"] == [] and v["suggest_tick_ms"] is None
    assert v["tick_ms_p50"] == 20.0 and v["host_age_p95"] == 0
    assert abs(v["hub_busy"] - 0.25) < 1e-9
    assert in_words(v, 30) == "this machine kept 30 robots at --tick-ms 20"


def test_stretched_ticks_are_not_kept_and_a_slower_tick_is_suggested():
    clock, now = _clock([62.0] * 200)
    v = clock.verdict(now, obs_sent=100, answered=100)
    assert v["kept_up"] is False and "ticks took 62 ms" in v["missed"][0]
    assert v["suggest_tick_ms"] >= 62 / host.PERIOD_P50 and v["suggest_tick_ms"] % 5 == 0
    words = in_words(v, 100)
    assert words.startswith("this machine cannot keep 100 robots at --tick-ms 20: ticks took 62")
    assert f"try --tick-ms {v['suggest_tick_ms']} or fewer robots" in words


def test_late_decisions_and_unanswered_observations_are_the_hosts():
    clock, now = _clock([20.0] * 100, ages=[5] * 100)
    v = clock.verdict(now, obs_sent=100, answered=50)
    assert v["kept_up"] is False and len(v["missed"]) == 2
    assert v["suggest_tick_ms"] >= 20 / 0.5 * host.ANSWERED


def test_lags_and_injected_delays_are_the_models_not_the_hosts():
    # lags of 3 ticks and 45 ms of delay (3 ticks of 20 ms): ages of 6 are the model's
    clock, now = _clock([20.0] * 100, ages=[6] * 100, lags=3, delay_ms=45.0)
    v = clock.verdict(now, obs_sent=100, answered=100)
    assert v["host_age_p95"] == 0 and v["kept_up"] is True


def test_lockstep_has_figures_and_no_time_to_keep():
    clock, now = _clock([3.0] * 50, lockstep=True)
    v = clock.verdict(now, obs_sent=10, answered=10)
    assert v["kept_up"] is None and v["tick_ms_asked"] is None and v["tick_ms_p50"] == 3.0
    assert in_words(v, 5).startswith("lockstep")


def test_the_figures_stay_bounded_whatever_the_run_length():
    clock, now = _clock([20.0, 20.1, 19.9] * 20_000, ages=[0, 1, 2] * 20_000)
    assert len(clock.periods) == 3 and len(clock.ages) == 3
    assert len(clock.recent_periods) == host.WINDOW and len(clock.recent_ages) == host.WINDOW
    recent = clock.verdict(now, 10, 10, recent=True)
    assert recent["kept_up"] is True


def test_observations_still_on_their_way_are_not_held_against_the_host():
    # 40 ticks of 100 robots, 150 ms each way at --tick-ms 100: the last 4 ticks' 400
    # observations cannot have been answered by the end (measured: 84% "answered", a host
    # that kept up judged as one that did not, in the latency experiment at rho 3)
    clock = HostClock(100.0, False, 0, in_flight_ms=300.0)
    now = 0.0
    for _ in range(40):
        clock.tick(now, 0.0)
        clock.sent(100)
        now += 0.1
    v = clock.verdict(now, obs_sent=4000, answered=3600)
    assert v["answered"] == 1.0 and v["kept_up"] is True, v
    v = clock.verdict(now, obs_sent=4000, answered=3000)  # a quarter never answered
    assert v["answered"] == 3000 / 3600 and v["kept_up"] is False
    assert HostClock(20.0, False, 0).in_flight.maxlen == 1  # no delay: the tick's own only


@given(
    st.lists(st.floats(0.0, 0.05), min_size=1, max_size=200),  # the hub's work in each tick (s)
    st.sampled_from([0.005, 0.02, 0.04]),
)
def test_the_asynchronous_clock_keeps_its_rate_and_never_shrinks_a_window(works, period):
    """A fixed-rate clock (host.deadline): while the hub's work leaves the robots half a
    tick, every tick lasts exactly the period (no drift from the work); a tick that ran
    behind gets a whole window again, and no later window is shorter than BEHIND of it."""
    now, last = 0.0, None
    for work in works:
        now += work  # the hub's own work before the window opens (close, sends, log)
        due = host.deadline(last, now, period)
        assert due - now >= host.BEHIND * period - 1e-12  # the robots' window
        # (the comparison as deadline makes it: at the boundary, rounding picks the branch)
        if last is not None and last + period >= now + host.BEHIND * period:
            assert due == last + period  # kept: the period, to the clock
        else:
            assert due == now + period  # fell behind (or first): a whole window, no catch-up
        now, last = due, due
