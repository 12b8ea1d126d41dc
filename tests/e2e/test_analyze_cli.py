"""`swarm analyze`, `compare`, `log recover` and `experiment paper`: the real commands in subprocesses."""

from __future__ import annotations

import csv
import json

import pytest

from swarm.environment.log.recorder import Recorder
from swarm.orchestrator.config import RunConfig
from tests.e2e.conftest import Swarm

PNG = b"\x89PNG\r\n\x1a\n"
SMALL = ("--robots", "6", "--loads", "20,10,15,5")


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """Two simulated logs per selection rule, and what `swarm sim --json` said about each
    (made once: the tests only read them)."""
    root = tmp_path_factory.mktemp("sims")
    swarm = Swarm(root)
    said = {}
    try:
        for rule in ("max", "random"):
            (root / rule).mkdir()
            for seed in (1, 2):
                out = root / rule / f"s{seed}.mcap"
                done = swarm.run(
                    *("sim", "--runs", "1", "--seed", str(seed), "--selection", rule, *SMALL),
                    *("--out", str(out), "--json"),
                )
                assert done.returncode == 0, done.stderr
                said[out] = json.loads(done.stdout)
    finally:
        swarm.kill_all()
    return said


def _dir(logs, rule: str) -> str:
    return str(next(p.parent for p in logs if p.parent.name == rule))


def test_analyze_json_reproduces_the_simulator(swarm, logs):
    paths = [p for p in logs if p.parent.name == "max"]
    done = swarm.run("analyze", *map(str, paths), "--json")
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert out["n"] == 2 and len(out["runs"]) == 2
    for run, path in zip(out["runs"], paths, strict=True):
        sim = logs[path]
        assert run["source"] == "simulator" and not run["torn"]
        assert run["makespan"] == sim["makespan"]["mean"]
        assert run["optimum"] == sim["optimum"]
        for key in ("work_ticks", "wasted_ticks", "idle_ticks", "switches_per_robot"):
            assert run[key] == pytest.approx(sim[key]), key
        assert set(run["policy"]) >= {"kind", "mean", "preferred", "specialists"}
        assert len(run["series"]["robots_on"]) == run["ticks"]
    for key in ("makespan", "ratio", "wasted_ticks", "switches_per_robot"):
        assert set(out["mean"][key]) >= {"mean", "ci95", "std", "n"}


def test_analyze_prints_tables_and_draws_a_plot(swarm, logs, tmp_path):
    done = swarm.run("analyze", _dir(logs, "max"), "--plot", str(tmp_path / "loads.png"))
    assert done.returncode == 0, done.stderr
    assert "makespan" in done.stdout and "95% CI" in done.stdout
    png = (tmp_path / "loads.png").read_bytes()
    assert png.startswith(PNG) and len(png) > 10_000


def test_compare_gives_differences_with_intervals(swarm, logs):
    done = swarm.run("compare", _dir(logs, "max"), _dir(logs, "random"), "--json")
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert (out["n_a"], out["n_b"]) == (2, 2)
    rows = {m["measure"]: m for m in out["measures"]}
    assert rows["makespan"]["difference"] == pytest.approx(
        rows["makespan"]["b"] - rows["makespan"]["a"]
    )
    assert len(rows["makespan"]["ci95"]) == 2
    text = swarm.run("compare", _dir(logs, "max"), _dir(logs, "random"))
    assert text.returncode == 0 and "B - A" in text.stdout


def test_a_torn_log_warns_and_log_recover_fixes_it(swarm, tmp_path):
    whole = tmp_path / "whole.mcap"
    done = swarm.run(
        "sim", "--runs", "1", "--robots", "20", "--loads", "200,400,600,800", "--out", str(whole)
    )
    assert done.returncode == 0, done.stderr
    data = whole.read_bytes()
    torn = tmp_path / "torn.mcap"
    torn.write_bytes(data[: len(data) // 2])
    done = swarm.run("analyze", str(torn), "--json")
    assert done.returncode == 0, done.stderr
    assert "warning" in done.stderr and "torn" in done.stderr and "Traceback" not in done.stderr
    assert json.loads(done.stdout)["runs"][0]["torn"]
    done = swarm.run("log", "recover", str(torn), str(tmp_path / "fixed.mcap"))
    assert done.returncode == 0 and "recovered" in done.stdout, done.stderr
    done = swarm.run("analyze", str(tmp_path / "fixed.mcap"), "--json")
    # valid now, and still said to be incomplete: its run never wrote its summary
    assert done.returncode == 0 and "is torn" not in done.stderr, done.stderr
    assert "incomplete" in done.stderr and len(done.stderr.splitlines()) == 1, done.stderr
    fixed = json.loads(done.stdout)["runs"][0]
    assert not fixed["torn"] and fixed["verified"] is False
    again = swarm.run("log", "recover", str(torn), str(tmp_path / "fixed.mcap"))
    assert again.returncode == 2 and "--force" in again.stderr


def _one_line_error(done, *words):
    assert done.returncode == 2, (done.stdout, done.stderr)
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("swarm: error:"), done.stderr
    for word in words:
        assert word in lines[0]


def test_bad_input_is_one_line_and_exit_2(swarm, tmp_path):
    _one_line_error(swarm.run("analyze", str(tmp_path / "missing.mcap")), "missing.mcap")
    (tmp_path / "notes.mcap").write_text("not a log at all")
    _one_line_error(swarm.run("analyze", str(tmp_path / "notes.mcap")), "notes.mcap", "MCAP")
    quiet = tmp_path / "quiet.mcap"
    with Recorder(quiet, metadata={"config": RunConfig().to_dict(), "source": "emulator"}) as log:
        log.write("/fault", {"tick": 0, "kind": "join", "robot": 0, "detail": {}}, log_time_ns=1)
    _one_line_error(swarm.run("analyze", str(quiet)), "quiet.mcap", "/world")
    _one_line_error(swarm.run("compare", str(quiet), str(tmp_path / "missing.mcap")), "quiet.mcap")
    _one_line_error(
        swarm.run("log", "recover", str(tmp_path / "notes.mcap"), str(tmp_path / "x.mcap")),
        "notes.mcap",
    )


def test_experiment_paper_writes_figures_results_and_report(swarm, tmp_path):
    out = tmp_path / "paper"
    done = swarm.run(
        "experiment",
        "paper",
        "--runs",
        "2",
        "--robots",
        "10",
        "--max-ticks",
        "3000",
        "--out",
        str(out),
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    for fig in ("fig4", "fig5", "fig6", "fig7"):
        png = (out / f"{fig}.png").read_bytes()
        assert png.startswith(PNG) and len(png) > 20_000, fig
    with open(out / "results.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 * 2 * 4 * 3  # algorithms x rules x noises x (static, lambda0 10, 20)
    assert {r["algorithm"] for r in rows} == {"threshold", "automata"}
    assert {r["mode"] for r in rows} == {"static", "dynamic"}
    assert all(r["runs"] == "2" and float(r["makespan_mean"]) > 0 for r in rows)
    report = (out / "REPORT.md").read_text()
    for n in (1, 2, 3, 4):
        assert f"### Claim {n}:" in report
    assert "| # | the paper's claim |" in report and "supported" in report


@pytest.mark.slow
def test_experiment_paper_emulated_equals_simulated(swarm, tmp_path):
    # four runs, one standing swarm of 3 robots: each run as a fresh swarm would make it
    grid = (
        "--runs",
        "2",
        "--robots",
        "3",
        "--algorithms",
        "threshold,automata",
        "--selections",
        "max",
        "--noises",
        "0.05",
        "--lambdas",
        "",
        "--max-ticks",
        "2000",
    )
    sim = swarm.run("experiment", "paper", *grid, "--out", str(tmp_path / "sim"))
    emu = swarm.run(
        "experiment", "paper", *grid, "--emulate", "--out", str(tmp_path / "emu"), timeout=300
    )
    assert sim.returncode == 0 and emu.returncode == 0, emu.stderr
    assert len(list((tmp_path / "emu" / "logs").glob("*.mcap"))) == 4
    # lockstep with no faults is the simulator, run for run (repetition r: seed + r, run 0);
    # only the emulated runs have a host: its verdict (none in lockstep) and tick period
    _equal_but_the_host(tmp_path / "sim", tmp_path / "emu")
    assert not swarm.leftovers()


def test_a_faulted_log_is_measured_against_both_optima(swarm, tmp_path):
    """The fault-free optimum (what the faults took, too) and the fault-aware one (the
    allocation's own efficiency), as `swarm sim` reports them for the same run."""
    log = tmp_path / "f.mcap"
    sim = swarm.run(
        "sim", "--runs", "1", "--loss", "0.3", "--crash", "6@5", "--out", str(log), "--json"
    )
    assert sim.returncode == 0, sim.stderr
    want = json.loads(sim.stdout)
    got = swarm.run("analyze", str(log), "--json")
    assert got.returncode == 0, got.stderr
    run = json.loads(got.stdout)["runs"][0]
    assert run["optimum"] == want["optimum"] == 34.0
    assert run["optimum_faults"] == want["optimum_faults"] > run["optimum"]
    assert run["ratio_faults"] == run["makespan"] / run["optimum_faults"] >= 1.0
    assert "fault-aware optimum" in swarm.run("analyze", str(log)).stdout


@pytest.mark.slow
def test_experiment_paper_under_faults_emulated_equals_simulated(swarm, tmp_path):
    """The paper's grid under a fault schedule, with a crash (a fresh swarm per emulated run:
    crashed processes cannot be reset): the emulator in lockstep is the simulator."""
    grid = (
        *("--runs", "2", "--robots", "4", "--algorithms", "threshold", "--selections", "max"),
        *("--noises", "0.05", "--lambdas", "", "--loss", "0.1", "--crash", "1@3"),
    )
    sim = swarm.run("experiment", "paper", *grid, "--out", str(tmp_path / "sim"))
    emu = swarm.run(
        "experiment", "paper", *grid, "--emulate", "--out", str(tmp_path / "emu"), timeout=300
    )
    assert sim.returncode == 0 and emu.returncode == 0, emu.stderr
    assert json.loads((tmp_path / "sim" / "plan.json").read_text())["faults"]["loss"] == 0.1
    _equal_but_the_host(tmp_path / "sim", tmp_path / "emu")
    assert not swarm.leftovers()


def _equal_but_the_host(sim, emu):
    """The two results.csv are equal but for the host's columns, which only emulated runs have
    (no verdict in lockstep: no time to keep; the tick period it ran at)."""
    rows = {k: list(csv.DictReader((k / "results.csv").open())) for k in (sim, emu)}
    host = ("host_kept_up", "host_tick_ms_p50", "host_tick_ms_p95")
    for s, e in zip(rows[sim], rows[emu], strict=True):
        assert {k: v for k, v in s.items() if k not in host} == {
            k: v for k, v in e.items() if k not in host
        }
        assert s["host_tick_ms_p50"] == s["host_kept_up"] == e["host_kept_up"] == ""
        assert 0 < float(e["host_tick_ms_p50"]) <= float(e["host_tick_ms_p95"])
