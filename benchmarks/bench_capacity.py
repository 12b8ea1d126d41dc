"""How many robots this machine keeps at which --tick-ms: the host's verdict, measured.

Runs the real ``swarm up --robots N --tick-ms T`` (asynchronous, no faults, loads large
enough that nothing clears) for each N and T asked, one after the other, and prints one
markdown table: each cell is the verdict (kept, or not kept and the tick it suggests),
the tick period p50 / p95, the ticks a second, the host-induced decision age p95 and the
share of observations answered (docs/model.md, "Did the machine keep up?"). docs/lan.md's
"How fast a tick this machine keeps" is this table. Run it on a quiet machine: two cores
shared with anything else measure the contention.

    python benchmarks/bench_capacity.py                              # 10,30,60,100,300 x 10,20,40
    python benchmarks/bench_capacity.py --robots 100 --tick-ms 20 --delay-ms 5,3
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile

from source_tree import swarm_command


def run(robots: int, tick_ms: float, ticks: int, delay_ms: str | None) -> dict:
    """One asynchronous run's summary (``swarm up --json``)."""
    out = tempfile.mkdtemp(prefix="bench-capacity-")
    cmd = [*swarm_command(), "up", "--robots", str(robots), "--tick-ms", f"{tick_ms:g}"]
    cmd += ["--max-ticks", str(ticks), "--loads", ",".join([str(1000 * robots * ticks)] * 4)]
    cmd += ["--quiet", "--json", "--log-dir", out, "--run-id", "capacity", "--seed", "1"]
    if delay_ms:
        cmd += ["--delay-ms", delay_ms]
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    finally:
        shutil.rmtree(out, ignore_errors=True)
    if done.returncode != 0:
        raise SystemExit(f"swarm up failed ({done.returncode}): {done.stderr[-500:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def cell(summary: dict) -> str:
    host = summary["host"]
    verdict = "kept" if host["kept_up"] else f"not kept (suggests {host['suggest_tick_ms']})"
    answered = host["answered"]
    return (
        f"{verdict}: {host['tick_ms_p50']:.1f} / {host['tick_ms_p95']:.1f} ms, "
        f"{summary['ticks_per_s']:.1f} ticks/s, age p95 {host['host_age_p95']}, "
        f"{100 * answered:.0f}% answered"
        if answered is not None
        else verdict
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", default="10,30,60,100,300", help="comma-separated counts")
    parser.add_argument("--tick-ms", default="10,20,40", help="comma-separated periods")
    parser.add_argument("--ticks", type=int, default=300, help="ticks per run")
    parser.add_argument("--delay-ms", help="MEAN[,JITTER] injected delay, as swarm up's")
    args = parser.parse_args(argv)
    counts = [int(x) for x in args.robots.split(",")]
    periods = [float(x) for x in args.tick_ms.split(",")]
    rows = []
    for robots in counts:
        cells = []
        for tick_ms in periods:
            summary = run(robots, tick_ms, args.ticks, args.delay_ms)
            cells.append(cell(summary))
            load = " ".join(f"{x:.1f}" for x in os.getloadavg())
            print(
                f"{robots} robots at --tick-ms {tick_ms:g}: {cells[-1]} (load {load})", flush=True
            )
        rows.append((robots, cells))
    delay = f", --delay-ms {args.delay_ms}" if args.delay_ms else ""
    print(f"\n| robots{delay} | " + " | ".join(f"`--tick-ms {t:g}`" for t in periods) + " |")
    print("|---|" + "---|" * len(periods))
    for robots, cells in rows:
        print(f"| {robots} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
