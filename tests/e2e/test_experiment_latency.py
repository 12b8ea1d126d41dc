"""`swarm experiment latency`: a small grid through the real command, the simulator's cells
checked against `swarm sim` with the mapped lags, one level emulated asynchronously with its
staleness read back from the log."""

from __future__ import annotations

import csv
import json

import pytest

from swarm.environment.hub import host
from swarm.environment.model.faults import FaultModel
from swarm.environment.model.timing import Timing
from swarm.environment.model.world import WorldParams
from swarm.orchestrator.analysis.runlog import read_run
from swarm.orchestrator.analysis.staleness import work_staleness
from swarm.orchestrator.config import RunConfig
from swarm.orchestrator.experiments.latency import lags
from swarm.orchestrator.sim import simulate

pytestmark = pytest.mark.slow
GRID = ("--robots", "4", "--loads", "20,30,40", "--runs", "2", "--seed", "3", "--max-ticks", "300")
MODEL = ("--noise", "0.2", "--loss", "0.1")


def test_a_small_latency_grid_matches_swarm_sim_and_emulates_a_level(swarm, tmp_path):
    out = tmp_path / "latency"
    done = swarm.run(
        *("experiment", "latency", "--out", str(out), *GRID, "--levels", "0,1,3"),
        *("--algorithms", "threshold,automata", "--selections", "max", "--emulate"),
        *("--emulate-levels", "1", "--tick-ms", "20", "--lambdas", "", *MODEL),
        timeout=300,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    result = json.loads(done.stdout.strip().splitlines()[-1])
    assert result["cells"] == 6 and result["emulated"] == 2 and result["errors"] == []
    rows = list(csv.DictReader((out / "results.csv").read_text().splitlines()))
    assert len(rows) == 6
    by = {(r["algorithm"], float(r["rho"])): r for r in rows}
    for (algorithm, rho), r in by.items():
        assert (r["mode"], r["robots"], r["noise"], r["loss"]) == ("static", "4", "0.2", "0.1")
        obs_lag, act_lag = lags(rho)
        assert (int(r["obs_lag"]), int(r["act_lag"])) == (obs_lag, act_lag)
        assert float(r["one_way_ms"]) == rho * 10
        makespans, timed = [], []
        for rep in range(2):  # repetition r: seed 3 + r with the mapped lags, as `swarm sim`
            world = WorldParams(loads=(20, 30, 40), noise=0.2, max_ticks=300)
            cfg = RunConfig.of(algorithm, {"selection": "max"}, world=world, robots=4,
                               seed=3 + rep, timing=Timing(obs_lag, act_lag),
                               faults=FaultModel(loss=0.1))  # fmt: skip
            makespans.append(float(simulate(cfg).makespan[0]))
            timed.append(float(simulate(cfg.with_(algorithm="oracle_timing")).makespan[0]))
        assert float(r["makespan_mean"]) == pytest.approx(sum(makespans) / 2), (algorithm, rho)
        # the lag-aware optimum at the same lags and loss, and each run's ratio to it
        assert float(r["optimum_timing"]) == pytest.approx(sum(timed) / 2)
        ratios = [m / b for m, b in zip(makespans, timed, strict=True)]
        assert float(r["ratio_timing"]) == pytest.approx(sum(ratios) / 2, rel=1e-5)
        assert 1 <= float(r["ratio_timing"]) <= float(r["ratio"]) + 1e-9
        if (algorithm, rho) == ("automata", 3.0):  # and through the command line, once
            sim = swarm.run(
                *("sim", "--algorithm", algorithm, "--selection", "max", "--runs", "1"),
                *("--robots", "4", "--loads", "20,30,40", "--seed", "4", *MODEL),
                *("--obs-lag", str(obs_lag), "--act-lag", str(act_lag), "--json"),
                *("--max-ticks", "300"),
            )
            assert sim.returncode == 0, sim.stderr
            summary = json.loads(sim.stdout)
            assert summary["makespan"]["mean"] == makespans[1]
            assert summary["optimum_timing"] == timed[1]
        lo, hi = float(r["makespan_ci95_lo"]), float(r["makespan_ci95_hi"])
        assert lo <= float(r["makespan_mean"]) <= hi
        # the prediction interval is on the logarithms: skewed like the makespans, above 0
        assert 0 < float(r["makespan_pi95_lo"]) <= float(r["makespan_pi95_hi"])
        emulated = rho == 1
        assert bool(r["emulated_makespan"]) == bool(r["staleness_mean"]) == emulated, r
    for algorithm in ("threshold", "automata"):
        r = by[(algorithm, 1.0)]
        # its staleness is the log's, over the ticks up to its makespan (or its last tick)
        path = out / "logs" / f"{algorithm}-max-static-n4-rho1-r0.mcap"
        run = read_run(path)
        ticks = int(float(r["emulated_makespan"]))
        stale = work_staleness(run, ticks)
        assert run.config.timing.obs_lag == run.config.timing.act_lag == 0
        assert float(r["staleness_mean"]) == pytest.approx(stale["mean"], rel=1e-5)
        assert float(r["staleness_p90"]) == stale["p90"] and stale["max"] == int(r["staleness_max"])
        assert int(r["matched_lag"]) == int(stale["mean"] + 0.5)
        assert r["inside_mapped"] in ("True", "False") and r["inside_matched"] in ("True", "False")
        assert int(r["stalled_robots"]) >= 0 and float(r["rho_effective"]) > 0
        # 4 robots keep --tick-ms 20 on a quiet host; one short of CPU (a CI runner) may not,
        # and then the run is made once more, slower, and counts: never left out
        retried = int(r["host_retried"])
        assert r["host_kept_up"] == "True" and int(r["host_left_out"]) == 0, r
        assert float(r["host_tick_ms"]) == 20 if not retried else float(r["host_tick_ms"]) >= 40
        # the clock keeps a fixed rate (host.deadline): a tick after a late one is that much
        # shorter, so the median sits at the period asked, either side of it (19.9 in a CI
        # run at 20), never far below it
        asked = float(r["host_tick_ms"])
        assert 0.95 * asked <= float(r["host_tick_ms_p50"]) <= host.PERIOD_P50 * asked, r
        assert float(r["host_answered"]) > 0.9
    report = (out / "REPORT.md").read_text()
    assert "| threshold/max | 3 | 1, 2 |" in report and "2 emulated cells, " in report
    assert "| threshold/max | 4 | static | " in report  # when the ratio passes 1.1 and 1.5
    for name in ("latency-static-n4.png", "latency-ratio.png", "latency-staleness.png"):
        assert (out / name).stat().st_size > 10_000 and f"]({name})" in report
    assert not swarm.leftovers()


def test_a_level_the_machine_cannot_keep_is_run_again_slower_or_left_out(swarm, tmp_path):
    # --tick-ms 1: a tick lasts its period plus the hub's own work, so no host keeps it; the
    # run is made again at the tick the verdict suggests, its delay scaled to keep rho
    out = tmp_path / "latency"
    done = swarm.run(
        *("experiment", "latency", "--out", str(out), *GRID, "--levels", "0,2"),
        *("--algorithms", "threshold", "--selections", "max", "--emulate"),
        *("--emulate-levels", "2", "--tick-ms", "1", "--lambdas", ""),
        timeout=300,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    r = {float(r["rho"]): r for r in csv.DictReader((out / "results.csv").open())}[2.0]
    assert int(r["host_retried"]) == 1 and float(r["host_tick_ms"]) >= 5, r
    run = read_run(out / "logs" / "threshold-max-static-n4-rho2-r0.mcap")  # the retry's log
    assert run.summary["host"]["tick_ms_asked"] == float(r["host_tick_ms"])
    assert run.metadata["emulation"]["delay_ms"] == pytest.approx(float(r["host_tick_ms"]))  # rho 2
    report = (out / "REPORT.md").read_text()
    assert "1 runs did not keep up at first" in report
    if r["host_kept_up"] == "True":  # the slower tick kept: its numbers count
        assert r["emulated_makespan"] and float(r["rho_effective"]) > 1
    else:  # the machine's numbers, not the model's: out of the table and the figures
        assert not r["emulated_makespan"] and int(r["host_left_out"]) == 1
        assert "threshold/max, 4 robots, static, rho 2 run 0: --tick-ms" in report
    assert not swarm.leftovers()


@pytest.mark.parametrize(
    "args,needle",
    [
        (["--levels", "0,6"], "--levels"),
        (["--levels", "1,fast"], "--levels"),
        (["--emulate", "--levels", "0,1", "--emulate-levels", "2"], "--emulate-levels"),
        (["--emulate-levels", "1"], "needs --emulate"),
        (["--robots", "30,lots"], "--robots"),
        (["--robots", "2.5"], "--robots"),
        (["--no-static", "--lambdas", ""], "the grid is empty"),
    ],
)
def test_a_bad_value_is_one_line_exit_2(swarm, tmp_path, args, needle):
    done = swarm.run("experiment", "latency", "--out", str(tmp_path / "x"), *args, timeout=60)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in done.stderr, done.stderr
    assert needle in lines[0] and lines[0].startswith("swarm: error:"), lines
    assert not (tmp_path / "x").exists()


def test_dynamic_loads_and_two_swarm_sizes_each_get_their_cells_and_figure(swarm, tmp_path):
    out = tmp_path / "latency"
    done = swarm.run(
        *("experiment", "latency", "--out", str(out), *GRID[2:], "--robots", "3,5"),
        *("--levels", "0,2", "--algorithms", "fixed", "--selections", "max"),
        *("--lambdas", "4", "--no-static", *MODEL),
        timeout=120,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert {(r["mode"], r["robots"]) for r in rows} == {
        ("dynamic λ0 4", "3"),
        ("dynamic λ0 4", "5"),
    }
    for r in rows:  # the lag-aware optimum is a lower bound, and the start costs L + A
        assert float(r["optimum"]) <= float(r["optimum_timing"]) <= float(r["makespan_mean"])
        assert float(r["makespan_pi95_lo"]) > 0
    for name in ("latency-dynamic4-n3.png", "latency-dynamic4-n5.png", "latency-ratio.png"):
        assert (out / name).stat().st_size > 10_000
