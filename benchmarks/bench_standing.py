"""A standing swarm against fresh swarms: run-to-run overhead, and the emulated paper grid.

    python benchmarks/bench_standing.py                      # 30 robots, 10 runs; grid --runs 1
    python benchmarks/bench_standing.py --grid-runs 10       # the paper grid with --runs 10
    python benchmarks/bench_standing.py --no-grid --robots 10,30,100

Run-to-run overhead: a standing swarm (`swarm up --runs R`, one set of robot
processes) reports, for each run after the first, the time from the last tick of
the run before to its first tick; beside it, in the same run of this script, the
fresh-swarm baseline: launch to first tick of a `swarm up` of one run (what every
run cost before). The paper grid: `swarm experiment paper --emulate`'s plan made
by one standing swarm (`emulate_plan`), and, as the baseline, the same plan with a
fresh swarm per run; the grid's ticks alone are the sum of its makespans, so the
part of the wall time that is not ticks is shown too.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

from swarm.environment.hub.emulation import Emulation  # noqa: E402
from swarm.environment.model.world import WorldParams  # noqa: E402
from swarm.orchestrator.config import RunConfig  # noqa: E402
from swarm.orchestrator.emulate.run import run_emulation, run_standing  # noqa: E402


def _cfg(robots: int, seed: int) -> RunConfig:
    return RunConfig.of(
        "threshold", {"selection": "max"}, world=WorldParams(), robots=robots, seed=seed
    )


def run_to_run(robots: int, runs: int, fresh: int, tmp: Path) -> dict:
    """Gaps between the runs of one standing swarm; launch-to-first-tick of ``fresh`` fresh
    swarms (the baseline)."""
    emu = Emulation(lockstep=True)
    out = tmp / f"standing-{robots}"
    out.mkdir()
    started = time.perf_counter()
    summaries = run_standing(
        [_cfg(robots, k) for k in range(runs)], emu, run_id=f"bench-{robots}", host="127.0.0.1",
        port=0, spawn=robots, log_paths=[out / f"r{k}.mcap" for k in range(runs)], live=False,
    )  # fmt: skip
    wall = time.perf_counter() - started
    if len(summaries) < runs or any(s.get("error") for s in summaries):
        raise SystemExit(f"the standing swarm failed: {summaries[-1]}")
    gaps = [s["between_runs_s"] for s in summaries[1:]]
    starts = []
    for k in range(fresh):
        s = run_emulation(
            _cfg(robots, k), emu, run_id=f"fresh-{robots}-{k}", host="127.0.0.1", port=0,
            spawn=robots, log_path=out / f"fresh{k}.mcap", live=False,
        )  # fmt: skip
        starts.append(s["startup_s"])
    return {
        "robots": robots,
        "runs": runs,
        "first_start_s": summaries[0]["startup_s"],
        "gap_median_s": statistics.median(gaps),
        "gap_max_s": max(gaps),
        "standing_wall_s": wall,
        "fresh_start_median_s": statistics.median(starts),
        "ticks_per_s": statistics.median(s["ticks_per_s"] for s in summaries),
    }


def paper_grid(runs: int, tmp: Path, baseline: bool) -> dict:
    """The paper grid in the emulator: a standing swarm per robot count (as `swarm experiment
    paper --emulate` makes it) and, if ``baseline``, a fresh swarm per run."""
    from swarm.orchestrator.experiments import paper as ex

    plan = ex.Plan(runs=runs)
    n_runs = len(plan.settings()) * runs
    started = time.perf_counter()
    outcomes = ex.emulate_plan(plan, tmp / "grid")
    wall = time.perf_counter() - started
    ticks = int(sum(float(sum(o.makespan)) for o in outcomes))
    row = {"runs": n_runs, "ticks": ticks, "standing_wall_s": wall}
    if baseline:
        started = time.perf_counter()
        for s in plan.settings():
            for r in range(runs):
                cfg = plan.config(s, r)
                run_emulation(
                    cfg, Emulation(lockstep=True), run_id=f"g-{s.name}-{r}", host="127.0.0.1",
                    port=0, spawn=cfg.robots, log_path=tmp / f"g-{s.name}-{r}.mcap", live=False,
                )  # fmt: skip
        row["fresh_wall_s"] = time.perf_counter() - started
    return row


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--robots", default="30", help="robot counts, comma-separated")
    parser.add_argument("--runs", type=int, default=10, help="runs of the standing swarm")
    parser.add_argument("--fresh", type=int, default=3, help="fresh swarms for the baseline")
    parser.add_argument("--grid-runs", type=int, default=1, help="the paper grid's --runs")
    parser.add_argument(
        "--grid", default=True, action=argparse.BooleanOptionalAction, help="the paper grid too"
    )
    parser.add_argument("--baseline", action=argparse.BooleanOptionalAction, default=True,
                        help="also the grid with a fresh swarm per run (slow at --grid-runs 10)")  # fmt: skip
    args = parser.parse_args()
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores", flush=True)
    with tempfile.TemporaryDirectory(prefix="bench-standing-") as tmp:
        tmp = Path(tmp)
        print("robots  runs  first start s  gap median s  gap max s  fresh start s  ticks/s")
        for robots in (int(x) for x in args.robots.split(",")):
            r = run_to_run(robots, args.runs, args.fresh, tmp)
            print(
                f"{r['robots']:>6}  {r['runs']:>4}  {r['first_start_s']:>13.3f}  {r['gap_median_s']:>12.3f}  "
                f"{r['gap_max_s']:>9.3f}  {r['fresh_start_median_s']:>13.3f}  {r['ticks_per_s']:>7.1f}",
                flush=True,
            )
        if args.grid:
            g = paper_grid(args.grid_runs, tmp, args.baseline)
            line = (
                f"paper grid --runs {args.grid_runs} --emulate: {g['runs']} runs, {g['ticks']} ticks; "
                f"standing swarm {g['standing_wall_s']:.1f} s ({g['ticks'] / g['standing_wall_s']:.0f} ticks/s overall)"
            )
            if "fresh_wall_s" in g:
                line += f"; fresh swarm per run {g['fresh_wall_s']:.1f} s"
            print(line, flush=True)
    print(f"load average {os.getloadavg()[0]:.1f}", flush=True)


if __name__ == "__main__":
    main()
