"""`swarm sim` end to end: the JSON contract, the MCAP log, and the lean robot entry point."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np

from swarm.orchestrator.analysis.logread import iter_messages, read_metadata

CONTRACT = {
    "algorithm",
    "selection",
    "robots",
    "runs",
    "cleared",
    "makespan",
    "optimum",
    "ratio",
    "work_ticks",
    "wasted_ticks",
    "idle_ticks",
    "switches_per_robot",
    "seed",
}


def test_json_is_one_object_with_the_contract_fields(swarm):
    done = swarm.run(
        "sim",
        "--algorithm",
        "automata",
        "--selection",
        "random",
        "--runs",
        "20",
        "--robots",
        "12",
        "--noise",
        "0.05",
        "--seed",
        "4",
        "--json",
    )
    assert done.returncode == 0, done.stderr
    (line,) = done.stdout.strip().splitlines()
    summary = json.loads(line)
    assert set(summary) >= CONTRACT
    assert (summary["algorithm"], summary["selection"], summary["robots"], summary["runs"]) == (
        "automata",
        "random",
        12,
        20,
    )
    m = summary["makespan"]
    assert set(m) == {"mean", "std", "ci95", "min", "max"}
    assert m["min"] <= m["ci95"][0] <= m["mean"] <= m["ci95"][1] <= m["max"]
    assert summary["optimum"] == math.ceil(1000 / 12)
    assert math.isclose(summary["ratio"], m["mean"] / summary["optimum"])
    assert 0 <= summary["cleared"] <= 1 and summary["seed"] == 4


def test_the_table_is_readable_and_dynamic_mode_clears(swarm):
    done = swarm.run("sim", "--arrivals", "10", "--arrival-decay", "1", "--runs", "5")
    assert done.returncode == 0, done.stderr
    assert (
        "makespan" in done.stdout and "ratio to optimum" in done.stdout and "dynamic" in done.stdout
    )


def test_out_writes_every_tick_of_the_run(swarm, tmp_path):
    path = tmp_path / "sim.mcap"
    done = swarm.run(
        "sim",
        "--runs",
        "1",
        "--robots",
        "7",
        "--loads",
        "20,5,9,0",
        "--arrivals",
        "2",
        "--seed",
        "9",
        "--out",
        str(path),
        "--json",
    )
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    worlds = [m.data for m in iter_messages(path, topics="/world")]
    assert [w["tick"] for w in worlds] == list(range(len(worlds)))
    assert len(worlds) == summary["makespan"]["mean"]
    previous = np.array([20, 5, 9, 0])
    for w in worlds:
        np.testing.assert_array_equal(
            w["loads"], previous + np.array(w["arrivals"]) - np.array(w["work"])
        )
        assert w["alive"] == 7 and sum(w["robots_on"]) + w["idle"] == 7
        previous = np.array(w["loads"])
    assert previous.sum() == 0
    meta = read_metadata(path)["run"]
    assert meta["source"] == "simulator" and meta["seed"] == "9"
    choices = [m for m in iter_messages(path) if m.topic.endswith("/choice")]
    assert len(choices) == 7 * len(worlds)


def test_the_robot_entry_point_stays_lean():
    code = (
        "import sys, swarm.robot.node, swarm.robot.__main__; "
        "heavy = [m for m in ('typer', 'rich', 'matplotlib', 'mcap', 'click') if m in sys.modules]; "
        "print(heavy); sys.exit(1 if heavy else 0)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stdout + done.stderr
