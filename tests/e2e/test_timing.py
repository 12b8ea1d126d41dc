"""Asynchrony as the project models it (swarm.environment.model.timing): commitments, staleness, and the lag
model both backends share, through the real `swarm up` and its log."""

from __future__ import annotations

import itertools
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarm.environment.model.faults import FaultModel
from swarm.environment.model.timing import Timing
from swarm.environment.model.world import WorldParams
from swarm.orchestrator.analysis.runlog import COUNTED, read_run
from swarm.orchestrator.analysis.traces import trace_differences
from swarm.orchestrator.config import RunConfig
from tests.e2e.test_up import check_world, read_log

pytestmark = pytest.mark.slow
LOADS = (40, 60, 80)
RUN_IDS = itertools.count()


@settings(
    max_examples=4,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(
    lag=st.integers(0, 3),
    act=st.integers(0, 2),
    on_silence=st.sampled_from(["persist", "idle"]),
    max_staleness=st.none() | st.integers(2, 6),
    loss=st.sampled_from([0.0, 0.2]),
    seed=st.integers(0, 10_000),
    algorithm=st.sampled_from(["threshold", "automata"]),
)
def test_lockstep_with_lags_is_the_simulator(
    swarm, tmp_path, lag, act, on_silence, max_staleness, loss, seed, algorithm
):
    """Tick for tick and choice for choice, whatever the lags, the loss and the seed."""
    run_id = f"lag{next(RUN_IDS)}"
    timing = Timing(lag, act, on_silence, max_staleness)
    options = ["--obs-lag", str(lag), "--act-lag", str(act), "--on-silence", on_silence]
    if max_staleness is not None:
        options += ["--max-staleness", str(max_staleness)]
    if loss:
        options += ["--loss", str(loss)]
    summary = swarm.up_json(
        *("--robots", "6", "--lockstep", "--loads", ",".join(map(str, LOADS))),
        *("--algorithm", algorithm, "--seed", str(seed), "--max-ticks", "400"),
        *("--run-id", run_id, *options),
    )
    world = WorldParams(loads=LOADS, max_ticks=400)
    cfg = RunConfig.of(algorithm, {"selection": "max"}, world=world, robots=6, seed=seed)
    cfg = cfg.with_(timing=timing, faults=FaultModel(loss=loss))
    path = tmp_path / "logs" / f"{run_id}.mcap"
    assert trace_differences(path, cfg) == [], summary
    log = read_log(path)
    check_world(log, LOADS, 6)
    _check_hist_against_choices(path, timing)


def _check_hist_against_choices(path, timing: Timing) -> None:
    """Each tick's staleness histogram in /world, recomputed from the counted choices alone:
    a robot works at tick t on its newest counted choice that took effect by t (persist) or
    at t (idle), aged t - the tick it was decided on, unless older than max_staleness."""
    run = read_run(path)
    for w in run.world:
        t, ages = w["tick"], []
        for rows in run.choices.values():
            counted = [(c[3], c[0]) for c in rows if c[2] in COUNTED and c[3] <= t]
            if not counted:
                continue
            effect, seen = max(counted, key=lambda c: (c[1], c[0]))
            if timing.on_silence == "idle" and effect != t:
                continue
            if timing.max_staleness is not None and t - seen > timing.max_staleness:
                continue
            ages.append(t - seen)
        values, counts = np.unique(ages, return_counts=True)
        want = [[int(a), int(n)] for a, n in zip(values, counts, strict=True)]
        assert w["staleness_hist"] == want, (t, w)
        assert sum(n for _, n in w["staleness_hist"]) == len(ages) == sum(w["robots_on"])


def test_a_round_trip_of_several_ticks_still_clears(swarm, tmp_path):
    """60 ms each way (jitter 30) at 20 ms ticks: every choice arrives ticks late, and the
    robots work on their commitments meanwhile, so the run clears near the optimum."""
    summary = swarm.up_json(
        *("--robots", "10", "--tick-ms", "20", "--delay-ms", "60,30", "--max-ticks", "600"),
        *("--run-id", "slow", "--seed", "1"),
    )
    assert summary["cleared"] and summary["ratio"] < 1.5, summary
    assert summary["choices_late"] > 0 and summary["delayed"] > 0
    path = tmp_path / "logs" / "slow.mcap"
    log = read_log(path)
    check_world(log, (100, 200, 300, 400), 10)
    # the work's staleness is what the delays imply: a choice decided on the observation of
    # tick t was sent back at least 60 + 60 - 2 * 30 ms after it, i.e. it counts after t
    run = read_run(path)
    ages = [c[3] - c[0] for rows in run.choices.values() for c in rows if c[2] in COUNTED]
    assert min(ages) >= 1 and np.mean(ages) >= 2, np.mean(ages)
    hist = {}
    for w in log["/world"]:
        for age, n in w["staleness_hist"]:
            hist[age] = hist.get(age, 0) + n
    assert min(hist) >= 1 and sum(hist.values()) == sum(sum(w["robots_on"]) for w in log["/world"])
    assert sum(w["persisted"] for w in log["/world"]) > 0  # worked on while the next was in flight
    assert not swarm.leftovers()


def _decision_ages(path) -> list[int]:
    """``counted_tick - tick`` of every counted choice of a run log."""
    choices = [c for topic, cs in read_log(path).items() if topic.endswith("/choice") for c in cs]
    counted = (c for c in choices if not (c.get("dropped") or c.get("lost")))
    return [c["counted_tick"] - c["tick"] for c in counted if c.get("counted_tick") is not None]


def test_robots_kept_for_a_restart_decide_as_fresh_as_any(swarm, tmp_path):
    """--restart keep costs a robot nothing on its tick: asynchronous, 30 robots, a crash
    schedule, its decisions are as fresh as a run's without one (it wrote a file every
    tick, and every robot fell tens to hundreds of ticks behind its observations)."""
    loads = ",".join(["100000"] * 4)  # nothing clears: every robot decides every tick
    common = ("--robots", "30", "--tick-ms", "20", "--max-ticks", "300", "--loads", loads)
    summary = swarm.up_json(*common, "--crash", "3@100+50", "--restart", "keep", "--run-id", "kept")
    assert summary["restarts"] == 3
    ages = _decision_ages(tmp_path / "logs" / "kept.mcap")
    assert len(ages) > 0.9 * 30 * 300
    assert np.percentile(ages, 95) <= 2, np.percentile(ages, [50, 95, 100])


def test_a_run_that_keeps_the_time_asked_says_so(swarm, tmp_path):
    summary = swarm.up_json(
        # 400 ticks: over 150, a few slow ticks at the start (robots warming up, the last
        # test's processes leaving) were the p95 once (32.9 ms against 30 allowed)
        *("--robots", "10", "--tick-ms", "20", "--max-ticks", "400", "--run-id", "calm"),
        *("--loads", ",".join(["100000"] * 4)),
    )
    host = summary["host"]
    assert host["kept_up"] is True and host["suggest_tick_ms"] is None, host
    assert host["tick_ms_asked"] == 20 and host["answered"] > 0.9
    (logged,) = read_log(tmp_path / "logs" / "calm.mcap")["/summary"]
    assert logged["host"]["kept_up"] is True  # the log says it too


def test_an_overloaded_host_says_so_and_its_decisions_stay_fresh(swarm, tmp_path):
    """100 robots at --tick-ms 5 on two cores: the ticks stretch, the run says it did not
    keep up and what to try, and no backlog builds (decisions stay a few ticks old)."""
    summary = swarm.up_json(
        *("--robots", "100", "--tick-ms", "5", "--max-ticks", "300", "--run-id", "busy"),
        *("--loads", ",".join(["100000"] * 4)),
    )
    host = summary["host"]
    assert host["kept_up"] is False and host["suggest_tick_ms"] > 5, host
    assert any("ticks took" in m for m in host["missed"]), host
    ages = _decision_ages(tmp_path / "logs" / "busy.mcap")
    # a backlog would make them hundreds of ticks old; what is left is the scheduler's share
    # of two cores among 101 processes, in ticks that are now shorter (the hub's log is
    # written by its own process: ticks 19-25 ms p50 here, 35 before), so the same stall
    # is more ticks: p50 1, p95 3-4, p99 4-7, max 7-11 over four runs on this machine, and
    # p95 6 in one CI run where one robot stalled 33 ticks (p95 2-4 before, at 35 ms ticks)
    assert np.percentile(ages, 95) <= 8, np.percentile(ages, [50, 95, 100])
    done = swarm.run("analyze", str(tmp_path / "logs" / "busy.mcap"))
    assert done.returncode == 0 and "did not keep the time asked" in done.stderr


def test_beside_a_cpu_hog_no_backlog_builds(swarm, tmp_path):
    """A busy loop takes one of the machine's cores for the whole run: the robots (a crash
    schedule, --restart keep) still decide on fresh observations, and the run says whether
    the machine kept the time asked, either way."""
    hog = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        summary = swarm.up_json(
            *("--robots", "30", "--tick-ms", "20", "--max-ticks", "300", "--run-id", "hog"),
            *("--crash", "3@100+50", "--restart", "keep", "--loads", ",".join(["100000"] * 4)),
        )
    finally:
        hog.kill()
        hog.wait(10)
    assert summary["host"]["kept_up"] in (True, False) and summary["restarts"] == 3
    ages = _decision_ages(tmp_path / "logs" / "hog.mcap")
    assert np.percentile(ages, 95) <= 3, np.percentile(ages, [50, 95, 100])
