"""The measures of docs/model.md from a run's log, as plain, JSON-ready values.

:func:`run_measures` turns a :class:`swarm.orchestrator.analysis.runlog.RunLog` into
every measure of one run; :func:`aggregate` gives their mean and 95% interval
over runs. Pure functions of the decoded messages, apart from the oracle's
makespan (a simulated reference run).

The counting rules are the batch simulator's (``orchestrator/sim/batch.py``,
``Chunk._tally``): work = robots on a task - wasted; a *switch* is taking up a
task different from the last task worked on, idle ticks ignored; only choices
that counted for a tick (in time, or late) are work.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from functools import lru_cache

import numpy as np

from swarm.environment.model.faults import FaultModel
from swarm.orchestrator.analysis.delivery import message_counts, staleness
from swarm.orchestrator.analysis.membership import membership_summary
from swarm.orchestrator.analysis.runlog import COUNTED, RunLog
from swarm.orchestrator.analysis.staleness import work_staleness
from swarm.orchestrator.config import RunConfig
from swarm.orchestrator.stats import summarize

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
# ... of runs whose /world carries the work's staleness (commitments; analysis.staleness)
STALENESS_MEASURES = (
    ("work_staleness", "work's staleness (ticks, mean)", True),
    ("stale_work", "work on stale decisions (share)", True),
    ("persisted_work", "work on persisted commitments (share)", None),
)
# ... of runs under faults: the oracle with the same workforce each tick (docs/model.md)
FAULT_MEASURES = (
    ("optimum_faults", "fault-aware optimum (ticks)", True),
    ("ratio_faults", "ratio to it (allocation)", True),
)
# ... of runs with lags or another timing: the oracle facing the same lags (docs/model.md)
TIMING_MEASURES = (
    ("optimum_timing", "lag-aware optimum (ticks)", True),
    ("ratio_timing", "ratio to it (timing)", True),
)
FAULT_KINDS = ("loss", "crash", "restart", "partition_start", "duplicate", "delay", "leave")


def fault_counts(run: RunLog) -> dict:
    """The run's /fault records per kind (joins and rejections are not faults of the model)."""
    counts = dict.fromkeys(FAULT_KINDS, 0)
    for f in run.faults:
        kind = f.get("kind")
        if kind in counts:
            counts[kind] += 1
    return counts


def workforce_lost(run: RunLog, ticks: int) -> int:
    """Robot-ticks the run could not use, up to its makespan: robots crashed (not in the run)
    and members whose choice did not count (cut off, a message lost, silent)."""
    n = run.config.robots
    return int(sum(n - w.get("alive", n) + w.get("silent", 0) for w in run.world[:ticks]))


EMULATED_MEASURES = (
    ("lost", "messages lost", True),
    ("delayed", "messages delayed", True),
    ("rejected", "messages rejected", True),
    ("staleness_ticks", "staleness (ticks)", True),
    ("delay_ms", "injected delay per choice (ms)", True),
    ("rejoins", "robots rejoined", None),
)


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

    The state is read under the name the policy gives it (``thresholds``,
    ``probabilities``, ...; older logs: one of those two). A robot prefers the task
    of its lowest threshold (RTM: it responds to it first), of its highest
    probability (LA), or as the policy says (``prefers`` in the configuration).
    """
    kind, prefers = _state_kind(run)
    if kind is None:
        return {"kind": None}
    ids = sorted(r for r, s in run.states.items() if kind in s)
    values = np.asarray([run.states[r][kind] for r in ids], dtype=np.float64)
    k = values.shape[1]
    out = {
        "kind": kind,
        "prefers": prefers,
        "robots": len(ids),
        "tick": int(max(run.states[r]["tick"] for r in ids)),
        "mean": values.mean(axis=0).tolist(),
        "min": values.min(axis=0).tolist(),
        "max": values.max(axis=0).tolist(),
    }
    if prefers != "none":
        best = values.argmax(axis=1) if prefers == "max" else values.argmin(axis=1)
        out["preferred"] = {str(r): int(t) for r, t in zip(ids, best, strict=True)}
        out["specialists"] = np.bincount(best, minlength=k).tolist()
    return out


LEGACY_PREFERS = {"thresholds": "min", "probabilities": "max"}


def _state_kind(run: RunLog) -> tuple[str | None, str]:
    """The state's field name in this log, and which value marks the preferred task."""
    named = run.metadata.get("config", {}).get("policy", {})
    name = named.get("state_name") if isinstance(named, dict) else None
    found = {k for s in run.states.values() for k in s if k != "tick"}
    if name not in found:  # a log from before the contract, or without the name
        name = next((k for k in ("probabilities", "thresholds") if k in found), None)
        name = name or (sorted(found)[0] if found else None)
    prefers = named.get("prefers") if isinstance(named, dict) else None
    if prefers not in ("max", "min", "none"):
        prefers = LEGACY_PREFERS.get(name, "max")
    return name, prefers


@lru_cache(maxsize=256)
def oracle_makespan(cfg: RunConfig, algorithm: str = "oracle") -> float | None:
    """The oracle's makespan for this configuration and seed (run 0: the same arrivals);
    ``algorithm`` "oracle_timing" for the one facing the run's lags."""
    from swarm.orchestrator.sim import simulate  # the simulator's start-up only when asked

    result = simulate(cfg.with_(algorithm=algorithm, runs=1))
    return float(result.makespan[0]) if result.cleared[0] else None


def _within(cfg: RunConfig, ticks: int) -> RunConfig:
    """``cfg`` with no more than ``ticks`` ticks (at least one)."""
    most = max(1, min(cfg.world.max_ticks, ticks))
    return cfg.with_(world=dataclasses.replace(cfg.world, max_ticks=most))


def run_measures(run: RunLog, *, with_series: bool = True) -> dict:
    """Every measure of one run, JSON-ready."""
    cfg, s = run.config, series(run)
    cleared, makespan = clearing(cfg, s["tick"], s["loads"])
    n = makespan if cleared else len(s["tick"])  # the ticks that count, as in the simulator
    # a run that did not clear (stopped, or at --max-ticks) is measured against the oracles
    # within the ticks it had: none of them past those, where an interrupted run of a long
    # --max-ticks would have the oracle simulate, for nothing, every tick it never reached
    bounded = cfg if cleared else _within(cfg, n)
    optimum = oracle_makespan(bounded.with_(faults=FaultModel()))  # what the faults took, too
    aware = oracle_makespan(bounded) if cfg.faults is not None and cfg.faults.any else None
    timed = None if cfg.timing.default else oracle_makespan(bounded, "oracle_timing")
    out = {
        "file": run.path,
        "source": run.source,
        "torn": run.torn is not None,
        "algorithm": cfg.algorithm,
        "selection": cfg.policy.get("selection"),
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
        "optimum_faults": aware,
        "ratio_faults": makespan / aware if cleared and aware else None,
        "optimum_timing": timed,
        "ratio_timing": makespan / timed if cleared and timed else None,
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
        "faults": fault_counts(run),
        "workforce_lost": workforce_lost(run, n),
        "staleness_of_work": (stale_work := work_staleness(run, n)),
        "work_staleness": None if stale_work is None else stale_work["mean"],
        "stale_work": None if stale_work is None else stale_work["stale_share"],
        "persisted_work": None if stale_work is None else stale_work["persisted_share"],
        "verified": None if run.verdict is None else run.verdict.ok,
        "verification": None if run.verdict is None else run.verdict.text,
        "signed": run.verdict is not None and run.verdict.signed,
        "signature_checked": run.verdict is not None and run.verdict.signature_checked,
    }
    if run.emulated:
        msgs, stale = message_counts(run), staleness(run)
        out["messages"], out["staleness"] = msgs, stale
        total = msgs["total"]
        out["membership"] = membership_summary(run)
        out["host"] = host_verdict(run)
        out["host_kept_up"] = None if out["host"] is None else out["host"].get("kept_up")
        out.update(
            rejoins=out["membership"]["rejoins"],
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
    keys = [k for k, _, _ in MEASURES]
    if any(r.get("optimum_faults") is not None for r in runs):
        keys += [k for k, _, _ in FAULT_MEASURES]
    if any(r.get("optimum_timing") is not None for r in runs):
        keys += [k for k, _, _ in TIMING_MEASURES]
    if any(r.get("work_staleness") is not None for r in runs):
        keys += [k for k, _, _ in STALENESS_MEASURES]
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


def host_verdict(run: RunLog) -> dict | None:
    """Whether the machine kept the time the run asked for (the hub's verdict in its
    ``/summary``, swarm.environment.hub.host), or None for a log without one."""
    host = (run.summary or {}).get("host")
    if not isinstance(host, dict) or host.get("kept_up") not in (True, False, None):
        return None
    return host
