"""One run's log read back: from the MCAP log contract to a :class:`RunLog`, in a single pass.

The simulator's logs (``swarm sim --out``) and the emulator's (``swarm up``) are
read the same way: :func:`read_run` folds one log's messages into a RunLog.
Imports no Zenoh and no matplotlib; the measures are in :mod:`orchestrator.analysis.measures`.
"""

from __future__ import annotations

import json
import os
import warnings
from collections.abc import Iterable
from dataclasses import dataclass, field

from orchestrator.analysis.logread import LogError, TornLogWarning, iter_messages, read_metadata
from orchestrator.analysis.verify import Seal, Verdict, judge
from orchestrator.config import RunConfig

COUNTED = ("in_time", "late")  # the choices that were work for a tick


@dataclass
class RunLog:
    """What one run's log holds, gathered in one pass (lists in file order)."""

    path: str
    metadata: dict
    config: RunConfig
    world: list[dict] = field(default_factory=list)
    choices: dict[int, list[tuple[int, int, str, int]]] = field(default_factory=dict)
    states: dict[int, dict] = field(default_factory=dict)  # the last one per robot
    faults: list[dict] = field(default_factory=list)
    summary: dict | None = None
    torn: str | None = None  # the TornLogWarning's text, if the log was torn
    seal: Seal = field(default_factory=Seal)  # the digest as read (orchestrator.analysis.verify)
    verdict: Verdict | None = None  # complete and unaltered? (read_run fills it in)

    @property
    def source(self) -> str:
        return self.metadata.get("source", "unknown")

    @property
    def emulated(self) -> bool:
        return self.source == "emulator"


def run_metadata(path: str | os.PathLike, records: dict | None = None) -> tuple[dict, RunConfig]:
    """The decoded `run` metadata record and the run's configuration; LogError if none.

    ``records``: the file's metadata records, if read already."""
    raw = (read_metadata(path) if records is None else records).get("run", {})
    meta = {k: _decoded(v) for k, v in raw.items()}
    if "config" not in meta and isinstance(meta.get("run"), dict):
        meta = meta["run"]  # logs written by an early `swarm sim --out` nested the record
    if not isinstance(meta.get("config"), dict):
        raise LogError(
            f"{os.fspath(path)} has no run configuration in its metadata: "
            "pass a log written by `swarm up` or `swarm sim --out`"
        )
    try:
        # a policy not installed here (a plug-in's log read elsewhere) is kept by name
        return meta, RunConfig.from_dict(meta["config"], strict=False)
    except (TypeError, ValueError, KeyError) as err:
        raise LogError(f"{os.fspath(path)}: its run configuration is unreadable: {err}") from None


def _decoded(text: str):
    try:
        return json.loads(text)
    except (TypeError, ValueError):
        return text


def read_run(path: str | os.PathLike) -> RunLog:
    """Read a run log; LogError for a path that is no run log.

    A torn log is read up to its last complete message: ``torn`` holds the
    TornLogWarning's text, and the warning is raised as well.
    """
    records = read_metadata(path)
    meta, cfg = run_metadata(path, records)
    run = RunLog(os.fspath(path), meta, cfg)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", TornLogWarning)
        collect(run, iter_messages(path, decode=False))
    for w in caught:  # pass every warning on; keep the tear's text with the run
        if issubclass(w.category, TornLogWarning):
            run.torn = str(w.message)
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    run.verdict = judge(path, run.seal, records, torn=run.torn is not None)
    if not run.world:
        raise LogError(
            f"{run.path} has no /world messages: its run stopped before its first tick, "
            "or it is not a swarm run log; rerun it"
        )
    return run


def collect(run: RunLog, messages: Iterable) -> RunLog:
    """Fold log messages (topic, ..., data) into ``run``: the one hot loop.

    ``data`` is a decoded dict or the raw JSON bytes (``iter_messages(decode=False)``);
    raw payloads are decoded only where needed: observations never, states only the
    last one per robot.
    """
    world, faults, choices = run.world, run.faults, run.choices
    last_state: dict[int, object] = {}
    kinds: dict[str, tuple[str, int]] = {}
    loads = json.loads
    seal = run.seal.add
    for topic, log_time_ns, _, data in messages:
        seal(topic, log_time_ns, data)
        kind = kinds.get(topic)
        if kind is None:
            kind = kinds[topic] = _kind(topic)
        what = kind[0]
        if what == "choice":
            if not isinstance(data, dict):
                data = loads(data)
            tick = data["tick"]
            if len(data) == 3:  # tick, task, in_time: the simulator's, always counted
                status = "in_time" if data["in_time"] else "dropped"
            else:
                status = _status(data)
            choices.setdefault(kind[1], []).append(
                (tick, data["task"], status, data.get("counted_tick", tick))
            )
        elif what == "state":
            last_state[kind[1]] = data
        elif what == "world":
            world.append(data if isinstance(data, dict) else loads(data))
        elif what == "fault":
            faults.append(data if isinstance(data, dict) else loads(data))
        elif what == "summary":
            run.summary = data if isinstance(data, dict) else loads(data)
    for robot, data in last_state.items():
        run.states[robot] = data if isinstance(data, dict) else loads(data)
    return run


def _status(choice: dict) -> str:
    """How a logged choice counted: in_time, late, dropped, or lost (never sent)."""
    if choice.get("lost"):
        return "lost"
    if choice.get("dropped"):
        return "dropped"
    if choice.get("late"):
        return "late"
    return "in_time" if choice.get("in_time", True) else "dropped"


def _kind(topic: str) -> tuple[str, int]:
    if topic.startswith("/robot/"):
        parts = topic.split("/")
        if len(parts) == 4 and parts[2].isdigit():
            return parts[3], int(parts[2])
        return "other", -1
    return {"/world": ("world", -1), "/fault": ("fault", -1), "/summary": ("summary", -1)}.get(
        topic, ("other", -1)
    )
