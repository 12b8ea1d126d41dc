"""The wire: one frozen dataclass per message, its key expression, version and msgpack round trip.

Every payload is a msgpack map with the dataclass's field names plus ``"v"``
(the schema version), so any Zenoh client can read it (docs/protocol.md).
``decode`` validates the shape and types and raises :class:`ProtocolError` on
anything else; the environment counts such messages as rejected and goes on.

Imports msgpack and the standard library only: robot processes load it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import ClassVar

import msgpack

VERSION = 2  # 2: the policy contract (Obs.feedback_performed; the welcome's policy)
PREFIX = "swarm"


class ProtocolError(ValueError):
    """A payload that is not a valid message of the expected type; the text says why."""


def _is_int(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _is_number(x) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def _is_numbers(x) -> bool:
    return isinstance(x, list) and all(_is_number(v) for v in x)


_CHECKS = {
    "int": _is_int,
    "float": _is_number,
    "str": lambda x: isinstance(x, str),
    "bool": lambda x: isinstance(x, bool),
    "list[float]": _is_numbers,
    "dict": lambda x: isinstance(x, dict),
}


class Message:
    """Base of all wire messages: encode/decode with validation."""

    kind: ClassVar[str]
    _fields: ClassVar[tuple[tuple[str, object], ...]]

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)

    def encode(self) -> bytes:
        body = {f: getattr(self, f) for f, _ in self._spec()}
        body["v"] = VERSION
        return msgpack.packb(body, use_bin_type=True)

    @classmethod
    def _spec(cls) -> tuple[tuple[str, object], ...]:
        spec = cls.__dict__.get("_spec_cache")
        if spec is None:
            spec = tuple((f.name, _CHECKS[f.type]) for f in dataclasses.fields(cls))
            cls._spec_cache = spec
        return spec

    @classmethod
    def decode(cls, payload: bytes):
        try:
            body = msgpack.unpackb(payload, raw=False, strict_map_key=True)
        except Exception as err:  # msgpack raises several unrelated types
            raise ProtocolError(f"{cls.kind}: not msgpack ({type(err).__name__})") from None
        if not isinstance(body, dict):
            raise ProtocolError(f"{cls.kind}: expected a map, got {type(body).__name__}")
        if body.get("v") != VERSION:
            raise ProtocolError(f"{cls.kind}: schema version {body.get('v')!r}, expected {VERSION}")
        values = {}
        for name, check in cls._spec():
            if name not in body:
                raise ProtocolError(f"{cls.kind}: missing field {name!r}")
            value = body[name]
            if not check(value):
                raise ProtocolError(f"{cls.kind}: field {name!r} has a wrong type: {value!r:.60}")
            values[name] = value
        return cls(**values)


# --- robot to environment -------------------------------------------------------------------


@dataclass(frozen=True)
class Hello(Message):
    """A robot asks to join (repeated until it is welcomed)."""

    kind: ClassVar[str] = "hello"
    robot: int
    pid: int
    host: str
    version: str


@dataclass(frozen=True)
class Choice(Message):
    """A robot's decision for ``tick`` and the state it decided with."""

    kind: ClassVar[str] = "choice"
    tick: int
    robot: int
    task: int
    state: list[float]
    obs_delay_ms: float  # injected delay the robot held the observation for
    choice_delay_ms: float  # injected delay before this message was sent


@dataclass(frozen=True)
class Report(Message):
    """Instrumentation: a fault the robot injected on itself (never subject to injection)."""

    kind: ClassVar[str] = "report"
    tick: int
    robot: int
    fault: str  # "loss"
    detail: dict  # e.g. {"message": "obs"} or {"message": "choice", "task": 2, "state": [...]}


# --- environment to robot -------------------------------------------------------------------


@dataclass(frozen=True)
class Welcome(Message):
    """The environment admits a robot and hands it the run's configuration."""

    kind: ClassVar[str] = "welcome"
    robot: int
    tick: int
    config: dict


@dataclass(frozen=True)
class Obs(Message):
    """What a robot perceives at ``tick``, and the feedback for its last counted choice.

    ``feedback_tick`` is -1 when there is none (first tick, or just joined). Else
    the feedback of the policy contract: ``feedback_task`` the task credited (-1
    none), ``feedback_reward`` the reward of eq. 10 (0/1), ``feedback_performed``
    the task performed (-1 none).
    """

    kind: ClassVar[str] = "obs"
    tick: int
    robot: int
    loads: list[float]
    feedback_tick: int
    feedback_task: int
    feedback_reward: int
    feedback_performed: int


@dataclass(frozen=True)
class Kill(Message):
    """Injected crash: the robot dies at once (SIGKILL on itself), as a real crash would."""

    kind: ClassVar[str] = "kill"
    robot: int
    tick: int


@dataclass(frozen=True)
class Control(Message):
    """Broadcast to every robot: ``stop`` ends the run."""

    kind: ClassVar[str] = "control"
    command: str
    reason: str


# --- key expressions ------------------------------------------------------------------------


def robot_key(run: str, robot: int | str, kind: str) -> str:
    """Robot to environment: ``swarm/<run>/robot/<id>/{hello,choice,report}``."""
    return f"{PREFIX}/{run}/robot/{robot}/{kind}"


def to_robot_key(run: str, robot: int | str, kind: str) -> str:
    """Environment to one robot: ``swarm/<run>/to/<id>/{welcome,obs,kill}``."""
    return f"{PREFIX}/{run}/to/{robot}/{kind}"


def control_key(run: str) -> str:
    return f"{PREFIX}/{run}/control"


def alive_key(run: str, robot: int | str) -> str:
    """Liveliness token of a robot: present while its process lives."""
    return f"{PREFIX}/{run}/alive/{robot}"


def topic_key(run: str, topic: str) -> str:
    """Environment to watchers: ``swarm/<run>/{world,fault,status}``."""
    return f"{PREFIX}/{run}/{topic}"


def parse_robot_key(key: str) -> tuple[int, str]:
    """``swarm/<run>/robot/<id>/<kind>`` (or ``.../alive/<id>``) to ``(id, kind)``."""
    parts = key.split("/")
    try:
        if len(parts) == 4 and parts[2] == "alive":
            return int(parts[3]), "alive"
        if len(parts) == 5 and parts[2] == "robot":
            return int(parts[3]), parts[4]
    except ValueError:
        pass
    raise ProtocolError(f"not a robot key: {key!r}")


BY_KIND = {cls.kind: cls for cls in (Hello, Choice, Report, Welcome, Obs, Kill, Control)}
FROM_ROBOTS = {cls.kind: cls for cls in (Hello, Choice, Report)}


def decode_from_robot(key: str, payload: bytes) -> tuple[int, str, Message]:
    """A sample the environment received: (robot id of its key, kind, message).

    ProtocolError for a key that is no robot's, a kind robots do not send, or a
    payload that is not a valid message of that kind.
    """
    robot, kind = parse_robot_key(key)
    cls = FROM_ROBOTS.get(kind)
    if cls is None:
        raise ProtocolError(f"unknown message kind {kind!r}")
    return robot, kind, cls.decode(payload)
