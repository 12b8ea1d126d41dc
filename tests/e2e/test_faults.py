"""Faults as a model both backends share: every fault kind, and all of them at once, in a real
`swarm up --lockstep` equal to the simulator tick for tick and choice for choice; and in
asynchronous runs, every tick once, loads conserved, every fault in the log."""

from __future__ import annotations

import collections
import json

import pytest

from swarm.environment.model.faults import Crash, FaultModel, Partition
from swarm.environment.model.world import WorldParams
from swarm.orchestrator.analysis.logread import read_metadata
from swarm.orchestrator.analysis.traces import trace_differences
from swarm.orchestrator.sim.log import write_sim_log
from tests.e2e.test_up import check_world, read_log

pytestmark = pytest.mark.slow
LOADS = (60, 90, 120, 150)
ROBOTS = 8

KINDS = {
    "loss": (["--loss", "0.15"], FaultModel(loss=0.15)),
    "bursts": (["--loss", "0.2", "--burst", "4"], FaultModel(loss=0.2, burst=4.0)),
    "partitions": (
        ["--partition", "0-2@5-15", "--partition", "30%@3-9"],
        FaultModel(partitions=(Partition.parse("0-2@5-15"), Partition.parse("30%@3-9"))),
    ),
    "crash": (["--crash", "3@6"], FaultModel(crashes=(Crash.parse("3@6"),))),
    "restart-fresh": (["--crash", "3@6+5"], FaultModel(crashes=(Crash.parse("3@6+5"),))),
    "restart-keep": (
        ["--crash", "3@6+5", "--restart", "keep"],
        FaultModel(crashes=(Crash.parse("3@6+5"),), restart="keep"),
    ),
    "duplicates": (["--duplicate", "0.3"], FaultModel()),  # the emulator's own: changes nothing
}
KINDS["everything"] = (
    sum((KINDS[k][0] for k in ("bursts", "partitions", "restart-keep", "duplicates")), [])
    + ["--crash", "1@12"],
    FaultModel(
        loss=0.2,
        burst=4.0,
        partitions=KINDS["partitions"][1].partitions,
        crashes=(Crash.parse("3@6+5"), Crash.parse("1@12")),
        restart="keep",
    ),
)


# every kind with RTM by the maximum rule; a learning automaton by the random rule with a
# crash and with everything at once (which holds every other kind)
LOCKSTEP = [("threshold", "max", kind) for kind in KINDS] + [
    ("lrp", "random", kind) for kind in ("crash", "everything")
]


@pytest.mark.parametrize("algorithm,selection,kind", LOCKSTEP)
def test_lockstep_with_faults_is_the_simulator(swarm, tmp_path, kind, algorithm, selection):
    """RTM, and a learning automaton (L_R-P: L_R-I's robots lock onto their first tasks, and
    a crash can take a task's whole crew for ever; the simulator agrees, but never clears)."""
    options, model = KINDS[kind]
    loads = ",".join(map(str, LOADS))
    summary = swarm.up_json(
        *("--robots", str(ROBOTS), "--lockstep", "--loads", loads, "--algorithm", algorithm),
        *("--selection", selection),
        *("--seed", "4", "--run-id", "f", "--max-ticks", "2000", *options),
    )
    assert summary["cleared"], summary
    from swarm.orchestrator.config import RunConfig

    world = WorldParams(loads=LOADS, max_ticks=2000)
    cfg = RunConfig.of(algorithm, {"selection": selection}, world=world, robots=ROBOTS, seed=4)
    cfg = cfg.with_(faults=model)
    path = tmp_path / "logs" / "f.mcap"
    assert trace_differences(path, cfg) == []
    log = read_log(path)
    faults = collections.Counter(f["kind"] for f in log["/fault"])
    if model.crashes:
        assert faults["crash"] == sum(c.count for c in model.crashes)
        restarts = sum(c.count for c in model.crashes if c.restart_after)
        assert faults["restart"] == summary["restarts"] == restarts
    if model.loss:
        assert faults["loss"] == summary["lost_obs"] + summary["lost_choices"] > 0
    if model.partitions:
        assert faults["partition_start"] == faults["partition_end"] == len(model.partitions)
    if kind in ("duplicates", "everything"):
        assert faults["duplicate"] == summary["duplicates"] > 0
    assert (summary.get("optimum_faults") is not None) == model.any
    # the simulator's log of the same run has the same faults, fault for fault
    write_sim_log(cfg.with_(runs=1), tmp_path / "sim.mcap")
    assert _model_faults(read_log(tmp_path / "sim.mcap")) == _model_faults(log)
    assert not swarm.leftovers()


@pytest.mark.parametrize(
    "kind,lags",
    [("restart-fresh", ("2", "1")), ("restart-keep", ("1", "3"))]
    + [("everything", lags) for lags in (("2", "1"), ("1", "3"))],
)
def test_crashes_restarts_and_lags_together_are_the_simulator_record_for_record(
    swarm, tmp_path, kind, lags
):
    """A robot back from a crash under lags decides first on an observation made after it
    came back to life (the environment has none of the ticks it was dead), learns no
    feedback from before its new process, and a crashed robot's choices on their way are
    forgotten: the simulator's log and the lockstep emulator's compared record by record
    (observations, feedback, states, choices, the world, the faults) by `swarm log diff`."""
    options = [*KINDS[kind][0], "--obs-lag", lags[0], "--act-lag", lags[1]]
    common = ("--robots", "6", "--loads", "30,40,50", "--seed", "5", "--max-ticks", "400")
    at = options.index("--duplicate") if "--duplicate" in options else len(options)
    ours = options[:at] + options[at + 2 :]  # duplicates are the emulator's own: change nothing
    sim = swarm.run("sim", *common, *ours, "--runs", "1", "--out", str(tmp_path / "sim.mcap"))
    assert sim.returncode == 0, sim.stderr
    swarm.up_json(*common, *options, "--lockstep", "--run-id", "emu")
    diff = swarm.run("log", "diff", str(tmp_path / "sim.mcap"), str(tmp_path / "logs" / "emu.mcap"))
    assert diff.returncode == 0, diff.stdout + diff.stderr
    assert "equal:" in diff.stdout
    assert not swarm.leftovers()


def _model_faults(log) -> collections.Counter:
    """The fault model's own records (not the emulator's joins, leaves and duplicates)."""
    kinds = ("loss", "crash", "restart", "partition_start", "partition_end")
    return collections.Counter(
        (
            f["tick"],
            f["kind"],
            f["robot"],
            f["detail"].get("message"),
            f["detail"].get("decided_tick"),
        )
        for f in log["/fault"]
        if f["kind"] in kinds
    )


@pytest.mark.parametrize("kind", ["bursts", "partitions", "restart-keep", "everything"])
def test_asynchronous_runs_with_faults_keep_the_books(swarm, tmp_path, kind):
    options, model = KINDS[kind]
    summary = swarm.up_json(
        *("--robots", str(ROBOTS), "--tick-ms", "15", "--seed", "2", "--run-id", "a"),
        *("--max-ticks", "3000", "--delay-ms", "2,2", *options),
    )
    log = read_log(tmp_path / "logs" / "a.mcap")
    check_world(log, (100, 200, 300, 400), ROBOTS)  # every tick once, loads conserved
    faults = collections.Counter(f["kind"] for f in log["/fault"])
    assert faults["join"] == ROBOTS
    if model.loss:
        assert faults["loss"] == summary["lost_obs"] + summary["lost_choices"] > 0
    if model.partitions:
        assert faults["partition_start"] == faults["partition_end"] == len(model.partitions)
    if model.crashes:
        assert faults["crash"] == summary["crashes"] == sum(c.count for c in model.crashes)
        back = [f["robot"] for f in log["/fault"] if f["kind"] == "restart"]
        assert (
            len(back)
            == summary["restarts"]
            == sum(c.count for c in model.crashes if c.restart_after)
        )
        for robot in back:  # a restarted robot rejoined and worked again
            since = max(
                f["tick"] for f in log["/fault"] if f["kind"] == "restart" and f["robot"] == robot
            )
            counted = [c for c in log[f"/robot/{robot}/choice"] if c["in_time"] or c.get("late")]
            assert any(c["counted_tick"] > since for c in counted), robot
    meta = json.loads(read_metadata(tmp_path / "logs" / "a.mcap")["run"]["config"])
    assert FaultModel.from_dict(meta["faults"]) == model
    assert not swarm.leftovers()


def test_a_scenario_file_is_the_options_and_is_kept_in_the_log(swarm, tmp_path):
    scenario = tmp_path / "storm.toml"
    scenario.write_text(
        'name = "storm"\nloss = 0.1\nburst = 3\npartition = ["0-1@2-6"]\ncrash = ["2@4+3"]\n'
        'restart = "keep"\n'
    )
    given = ["--loss", "0.1", "--burst", "3", "--partition", "0-1@2-6", "--crash", "2@4+3"]
    by_file = swarm.run("sim", "--runs", "5", "--faults", str(scenario), "--json")
    by_options = swarm.run("sim", "--runs", "5", *given, "--restart", "keep", "--json")
    assert by_file.returncode == by_options.returncode == 0, by_file.stderr
    a, b = json.loads(by_file.stdout), json.loads(by_options.stdout)
    assert a["makespan"] == b["makespan"] and a["faults"] == b["faults"]
    assert a["faults"]["restart"] == "keep" and a["ratio_faults"] <= a["ratio"]
    swarm.up_json("--robots", "6", "--lockstep", "--run-id", "s", "--faults", str(scenario))
    meta = read_metadata(tmp_path / "logs" / "s.mcap")["run"]
    assert json.loads(meta["scenario"])["name"] == "storm"
    bad = swarm.run("sim", "--faults", str(tmp_path / "missing.toml"))
    assert bad.returncode == 2 and "--faults" in bad.stderr
