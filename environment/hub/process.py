"""`python -m swarm.environment`: the environment process (the orchestrator starts it).

Reads the run description (model config and emulation settings) from a JSON
file, opens the hub, runs to the end and prints one ``SUMMARY {json}`` line (a
standing swarm: one per run, as each ends). Exit codes: 0 done, 2 bad input, 3
the bus could not be set up, 4 robots did not join in time (the message lists
the missing ids) or a standing swarm lost one between two runs, 5 a robot cannot
run the policy, 130 interrupted.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import json
import os
import signal
import sys

from swarm.environment.bus import session as bus
from swarm.environment.errors import (
    ConfigError,
    JoinTimeout,
    PkiError,
    RobotRefused,
    StandingSwarmError,
)
from swarm.environment.hub import checkpoint
from swarm.environment.hub.emulation import Emulation
from swarm.environment.hub.entities import HubEntities
from swarm.environment.hub.node import EnvironmentNode
from swarm.environment.hub.standing import hand_over
from swarm.environment.log.offload import OffloadedRecorder
from swarm.environment.security import pki
from swarm.environment.security.acl import run_policy
from swarm.environment.wire import protocol as wire


def _interrupt(signum, _frame):
    # One-shot: Ctrl-C in a terminal reaches the environment twice (from the process group,
    # then from the orchestrator), and a second KeyboardInterrupt landing while the first
    # unwinds would cut the summary and the log's end short.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    raise KeyboardInterrupt(signal.Signals(signum).name)


def _end_with_parent(parent_pid: int) -> None:
    """Ask Linux for SIGTERM when the orchestrator dies (even SIGKILLed), so a run never
    goes on alone: SIGTERM ends it like Ctrl-C, with the log closed and the robots told."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return  # not Linux: the run then ends at --max-ticks or on Ctrl-C
    if os.getppid() != parent_pid:
        os.kill(os.getpid(), signal.SIGTERM)  # the parent died before we asked


RESET_TIMEOUT_S = 10.0  # a standing swarm: how long every robot has to acknowledge a reset


def main_loop(
    listen: list[str],
    run_id: str,
    config: dict,
    emu: Emulation,
    log_path: str,
    metadata: dict,
    resume: dict | None = None,
    then: list[dict] = (),
    on_summary=None,
) -> dict:
    """Open the hub, run the environment to the end, close everything; returns the summary.

    A secure run (``emu.pki_dir``) listens with mutual TLS, enforces the run's access
    control policy, and signs its log's digest with the environment's key. ``resume``: a
    checkpoint (swarm.environment.hub.checkpoint) to carry the run on from, in a new log segment.

    ``then``: the further runs of a standing swarm (each ``{config, metadata, log}``), made
    one after the other through the same robot processes, which are ``reset`` between two
    runs; ``on_summary(summary)`` is told each run's summary as it ends (the last one is
    also returned). An interrupted run ends the swarm."""
    tls = None if emu.pki_dir is None else pki.files(emu.pki_dir, "env")
    hub = bus.make_config(
        "router",
        listen=listen,
        lease_ms=emu.lease_ms,
        size_limit=wire.HUB_DROP_BYTES,
        tls=tls,
        access_control=None if tls is None else run_policy(run_id, int(config["robots"])),
        clients=int(config["robots"]),  # session limits for them all (docs/lan.md)
    )
    bus.size_rx_runtime(int(config["robots"]))  # before the first session: docs/lan.md
    runs = [{"config": config, "metadata": metadata, "log": log_path}, *then]
    hellos: list = []
    with contextlib.ExitStack() as owner:  # the session, then its entities, closed in reverse
        session = bus.open_session(hub)
        owner.callback(session.close)
        entities = HubEntities(session, run_id)
        owner.callback(entities.close)
        for k, run in enumerate(runs):
            last = k == len(runs) - 1
            with (
                OffloadedRecorder(run["log"], metadata=signed(run["metadata"], tls)) as recorder,
                EnvironmentNode(
                    session, run_id, run["config"], emu, recorder, signer=tls,
                    resume=resume if k == 0 else None, entities=entities,
                ) as node,
            ):  # fmt: skip
                node.take(hellos)
                summary = node.run(then="stop" if last else "reset")
            if on_summary is not None:
                on_summary(summary)
            if last or summary.get("interrupted"):
                return summary
            seed = runs[k + 1]["config"]["seed"]
            hellos = hand_over(node, f"run {k + 2} of {len(runs)}, seed {seed}", RESET_TIMEOUT_S)
        return summary


def signed(metadata: dict, tls) -> dict:
    """A log's ``run`` metadata, saying that its summary will be signed (in a secure run):
    the digest covers it, so a log whose signature was removed no longer verifies."""
    return metadata if tls is None else {**metadata, "signed": True}


def print_summary(summary: dict) -> None:
    sys.stdout.write("SUMMARY " + json.dumps(summary) + "\n")
    sys.stdout.flush()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m swarm.environment", description=__doc__)
    parser.add_argument("--listen", action="append", required=True, help="endpoint(s) to listen on")
    parser.add_argument("--run-id", required=True)
    parser.add_argument("--spec", required=True, help="JSON file: {config, emulation, metadata}")
    parser.add_argument("--log", required=True, help="the MCAP file to write")
    parser.add_argument("--parent-pid", type=int, help="end the run (cleanly) if this process dies")
    args = parser.parse_args(argv)
    try:
        wire.check_run_id(args.run_id)
    except ValueError as err:
        parser.error(f"--run-id: {err}")
    # explicit, so that SIGINT works even when started with it ignored (a shell's background job)
    signal.signal(signal.SIGINT, _interrupt)
    signal.signal(signal.SIGTERM, _interrupt)
    if args.parent_pid is not None:
        _end_with_parent(args.parent_pid)
    try:
        with open(args.spec) as f:
            spec = json.load(f)
        emulation = Emulation.from_dict(spec["emulation"])
        resume = spec.get("resume")
        if resume is not None:
            n_tasks = len(spec["config"]["world"]["loads"])
            resume = checkpoint.validate(resume, n_tasks, int(spec["config"]["robots"]))
        then = spec.get("then") or []
        summary = main_loop(
            args.listen,
            args.run_id,
            spec["config"],
            emulation,
            args.log,
            spec.get("metadata", {}),
            resume,
            then,
            on_summary=print_summary if then else None,
        )
    except PkiError as err:
        print(f"environment: {err}", file=sys.stderr)
        return 2
    except (JoinTimeout, TimeoutError) as err:  # before OSError: not a bad run description
        print(f"environment: {err}", file=sys.stderr)
        return 4
    except bus.BusError as err:
        print(f"environment: {err}", file=sys.stderr)
        return 3
    except StandingSwarmError as err:
        print(f"environment: {err}", file=sys.stderr)
        return 4
    except RobotRefused as err:
        print(f"environment: {err}", file=sys.stderr)
        return 5
    except (ConfigError, KeyError, ValueError, OSError) as err:
        print(f"environment: bad run description {args.spec}: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("environment: interrupted; the log is closed and readable", file=sys.stderr)
        return 130
    if not then:
        print_summary(summary)
    return 130 if summary.get("interrupted") else 0


if __name__ == "__main__":
    sys.exit(main())
