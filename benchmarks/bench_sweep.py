"""Speed of a simulated sweep (`swarm experiment faults`), before and after, in one run.

Issue 24, item 4: the faults sweep (216 cells x ``--runs`` repetitions, both
oracles) took a minute while the simulator steps one cell's thousand runs in a
second: the time was per batch, since every fault level was a batch of its own.
Three figures, each side in a fresh interpreter:

* the command: ``swarm experiment faults --runs R`` start to end (imports,
  figures, results.csv and REPORT.md included), wall time;
* the sweep alone: ``simulate_faults`` (what the command spends simulating);
* the batching, in the same tree: every configuration of the sweep handed to
  ``simulate_many`` grouped by fault level (one call per distinct fault model,
  the batches the simulator made before) beside all of them in one call (one
  batch per algorithm and rule, where the tree can).

"before" is ``--baseline`` (default 978f6d7, the tree before the change),
checked out into a temporary git worktree that is removed afterwards; "after"
is this working tree. The sides alternate ``--repeat`` times; each figure is the
best. The two sides' results.csv are compared byte for byte.

    python benchmarks/bench_sweep.py                  # before and after, ~4 minutes
    python benchmarks/bench_sweep.py --no-baseline    # after only
    python benchmarks/bench_sweep.py --repeat 1 --runs 3

The machine is shared: the load average is printed with the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def measure(root: str, runs: int) -> dict:
    """The sweep and its batching with the simulator of the checkout at ``root``."""
    from source_tree import import_from

    fx = import_from(
        root, "swarm.orchestrator.experiments.faults", "orchestrator.experiments.faults"
    )
    sim = import_from(root, "swarm.orchestrator.sim", "orchestrator.sim")
    plan = fx.FaultPlan(runs=runs)
    out = {}
    started = time.perf_counter()
    fx.simulate_faults(plan)
    out["sweep (simulate_faults)"] = time.perf_counter() - started
    cfgs = [plan.config(c, r) for c in plan.cells() for r in range(plan.runs)]
    clean = [c.with_(algorithm="oracle", faults=fx.FaultModel()) for c in cfgs]
    every = cfgs + clean + [c.with_(algorithm="oracle") for c in cfgs]
    by_level: dict = {}
    for c in every:
        by_level.setdefault(c.faults, []).append(c)
    started = time.perf_counter()
    for group in by_level.values():
        sim.simulate_many(group)
    out[f"grouped by fault level ({len(by_level)} calls)"] = time.perf_counter() - started
    started = time.perf_counter()
    sim.simulate_many(every)
    out["every configuration in one call"] = time.perf_counter() - started
    return out


def run_side(root: str, args, out_dir: str) -> dict:
    """``measure`` in a fresh interpreter, then the command itself, for the checkout at ``root``."""
    from source_tree import cli_module, pythonpath

    env = dict(os.environ, PYTHONPATH=pythonpath(root))
    command = [sys.executable, os.path.abspath(__file__), "--measure", "--root", root]
    command += ["--runs", str(args.runs)]
    done = subprocess.run(command, env=env, cwd=root, capture_output=True, text=True, check=False)
    if done.returncode:
        raise SystemExit(f"the measurement under {root} failed:\n{done.stderr}")
    figures = json.loads(done.stdout.strip().splitlines()[-1])
    swarm = [sys.executable, "-m", cli_module(root), "experiment", "faults"]
    swarm += ["--runs", str(args.runs), "--out", out_dir]
    started = time.perf_counter()
    done = subprocess.run(swarm, env=env, cwd=root, capture_output=True, text=True, check=False)
    if done.returncode:
        raise SystemExit(f"swarm experiment faults under {root} failed:\n{done.stderr}")
    return {"command (swarm experiment faults)": time.perf_counter() - started, **figures}


def report(after: dict, before: dict | None, args, baseline: str, same: bool | None) -> None:
    load = " ".join(f"{x:.1f}" for x in os.getloadavg())
    side = f"before ({baseline}) vs after (this tree)" if before else "after (this tree)"
    print(f"swarm experiment faults --runs {args.runs}, {side}: {os.cpu_count()} CPUs,")
    print(f"load average {load}; wall time, best of {args.repeat}")
    print(f"\n  {'':40s} {'before':>8s} {'after':>8s} {'speedup':>8s}")
    for key, seconds in after.items():
        old = before.get(key) if before else None
        cells = f"{old:6.2f} s" if old is not None else f"{'-':>8s}"
        gain = f"{old / seconds:7.1f}x" if old is not None else ""
        print(f"  {key:40s} {cells} {seconds:6.2f} s {gain}")
    if same is not None:
        print(f"\nresults.csv before and after: {'identical' if same else 'DIFFERENT'}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--baseline", default="978f6d7", help="git revision measured as 'before'")
    parser.add_argument("--no-baseline", action="store_true", help="measure this tree only")
    parser.add_argument("--repeat", type=int, default=2, help="alternating rounds; best is kept")
    parser.add_argument("--runs", type=int, default=10, help="repetitions per cell")
    parser.add_argument("--measure", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--root", default=REPO, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.measure:  # the child: import the simulator under --root and print one JSON line
        print(json.dumps(measure(args.root, args.runs)))
        return
    from source_tree import alternate

    baseline = None if args.no_baseline else args.baseline
    scratch = tempfile.mkdtemp(prefix="swarm-sweep-")
    try:
        samples = alternate(
            REPO, baseline, args.repeat,
            lambda name, root: run_side(root, args, os.path.join(scratch, name)),
        )  # fmt: skip
        csv = {name: Path(scratch, name, "results.csv").read_bytes() for name in samples}
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    best = {
        name: {key: min(s[key] for s in runs) for key in runs[0]} for name, runs in samples.items()
    }
    same = csv["after"] == csv["before"] if "before" in csv else None
    report(best["after"], best.get("before"), args, args.baseline, same)


if __name__ == "__main__":
    main()
