"""Speed of the batch simulator, before and after, measured the same way in one run.

Two figures (issue "simulator speed"):

* throughput: robot-decisions per second of ``simulate()`` at 10,000 robots x 100
  runs for each algorithm x rule, with the default loads x1000 so no run clears
  while it is measured (``--ticks`` ticks, default 20; setup included); the
  policies beyond the paper too, where the tree has them (the policy contract);
* the paper's grid: 2 algorithms x 2 rules x 4 noise levels (0, 0.005, 0.05, 0.2)
  x static and dynamic loads (arrivals lambda0 = 10 per task, alpha = 1, on the
  default loads) x 10 runs of 30 robots, wall time for all 32 configurations.

"before" is the simulator at ``--baseline`` (default cdc6569, the first
vectorised one), checked out into a temporary git worktree that is removed
afterwards; "after" is this working tree. Each side runs in a fresh interpreter,
the two alternate ``--repeat`` times, and each figure is the best of those.

    python benchmarks/bench_sim.py                  # before and after, ~3 minutes
    python benchmarks/bench_sim.py --no-baseline    # after only
    python benchmarks/bench_sim.py --repeat 1 --ticks 10

The machine is shared: the load average is printed with the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ALGORITHMS = ("threshold", "automata")
RULES = ("max", "random")
AFTER_THE_PAPER = (("lrp", "max"), ("lrep", "max"), ("ant", None), ("proportional", None))
NOISE = (0.0, 0.005, 0.05, 0.2)
LOADS = (100, 200, 300, 400)


def measure(root: str, robots: int, runs: int, ticks: int) -> dict:
    """One pass over every figure with the simulator of the checkout at ``root``."""
    from source_tree import import_from

    WorldParams = import_from(
        root, "swarm.environment.model.world", "environment.world"
    ).WorldParams
    sim = import_from(root, "swarm.orchestrator.sim", "orchestrator.sim")
    RunConfig = import_from(root, "swarm.orchestrator.config", "orchestrator.config").RunConfig

    contract = hasattr(RunConfig, "of")  # a tree with the policy contract

    def config(algorithm, rule, **kw):
        n_robots, n_runs = kw.pop("robots", 30), kw.pop("runs", 10)
        world = WorldParams(**kw)
        if contract:
            rule = {"selection": rule} if rule else None
            return RunConfig.of(algorithm, rule, world=world, robots=n_robots, runs=n_runs)
        PolicyParams = import_from(
            root, "swarm.robot.policy", "robot.policy"
        ).PolicyParams  # a tree from before it

        return RunConfig(
            world=world,
            policy=PolicyParams(algorithm=algorithm, selection=rule, n_tasks=world.n_tasks),
            algorithm=algorithm,
            robots=n_robots,
            runs=n_runs,
        )

    out: dict = {"throughput": {}, "grid": {}}
    big_loads = tuple(1000 * x for x in LOADS)
    sim.simulate(config("threshold", "max", robots=robots, runs=2, loads=big_loads, max_ticks=2))
    pairs = [(a, r) for a in ALGORITHMS for r in RULES]
    for algorithm, rule in pairs + (list(AFTER_THE_PAPER) if contract else []):
        cfg = config(algorithm, rule, robots=robots, runs=runs, loads=big_loads, max_ticks=ticks)
        started = time.perf_counter()
        result = sim.simulate(cfg)
        elapsed = time.perf_counter() - started
        assert not result.cleared.any(), "a run cleared: raise the loads"
        out["throughput"][f"{algorithm} {rule or ''}".strip()] = result.decisions / elapsed
    grid = [
        config(algorithm, rule, noise=noise, loads=LOADS, arrivals=arrivals, arrival_decay=1.0)
        for algorithm in ALGORITHMS
        for rule in RULES
        for noise in NOISE
        for arrivals in (None, (10.0,))
    ]
    started = time.perf_counter()
    for cfg in grid:
        sim.simulate(cfg)
    out["grid"]["one by one"] = time.perf_counter() - started
    if hasattr(sim, "simulate_many"):
        started = time.perf_counter()
        sim.simulate_many(grid)
        out["grid"]["batched (simulate_many)"] = time.perf_counter() - started
    return out


def run_side(root: str, args) -> dict:
    """``measure`` in a fresh interpreter that imports the simulator from ``root``."""
    from source_tree import pythonpath

    env = dict(os.environ, PYTHONPATH=pythonpath(root))
    command = [sys.executable, os.path.abspath(__file__), "--measure", "--root", root]
    command += ["--robots", str(args.robots), "--runs", str(args.runs), "--ticks", str(args.ticks)]
    done = subprocess.run(command, env=env, cwd=root, capture_output=True, text=True, check=False)
    if done.returncode:
        raise SystemExit(f"the measurement under {root} failed:\n{done.stderr}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def best(samples: list[dict], higher_is_better: bool) -> dict:
    pick = max if higher_is_better else min
    return {key: pick(s[key] for s in samples) for key in samples[0]}


def report(after: dict, before: dict | None, args, baseline: str) -> None:
    load = " ".join(f"{x:.1f}" for x in os.getloadavg())
    side = f"before ({baseline}) vs after (this tree)" if before else "after (this tree)"
    print(f"swarm batch simulator, {side}: {os.cpu_count()} CPUs, load average {load}")
    print(
        f"\nthroughput: {args.robots} robots x {args.runs} runs, loads x1000, {args.ticks} ticks,"
        f" setup included (robot-decisions per second, best of {args.repeat})"
    )
    print(f"  {'algorithm x rule':18s} {'before':>10s} {'after':>10s} {'speedup':>8s}")
    for key, rate in after["throughput"].items():
        old = before["throughput"].get(key) if before else None
        cells = f"{old / 1e6:7.2f} M/s" if old else f"{'-':>10s}"
        gain = f"{rate / old:7.1f}x" if old else ""
        print(f"  {key:18s} {cells} {rate / 1e6:7.2f} M/s {gain}")
    print(
        f"\npaper grid: {len(ALGORITHMS)} algorithms x {len(RULES)} rules x {len(NOISE)} noise"
        f" levels x static/dynamic x 10 runs, 30 robots (wall time, best of {args.repeat})"
    )
    reference = before["grid"]["one by one"] if before else None
    if before:
        print(f"  {'before, one by one':32s} {reference:6.2f} s")
    for key, seconds in after["grid"].items():
        gain = f"{reference / seconds:6.1f}x" if reference else ""
        print(f"  {'after, ' + key:32s} {seconds:6.2f} s {gain}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--baseline", default="cdc6569", help="git revision measured as 'before'")
    parser.add_argument("--no-baseline", action="store_true", help="measure this tree only")
    parser.add_argument("--repeat", type=int, default=3, help="alternating rounds; best is kept")
    parser.add_argument("--robots", type=int, default=10_000)
    parser.add_argument("--runs", type=int, default=100)
    parser.add_argument("--ticks", type=int, default=20)
    parser.add_argument("--measure", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--root", default=REPO, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.measure:  # the child: import the simulator under --root and print one JSON line
        print(json.dumps(measure(args.root, args.robots, args.runs, args.ticks)))
        return
    from source_tree import alternate

    baseline = None if args.no_baseline else args.baseline
    samples = alternate(REPO, baseline, args.repeat, lambda _name, root: run_side(root, args))
    results = {
        name: {
            "throughput": best([s["throughput"] for s in runs], higher_is_better=True),
            "grid": best([s["grid"] for s in runs], higher_is_better=False),
        }
        for name, runs in samples.items()
    }
    report(results["after"], results.get("before"), args, args.baseline)


if __name__ == "__main__":
    main()
