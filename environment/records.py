"""The log contract's message bodies (see docs/protocol.md, "Log topics").

Plain dicts of Python numbers, built in one place so the batch simulator and the
emulator's environment write the same fields. No I/O here.
"""

from __future__ import annotations

import numpy as np

WORLD = "/world"
FAULT = "/fault"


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


def choice(tick, task, in_time=True, **extra) -> dict:
    return {"tick": int(tick), "task": int(task), "in_time": bool(in_time), **extra}


def state(tick, algorithm: str, values) -> dict:
    name = "probabilities" if algorithm == "automata" else "thresholds"
    return {"tick": int(tick), name: _floats(values)}


def obs(tick, loads, *, reward=None, performed=None, **extra) -> dict:
    body = {"tick": int(tick), "loads": _floats(loads)}
    if reward is not None:
        body["reward"] = int(reward)
    if performed is not None:
        body["performed"] = int(performed)
    return {**body, **extra}


def fault(tick, kind: str, robot=None, detail: dict | None = None) -> dict:
    return {
        "tick": int(tick),
        "kind": kind,
        "robot": None if robot is None else int(robot),
        "detail": detail or {},
    }
