"""`swarm up --resume LOG`: carry a run on from its last checkpoint, after its environment died.

Everything comes from the log: the configuration, the emulation settings, the
run id, the endpoint and how many robots this machine started. The new
environment listens on the same endpoint (robots that lost theirs wait for it,
``swarm robot --give-up-s``), restores the last checkpoint of the run's latest
segment (swarm.environment.hub.checkpoint) and writes the next segment,
``<run>.r<n>.mcap``; ``swarm analyze`` reads the segments as one run.
"""

from __future__ import annotations

import json
import re
import sys
import warnings
from pathlib import Path

import typer

from swarm.orchestrator.analysis.logread import LogError, TornLogWarning, iter_messages
from swarm.orchestrator.analysis.runlog import run_metadata


def _fail(message: str) -> typer.Exit:
    print(f"swarm: error: {message}", file=sys.stderr)
    return typer.Exit(2)


def _last(path: Path, topic: str) -> dict | None:
    last = None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TornLogWarning)
        for msg in iter_messages(path, topics=topic):
            last = msg.data
    return last


def plan(path: Path) -> dict:
    """What resuming the run of ``path`` takes; typer.Exit(2) with the reason if it cannot."""
    from swarm.environment.hub.emulation import Emulation
    from swarm.environment.log import segments

    try:
        meta, cfg = run_metadata(path)
    except LogError as err:
        raise _fail(f"cannot resume from {path}: {err}") from None
    run_id = meta.get("run_id")
    if meta.get("source") != "emulator" or not isinstance(run_id, str):
        raise _fail(f"{path} is not the log of an emulated run ('swarm up'); nothing to resume")
    chain = segments.segment_paths(path.parent, run_id)
    if not chain:
        raise _fail(f"{path.parent / (run_id + '.mcap')} is missing: resume from the run's first log")  # fmt: skip
    summary = _last(chain[-1], "/summary")
    if summary is not None and not summary.get("interrupted"):
        raise _fail(f"run {run_id} ended normally ({chain[-1]} is complete); there is nothing to resume")  # fmt: skip
    ckpt, source = None, None
    for segment in reversed(chain):  # the latest segment may have died before its first one
        ckpt = _last(segment, segments.CHECKPOINT)
        if ckpt is not None:
            source = segment
            break
    if ckpt is None:
        raise _fail(f"run {run_id} has no checkpoint (it died before its first second of ticks): start it again with another --run-id")  # fmt: skip
    emu = Emulation.from_dict(json.loads(meta["emulation"]) if isinstance(meta["emulation"], str) else meta["emulation"])  # fmt: skip
    listen = re.match(r"^[a-z]+/(?P<host>.+):(?P<port>\d+)$", meta.get("listen", ""))
    if listen is None:
        raise _fail(f"{path} does not say where its environment listened ('listen' metadata)")
    log_path, n = segments.next_segment(path.parent, run_id)
    return {
        "cfg": cfg,
        "emu": emu,
        "run_id": run_id,
        "host": listen["host"].strip("[]"),
        "port": int(listen["port"]),
        "spawn": int(meta.get("spawn", cfg.robots)),
        "log_path": log_path,
        "resume": ckpt,
        "segment": {"segment": n, "resumed_from": source.name, "resumed_tick": ckpt["tick"]},
    }


def resume_run(path: Path, *, quiet: bool, json_out: bool) -> None:
    from swarm.orchestrator.emulate.run import run_emulation

    p = plan(path)
    print(
        f"swarm: resuming run {p['run_id']} from tick {p['resume']['tick'] + 1} "
        f"(checkpoint in {p['segment']['resumed_from']}), logging to {p['log_path']}",
        file=sys.stderr,
    )
    summary = run_emulation(
        p["cfg"], p["emu"], run_id=p["run_id"], host=p["host"], port=p["port"], spawn=p["spawn"],
        log_path=p["log_path"], live=not quiet and not json_out, resume=p["resume"],
        segment=p["segment"],
    )  # fmt: skip
    from swarm.orchestrator.cli.summaries import finish_up

    finish_up(summary, json_out)
