"""One emulated run from start to end: hub, robots, live view, shutdown, summary.

The orchestrator is an edge: it starts the processes, watches the bus like any
other client, and stops everything (the environment decides nothing for it).
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import socket
import tempfile
import time
from pathlib import Path

from environment import bus, pki
from environment.emulation import Emulation
from orchestrator.config import RunConfig
from orchestrator.emulate.launch import EnvironmentProcess, RobotFleet, send_signal
from orchestrator.provenance import versions


def run_emulation(
    cfg: RunConfig,
    emu: Emulation,
    *,
    run_id: str,
    host: str,
    port: int,
    spawn: int,
    log_path: Path,
    live: bool,
    resume: dict | None = None,
    segment: dict | None = None,
) -> dict:
    """Run to the end (cleared, --max-ticks, or Ctrl-C) and return the summary.

    ``resume``: a checkpoint to carry an earlier run on from (environment.checkpoint), and
    ``segment`` the metadata saying which segment of that run this log is."""
    started_ns = time.time_ns()
    if port == 0:
        port = bus.free_tcp_port() if host in ("127.0.0.1", "localhost") else 7447
    proto = "tcp" if emu.pki_dir is None else "tls"
    listen = bus.endpoint(host, port, proto)
    connect = bus.endpoint("127.0.0.1" if host in ("0.0.0.0", "localhost") else host, port, proto)
    config = cfg.to_dict()
    metadata = {
        "config": config,
        "emulation": emu.to_dict(),
        "run_id": run_id,
        "seed": cfg.seed,
        "versions": versions(),
        "host": socket.gethostname(),
        "listen": listen,
        "mode": "lockstep" if emu.lockstep else "async",
        "source": "emulator",
        "started_ns": started_ns,
        "spawn": spawn,
        **(segment or {}),
    }
    spec = {"config": config, "emulation": emu.to_dict(), "metadata": metadata, "resume": resume}
    with tempfile.NamedTemporaryFile("w", suffix=".json", prefix="swarm-spec-", delete=False) as f:
        json.dump(spec, f)
    env = EnvironmentProcess(listen, run_id, f.name, str(log_path))
    fleet = RobotFleet(connect, run_id, emu.lease_ms, emu.pki_dir)
    watcher = None
    interrupted = False
    try:
        fleet.start(range(spawn))
        from orchestrator.emulate.live import Watcher

        tls = None if emu.pki_dir is None else pki.files(emu.pki_dir, "watcher")
        watcher = Watcher(connect, run_id, hub_alive=lambda: env.poll() is None, tls=tls)
        _watch(env, watcher, run_id, cfg, live)
    except bus.BusError:
        pass  # the environment died before its hub was up: its own error says why
    except KeyboardInterrupt:
        interrupted = True
        send_signal(env.proc.pid, signal.SIGINT)
    finally:
        signal.signal(
            signal.SIGINT, signal.SIG_IGN
        )  # a second Ctrl-C must not cut the cleanup short
        if watcher is not None:
            watcher.close()
        code = env.finish(timeout_s=30.0)
        fleet.stop()
        os.unlink(f.name)
    summary = env.summary() or {"error": f"the environment exited with code {code} and no summary"}
    summary["interrupted"] = interrupted or bool(summary.get("interrupted"))
    summary["environment_exit_code"] = code
    summary["log"] = str(log_path)
    summary["startup_s"] = (
        (summary["first_tick_ns"] - started_ns) / 1e9 if summary.get("first_tick_ns") else None
    )
    summary.update(_optimum(cfg, summary))
    return summary


def _watch(env: EnvironmentProcess, watcher, run_id: str, cfg: RunConfig, live: bool) -> None:
    """Until the environment exits: nothing, or a live view of the latest world and status."""
    if not live:
        while env.poll() is None:
            time.sleep(0.1)
        return
    from rich.live import Live

    from orchestrator.emulate.live import render

    initial = list(cfg.world.loads)
    with Live(render(run_id, None, 0.0, initial), refresh_per_second=8) as view:
        while env.poll() is None:
            status = watcher.get("status")
            rate = watcher.tick_rate(status["tick"]) if status else 0.0
            view.update(render(run_id, status, rate, initial))
            time.sleep(0.125)


def _optimum(cfg: RunConfig, summary: dict) -> dict:
    """The oracle's makespan on the same arrivals (it is optimal, so it clears by our makespan)."""
    from orchestrator.sim import simulate

    makespan = summary.get("makespan")
    if not makespan:
        return {"optimum": None, "ratio": None}  # a run that did not clear has no ratio
    world = dataclasses.replace(cfg.world, max_ticks=makespan)
    oracle = simulate(cfg.with_(algorithm="oracle", runs=1, world=world))
    best = float(oracle.makespan[0]) if oracle.cleared[0] else None
    return {"optimum": best, "ratio": makespan / best if best else None}
