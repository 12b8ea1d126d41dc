"""The wire: one frozen dataclass per message, its schema, key expression and msgpack round trip.

Every payload is a msgpack map with the dataclass's field names plus ``"v"``
(the schema version), so any Zenoh client can read it (docs/protocol.md). The
bus is hostile: ``decode`` refuses a payload over :data:`MAX_PAYLOAD` before
unpacking it, unpacks with bounded lengths, and checks every field against the
message's schema (type, range, finite numbers, list lengths, text lengths,
known keys only) before any handler sees it. What it refuses raises
:class:`ProtocolError`, whose ``code`` names the kind of fault for counting.

Imports msgpack and the standard library only: robot processes load it.
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass
from functools import partial
from typing import ClassVar

import msgpack

from swarm.environment.wire import tick_codec as fastwire
from swarm.environment.wire.keys import _RUN_ID
from swarm.environment.wire.keys import MAX_ROBOTS as MAX_ROBOTS
from swarm.environment.wire.keys import PREFIX as PREFIX
from swarm.environment.wire.keys import RUN_ID_FORM as RUN_ID_FORM
from swarm.environment.wire.keys import alive_key as alive_key
from swarm.environment.wire.keys import check_run_id as check_run_id
from swarm.environment.wire.keys import parse_robot_key as parse_robot_key
from swarm.environment.wire.keys import robot_key as robot_key
from swarm.environment.wire.keys import run_of_env_key as run_of_env_key
from swarm.environment.wire.keys import to_robot_key as to_robot_key
from swarm.environment.wire.keys import topic_key as topic_key
from swarm.environment.wire.schema import MAX_DELAY_MS as MAX_DELAY_MS
from swarm.environment.wire.schema import MAX_TASKS as MAX_TASKS
from swarm.environment.wire.schema import MAX_TEXT as MAX_TEXT
from swarm.environment.wire.schema import MAX_TICK as MAX_TICK
from swarm.environment.wire.schema import AnyMap, Bool, Field, Float, Int, Map, Numbers, Text
from swarm.environment.wire.schema import Limits as Limits
from swarm.environment.wire.schema import ProtocolError as ProtocolError
from swarm.environment.wire.terms import Terms as Terms

VERSION = 4  # 2: every field checked, the process nonce, the policy contract's feedback;
# 3: hello's address, rejoin and restart; control's rejoin and abort; kill's restart_after;
# 4: the hub's tag in welcome, obs, kill and control
MAX_PAYLOAD = 64 * 1024  # bytes: larger payloads are refused (and counted) before decoding
HUB_DROP_BYTES = 1 << 20  # and the hub's Zenoh low_pass_filter drops these unseen
_UNPACK_LIMITS = dict(
    max_str_len=MAX_PAYLOAD, max_bin_len=MAX_PAYLOAD, max_array_len=4 * MAX_TASKS, max_map_len=64
)


ROBOT = Int(0, MAX_ROBOTS - 1, "n_robots")
TICK = Int(0, MAX_TICK)
TASK = Int(-1, MAX_TASKS - 1, "n_tasks")  # -1: idle, or none
NONCE = Int(0, 2**63 - 1)  # a robot process's random incarnation number
TAG = Int(0, 2**63 - 1)  # the hub's random number, learnt from a welcome (0: none yet)
DELAY = Float(0.0, MAX_DELAY_MS)


class Message:
    """Base of all wire messages: encode, and decode with the class's ``SCHEMA``."""

    kind: ClassVar[str]
    SCHEMA: ClassVar[dict[str, Field]]
    ANY_VERSION: ClassVar[bool] = False  # read whatever the wire version (a refusal must be)
    OPTIONAL: ClassVar[frozenset[str]] = frozenset()  # fields a sender may leave out (default)

    def encode(self) -> bytes:
        # a frozen dataclass's __dict__ holds its fields in their order (dataclasses.fields
        # cost more than the packing: measured 3.1 -> 1.3 us an observation)
        return msgpack.packb({**self.__dict__, "v": VERSION}, use_bin_type=True)

    @classmethod
    def decode(cls, payload: bytes, limits: Limits | None = None):
        """The message in ``payload``, checked in full; ProtocolError for anything else."""
        limits = limits or Limits()
        if not isinstance(payload, bytes | bytearray):
            raise ProtocolError(f"{cls.kind}: payload is not bytes", "wrong_type")
        if len(payload) > MAX_PAYLOAD:
            raise ProtocolError(
                f"{cls.kind}: payload of {len(payload)} bytes, at most {MAX_PAYLOAD}", "too_large"
            )
        try:
            body = msgpack.unpackb(payload, raw=False, strict_map_key=True, **_UNPACK_LIMITS)
        except Exception as err:  # msgpack raises several unrelated types
            raise ProtocolError(
                f"{cls.kind}: not msgpack ({type(err).__name__})", "not_msgpack"
            ) from None
        if not isinstance(body, dict):
            raise ProtocolError(f"{cls.kind}: expected a map, got {type(body).__name__}", "not_map")
        fast = _FAST_DECODE.get(cls)
        if fast is not None and (msg := fast(body, limits)) is not None:
            return msg
        if body.get("v") != VERSION and not (cls.ANY_VERSION and isinstance(body.get("v"), int)):
            raise ProtocolError(
                f"{cls.kind}: schema version {body.get('v')!r:.20}, expected {VERSION}",
                "bad_version",
            )
        unknown = [k for k in body if k != "v" and k not in cls.SCHEMA]
        if unknown:
            raise ProtocolError(f"{cls.kind}: unknown fields {unknown!r:.80}", "unknown_key")
        values = {}
        for name, schema in cls.SCHEMA.items():
            if name not in body:
                if name in cls.OPTIONAL:
                    continue
                raise ProtocolError(f"{cls.kind}: missing field {name!r}", "missing_field")
            try:
                values[name] = schema.check(name, body[name], limits)
            except ProtocolError as err:
                raise ProtocolError(f"{cls.kind}: {err}", err.code) from None
        return cls(**values)


RESTARTS = ("keep", "fresh")
COMMANDS = ("stop", "rejoin", "abort", "reset")

# --- robot to environment -------------------------------------------------------------------


@dataclass(frozen=True)
class Hello(Message):
    """A robot asks to join (repeated until it is welcomed or refused)."""

    kind: ClassVar[str] = "hello"
    SCHEMA: ClassVar = {
        "robot": Int(0, MAX_ROBOTS - 1),  # any id: the environment refuses one not in its run
        "pid": Int(0, 2**31 - 1),
        "host": Text(),
        "version": Text(max_len=64),
        "nonce": NONCE,
        "address": Text(max_len=64),
        "rejoin": Bool(),
        "restart": Text(RESTARTS),
        "numerics": Text(max_len=128),
    }
    OPTIONAL: ClassVar = frozenset({"numerics"})  # older and outside clients say nothing
    robot: int
    pid: int
    host: str
    version: str  # the swarm package's: the environment refuses another one
    nonce: int  # this process's incarnation: the environment admits one per id
    address: str = ""  # the robot's own address on its route to the environment
    rejoin: bool = False  # it was welcomed before, lost its environment, and is back
    restart: str = "keep"  # on a rejoin: "keep" its policy state, or start "fresh"
    numerics: str = ""  # its host's numeric fingerprint (swarm.environment.model.numerics)


@dataclass(frozen=True)
class Choice(Message):
    """A robot's decision for ``tick`` and the state it decided with."""

    kind: ClassVar[str] = "choice"
    SCHEMA: ClassVar = {
        "tick": TICK,
        "robot": ROBOT,
        "task": TASK,
        "state": Numbers(),
        "obs_delay_ms": DELAY,
        "choice_delay_ms": DELAY,
        "nonce": NONCE,
    }
    tick: int
    robot: int
    task: int
    state: list[float]
    obs_delay_ms: float  # injected delay the robot held the observation for
    choice_delay_ms: float  # injected delay before this message was sent
    nonce: int


REPORT_DETAIL = Map({"error": Text(max_len=500)})  # policy: why the robot cannot run it


@dataclass(frozen=True)
class Report(Message):
    """Instrumentation: a fault the robot injected on itself (never subject to injection)."""

    kind: ClassVar[str] = "report"
    SCHEMA: ClassVar = {
        "tick": TICK,
        "robot": ROBOT,
        "fault": Text(("policy",)),
        "detail": REPORT_DETAIL,
        "nonce": NONCE,
    }
    tick: int
    robot: int
    fault: str  # "policy": the robot cannot run the run's policy, and leaves
    detail: dict  # {"error": "..."}
    nonce: int


# --- environment to robot -------------------------------------------------------------------


@dataclass(frozen=True)
class Welcome(Message):
    """The environment admits the robot process ``nonce`` and hands it the run's configuration."""

    kind: ClassVar[str] = "welcome"
    SCHEMA: ClassVar = {
        "robot": ROBOT,
        "tick": Int(-1, MAX_TICK),
        "nonce": NONCE,
        "config": AnyMap(),
        "tag": TAG,
    }
    robot: int
    tick: int
    nonce: int
    config: dict  # the run's terms as a plain map: read them with terms()
    tag: int = 0  # the hub's: every obs, kill and control to this robot carries it (the outbox's)

    def terms(self) -> Terms:
        """The run's terms in ``config``, checked in full (swarm.environment.wire.terms);
        ProtocolError for terms a robot cannot take."""
        return Terms.decode(self.config)


@dataclass(frozen=True)
class Refuse(Message):
    """The environment refuses the robot process ``nonce`` (its id is taken, say); it leaves.

    Read whatever its wire version, so that a robot of another version learns why."""

    kind: ClassVar[str] = "refuse"
    ANY_VERSION: ClassVar[bool] = True
    SCHEMA: ClassVar = {"robot": ROBOT, "nonce": NONCE, "reason": Text(max_len=4 * MAX_TEXT)}
    robot: int
    nonce: int
    reason: str


@dataclass(frozen=True)
class Obs(Message):
    """What a robot perceives at ``tick``, and the feedback for its last counted choice.

    ``feedback_tick`` is -1 when there is none (first tick, or just joined). Else
    the feedback of the policy contract: ``feedback_task`` the task credited (-1
    none), ``feedback_reward`` the reward of eq. 10 (0/1), ``feedback_performed``
    the task performed (-1 none).
    """

    kind: ClassVar[str] = "obs"
    SCHEMA: ClassVar = {
        "tick": TICK,
        "robot": ROBOT,
        "loads": Numbers(0.0),
        "feedback_tick": Int(-1, MAX_TICK),
        "feedback_task": TASK,
        "feedback_reward": Int(0, 1),
        "feedback_performed": TASK,
        "tag": TAG,
    }
    tick: int
    robot: int
    loads: list[float]
    feedback_tick: int
    feedback_task: int
    feedback_reward: int
    feedback_performed: int
    tag: int = 0  # the hub's, as in the robot's welcome

    @staticmethod
    def pack(tick: int, robot: int, loads: list[float], feedback: tuple, tag: int) -> bytes:
        """``Obs(tick, robot, loads, *feedback, tag).encode()``, without making the message:
        the hub's per-robot send (tests/unit/test_protocol.py holds the bytes equal)."""
        fb_tick, fb_task, fb_reward, fb_performed = feedback
        body = {"tick": tick, "robot": robot, "loads": loads, "feedback_tick": fb_tick}
        body |= {"feedback_task": fb_task, "feedback_reward": fb_reward}
        body |= {"feedback_performed": fb_performed, "tag": tag, "v": VERSION}
        return msgpack.packb(body, use_bin_type=True)


@dataclass(frozen=True)
class Kill(Message):
    """Injected crash: the robot dies at once, as a real crash would (SIGKILL on itself, or,
    when it is to come back ``restart_after`` ticks later, an exit its launcher restarts)."""

    kind: ClassVar[str] = "kill"
    SCHEMA: ClassVar = {
        "robot": ROBOT,
        "tick": TICK,
        "restart_after": Int(0, MAX_TICK),
        "tag": TAG,
    }
    robot: int
    tick: int
    restart_after: int = 0  # 0: it stays dead
    tag: int = 0  # the hub's, as in the robot's welcome


@dataclass(frozen=True)
class Control(Message):
    """To one robot: ``stop`` ends its run (``abort``: one that never started); ``rejoin``:
    say hello again (a cut link); ``reset``: another run follows (swarm.environment.hub.standing)."""

    kind: ClassVar[str] = "control"
    SCHEMA: ClassVar = {"robot": ROBOT, "command": Text(COMMANDS), "reason": Text(), "tag": TAG}
    robot: int
    command: str
    reason: str
    tag: int = 0  # the hub's, as in the robot's welcome


# --- key expressions (swarm.environment.wire.keys) -----------------------------------------------------


def version_key(run: str) -> str:
    """The environment's second token, ``swarm/<run>/version/v<wire>/<swarm version>``: what
    it speaks, for ``swarm doctor`` to read without asking anything of the run."""
    return f"{PREFIX}/{run}/version/v{VERSION}/{_key_safe(software_version())}"


def parse_version_key(key: str) -> tuple[str, int, str] | None:
    """(run, wire version, swarm version) of a version token's key, or None."""
    parts = key.split("/")
    if (
        len(parts) != 5
        or parts[0] != PREFIX
        or parts[2] != "version"
        or not _RUN_ID.match(parts[1])
    ):
        return None
    if not (parts[3][:1] == "v" and parts[3][1:].isdigit() and len(parts[3]) <= 8):
        return None
    return parts[1], int(parts[3][1:]), parts[4][:64]


def _key_safe(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._+-]", "_", text) or "unknown"


DISTRIBUTION = "swarm-task-selection"  # pyproject's name ("swarm" on PyPI is another project)


@functools.cache
def software_version() -> str:
    """The installed swarm package's version (robots and environment must agree); looked
    up once a process (a forked robot inherits it: swarm.orchestrator.emulate.preload)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(DISTRIBUTION)
    except PackageNotFoundError:
        return "0+unknown"


def peek_hello(payload: bytes) -> dict | None:
    """What a hello of another wire version says about its sender, read leniently:
    ``robot``, ``nonce``, ``v`` and ``version`` if they have the expected types, else None.
    Only to tell that sender why it is refused; nothing else is believed."""
    if not isinstance(payload, bytes | bytearray) or len(payload) > MAX_PAYLOAD:
        return None
    try:
        body = msgpack.unpackb(payload, raw=False, strict_map_key=True, **_UNPACK_LIMITS)
    except Exception:  # noqa: BLE001 - msgpack raises several unrelated types
        return None
    if not isinstance(body, dict):
        return None
    want = {"robot": int, "nonce": int, "v": int, "version": str}
    if not all(type(body.get(k)) is t for k, t in want.items()):
        return None
    if not (0 <= body["robot"] < MAX_ROBOTS and 0 <= body["nonce"] < 2**63):
        return None
    return {k: body[k] if t is int else body[k][:64] for k, t in want.items()}


_FAST_DECODE = {Obs: partial(fastwire.obs, Obs, VERSION, MAX_ROBOTS, MAX_TICK)}  # inline checks
_FAST_DECODE[Choice] = partial(fastwire.choice, Choice, VERSION, MAX_ROBOTS, MAX_TICK, MAX_DELAY_MS)
BY_KIND = {cls.kind: cls for cls in (Hello, Choice, Report, Welcome, Refuse, Obs, Kill, Control)}
FROM_ROBOTS = {cls.kind: cls for cls in (Hello, Choice, Report)}
TO_ROBOTS = {cls.kind: cls for cls in (Welcome, Refuse, Obs, Kill, Control)}
TAGGED = (Obs, Kill, Control)  # a robot acts on these only with its welcome's tag


def decode_from_robot(
    key: str, payload: bytes, limits: Limits | None = None
) -> tuple[int, str, Message]:
    """A sample the environment received: (robot id of its key, kind, message).

    ProtocolError for a key that is no robot's, a kind robots do not send, a
    payload that is not a valid message of that kind, or a message whose
    ``robot`` is not the id in its key.
    """
    robot, kind = parse_robot_key(key)
    cls = FROM_ROBOTS.get(kind)
    if cls is None:
        raise ProtocolError(f"unknown message kind {kind!r:.40}", "unknown_kind")
    msg = cls.decode(payload, limits)
    if msg.robot != robot:
        raise ProtocolError(f"robot id {msg.robot} does not match its key ({robot})", "id_mismatch")
    return robot, kind, msg
