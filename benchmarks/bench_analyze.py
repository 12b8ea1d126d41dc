"""Messages per second that `swarm analyze` processes, against the bare `mcap` reader.

Writes one simulated run log of at least a million messages once (``write_sim_log``
on a config big enough: the real /world and /robot/<id>/obs|state|choice topics),
then, alternating a few times so that a busy machine slows both alike:

- the bare reader: ``mcap.reader.make_reader(f).iter_messages(log_time_order=False)``
  over every message, no payload decoded;
- the analysis: ``swarm.orchestrator.analysis.read_run`` + ``run_measures`` (what
  ``swarm analyze`` does for one file, the oracle's makespan included).

Prints both rates (messages in the file / wall time; best of the repetitions) and
their ratio. Target: the analysis at >= 0.5 of the bare reader's rate.

    python benchmarks/bench_analyze.py [--robots 100] [--min-messages 1000000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from mcap.reader import make_reader  # noqa: E402

from swarm.environment.model.world import WorldParams  # noqa: E402
from swarm.orchestrator import analysis  # noqa: E402
from swarm.orchestrator.config import RunConfig  # noqa: E402
from swarm.orchestrator.sim.log import write_sim_log  # noqa: E402


def make_log(path: Path, robots: int, min_messages: int) -> int:
    """A threshold/max run long enough for ``min_messages`` (3 per robot per tick + /world)."""
    ticks = -(-min_messages // (3 * robots + 1)) + 10
    unit = ticks * robots // 10  # a ratio to the optimum near 1: about `ticks` ticks
    world = WorldParams(
        loads=(unit, 2 * unit, 3 * unit, 4 * unit), noise=0.005, max_ticks=10 * ticks
    )
    cfg = RunConfig.of("threshold", {"selection": "max"}, world=world, robots=robots, seed=1)
    result = write_sim_log(cfg, path)
    return int(result.makespan[0]) * (3 * robots + 1) + 1


def bare(path: Path) -> int:
    with open(path, "rb") as f:
        return sum(1 for _ in make_reader(f).iter_messages(log_time_order=False))


def analyze(path: Path) -> dict:
    return analysis.run_measures(analysis.read_run(path), with_series=False)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, default=100)
    parser.add_argument("--min-messages", type=int, default=1_000_000)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-analyze-") as tmp:
        path = Path(tmp) / "run.mcap"
        started = time.perf_counter()
        make_log(path, args.robots, args.min_messages)
        print(f"wrote {path.stat().st_size / 1e6:.1f} MB in {time.perf_counter() - started:.1f} s")
        count = bare(path)
        print(f"{count} messages, {args.robots} robots")
        times: dict[str, list[float]] = {"bare mcap reader": [], "swarm analyze": []}
        for _ in range(args.repeat):
            for name, fn in (("bare mcap reader", bare), ("swarm analyze", analyze)):
                t0 = time.perf_counter()
                fn(path)
                times[name].append(time.perf_counter() - t0)
        rates = {name: count / min(ts) for name, ts in times.items()}
        for name, rate in rates.items():
            print(f"{name:>18}: {rate:12,.0f} msg/s  (best of {args.repeat})")
        ratio = rates["swarm analyze"] / rates["bare mcap reader"]
        print(f"{'ratio':>18}: {ratio:12.2f}  (target >= 0.5)")


if __name__ == "__main__":
    main()
