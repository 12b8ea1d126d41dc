"""Key expressions of a run: who sends what where, and reading a robot's key back.

``swarm/<run>/robot/<id>/<kind>`` from a robot, ``swarm/<run>/to/<id>/<kind>`` to it,
``swarm/<run>/alive/<id>`` its liveliness token, ``swarm/<run>/<topic>`` to watchers
(docs/protocol.md). A key read from the bus is checked before it is believed. Standard
library only: robot processes load it.
"""

from __future__ import annotations

import re

from swarm.environment.wire.schema import ProtocolError

PREFIX = "swarm"
MAX_ROBOTS = 1_000_000


def robot_key(run: str, robot: int | str, kind: str) -> str:
    """Robot to environment: ``swarm/<run>/robot/<id>/{hello,choice,report}``."""
    return f"{PREFIX}/{run}/robot/{robot}/{kind}"


def to_robot_key(run: str, robot: int | str, kind: str) -> str:
    """Environment to one robot: ``swarm/<run>/to/<id>/{welcome,refuse,obs,kill,control}``."""
    return f"{PREFIX}/{run}/to/{robot}/{kind}"


def alive_key(run: str, robot: int | str) -> str:
    """Liveliness token of a robot (or ``env``): present while its process lives."""
    return f"{PREFIX}/{run}/alive/{robot}"


def topic_key(run: str, topic: str) -> str:
    """Environment to watchers: ``swarm/<run>/{world,fault,status}``."""
    return f"{PREFIX}/{run}/{topic}"


RUN_ID_FORM = "letters, digits, '.', '_' or '-', starting with a letter or digit, up to 64"
_RUN_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")


def check_run_id(run_id: object) -> str:
    """``run_id`` if it can name a run (a key expression chunk and a file name), else
    ValueError saying what is allowed."""
    if not isinstance(run_id, str) or not _RUN_ID.match(run_id):
        raise ValueError(f"a run id uses {RUN_ID_FORM}: {run_id!r:.80}")
    return run_id


def run_of_env_key(key: str) -> str | None:
    """The run id of an environment's token key ``swarm/<run>/alive/env``, or None."""
    parts = key.split("/")
    ok = len(parts) == 4 and parts[0] == PREFIX and parts[2:] == ["alive", "env"]
    return parts[1] if ok and _RUN_ID.match(parts[1]) else None


_PARSED: dict[str, tuple[int, str]] = {}  # keys read before (bounded: the bus is hostile)
_PARSED_MAX = 1 << 16


def parse_robot_key(key: str) -> tuple[int, str]:
    """``swarm/<run>/robot/<id>/<kind>`` (or ``.../alive/<id>``) to ``(id, kind)``."""
    parsed = _PARSED.get(key)
    if parsed is None:
        parsed = _parse_robot_key(key)
        if len(_PARSED) < _PARSED_MAX:
            _PARSED[key] = parsed
    return parsed


def _parse_robot_key(key: str) -> tuple[int, str]:
    parts = key.split("/")
    if len(parts) == 4 and parts[2] == "alive" and _is_id(parts[3]):
        return int(parts[3]), "alive"
    if len(parts) == 5 and parts[2] == "robot" and _is_id(parts[3]):
        return int(parts[3]), parts[4]
    raise ProtocolError(f"not a robot key: {key!r:.120}", "bad_key")


def _is_id(text: str) -> bool:
    return text.isascii() and text.isdigit() and len(text) <= 7 and int(text) < MAX_ROBOTS
