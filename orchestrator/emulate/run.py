"""One emulated run from start to end: hub, robots, live view, shutdown, summary.

The orchestrator is an edge: it starts the processes, watches the bus like any
other client, and stops everything (the environment decides nothing for it).
"""

from __future__ import annotations

import json
import os
import signal
import socket
import sys
import tempfile
import time
from pathlib import Path

from environment import bus, pki
from environment.emulation import Emulation
from orchestrator.config import RunConfig
from orchestrator.emulate.follow import POLL_S, LiveView, optimum_of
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
    foxglove: tuple[str, int] | None = None,
    scenario: dict | None = None,
    say=lambda text: print(text, file=sys.stderr, flush=True),
    resume: dict | None = None,
    segment: dict | None = None,
) -> dict:
    """Run to the end (cleared, --max-ticks, or Ctrl-C) and return the summary; with
    ``foxglove`` (host, port), serve it live over the Foxglove WebSocket protocol too.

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
        **({"scenario": scenario} if scenario else {}),  # a --faults file, as it was
        **(segment or {}),
    }
    spec = {"config": config, "emulation": emu.to_dict(), "metadata": metadata, "resume": resume}
    bridge = None
    if foxglove is not None:  # before any process: a port in use then costs nothing
        from orchestrator.emulate.foxglove import FoxgloveBridge

        bridge = FoxgloveBridge(*foxglove, run_id)
        say(f"swarm up: Foxglove WebSocket at {bridge.url}")
    with tempfile.NamedTemporaryFile("w", suffix=".json", prefix="swarm-spec-", delete=False) as f:
        json.dump(spec, f)
    env = EnvironmentProcess(listen, run_id, f.name, str(log_path))
    fleet = RobotFleet(connect, run_id, emu.lease_ms, emu.pki_dir)
    watcher = None
    interrupted = False
    try:
        fleet.start(range(spawn))
        from orchestrator.emulate.live import Watcher

        watcher = Watcher(
            connect,
            run_id,
            hub_alive=lambda: env.poll() is None,
            worlds=foxglove is not None,
            robots=foxglove is not None and emu.pki_dir is None,  # the watcher may not read robots
            tls=None if emu.pki_dir is None else pki.files(emu.pki_dir, "watcher"),
        )
        watcher.top_load = max(cfg.world.loads, default=1)
        _watch(env, watcher, bridge, run_id, live, fleet)
    except bus.BusError:
        pass  # the environment died before its hub was up: its own error says why
    except KeyboardInterrupt:
        interrupted = True
        send_signal(env.proc.pid, signal.SIGINT)
    finally:
        signal.signal(
            signal.SIGINT, signal.SIG_IGN
        )  # a second Ctrl-C must not cut the cleanup short
        if bridge is not None:
            bridge.close()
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
    summary.update(optimum_of(cfg, summary))
    return summary


LAST_STATUS_S = 2.0  # how long the environment's last messages may trail its exit


def _watch(env: EnvironmentProcess, watcher, bridge, run_id: str, live: bool, fleet) -> None:
    """Until the environment exits: the live view (if any) and the Foxglove feed (if any); the
    robots the fault schedule crashed to come back are started again."""
    view = LiveView(f"swarm up — run {run_id}", "starting the environment...") if live else None
    try:
        while env.poll() is None:
            fleet.revive()
            update = watcher.poll()
            if bridge is not None:
                bridge.feed(update)
            if view is not None:
                view.show(watcher, update)
            time.sleep(POLL_S)
        if bridge is not None:  # the last worlds and the done status, to Foxglove too
            deadline = time.monotonic() + LAST_STATUS_S
            while time.monotonic() < deadline:
                bridge.feed(watcher.poll())
                if (watcher.status or {}).get("phase") == "done":
                    break
                time.sleep(POLL_S / 4)
    finally:
        if view is not None:
            view.close()
