"""How each robot's messages fared in an emulated run: sent, lost, delayed, rejected, stale.

Pure functions of a :class:`swarm.orchestrator.analysis.runlog.RunLog`: the flags of
``/robot/<id>/choice`` (in_time, late, dropped, lost, counted_tick) and the
``/fault`` events (loss, delay, rejected, crash), see docs/protocol.md.
"""

from __future__ import annotations

import numpy as np

from swarm.orchestrator.analysis.runlog import COUNTED, RunLog

_STATUSES = ("in_time", "late", "dropped", "lost")
_COUNTS = ("made", "sent", *_STATUSES, "lost_obs", "lost_choices", "delayed", "rejected", "crashed")


def message_counts(run: RunLog) -> dict:
    """Per robot and in total: choices made, how they counted, messages lost, delayed, rejected.

    ``sent`` = choices that went on the wire (made - lost before sending);
    ``lost`` = lost observations + lost choices (/fault loss events).
    """
    per: dict[int, dict] = {}

    def row(robot: int) -> dict:
        return per.setdefault(robot, dict.fromkeys(_COUNTS, 0))

    for robot, choices in run.choices.items():
        r = row(robot)
        for c in choices:
            r[c[2]] += 1
        r["made"] = len(choices)
    strangers = 0  # messages rejected from no robot of the run (an unknown id, a foreign key)
    for f in run.faults:
        kind, robot, detail = f.get("kind"), f.get("robot"), f.get("detail") or {}
        if kind == "rejected" and robot is None:
            strangers += _count(detail)
        if robot is None or kind not in ("loss", "delay", "rejected", "crash"):
            continue
        r = row(int(robot))
        if kind == "loss":
            r["lost_obs" if detail.get("message") == "obs" else "lost_choices"] += 1
        elif kind == "crash":
            r["crashed"] = 1
        elif kind == "delay":
            r["delayed"] += 1
        else:
            r["rejected"] += _count(detail)
    for r in per.values():
        r["lost_choices"] = max(r["lost_choices"], r.pop("lost"))  # /fault events, or the records
        r["lost"] = r["lost_obs"] + r["lost_choices"]
        r["sent"] = r["made"] - r["lost_choices"]
    total = {k: sum(r[k] for r in per.values()) for k in _COUNTS}
    total["rejected"] += strangers
    total["rejected_strangers"] = strangers
    return {"per_robot": {str(k): v for k, v in sorted(per.items())}, "total": total}


def _count(detail) -> int:
    """Messages one `rejected` record stands for: one sender, kind and second (1 in old logs)."""
    count = detail.get("count", 1) if isinstance(detail, dict) else 1
    return count if isinstance(count, int) and not isinstance(count, bool) and count > 0 else 1


def staleness(run: RunLog) -> dict:
    """How old each robot's observation was when its choice counted.

    ``ticks``: counted tick - the tick decided on (0 in time, 1 late);
    ``delay_ms``: the injected delays of that decision (obs + choice, /fault delay).
    """
    delays: dict[tuple[int, int], float] = {}
    for f in run.faults:
        if f.get("kind") == "delay" and f.get("robot") is not None:
            d = f.get("detail") or {}
            key = (int(f["robot"]), int(d.get("decided_tick", f["tick"])))
            delays[key] = delays.get(key, 0.0) + float(d.get("delay_ms", 0.0))
    ages, waits, per = [], [], {}
    for robot, choices in sorted(run.choices.items()):
        mine = [(c[3] - c[0], delays.get((robot, c[0]), 0.0)) for c in choices if c[2] in COUNTED]
        if mine:
            a, d = zip(*mine, strict=True)
            ages += a
            waits += d
            per[str(robot)] = {"ticks_mean": float(np.mean(a)), "delay_ms_mean": float(np.mean(d))}
    if not ages:
        return {"ticks_mean": None, "ticks_max": None, "delay_ms_mean": None, "per_robot": {}}
    return {
        "ticks_mean": float(np.mean(ages)),
        "ticks_max": int(max(ages)),
        "late_fraction": float(np.mean(np.asarray(ages) > 0)),
        "delay_ms_mean": float(np.mean(waits)),
        "delay_ms_max": float(max(waits)),
        "per_robot": per,
    }
