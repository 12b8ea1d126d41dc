"""A standing swarm (`swarm up --runs R`): R runs through the same robot processes, each log
equal to the one a fresh `swarm up` with that seed writes, and to the simulator; a robot lost
on the way ends the swarm with a clear error, the runs already made complete in their logs."""

from __future__ import annotations

import json
import os
import signal
import time

import pytest

from swarm.environment.model.faults import FaultModel
from swarm.orchestrator.analysis.logread import read_metadata
from swarm.orchestrator.analysis.runlog import read_run
from swarm.orchestrator.analysis.traces import trace_differences
from tests.e2e.conftest import _descendants

pytestmark = pytest.mark.slow
LOADS = (40, 60, 80)
ROBOTS = 6
# dynamic arrivals, noise and message loss: every draw a robot or the hub makes is in play
OPTIONS = (
    *("--robots", str(ROBOTS), "--loads", ",".join(map(str, LOADS)), "--lockstep"),
    *("--arrivals", "3", "--noise", "0.05", "--loss", "0.1", "--max-ticks", "400"),
)


def _content(path) -> dict:
    """What a run's log says of the run itself, leaving out when and by which processes."""
    run = read_run(path)
    faults = sorted(
        (f["tick"], f["kind"], f.get("robot") if f["kind"] != "join" else None)
        for f in run.faults
        if f["kind"] != "rejected"
    )
    return {"world": run.world, "choices": run.choices, "faults": faults}


def test_standing_runs_equal_fresh_runs_and_the_simulator(swarm, tmp_path):
    runs, seed = 3, 21
    out = swarm.up_json(*OPTIONS, "--algorithm", "automata", "--selection", "random",
                        "--seed", str(seed), "--runs", str(runs), "--run-id", "st")  # fmt: skip
    summaries = out["runs"]
    assert [s["seed"] for s in summaries] == [seed, seed + 1, seed + 2]
    assert all(s["cleared"] for s in summaries), summaries
    assert all(s["between_runs_s"] > 0 for s in summaries[1:])
    # the robots are the same processes in every run
    pids = [
        sorted(json.loads(r)["pid"] for r in read_metadata(tmp_path / "logs" / f"st-r{k}.mcap")["robots"].values())
        for k in range(runs)
    ]  # fmt: skip
    assert pids[0] == pids[1] == pids[2] and len(pids[0]) == ROBOTS
    for k in range(runs):
        fresh = swarm.up_json(*OPTIONS, "--algorithm", "automata", "--selection", "random",
                              "--seed", str(seed + k), "--run-id", f"fresh{k}")  # fmt: skip
        assert fresh["makespan"] == summaries[k]["makespan"]
        standing_log = tmp_path / "logs" / f"st-r{k}.mcap"
        assert _content(standing_log) == _content(tmp_path / "logs" / f"fresh{k}.mcap")
        meta = read_metadata(standing_log)["run"]
        assert json.loads(meta["standing"]) == {"run": k, "runs": runs}
        cfg = read_run(standing_log).config  # as the command line made it
        assert (cfg.seed, cfg.faults, cfg.robots) == (seed + k, FaultModel(loss=0.1), ROBOTS)
        assert trace_differences(standing_log, cfg) == []


def test_a_robot_lost_on_the_way_ends_the_swarm_with_a_clear_error(swarm, tmp_path):
    """Chosen: the swarm stops rather than going on short-handed, because every run of a
    standing swarm must be the run a fresh swarm with that seed makes."""
    proc = swarm.start(
        "up", "--robots", "4", "--lockstep", "--runs", "1000", "--max-ticks", "30",
        "--lease-ms", "500", "--log-dir", str(tmp_path / "logs"), "--run-id", "lose", "--quiet",
    )  # fmt: skip
    deadline = time.monotonic() + 60
    while not (tmp_path / "logs" / "lose-r2.mcap").exists():  # two runs made, the swarm stands
        assert proc.poll() is None and time.monotonic() < deadline, proc.poll()
        time.sleep(0.05)
    meta = read_metadata(tmp_path / "logs" / "lose-r0.mcap")["robots"]
    robots = sorted(json.loads(r)["pid"] for r in meta.values())
    assert len(robots) == 4 and all(pid in _descendants(proc.pid) for pid in robots)
    os.kill(json.loads(meta["0"])["pid"], signal.SIGKILL)  # robot 0's process
    done = swarm.wait(proc, timeout=60)
    assert done.returncode == 4, done.stderr[-2000:]
    # dead during a run (seen at the next reset) or during a reset: either way, said so
    said = ("robots 0 left during the run that just ended", "robot 0 died between two runs")
    assert any(text in done.stderr for text in said), done.stderr[-2000:]
    made = sorted((tmp_path / "logs").glob("lose-r*.mcap"))
    assert 3 <= len(made) < 1000
    for path in made:  # every run made is complete in its log, the last one too
        run = read_run(path)
        assert run.verdict.ok, (path, run.verdict)
    assert not swarm.leftovers()
