"""Post-hoc analysis of run logs: from the MCAP log contract to the measures of MODEL.md.

The simulator's logs (``swarm sim --out``) and the emulator's (``swarm up``) are
read the same way: :func:`read_run` folds one log's messages into a
:class:`RunLog` in a single pass, and :func:`run_measures` turns that into the
measures as plain, JSON-ready values. Everything but the reading is a pure
function of the decoded messages. Imports no Zenoh and no matplotlib.

The counting rules are the batch simulator's (orchestrator/sim.py, ``_tally``):
work = robots on a task - wasted; a *switch* is taking up a task different from
the last task worked on, idle ticks ignored; only choices that counted for a tick
(in time, or late) are work.
"""

from __future__ import annotations

import json
import os
import warnings
from collections.abc import Iterable
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from orchestrator.config import RunConfig
from orchestrator.logread import LogError, TornLogWarning, iter_messages, read_metadata

# Per-run scalar measures, in display order: (key, label, lower is better)
MEASURES = (
    ("cleared", "cleared", False),
    ("makespan", "makespan (ticks)", True),
    ("optimum", "optimum (ticks)", True),
    ("ratio", "ratio to optimum", True),
    ("work_ticks", "work (robot-ticks)", None),
    ("wasted_ticks", "wasted (robot-ticks)", True),
    ("idle_ticks", "idle (robot-ticks)", None),
    ("switches_per_robot", "switches per robot", True),
)
COUNTED = ("in_time", "late")  # the choices that were work for a tick
EMULATED_MEASURES = (
    ("lost", "messages lost", True),
    ("delayed", "messages delayed", True),
    ("rejected", "messages rejected", True),
    ("staleness_ticks", "staleness (ticks)", True),
    ("delay_ms", "injected delay per choice (ms)", True),
)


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

    @property
    def source(self) -> str:
        return self.metadata.get("source", "unknown")

    @property
    def emulated(self) -> bool:
        return self.source == "emulator"


def run_metadata(path: str | os.PathLike) -> tuple[dict, RunConfig]:
    """The decoded `run` metadata record and the run's configuration; LogError if none."""
    raw = read_metadata(path).get("run", {})
    meta = {k: _decoded(v) for k, v in raw.items()}
    if "config" not in meta and isinstance(meta.get("run"), dict):
        meta = meta["run"]  # logs written by an early `swarm sim --out` nested the record
    if not isinstance(meta.get("config"), dict):
        raise LogError(
            f"{os.fspath(path)} has no run configuration in its metadata: "
            "pass a log written by `swarm up` or `swarm sim --out`"
        )
    try:
        return meta, RunConfig.from_dict(meta["config"])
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
    meta, cfg = run_metadata(path)
    run = RunLog(os.fspath(path), meta, cfg)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", TornLogWarning)
        collect(run, iter_messages(path, decode=False))
    for w in caught:  # pass every warning on; keep the tear's text with the run
        if issubclass(w.category, TornLogWarning):
            run.torn = str(w.message)
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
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
    for topic, _, _, data in messages:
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


# --- measures --------------------------------------------------------------------------------


def series(run: RunLog) -> dict[str, np.ndarray]:
    """The world's time series: tick (T,), loads, robots_on, arrivals, work (T, K), and more."""
    w = run.world
    loads = np.asarray([m["loads"] for m in w], dtype=np.int64)
    robots_on = np.asarray([m["robots_on"] for m in w], dtype=np.int64)
    work = np.asarray([m["work"] for m in w], dtype=np.float64)
    busy = robots_on.sum(axis=1)
    alive = np.asarray([m.get("alive", run.config.robots) for m in w], dtype=np.int64)
    if all("wasted" in m for m in w):
        wasted = np.asarray([m["wasted"] for m in w], dtype=np.int64)
    else:  # robots beyond the load there was before the work (unit work rates)
        wasted = np.maximum(0, robots_on - (loads + work).astype(np.int64)).sum(axis=1)
    if all("idle" in m for m in w):
        idle = np.asarray([m["idle"] for m in w], dtype=np.int64)
    else:
        idle = alive - busy
    return {
        "tick": np.asarray([m["tick"] for m in w], dtype=np.int64),
        "loads": loads,
        "robots_on": robots_on,
        "arrivals": np.asarray([m.get("arrivals", [0] * loads.shape[1]) for m in w]),
        "work": work,
        "busy": busy,
        "wasted": wasted,
        "idle": idle,
        "alive": alive,
    }


def clearing(cfg: RunConfig, ticks: np.ndarray, loads: np.ndarray) -> tuple[bool, int]:
    """(cleared, makespan): the first tick after which nothing is left and nothing can come.

    A run that did not clear has the ticks it ran as makespan (the simulator
    counts ``max_ticks``): a lower bound.
    """
    last = cfg.world.last_arrival_tick()
    if last is not None:
        done = np.flatnonzero((loads.sum(axis=1) == 0) & (ticks >= last))
        if done.size:
            return True, int(ticks[done[0]]) + 1
    return False, int(ticks[-1]) + 1 if ticks.size else 0


def counted(choices: list[tuple[int, int, str, int]]) -> list[tuple[int, int]]:
    """(counted tick, task) of the choices that counted for a tick, in tick order."""
    return sorted((c[3], c[1]) for c in choices if c[2] in COUNTED)


def switches(tasks: Iterable[int]) -> int:
    """Times a robot took up a task other than the last one it worked on (idle ignored)."""
    count, last = 0, -1
    for task in tasks:
        if task >= 0:
            if last >= 0 and task != last:
                count += 1
            last = task
    return count


def switches_per_robot(run: RunLog, until_tick: int) -> float:
    """Switches of all robots in ticks < ``until_tick``, divided by N (as the simulator)."""
    total = sum(
        switches(task for tick, task in counted(c) if tick < until_tick)
        for c in run.choices.values()
    )
    return total / run.config.robots


def policy_summary(run: RunLog) -> dict:
    """The final policies: per-task mean, min, max, and each robot's preferred task.

    RTM: a robot prefers the task with its lowest threshold (it responds to it
    first); LA: the task with its highest probability.
    """
    if not run.states:
        return {"kind": None}
    kind = (
        "probabilities"
        if any("probabilities" in s for s in run.states.values())
        else ("thresholds")
    )
    ids = sorted(r for r, s in run.states.items() if kind in s)
    values = np.asarray([run.states[r][kind] for r in ids], dtype=np.float64)
    best = values.argmax(axis=1) if kind == "probabilities" else values.argmin(axis=1)
    k = values.shape[1]
    return {
        "kind": kind,
        "robots": len(ids),
        "tick": int(max(run.states[r]["tick"] for r in ids)),
        "mean": values.mean(axis=0).tolist(),
        "min": values.min(axis=0).tolist(),
        "max": values.max(axis=0).tolist(),
        "preferred": {str(r): int(t) for r, t in zip(ids, best, strict=True)},
        "specialists": np.bincount(best, minlength=k).tolist(),
    }


@lru_cache(maxsize=256)
def oracle_makespan(cfg: RunConfig) -> float | None:
    """The oracle's makespan for this configuration and seed (run 0: the same arrivals)."""
    from orchestrator.sim import simulate

    result = simulate(cfg.with_(algorithm="oracle", runs=1))
    return float(result.makespan[0]) if result.cleared[0] else None


def run_measures(run: RunLog, *, with_series: bool = True) -> dict:
    """Every measure of one run, JSON-ready."""
    cfg, s = run.config, series(run)
    cleared, makespan = clearing(cfg, s["tick"], s["loads"])
    n = makespan if cleared else len(s["tick"])  # the ticks that count, as in the simulator
    optimum = oracle_makespan(cfg)
    out = {
        "file": run.path,
        "source": run.source,
        "torn": run.torn is not None,
        "algorithm": cfg.algorithm,
        "selection": cfg.policy.selection,
        "robots": cfg.robots,
        "loads0": list(cfg.world.loads),
        "noise": cfg.world.noise,
        "dynamic": cfg.world.dynamic,
        "seed": cfg.seed,
        "ticks": len(s["tick"]),
        "cleared": cleared,
        "makespan": makespan,
        "optimum": optimum,
        "ratio": makespan / optimum if cleared and optimum else None,
        "work_ticks": int((s["busy"] - s["wasted"])[:n].sum()),
        "wasted_ticks": int(s["wasted"][:n].sum()),
        "idle_ticks": int(s["idle"][:n].sum()),
        "switches_per_robot": switches_per_robot(run, int(s["tick"][n - 1]) + 1 if n else 0),
        "final_loads": s["loads"][-1].tolist(),
        "robots_per_task": {
            "mean": s["robots_on"][:n].mean(axis=0).tolist() if n else None,
            "max": s["robots_on"][:n].max(axis=0).tolist() if n else None,
        },
        "policy": policy_summary(run),
    }
    if run.emulated:
        from orchestrator.delivery import message_counts, staleness

        msgs, stale = message_counts(run), staleness(run)
        out["messages"], out["staleness"] = msgs, stale
        total = msgs["total"]
        out.update(
            lost=total.get("lost", 0),
            delayed=total.get("delayed", 0),
            rejected=total.get("rejected", 0),
            staleness_ticks=stale["ticks_mean"],
            delay_ms=stale["delay_ms_mean"],
        )
    if with_series:
        out["series"] = {
            "tick": s["tick"].tolist(),
            "loads": s["loads"].tolist(),
            "robots_on": s["robots_on"].tolist(),
        }
    return out


def aggregate(runs: list[dict]) -> dict:
    """The mean, std and 95% interval over runs of every scalar measure (None values left out)."""
    from orchestrator.stats import summarize

    keys = [k for k, _, _ in MEASURES]
    if any(r["source"] == "emulator" for r in runs):
        keys += [k for k, _, _ in EMULATED_MEASURES]
    out = {}
    for key in keys:
        values = [float(r[key]) for r in runs if r.get(key) is not None]
        out[key] = summarize(values)
    return out


def curves(runs: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    """(T, R, K) loads and robots per task over runs, padded to the longest run.

    After a run's last tick its loads stay where they ended and no robot works.
    """
    length = max(len(r["series"]["tick"]) for r in runs)
    k = len(runs[0]["series"]["loads"][0])
    loads = np.zeros((length, len(runs), k))
    robots = np.zeros((length, len(runs), k))
    for i, r in enumerate(runs):
        ld, on = np.asarray(r["series"]["loads"]), np.asarray(r["series"]["robots_on"])
        loads[: len(ld), i], loads[len(ld) :, i] = ld, ld[-1]
        robots[: len(on), i] = on
    return loads, robots
