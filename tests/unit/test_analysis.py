"""The analysis of run logs: a known simulated log, checked by hand and against the simulator."""

from __future__ import annotations

import itertools
import math
import warnings

import numpy as np
import pytest

from swarm.environment.log.recorder import Recorder
from swarm.environment.model.world import WorldParams
from swarm.orchestrator import analysis
from swarm.orchestrator.analysis import delivery, measures, runlog
from swarm.orchestrator.analysis.logread import LogError, TornLogWarning, iter_messages, recover
from swarm.orchestrator.config import RunConfig
from swarm.orchestrator.sim import simulate
from swarm.orchestrator.sim.log import write_sim_log
from swarm.orchestrator.stats import contrast, proportion, welch


def config(
    algorithm="threshold",
    selection="max",
    *,
    robots=5,
    loads=(10, 5, 8, 3),
    seed=7,
    max_ticks=3000,
    **world,
) -> RunConfig:
    w = WorldParams(loads=loads, max_ticks=max_ticks, **world)
    rule = {"selection": selection} if selection else None
    return RunConfig.of(algorithm, rule, world=w, robots=robots, seed=seed)


@pytest.fixture(scope="module")
def known(tmp_path_factory):
    """A small simulated log with a fixed seed, and what the simulator said about it."""
    path = tmp_path_factory.mktemp("logs") / "known.mcap"
    cfg = config(noise=0.005)
    result = write_sim_log(cfg, path)
    return path, cfg, result


def test_measures_match_the_world_messages_by_hand(known):
    path, cfg, _ = known
    worlds = [m.data for m in iter_messages(path, "/world")]
    m = analysis.run_measures(analysis.read_run(path))
    # the run clears at the first tick with nothing left (static: no arrivals to wait for)
    first_empty = next(w["tick"] for w in worlds if sum(w["loads"]) == 0)
    assert m["cleared"] and m["makespan"] == first_empty + 1 == len(worlds)
    assert m["work_ticks"] == sum(sum(w["robots_on"]) - w["wasted"] for w in worlds)
    assert m["wasted_ticks"] == sum(w["wasted"] for w in worlds)
    assert m["idle_ticks"] == sum(w["idle"] for w in worlds)
    # all the work there was got done, one load unit per robot-tick (unit work rates)
    assert m["work_ticks"] == sum(cfg.world.loads)
    assert m["optimum"] == math.ceil(sum(cfg.world.loads) / cfg.robots)
    assert m["ratio"] == m["makespan"] / m["optimum"]
    assert m["series"]["loads"] == [w["loads"] for w in worlds]
    on = np.array([w["robots_on"] for w in worlds])
    assert m["robots_per_task"]["mean"] == pytest.approx(on.mean(axis=0).tolist())


def test_measures_match_the_simulators_own(known):
    path, _, result = known
    m = analysis.run_measures(analysis.read_run(path))
    assert m["cleared"] == bool(result.cleared[0])
    assert m["makespan"] == int(result.makespan[0])
    assert m["work_ticks"] == int(result.work_ticks[0])
    assert m["wasted_ticks"] == int(result.wasted_ticks[0])
    assert m["idle_ticks"] == int(result.idle_ticks[0])
    assert m["switches_per_robot"] == pytest.approx(float(result.switches_per_robot[0]))


def test_switches_counted_by_hand_from_the_choices(known):
    path, cfg, _ = known
    tasks: dict[int, list[int]] = {}
    for msg in iter_messages(path):
        if msg.topic.endswith("/choice"):
            tasks.setdefault(int(msg.topic.split("/")[2]), []).append(msg.data["task"])
    by_hand = 0
    for seq in tasks.values():
        worked = [t for t in seq if t >= 0]  # idle ticks ignored
        by_hand += sum(a != b for a, b in itertools.pairwise(worked))
    m = analysis.run_measures(analysis.read_run(path))
    assert m["switches_per_robot"] == pytest.approx(by_hand / cfg.robots)


@pytest.mark.parametrize(
    "algorithm,selection,arrivals,noise",
    list(
        itertools.product(("threshold", "automata"), ("max", "random"), (None, (3.0,)), (0.0, 0.2))
    ),
)
def test_every_kind_of_run_reproduces_the_simulator(
    tmp_path, algorithm, selection, arrivals, noise
):
    cfg = config(algorithm, selection, arrivals=arrivals, noise=noise, max_ticks=400)
    result = write_sim_log(cfg, tmp_path / "run.mcap")
    m = analysis.run_measures(analysis.read_run(tmp_path / "run.mcap"))
    got = (m["cleared"], m["makespan"], m["work_ticks"], m["wasted_ticks"], m["idle_ticks"])
    want = tuple(
        int(x[0])
        for x in (
            result.cleared,
            result.makespan,
            result.work_ticks,
            result.wasted_ticks,
            result.idle_ticks,
        )
    )
    assert got == want
    assert m["switches_per_robot"] == pytest.approx(float(result.switches_per_robot[0]))
    oracle = simulate(cfg.with_(algorithm="oracle"))
    assert m["optimum"] == (float(oracle.makespan[0]) if oracle.cleared[0] else None)


def test_final_policy_is_the_last_logged_state(known):
    path, cfg, result = known
    last = {}
    for msg in iter_messages(path):
        if msg.topic.endswith("/state"):
            last[int(msg.topic.split("/")[2])] = msg.data["thresholds"]
    theta = np.array([last[i] for i in range(cfg.robots)])
    pol = analysis.run_measures(analysis.read_run(path))["policy"]
    assert pol["kind"] == "thresholds" and pol["robots"] == cfg.robots
    assert pol["mean"] == pytest.approx(theta.mean(axis=0).tolist())
    assert pol["preferred"] == {str(i): int(np.argmin(theta[i])) for i in range(cfg.robots)}
    assert sum(pol["specialists"]) == cfg.robots
    # the state decided with at the last tick: one learning step (sigma) from the final state
    assert np.abs(theta - result.final_state[0]).max() <= cfg.policy.params.sigma + 1e-9


def test_a_torn_log_is_analysed_with_a_warning_and_recovers(tmp_path):
    path = tmp_path / "whole.mcap"
    write_sim_log(config(robots=20, loads=(200, 400, 600, 800)), path)  # several chunks
    whole = analysis.run_measures(analysis.read_run(path))
    torn = tmp_path / "torn.mcap"
    data = path.read_bytes()
    torn.write_bytes(data[: len(data) // 2])  # a killed run: cut mid-way, no footer
    with pytest.warns(TornLogWarning, match="torn"):
        run = analysis.read_run(torn)
    assert run.torn and "swarm log recover" in run.torn
    m = analysis.run_measures(run)
    assert 0 < m["ticks"] < whole["ticks"] and m["torn"] and not m["cleared"]
    assert m["series"]["loads"] == whole["series"]["loads"][: m["ticks"]]
    fixed = tmp_path / "fixed.mcap"
    recover(torn, fixed)
    with warnings.catch_warnings():
        warnings.simplefilter("error", TornLogWarning)
        again = analysis.run_measures(analysis.read_run(fixed))
    assert not again["torn"]
    assert again["verified"] is m["verified"] is False  # incomplete, both: no summary
    assert {k: v for k, v in again.items() if k not in ("file", "torn", "verification")} == {
        k: v for k, v in m.items() if k not in ("file", "torn", "verification")
    }


def test_a_run_that_did_not_clear_meets_the_oracle_within_the_ticks_it_had(tmp_path, monkeypatch):
    """A run of a long --max-ticks stopped early (a torn log): the oracle simulates no tick
    past the run's last (it once simulated all 100000), and its makespan is there when it
    cleared within them."""
    path = tmp_path / "whole.mcap"
    write_sim_log(
        config("threshold", "random", robots=20, loads=(200, 400, 600, 800), max_ticks=100_000),
        path,
    )
    whole = analysis.run_measures(analysis.read_run(path))
    asked = []
    oracle = measures.oracle_makespan

    def spy(cfg, algorithm="oracle"):
        asked.append(cfg.world.max_ticks)
        return oracle(cfg, algorithm)

    monkeypatch.setattr(measures, "oracle_makespan", spy)
    data, seen = path.read_bytes(), set()
    for share in (0.06, 0.5):  # stopped before the oracle would have cleared, then after
        torn = tmp_path / f"torn{share}.mcap"
        torn.write_bytes(data[: int(len(data) * share)])
        with pytest.warns(TornLogWarning):
            m = analysis.run_measures(analysis.read_run(torn))
        assert 0 < m["ticks"] < whole["ticks"] and not m["cleared"] and asked[-1] == m["ticks"]
        assert m["optimum"] == (whole["optimum"] if whole["optimum"] <= m["ticks"] else None)
        seen.add(m["optimum"] is None)
    assert seen == {True, False} and whole["cleared"] and max(asked) < whole["ticks"]


def test_bad_logs_raise_log_errors_naming_the_file(tmp_path):
    with pytest.raises(LogError, match="missing.mcap"):
        analysis.read_run(tmp_path / "missing.mcap")
    (tmp_path / "text.mcap").write_text("not a log")
    with pytest.raises(LogError, match="text.mcap"):
        analysis.read_run(tmp_path / "text.mcap")
    quiet = tmp_path / "quiet.mcap"
    with Recorder(quiet, metadata={"config": config().to_dict(), "source": "emulator"}) as log:
        log.write("/fault", {"tick": 0, "kind": "join", "robot": 0, "detail": {}}, log_time_ns=1)
    with pytest.raises(LogError, match="no /world"):
        analysis.read_run(quiet)


def test_an_early_sim_log_with_nested_metadata_still_reads(tmp_path):
    path = tmp_path / "nested.mcap"
    with Recorder(
        path, metadata={"run": {"config": config().to_dict(), "source": "simulator"}}
    ) as log:
        log.write(
            "/world",
            {
                "tick": 0,
                "loads": [0, 0, 0, 0],
                "arrivals": [0] * 4,
                "work": [1] * 4,
                "robots_on": [1, 1, 1, 1],
                "alive": 5,
            },
            log_time_ns=1,
        )
    m = analysis.run_measures(analysis.read_run(path))
    assert m["source"] == "simulator" and m["cleared"] and m["idle_ticks"] == 1


LEGACY_CONFIG = {  # a configuration as logs wrote it before the policy contract
    "world": {"loads": [2, 1], "noise": 0.0, "arrivals": None, "arrival_decay": 1.0}
    | {"max_ticks": 100},
    "policy": {"algorithm": "automata", "selection": "max", "n_tasks": 2, "theta_min": 1.0}
    | {"theta_max": 100.0, "steepness": 2.0, "sigma": 1.0, "learning_rate": 0.2},
    "algorithm": "automata",
    "robots": 2,
    "runs": 1,
    "seed": 4,
    "work_rates": None,
}


@pytest.mark.parametrize("kind", ["probabilities", "thresholds"])
def test_a_log_from_before_the_policy_contract_still_reads(tmp_path, kind):
    path = tmp_path / "old.mcap"
    cfg = dict(LEGACY_CONFIG)
    if kind == "thresholds":
        cfg["algorithm"] = "threshold"
        cfg["policy"] = {**cfg["policy"], "algorithm": "threshold"}
    with Recorder(path, metadata={"config": cfg, "source": "emulator"}) as log:
        for robot, state in ((0, [0.9, 0.1]), (1, [0.2, 0.8])):
            log.write(f"/robot/{robot}/state", {"tick": 0, kind: state}, log_time_ns=1)
            log.write(
                f"/robot/{robot}/obs",
                {"tick": 0, "loads": [2.0, 1.0], "reward": None},
                log_time_ns=1,
            )
            log.write(
                f"/robot/{robot}/choice", {"tick": 0, "task": robot, "in_time": True}, log_time_ns=1
            )
        world = {"tick": 0, "loads": [1, 0], "arrivals": [0, 0], "work": [1, 1]}
        log.write("/world", world | {"robots_on": [1, 1], "alive": 2}, log_time_ns=2)
        world = {"tick": 1, "loads": [0, 0], "arrivals": [0, 0], "work": [1, 0]}
        log.write("/world", world | {"robots_on": [1, 0], "alive": 2}, log_time_ns=3)
    run = analysis.read_run(path)
    assert run.config.policy.name == cfg["algorithm"]
    m = analysis.run_measures(run)
    assert m["cleared"] and m["makespan"] == 2 and m["selection"] == "max"
    pol = m["policy"]
    assert pol["kind"] == kind and pol["prefers"] == ("max" if kind == "probabilities" else "min")
    want = {"0": 0, "1": 1} if kind == "probabilities" else {"0": 1, "1": 0}
    assert pol["preferred"] == want and pol["specialists"] == [1, 1]


def test_a_new_policy_state_is_summarised_under_its_own_name(tmp_path):
    path = tmp_path / "ant.mcap"
    write_sim_log(config("ant", None, robots=6, loads=(10, 5, 8, 3)), path)
    pol = analysis.run_measures(analysis.read_run(path))["policy"]
    assert pol["kind"] == "commitment" and pol["robots"] == 6
    assert sum(pol["specialists"]) == 6
    path = tmp_path / "proportional.mcap"
    write_sim_log(config("proportional", None, robots=6, loads=(10, 5, 8, 3)), path)
    pol = analysis.run_measures(analysis.read_run(path))["policy"]
    assert pol["kind"] == "state" and pol["prefers"] == "none" and "specialists" not in pol
    obs = [m.data for m in iter_messages(path) if m.topic == "/robot/0/obs"]
    assert {"performed", "credited", "reward"} <= set(obs[1]) and obs[0]["feedback_tick"] == -1


# --- the emulator's extra measures, on hand-made messages -------------------------------------


def _msg(topic, data):
    return (topic, 0, 0, data)


def test_message_counts_and_staleness_of_an_emulated_run():
    run = analysis.RunLog("x.mcap", {"source": "emulator"}, config(robots=2))
    c = "/robot/{}/choice"
    runlog.collect(
        run,
        [
            _msg(
                c.format(0),
                {
                    "tick": 0,
                    "task": 1,
                    "in_time": True,
                    "late": False,
                    "dropped": False,
                    "counted_tick": 0,
                },
            ),
            _msg(
                c.format(0),
                {
                    "tick": 1,
                    "task": 2,
                    "in_time": False,
                    "late": True,
                    "dropped": False,
                    "counted_tick": 2,
                },
            ),
            _msg(
                c.format(0),
                {
                    "tick": 2,
                    "task": 2,
                    "in_time": False,
                    "late": False,
                    "dropped": True,
                    "counted_tick": 2,
                },
            ),
            _msg(
                c.format(1),
                {"tick": 0, "task": 3, "in_time": False, "lost": True, "counted_tick": 0},
            ),
            _msg(
                "/fault",
                {
                    "tick": 0,
                    "kind": "loss",
                    "robot": 1,
                    "detail": {"message": "choice", "decided_tick": 0},
                },
            ),
            _msg(
                "/fault",
                {
                    "tick": 1,
                    "kind": "loss",
                    "robot": 1,
                    "detail": {"message": "obs", "decided_tick": 1},
                },
            ),
            _msg(
                "/fault",
                {
                    "tick": 1,
                    "kind": "delay",
                    "robot": 0,
                    "detail": {"message": "obs", "decided_tick": 1, "delay_ms": 3.0},
                },
            ),
            _msg(
                "/fault",
                {
                    "tick": 2,
                    "kind": "delay",
                    "robot": 0,
                    "detail": {"message": "choice", "decided_tick": 1, "delay_ms": 5.0},
                },
            ),
            _msg(
                "/fault",
                {
                    "tick": 2,
                    "kind": "rejected",
                    "robot": 0,
                    "detail": {"key": "k", "reason": "dup"},
                },
            ),
            _msg("/fault", {"tick": 3, "kind": "crash", "robot": 1, "detail": {"injected": True}}),
        ],
    )
    counts = delivery.message_counts(run)
    r0, r1 = counts["per_robot"]["0"], counts["per_robot"]["1"]
    assert (r0["made"], r0["sent"], r0["in_time"], r0["late"], r0["dropped"]) == (3, 3, 1, 1, 1)
    assert (r0["delayed"], r0["rejected"], r0["lost"]) == (2, 1, 0)
    assert (r1["made"], r1["sent"], r1["lost_choices"], r1["lost_obs"], r1["crashed"]) == (
        1,
        0,
        1,
        1,
        1,
    )
    assert counts["total"]["lost"] == 2 and counts["total"]["delayed"] == 2
    stale = delivery.staleness(run)
    # robot 0's counted choices: tick 0 in time (age 0, no delay), tick 1 late (age 1, 3 + 5 ms)
    assert stale["ticks_mean"] == 0.5 and stale["ticks_max"] == 1
    assert stale["delay_ms_mean"] == 4.0 and stale["late_fraction"] == 0.5
    # a switch needs a counted choice: robot 0 worked 1 then 2 (the dropped one does not count)
    assert measures.switches_per_robot(run, until_tick=10) == 1 / 2


def test_switches_ignore_idle_ticks():
    assert measures.switches([0, 0, -1, 0, 1, -1, -1, 1, 2]) == 2
    assert measures.switches([-1, -1]) == 0


def test_clearing_waits_for_the_last_arrival():
    cfg = config(arrivals=(3.0,))  # lambda = 3 - t: arrivals until tick 2
    ticks = np.arange(5)
    loads = np.array([[0, 0, 0, 0], [1, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0]])
    assert measures.clearing(cfg, ticks, loads) == (True, 3)
    assert measures.clearing(cfg, ticks[:2], loads[:2]) == (False, 2)


def test_curves_pad_runs_to_the_longest():
    runs = [
        {"series": {"tick": [0, 1], "loads": [[2, 1], [0, 0]], "robots_on": [[1, 1], [1, 0]]}},
        {"series": {"tick": [0], "loads": [[3, 3]], "robots_on": [[2, 0]]}},
    ]
    loads, robots = analysis.curves(runs)
    assert loads.shape == (2, 2, 2) and loads[1, 1].tolist() == [3, 3]  # stays where it ended
    assert robots[1, 1].tolist() == [0, 0]


# --- statistics -------------------------------------------------------------------------------


def test_welch_difference_and_interval():
    d = welch([1, 2, 3, 4], [3, 4, 5, 6, 7])
    assert d["estimate"] == 2.5
    # se^2 = 1.667/4 + 2.5/5; Satterthwaite dof 6.98, rounded down to 6: t = 2.447
    half = 2.447 * math.sqrt(5 / 12 + 0.5)
    assert d["ci95"] == pytest.approx([2.5 - half, 2.5 + half])
    assert d["significant"]
    assert welch([1, 2, 3], [1, 2, 3])["significant"] is False
    assert welch([1], [2])["ci95"] == [None, None]


def test_contrast_of_differences_and_proportion():
    a, b = [10, 12, 11, 13], [10, 12, 11, 13]
    c = contrast([a, b, a, b], (1, -1, -1, 1))
    assert c["estimate"] == 0 and not c["significant"]
    p = proportion(10, 10)
    assert p["estimate"] == 1 and p["ci95"][1] == 1 and 0.7 < p["ci95"][0] < 0.75
