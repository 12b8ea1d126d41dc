"""The log contract's message bodies (see docs/protocol.md, "Log topics").

Plain dicts of Python numbers, built in one place so the batch simulator and the
emulator's environment write the same fields. No I/O here.
"""

from __future__ import annotations

import numpy as np

WORLD = "/world"
FAULT = "/fault"
DECISION = ""  # not a topic: a queued decision, three records once expanded (see expand)


def robot_topic(robot: int, kind: str) -> str:
    """``/robot/<id>/<kind>`` with kind in choice, state, obs."""
    return f"/robot/{robot}/{kind}"


def _floats(values) -> list:
    # the emulator hands over lists of Python floats already; the simulator numpy rows
    return values if type(values) is list else np.asarray(values, dtype=float).tolist()


def world(tick, loads, arrivals, work, robots_on, alive, **extra) -> dict:
    return {
        "tick": int(tick),
        "loads": np.asarray(loads).tolist(),
        "arrivals": np.asarray(arrivals).tolist(),
        "work": np.asarray(work).tolist(),
        "robots_on": np.asarray(robots_on).tolist(),
        "alive": int(alive),
        **extra,
    }


def staleness(ages, persisted: int) -> dict:
    """The /world fields of a tick's staleness: ``ages`` are the ticks since the observation
    each working robot's work was decided on; ``persisted`` how many work on a commitment
    no fresh choice renewed this tick. ``staleness_hist``: [[age, robots], ...] by age."""
    ages = [int(a) for a in ages]
    counts: dict[int, int] = {}
    for a in ages:
        counts[a] = counts.get(a, 0) + 1
    return {
        "staleness_mean": float(np.mean(ages)) if ages else None,
        "staleness_max": max(ages, default=None),
        "staleness_hist": [[a, n] for a, n in sorted(counts.items())],
        "persisted": int(persisted),
    }


def choice(tick, task, in_time=True, **extra) -> dict:
    return {"tick": int(tick), "task": int(task), "in_time": bool(in_time), **extra}


def state_field(config: dict) -> str:
    """The name a run's policy gives its state (the configuration says; ``state`` if not)."""
    policy = config.get("policy")
    name = policy.get("state_name") if isinstance(policy, dict) else None
    return name if isinstance(name, str) and name.isidentifier() else "state"


def state(tick, name: str, values) -> dict:
    """A robot's policy state under the policy's own name for it (``thresholds``,
    ``probabilities``, ...; docs/policies.md)."""
    return {"tick": int(tick), name: _floats(values)}


def obs(tick, loads, *, reward=None, performed=None, credited=None, **extra) -> dict:
    """What a robot perceived, and the feedback it got with it (all three of the contract;
    logs from before it have only ``reward`` (LA) or ``performed`` (RTM))."""
    body = {"tick": int(tick), "loads": _floats(loads)}
    for key, value in (("performed", performed), ("credited", credited), ("reward", reward)):
        if value is not None:
            body[key] = int(value)
    return {**body, **extra}


def fault(tick, kind: str, robot=None, detail: dict | None = None) -> dict:
    return {
        "tick": int(tick),
        "kind": kind,
        "robot": None if robot is None else int(robot),
        "detail": detail or {},
    }


def decision(robot, tick, task, values, sent, state_name: str, flags: dict) -> list:
    """A robot's decision for ``tick`` as the log has it, ``[(topic, body), ...]``: the
    observation it answered (``sent``: ``(loads, (feedback_tick, credited, reward,
    performed))``, if still known), the state it decided with (``values``; None: not well
    formed) and
    its choice with ``flags``."""
    out = []
    if sent is not None:
        row, (fb_tick, credited, reward, performed) = sent
        fb = {"performed": performed, "credited": credited, "reward": reward}
        out.append((robot_topic(robot, "obs"), obs(tick, row, feedback_tick=fb_tick, **fb)))
    if values is not None:
        out.append((robot_topic(robot, "state"), state(tick, state_name, values)))
    out.append((robot_topic(robot, "choice"), choice(tick, task, **flags)))
    return out


def expand(items):
    """``(topic, body, log_time_ns)`` for each queued item, in order: a record as it is, a
    decision (topic :data:`DECISION`, body the arguments of :func:`decision`) as its
    records. The hub queues a decision in this compact form, and the log writer expands
    it (swarm.environment.log.offload): the same records, made off the hub's tick."""
    for topic, body, log_time_ns in items:
        if topic == DECISION:
            for each, record in decision(*body):
                yield each, record, log_time_ns
        else:
            yield topic, body, log_time_ns
