"""Many robot processes on one machine: 300 start, work in lockstep and clear (issue 11).

Only what must hold is asserted (every robot joined and answered every tick, the run is the
simulator's); how fast it goes is benchmarks/bench_emulator.py's to say.
"""

from __future__ import annotations

import pytest

from swarm.environment.model.world import WorldParams
from swarm.orchestrator.analysis.traces import trace_differences
from swarm.orchestrator.config import RunConfig

pytestmark = pytest.mark.slow

ROBOTS = 300


def test_300_robot_processes_start_clear_and_are_the_simulator(swarm, tmp_path):
    loads = (900, 600, 1200, 300)
    summary = swarm.up_json(
        "--robots",
        str(ROBOTS),
        "--lockstep",
        "--loads",
        ",".join(map(str, loads)),
        "--seed",
        "5",
        "--max-ticks",
        "60",
        "--run-id",
        "many",
        timeout=85,
    )
    assert summary["cleared"] and summary["joins"] == ROBOTS and summary["alive"] == ROBOTS
    assert summary["choices_in_time"] == ROBOTS * summary["ticks"] and summary["rejected"] == 0
    world = WorldParams(loads=loads, max_ticks=60)
    cfg = RunConfig.of("threshold", world=world, robots=ROBOTS, seed=5)
    assert trace_differences(tmp_path / "logs" / "many.mcap", cfg) == []
    assert not swarm.leftovers()
