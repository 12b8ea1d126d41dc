"""`swarm analyze` and `swarm compare` output: tables that fit 80 columns without cutting a
number, and --format table|csv|json|markdown (--json its alias), through the real command."""

from __future__ import annotations

import csv
import io
import json

import pytest

from tests.e2e.conftest import Swarm

pytestmark = pytest.mark.slow
NARROW = {"COLUMNS": "80"}


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """A 30-robot emulated run with losses and a crash (so every table has rows), and two
    simulated runs with long file names."""
    tmp = tmp_path_factory.mktemp("formats")
    swarm = Swarm(tmp)
    try:
        args = ("--robots", "30", "--loss", "0.05", "--crash", "2@5", "--run-id", "emu30")
        swarm.up_json(*args)
        (tmp / "sim").mkdir()
        for seed in (1, 2):
            out = tmp / "sim" / f"a-simulated-run-with-a-long-name-seed{seed}.mcap"
            done = swarm.run("sim", "--runs", "1", "--seed", str(seed), "--out", str(out))
            assert done.returncode == 0, done.stderr
        assert not swarm.leftovers()
    finally:
        swarm.kill_all()
    return tmp


def _fits(text: str, width: int = 80) -> None:
    lines = text.splitlines()
    assert lines, "no output"
    too_long = [line for line in lines if len(line) > width]
    assert not too_long, f"{len(too_long)} lines over {width} columns:\n" + "\n".join(too_long)
    assert "…" not in text, text


@pytest.mark.parametrize("which", ["emulated", "simulated", "both"])
def test_analyze_fits_80_columns_and_cuts_no_number(swarm, logs, which):
    paths = {
        "emulated": [logs / "logs" / "emu30.mcap"],
        "simulated": [logs / "sim"],
        "both": [logs / "sim", logs / "logs" / "emu30.mcap"],
    }[which]
    done = swarm.run("analyze", *map(str, paths), env=NARROW)
    assert done.returncode == 0, done.stderr
    _fits(done.stdout)
    measures = json.loads(swarm.run("analyze", *map(str, paths), "--json").stdout)
    for run in measures["runs"]:  # every run's makespan and switches, whole, in the table
        assert f" {run['makespan']} " in done.stdout
        assert f" {run['switches_per_robot']:.2f} " in done.stdout
    if which != "simulated":  # the messages table: per robot, 13 columns, split in two
        assert "messages: emu30.mcap (1 of 2)" in done.stdout and "(2 of 2)" in done.stdout
        assert "lost" in done.stdout and "crashed" in done.stdout


def test_compare_and_the_summaries_fit_80_columns(swarm, logs):
    done = swarm.run("compare", str(logs / "sim"), str(logs / "logs"), env=NARROW)
    assert done.returncode == 0, done.stderr
    _fits(done.stdout)
    assert "no interval" in done.stdout
    for args in (("sim", "--runs", "20"), ("up", "--robots", "4", "--log-dir", "narrow")):
        done = swarm.run(*args, env=NARROW)
        assert done.returncode == 0, done.stderr
        _fits(done.stdout)
        assert "makespan" in done.stdout


def test_analyze_formats_agree_with_json(swarm, logs):
    paths = [str(logs / "sim"), str(logs / "logs" / "emu30.mcap")]
    as_json = json.loads(swarm.run("analyze", *paths, "--format", "json").stdout)
    assert json.loads(swarm.run("analyze", *paths, "--json").stdout) == as_json
    table = swarm.run("analyze", *paths, "--format", "table", env=NARROW)
    assert table.stdout == swarm.run("analyze", *paths, env=NARROW).stdout
    rows = list(csv.DictReader(io.StringIO(swarm.run("analyze", *paths, "--format", "csv").stdout)))
    assert len(rows) == 3 == as_json["n"]
    for row, run in zip(rows, as_json["runs"], strict=True):
        assert row["file"] == run["file"] and row["source"] == run["source"]
        assert int(row["makespan"]) == run["makespan"]
        assert float(row["ratio"]) == run["ratio"]  # full precision
        assert row["loads0"] == " ".join(map(str, run["loads0"]))
    assert rows[2]["lost"] == str(as_json["runs"][2]["lost"]) and rows[0]["lost"] == ""
    md = swarm.run("analyze", *paths, "--format", "markdown").stdout
    assert md.startswith("## swarm analyze: 3 run(s)")
    assert "### per run" in md and "### over 3 runs" in md and "### messages: emu30.mcap" in md
    per_run = md.split("### per run")[1].split("###")[0].strip().splitlines()
    assert per_run[0].startswith("| run | cleared | makespan |") and len(per_run) == 2 + 3
    assert all(line.startswith("|") and line.endswith("|") for line in per_run)


def test_compare_formats_agree_with_json(swarm, logs):
    pair = (str(logs / "sim"), str(logs / "logs"))
    as_json = json.loads(swarm.run("compare", *pair, "--format", "json").stdout)
    assert json.loads(swarm.run("compare", *pair, "--json").stdout) == as_json
    rows = list(csv.DictReader(io.StringIO(swarm.run("compare", *pair, "--format", "csv").stdout)))
    assert [r["measure"] for r in rows] == [m["measure"] for m in as_json["measures"]]
    for row, m in zip(rows, as_json["measures"], strict=True):
        assert float(row["difference"]) == m["difference"] and row["reading"] == m["reading"]
    md = swarm.run("compare", *pair, "--format", "markdown").stdout.strip().splitlines()
    assert md[0].startswith("### swarm compare: B - A")
    assert md[2] == "| measure | A mean | B mean | B - A | 95% CI (Welch) | reading |"
    assert len(md) == 4 + len(as_json["measures"])


def test_a_bad_format_is_one_line_exit_2(swarm, logs):
    for args in (("--format", "yaml"), ("--json", "--format", "csv")):
        done = swarm.run("analyze", str(logs / "sim"), *args)
        assert done.returncode == 2, done.stdout
        lines = done.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("swarm: error:"), done.stderr
        assert "--format" in lines[0]
