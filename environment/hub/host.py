"""Whether the machine kept the time a run asked for: the host's verdict.

An asynchronous run's staleness must be the model's (the lags and delays it was given),
not the machine's. The hub measures, tick by tick, the real tick period against
``--tick-ms``, the age of each counted decision beyond what the lags and the injected
delays explain (the *host-induced* age), the share of observations the robots answered,
and how busy its own loop was; at the end (and live) it gives a verdict, ``kept_up``,
with the figures and, when it did not keep up, a ``--tick-ms`` to try. The thresholds
are docs/model.md's ("Timing: did the machine keep up?"). Lockstep runs get the same
figures; there is no time to keep, so ``kept_up`` is None.

Pure bookkeeping: the caller passes the clock.
"""

from __future__ import annotations

import collections
import math

PERIOD_P50 = 1.10  # the median tick may run 10% over the asked period ...
PERIOD_P95 = 1.50  # ... and one tick in twenty 50% over
HOST_AGE_P95 = 2  # ticks a decision may age beyond its lags and injected delays (p95)
ANSWERED = 0.90  # the share of observations sent that the robots must answer
SUGGEST_HEADROOM = 1.25  # a suggested tick leaves this much room over what was measured
WINDOW = 500  # the live verdict's window: the last ticks, the last decisions


BEHIND = 0.5  # a tick whose window would be under this share of --tick-ms starts afresh


def deadline(previous_s: float | None, now_s: float, period_s: float) -> float:
    """When an asynchronous tick's window closes: one period after the last tick's (a
    fixed-rate clock: a tick lasts ``--tick-ms`` whatever the hub's own work in it, its
    sends, log and close), unless that leaves less than ``BEHIND`` of a period from
    ``now_s`` (the hub fell behind: the period stretches, the verdict sees it, and the
    next ticks do not shrink to catch up)."""
    due = now_s + period_s if previous_s is None else previous_s + period_s
    return due if due >= now_s + BEHIND * period_s else now_s + period_s


class HostClock:
    """Histograms of the whole run (bounded whatever its length) and the last ``WINDOW``
    ticks' figures for the live view."""

    def __init__(
        self, tick_ms: float, lockstep: bool, lag_ticks: int, in_flight_ms: float = 0.0
    ) -> None:
        self.tick_ms, self.lockstep, self.lag_ticks = tick_ms, lockstep, lag_ticks
        # observations of the last ticks are still on their way (the injected delay both
        # ways, and the tick itself): not yet answerable, so not held against the host
        window = 1 + (math.ceil(in_flight_ms / tick_ms) if tick_ms > 0 else 0)
        self.in_flight: collections.deque = collections.deque(maxlen=window)
        self.periods = collections.Counter()  # tick period, in 0.1 ms, -> how many
        self.ages = collections.Counter()  # host-induced age of a counted decision -> how many
        self.recent_periods: collections.deque = collections.deque(maxlen=WINDOW)
        self.recent_ages: collections.deque = collections.deque(maxlen=WINDOW)
        self.busy_s = 0.0  # the hub's own loop, not waiting for the bus
        self._started_s: float | None = None
        self._last_s: float | None = None
        self._cpu_s: float | None = None

    def tick(self, now_s: float, cpu_s: float) -> None:
        """A tick starts at ``now_s``, the hub's loop having used ``cpu_s`` of CPU so far
        (its own thread's: time blocked on the bus is not busy)."""
        if self._cpu_s is not None:
            self.busy_s += cpu_s - self._cpu_s
        self._cpu_s = cpu_s
        if self._last_s is not None:
            period = round(10_000 * (now_s - self._last_s))  # 0.1 ms
            self.periods[period] += 1
            self.recent_periods.append(period)
        else:
            self._started_s = now_s
        self._last_s = now_s

    def sent(self, observations: int) -> None:
        """The tick just opened sent this many observations."""
        self.in_flight.append(observations)

    def decision(self, age: int, delay_ms: float) -> None:
        """A counted decision ``age`` ticks old, whose messages were held ``delay_ms`` by
        injection: what the lags and that delay do not explain is the host's."""
        injected = math.ceil(delay_ms / self.tick_ms) if self.tick_ms > 0 else 0
        host = max(0, age - self.lag_ticks - injected)
        self.ages[host] += 1
        self.recent_ages.append(host)

    def figures(self, now_s: float, obs_sent: int, answered: int, recent: bool = False) -> dict:
        """The measured figures, over the whole run or (``recent``) its last ticks."""
        periods = collections.Counter(self.recent_periods) if recent else self.periods
        ages = collections.Counter(self.recent_ages) if recent else self.ages
        wall = (now_s - self._started_s) if self._started_s is not None else 0.0
        p50, p95 = _rank(periods, 50), _rank(periods, 95)
        return {
            "tick_ms_asked": None if self.lockstep else self.tick_ms,
            "tick_ms_p50": None if p50 is None else p50 / 10,
            "tick_ms_p95": None if p95 is None else p95 / 10,
            "host_age_p95": _rank(ages, 95),
            "host_age_max": max(ages) if ages else None,
            "answered": _share(answered, obs_sent - sum(self.in_flight)),
            "hub_busy": self.busy_s / wall if wall > 0 else None,
        }

    def verdict(self, now_s: float, obs_sent: int, answered: int, recent: bool = False) -> dict:
        """The figures with ``kept_up`` (None in lockstep or before two ticks), what was
        missed, and ``suggest_tick_ms`` (None unless it did not keep up)."""
        f = self.figures(now_s, obs_sent, answered, recent)
        judged = not self.lockstep and f["tick_ms_p50"] is not None
        missed = self._misses(f) if judged else []
        f["kept_up"] = (not missed) if judged else None
        f["missed"] = missed
        f["suggest_tick_ms"] = self._suggest(f) if missed else None
        return f

    def _misses(self, f: dict) -> list[str]:
        out = []
        if self._slow(f):
            out.append(f"ticks took {f['tick_ms_p50']:.3g} ms (p95 {f['tick_ms_p95']:.3g})")
        if f["host_age_p95"] is not None and f["host_age_p95"] > HOST_AGE_P95:
            out.append(f"decisions were {f['host_age_p95']} ticks late beyond their lags")
        if f["answered"] is not None and f["answered"] < ANSWERED:
            out.append(f"robots answered {100 * f['answered']:.0f}% of their observations")
        return out

    def _slow(self, f: dict) -> bool:
        asked = self.tick_ms
        return f["tick_ms_p50"] > PERIOD_P50 * asked or f["tick_ms_p95"] > PERIOD_P95 * asked

    def _suggest(self, f: dict) -> int:
        """A --tick-ms this host would keep: the largest of the measured periods over their
        allowances, the asked one stretched by the unanswered share and by the extra age."""
        asked = self.tick_ms
        need = [f["tick_ms_p50"] / PERIOD_P50, f["tick_ms_p95"] / PERIOD_P95]
        if self._slow(f) and f["hub_busy"] is not None:
            # the clock keeps --tick-ms while the hub's own work w leaves the robots BEHIND
            # of it (deadline): T >= w / (1 - BEHIND), w the hub thread's CPU per tick
            need.append(f["hub_busy"] * f["tick_ms_p50"] / (1 - BEHIND))
        if f["answered"]:
            need.append(asked * ANSWERED / min(f["answered"], ANSWERED))
        if f["host_age_p95"]:
            need.append(asked * (1 + f["host_age_p95"] / (HOST_AGE_P95 + 1)))
        return int(5 * math.ceil(SUGGEST_HEADROOM * max(need) / 5))


def _share(answered: int, due: int) -> float | None:
    """Answers over the observations that could have been answered by now (at most 1: the
    answers to the ones still in flight count too)."""
    return min(1.0, answered / due) if due > 0 else None


def _rank(histogram: collections.Counter, q: float) -> int | None:
    """The nearest-rank ``q``-th percentile of a histogram (value -> count)."""
    total = sum(histogram.values())
    if not total:
        return None
    rank, seen = math.ceil(q / 100 * total), 0
    for value in sorted(histogram):
        seen += histogram[value]
        if seen >= rank:
            return value
    return max(histogram)


def in_words(verdict: dict, robots: int) -> str:
    """One line for a person: kept up, or what to change."""
    if verdict.get("kept_up") is None:
        p50 = verdict.get("tick_ms_p50")
        return "lockstep: ticks as fast as the robots answer" + (
            f" ({p50:.1f} ms a tick)" if p50 is not None else ""
        )
    asked = verdict["tick_ms_asked"]
    if verdict["kept_up"]:
        return f"this machine kept {robots} robots at --tick-ms {asked:g}"
    return (
        f"this machine cannot keep {robots} robots at --tick-ms {asked:g}: "
        f"{'; '.join(verdict['missed'])}; try --tick-ms {verdict['suggest_tick_ms']} "
        "or fewer robots"
    )
