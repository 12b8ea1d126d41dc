"""`swarm up` end to end: the real command, real processes, the MCAP log read back."""

from __future__ import annotations

import collections
import os
import signal
import time
import warnings

import numpy as np
import pytest

from environment.world import WorldParams
from orchestrator.config import RunConfig
from orchestrator.conformance import trace_differences
from orchestrator.logread import TornLogWarning, iter_messages, read_metadata
from robot.policy import PolicyParams
from tests.e2e.conftest import _descendants

pytestmark = pytest.mark.slow


def read_log(path):
    topics = collections.defaultdict(list)
    for msg in iter_messages(path):
        topics[msg.topic].append(msg.data)
    return topics


def check_world(log, loads0, robots):
    ticks = [w["tick"] for w in log["/world"]]
    assert ticks == list(range(len(ticks))), "every tick present once, in order"
    previous = np.asarray(loads0)
    for w in log["/world"]:
        loads = np.asarray(w["loads"])
        assert np.all(loads >= 0)
        np.testing.assert_array_equal(
            loads, previous + np.asarray(w["arrivals"]) - np.asarray(w["work"])
        )
        assert sum(w["robots_on"]) <= w["alive"] <= robots
        previous = loads


def decisions(log):
    """(robot, tick) of every choice a robot made: logged choices plus lost ones in /fault."""
    made = set()
    for topic, msgs in log.items():
        if topic.startswith("/robot/") and topic.endswith("/choice"):
            robot = int(topic.split("/")[2])
            made |= {(robot, m["tick"]) for m in msgs}
    return made


def config(algorithm, selection, robots, seed, **world):
    w = WorldParams(**world)
    return RunConfig(
        world=w,
        policy=PolicyParams(algorithm=algorithm, selection=selection, n_tasks=w.n_tasks),
        algorithm=algorithm,
        robots=robots,
        seed=seed,
    )


@pytest.mark.parametrize(
    "algorithm,selection,noise,arrivals",
    [
        ("threshold", "max", 0.005, None),
        ("automata", "random", 0.05, "3"),
        ("threshold", "random", 0.2, None),
        ("automata", "max", 0.0, None),
    ],
)
def test_lockstep_without_faults_equals_the_simulator(
    swarm, tmp_path, algorithm, selection, noise, arrivals
):
    args = [
        "--robots",
        "6",
        "--algorithm",
        algorithm,
        "--selection",
        selection,
        "--noise",
        str(noise),
        "--loads",
        "30,20,10,40",
        "--seed",
        "11",
        "--lockstep",
        "--max-ticks",
        "400",
        "--run-id",
        "eq",
    ]
    world = dict(loads=(30, 20, 10, 40), noise=noise, max_ticks=400)
    if arrivals:
        args += ["--arrivals", arrivals]
        world["arrivals"] = (float(arrivals),)
    summary = swarm.up_json(*args)
    cfg = config(algorithm, selection, 6, 11, **world)
    assert trace_differences(tmp_path / "logs" / "eq.mcap", cfg) == []
    assert summary["choices_in_time"] == 6 * summary["ticks"] and summary["rejected"] == 0
    assert not swarm.leftovers()


def test_async_with_loss_delay_and_crash_logs_every_fault(swarm, tmp_path):
    summary = swarm.up_json(
        "--robots",
        "8",
        "--loss",
        "0.1",
        "--delay-ms",
        "2,2",
        "--crash",
        "2@5",
        "--tick-ms",
        "15",
        "--seed",
        "3",
        "--run-id",
        "faults",
        "--max-ticks",
        "3000",
    )
    log = read_log(tmp_path / "logs" / "faults.mcap")
    check_world(log, (100, 200, 300, 400), 8)
    faults = collections.Counter(f["kind"] for f in log["/fault"])
    assert faults["join"] == 8 and faults["crash"] == 2
    assert faults["loss"] == summary["lost_obs"] + summary["lost_choices"] > 0
    assert faults["delay"] == summary["delayed"] > 0
    crashed = {f["robot"] for f in log["/fault"] if f["kind"] == "crash"}
    assert all(f["tick"] == 5 for f in log["/fault"] if f["kind"] == "crash")
    assert all(w["alive"] == 6 for w in log["/world"][6:])
    # every observation a robot received was answered: logged as a choice or reported lost
    made = decisions(log)
    lost_choices = {
        (f["robot"], f["detail"]["decided_tick"])
        for f in log["/fault"]
        if f["kind"] == "loss" and f["detail"]["message"] == "choice"
    }
    assert lost_choices <= made
    for robot in set(range(8)) - crashed:
        ticks = {t for r, t in made if r == robot}
        assert len(ticks) >= summary["ticks"] * 0.5, f"robot {robot} answered too few ticks"
    meta = read_metadata(tmp_path / "logs" / "faults.mcap")["run"]
    assert '"loss": 0.1' in meta["emulation"] and meta["seed"] == "3"
    assert not swarm.leftovers()


def test_lockstep_with_loss_still_clears(swarm, tmp_path):
    summary = swarm.up_json(
        "--robots",
        "5",
        "--lockstep",
        "--timeout-ms",
        "50",
        "--loss",
        "0.05",
        "--loads",
        "20,20,20,20",
        "--run-id",
        "lossy",
        "--seed",
        "5",
    )
    assert summary["cleared"] and summary["lost_obs"] + summary["lost_choices"] > 0
    log = read_log(tmp_path / "logs" / "lossy.mcap")
    check_world(log, (20, 20, 20, 20), 5)
    assert not swarm.leftovers()


def test_ctrl_c_stops_cleanly_and_leaves_a_readable_log(swarm, tmp_path):
    proc = swarm.start(
        "up",
        "--robots",
        "4",
        "--quiet",
        "--json",
        "--tick-ms",
        "50",
        "--max-ticks",
        "100000",
        "--arrivals",
        "5",
        "--arrival-decay",
        "0",
        "--log-dir",
        str(tmp_path / "logs"),
        "--run-id",
        "stopped",
    )
    deadline = time.monotonic() + 60
    path = tmp_path / "logs" / "stopped.mcap"
    while time.monotonic() < deadline:
        swarm.seen |= _descendants(proc.pid)
        with warnings.catch_warnings():  # the log is being written: torn, as it should be
            warnings.simplefilter("ignore", TornLogWarning)
            ticks = sum(1 for _ in iter_messages(path, topics=["/world"])) if path.exists() else 0
        if ticks >= 10:
            break
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C does
    done = swarm.wait(proc, timeout=60)
    assert done.returncode == 130, done.stderr[-2000:]
    log = read_log(path)  # a whole, indexed file: no torn-log warning
    assert len(log["/world"]) >= 10 and log["/summary"][0]["interrupted"] is True
    check_world(log, (100, 200, 300, 400), 4)
    assert not swarm.leftovers()
