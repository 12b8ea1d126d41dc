"""A lab LAN of three namespace hosts: what a cut link costs the hub, and lockstep over hosts.

Hosts a, b, c are network namespaces joined by a bridge (tests/lanhosts.py), made
here and removed afterwards. The environment and robots 0..k-1 run on a, the
other robots split between b and c (the real `swarm up` and `swarm robot`).

    python benchmarks/bench_lan.py --measure cut            # 30 robots, cut b (10 robots)
    python benchmarks/bench_lan.py --measure cut --rx 2     # as Zenoh's default RX runtime
    python benchmarks/bench_lan.py --measure cut --no-lease # Zenoh's default 10 s lease
    python benchmarks/bench_lan.py --measure cut --lockstep
    python benchmarks/bench_lan.py --measure lockstep --robots 30,100

``cut``: an asynchronous run (20 ms ticks); once it ticks, host b's link goes
down for ``--cut-s`` (30 s). Printed: when each of b's robots was logged gone (s
after the cut), whether any robot of another host was logged gone, the hub's
largest gap between two ticks after the cut, and when b's robots rejoined (s after
the link came back). ``--rx N`` sets ``ZENOH_RUNTIME='(rx: (worker_threads: N))'``
in the environment (the run's own sizing otherwise).

``lockstep``: ticks/s of a lockstep run over the three hosts beside the same run
on one host, and whether each equals the batch simulator tick for tick.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from swarm.orchestrator.analysis.logread import TornLogWarning, iter_messages  # noqa: E402
from tests.lanhosts import LabHosts, unavailable  # noqa: E402

SWARM = [sys.executable, "-m", "swarm.orchestrator.cli"]


def _worlds(path: Path) -> list:
    if not path.exists():
        return []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TornLogWarning)
        return list(iter_messages(path, topics="/world"))


def _start(hosts: LabHosts | None, host: str | None, args: list[str], env=None, out=None):
    prefix = hosts.exec_prefix(host) if hosts is not None and host is not None else []
    return subprocess.Popen(
        [*prefix, *SWARM, *args],
        stdout=out or subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=env,
        cwd=ROOT,
        start_new_session=True,
    )


def _split(robots: int) -> list[tuple[str, int, int]]:
    """(host, first id, last id): a third of the robots on each host, a's with the hub."""
    third = robots // 3
    return [("a", 0, third - 1), ("b", third, 2 * third - 1), ("c", 2 * third, robots - 1)]


def _robot_args(hub: str, run: str, lo: int, hi: int, lease: list[str]) -> list[str]:
    return ["robot", "--connect", f"tcp/{hub}:7447", "--run-id", run, "--ids", f"{lo}-{hi}", *lease]


def measure_cut(
    robots: int,
    rx: int | None,
    lease_ms: int | None,
    logs: Path,
    lockstep: bool = False,
    cut_s: float = 30.0,
) -> dict:
    lease = [] if lease_ms is None else ["--lease-ms", str(lease_ms)]
    env = dict(os.environ)
    if rx is not None:
        env["ZENOH_RUNTIME"] = f"(rx: (worker_threads: {rx}))"
    run = f"cut{time.time_ns() % 10**8}"
    path = logs / f"{run}.mcap"
    split = _split(robots)
    with LabHosts(3) as hosts:
        hub = hosts.addr["a"]
        up_args = ["up", "--robots", str(robots), "--spawn", str(split[0][2] + 1)]
        up_args += ["--listen", f"{hub}:7447", "--run-id", run, "--log-dir", str(logs)]
        up_args += ["--quiet", "--json", "--tick-ms", "20", "--max-ticks", "100000"]
        up_args += ["--arrivals", "3", "--arrival-decay", "0", *lease]
        up_args += ["--lockstep"] if lockstep else []
        procs = [_start(hosts, "a", up_args, env)]
        for host, lo, hi in split[1:]:
            procs.append(_start(hosts, host, _robot_args(hub, run, lo, hi, lease)))
        try:
            deadline = time.monotonic() + 120
            while len(_worlds(path)) < 100:
                if time.monotonic() > deadline or procs[0].poll() is not None:
                    raise RuntimeError("the run did not start")
                time.sleep(0.2)
            cut_ns = time.time_ns()
            hosts.cut("b")
            time.sleep(cut_s)
            hosts.restore("b")
            restored_ns = time.time_ns()
            time.sleep(25 if lease_ms is not None else 45)
            procs[0].send_signal(2)
            procs[0].wait(60)
        finally:
            for p in procs:
                if p.poll() is None:
                    p.kill()
    leaves = [m for m in iter_messages(path, topics="/fault") if m.data["kind"] == "leave"]
    b_lo, b_hi = split[1][1], split[1][2]
    gone = sorted((m.log_time_ns - cut_ns) / 1e9 for m in leaves if b_lo <= m.data["robot"] <= b_hi)
    others = sorted(m.data["robot"] for m in leaves if not b_lo <= m.data["robot"] <= b_hi)
    joins = [m for m in iter_messages(path, topics="/fault") if m.data["kind"] == "join"]
    back = sorted(
        (m.log_time_ns - restored_ns) / 1e9 for m in joins if m.data["detail"].get("rejoin")
    )
    times = [m.log_time_ns for m in _worlds(path) if m.log_time_ns >= cut_ns - 100_000_000]
    gaps = [(b - a) / 1e9 for a, b in zip(times, times[1:], strict=False)]
    return {
        "mode": "lockstep" if lockstep else "async",
        "rx": rx,
        "lease_ms": lease_ms,
        "cut_robots": b_hi - b_lo + 1,
        "logged_gone_s": [round(g, 2) for g in gone],
        "others_gone": others,
        "cut_s": cut_s,
        "rejoined_s_after_restore": [round(t, 2) for t in back],
        "max_tick_gap_s": round(max(gaps), 3) if gaps else None,
    }


def _lockstep_run(robots: int, hosts: LabHosts | None, logs: Path, ticks: int) -> dict:
    run = f"ls{robots}-{'lan' if hosts else 'one'}-{time.time_ns() % 10**6}"
    model = ["--robots", str(robots), "--lockstep", "--max-ticks", str(ticks), "--loads"]
    model += ["100000,100000,100000,100000", "--seed", "3"]
    with tempfile.TemporaryFile("w+") as out:
        if hosts is None:
            up = _start(None, None, ["up", *model, "--run-id", run, "--log-dir", str(logs), "--quiet", "--json"], out=out)  # fmt: skip
            up.wait(600)
        else:
            split = _split(robots)
            hub = hosts.addr["a"]
            args = ["up", *model, "--spawn", str(split[0][2] + 1), "--listen", f"{hub}:7447"]
            up = _start(hosts, "a", [*args, "--run-id", run, "--log-dir", str(logs), "--quiet", "--json"], out=out)  # fmt: skip
            bots = [_start(hosts, h, _robot_args(hub, run, lo, hi, [])) for h, lo, hi in split[1:]]
            up.wait(600)
            for b in bots:
                b.wait(60)
        out.seek(0)
        summary = json.loads(out.read().strip().splitlines()[-1])
    from swarm.orchestrator.analysis.runlog import run_metadata
    from swarm.orchestrator.analysis.traces import trace_differences

    _, cfg = run_metadata(logs / f"{run}.mcap")
    diffs = trace_differences(logs / f"{run}.mcap", cfg)
    return {
        "ticks_per_s": round(summary["ticks_per_s"], 1),
        "startup_s": summary["startup_s"],
        "equal_to_sim": not diffs,
    }


def measure_lockstep(robots: int, logs: Path, ticks: int) -> dict:
    one = _lockstep_run(robots, None, logs, ticks)
    with LabHosts(3) as hosts:
        lan = _lockstep_run(robots, hosts, logs, ticks)
    return {"robots": robots, "one_host": one, "three_hosts": lan}


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--measure", default="cut", choices=("cut", "lockstep"))
    parser.add_argument("--robots", default="30", help="comma-separated counts")
    parser.add_argument(
        "--rx", type=int, help="RX worker threads of the environment's Zenoh runtime"
    )
    parser.add_argument("--no-lease", action="store_true", help="Zenoh's default 10 s lease")
    parser.add_argument("--lockstep", action="store_true", help="cut: a lockstep run")
    parser.add_argument("--cut-s", type=float, default=30.0, help="cut: how long b is cut")
    parser.add_argument("--ticks", type=int, default=1000, help="lockstep: ticks per run")
    args = parser.parse_args()
    why = unavailable()
    if why:
        print(f"bench_lan: {why}", file=sys.stderr)
        return 1
    with tempfile.TemporaryDirectory() as tmp:
        for n in (int(x) for x in args.robots.split(",")):
            if args.measure == "cut":
                lease = None if args.no_lease else 1000
                result = measure_cut(n, args.rx, lease, Path(tmp), args.lockstep, args.cut_s)
            else:
                result = measure_lockstep(n, Path(tmp), args.ticks)
            print(json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
