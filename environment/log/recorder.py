"""The MCAP writer for run logs: one file per run, JSON messages under JSON Schemas.

Holds `Recorder` and the log contract's schemas (topics, schema names, fields), so
Foxglove opens a run log as it is. Imports no Zenoh, and does no model logic: callers
hand it plain dicts (numpy scalars and arrays are converted through their ``tolist()``),
or the hub's compact decisions (made into records by swarm.environment.log.records.expand),
with the times they want recorded. The hub's recorder runs in a process of its own
(swarm.environment.log.offload).

Crash safety: a daemon thread finishes the open chunk and flushes it to the OS at
least every ``flush_s`` seconds, so a SIGKILLed run loses at most that much; the
torn file is read and rewritten by `swarm.orchestrator.analysis.logread`. No fsync: surviving a
killed process needs only the page cache, not the disk.
"""

from __future__ import annotations

import json
import os
import re
import threading
import weakref
from typing import Any

import orjson
from mcap.writer import CompressionType, Writer

from swarm.environment.log.digest import SUMMARY, LogDigest
from swarm.environment.log.mcap_append import MessageAppender
from swarm.environment.log.records import expand

_INT, _NUM, _BOOL = {"type": "integer"}, {"type": "number"}, {"type": "boolean"}
_INTS, _NUMS = {"type": "array", "items": _INT}, {"type": "array", "items": _NUM}


def _object(name: str, description: str, properties: dict, required: str, **extra: Any) -> dict:
    # Foxglove's JSON Schema reader needs "type": "object" with "properties", and one
    # plain "type" per field (no ["integer", "null"]): a nullable field is declared by
    # its non-null type, and a field of two types (Fault's detail) is left undeclared.
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": name,
        "description": description,
        "type": "object",
        "properties": properties,
        "required": required.split(),
        "additionalProperties": True,
        **extra,
    }


SCHEMAS: dict[str, dict] = {
    "swarm.World": _object(
        "swarm.World",
        "The true world after a tick: loads after its work, arrivals and work done in it, "
        "choices counted per task (robots_on), robots alive; optional wasted and idle.",
        {"tick": _INT, "loads": _INTS, "arrivals": _INTS, "work": _NUMS, "robots_on": _INTS}
        | {"alive": _INT, "wasted": _INT, "idle": _INT},
        "tick loads arrivals work robots_on alive",
    ),
    "swarm.Choice": _object(
        "swarm.Choice",
        "A robot's task for a tick (-1 idle), whether it arrived in time; optional late and "
        "received_tick.",
        {"tick": _INT, "task": _INT, "in_time": _BOOL, "late": _BOOL, "received_tick": _INT},
        "tick task in_time",
    ),
    "swarm.State": _object(
        "swarm.State",
        "A robot's policy state, one value per task, under the policy's name for it: thresholds "
        "(response threshold), probabilities (learning automata), commitment (ant), or another "
        "(docs/policies.md).",
        {"tick": _INT, "thresholds": _NUMS, "probabilities": _NUMS, "commitment": _NUMS},
        "tick",
    ),
    "swarm.Obs": _object(
        "swarm.Obs",
        "What a robot observed: noisy loads, and the feedback on an earlier choice: performed "
        "(a task, -1 none), credited (a task, -1 none) and reward (1, 0); optional "
        "feedback_tick. Logs written before the policy contract have only reward or performed.",
        {"tick": _INT, "loads": _NUMS, "reward": _INT, "performed": _INT, "credited": _INT}
        | {"feedback_tick": _INT},
        "tick loads",
        anyOf=[{"required": ["reward"]}, {"required": ["performed"]}],
    ),
    "swarm.Status": _object(
        "swarm.Status",
        "A run's progress, about 8 a second (live only, not in the log): phase (waiting, "
        "running, done), the last tick, robots alive and expected, loads and robots per task, "
        "message counters; done carries the summary.",
        {"phase": {"type": "string"}, "run_id": {"type": "string"}, "tick": _INT}
        | {"alive": _INT, "expected": _INT, "loads": _INTS, "robots_on": _INTS}
        | {k: _INT for k in ("obs_sent", "choices_in_time", "choices_late", "choices_dropped")}
        | {k: _INT for k in ("lost_obs", "lost_choices", "delayed", "rejected", "crashes")}
        | {"joins": _INT, "leaves": _INT},
        "phase tick alive expected loads",
    ),
    "swarm.Fault": _object(
        "swarm.Fault",
        "A fault or membership event: kind (loss, delay, crash, join, leave, rejected, ...), "
        "robot (null for none), and detail, an object or a string.",
        {"tick": _INT, "kind": {"type": "string"}, "robot": _INT},
        "tick kind robot",
    ),
}
ANY_SCHEMA = "swarm.Any"
_ROBOT_TOPIC = re.compile(r"/robot/[^/]+/(choice|state|obs)")
_ROBOT_SCHEMAS = {"choice": "swarm.Choice", "state": "swarm.State", "obs": "swarm.Obs"}


def schema_name_for(topic: str) -> str:
    """The contract's schema name for a topic, `swarm.Any` for a topic outside it."""
    if topic == "/world":
        return "swarm.World"
    if topic == "/fault":
        return "swarm.Fault"
    if topic == "/status":
        return "swarm.Status"
    match = _ROBOT_TOPIC.fullmatch(topic)
    return _ROBOT_SCHEMAS[match.group(1)] if match else ANY_SCHEMA


def schema_body(name: str) -> bytes:
    """The JSON Schema of ``name`` as the log stores it (a live Foxglove channel sends the same)."""
    schema = SCHEMAS.get(name) or _object(name, "Any JSON object.", {}, "")
    return json.dumps(schema, separators=(",", ":")).encode()


def _to_json(value: Any) -> Any:
    # numpy scalars and arrays (and array.array) all have tolist(); duck typing keeps
    # numpy out of this module's imports.
    tolist = getattr(value, "tolist", None)
    if tolist is None:
        raise TypeError(f"cannot log a {type(value).__name__} as JSON: {value!r}")
    return tolist()


_encode_wide = json.JSONEncoder(
    separators=(",", ":"), default=_to_json, check_circular=False
).encode


def _encode(message: dict) -> bytes:
    # orjson: about 10x the standard encoder on the emulator's small records (0.4 vs 3.7 us),
    # which matters at ~90 records per tick; numpy arrays and scalars natively. Non-finite
    # floats become null (strict JSON). Integers past 64 bits go through the standard encoder.
    try:
        return orjson.dumps(message, default=_to_json, option=orjson.OPT_SERIALIZE_NUMPY)
    except orjson.JSONEncodeError as err:
        if "Integer exceeds 64-bit range" not in str(err):
            raise TypeError(str(err)) from None
        return _encode_wide(message).encode()


def _flush_every(period_s: float, writer: Writer, lock: threading.Lock, stop: threading.Event):
    # Holds no reference to the Recorder, so a forgotten one can still be collected.
    while not stop.wait(period_s):
        with lock:
            writer.flush()


def _finish(writer: Writer, lock: threading.Lock, stop: threading.Event, flusher, stream):
    stop.set()
    flusher.join()
    with lock:
        writer.finish()
    stream.close()


class Recorder:
    """Writes one run log, registering a channel per topic on first sight; thread-safe.

    `close()` (or leaving the `with` block, or garbage collection, or normal interpreter
    exit) writes the summary and footer.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        metadata: dict | None = None,
        flush_s: float = 0.5,
        chunk_size: int = 256 * 1024,
    ):
        if not flush_s > 0:
            raise ValueError(f"'flush_s' must be > 0: {flush_s!r}")
        if chunk_size < 1:
            raise ValueError(f"'chunk_size' must be >= 1: {chunk_size!r}")
        self.path = os.fspath(path)
        run = {str(k): _as_text(v) for k, v in (metadata or {}).items()}  # fails before open
        self._channel_ids: dict[str, int] = {}
        self._channel_schemas: dict[str, str] = {}
        self._schema_ids: dict[str, int] = {}
        self._count = 0
        self._digest = LogDigest()
        self._closed = False
        self._lock = threading.Lock()
        stream = open(self.path, "wb")  # noqa: SIM115 (closed by the finalizer)
        # data CRCs: the data end record then carries a CRC of every byte before it (message
        # indexes and chunk headers too, which neither chunk CRCs nor the digest cover)
        self._writer = Writer(
            stream, chunk_size=chunk_size, compression=CompressionType.ZSTD, enable_data_crcs=True
        )
        self._writer.start(profile="", library="swarm")
        if run:
            self._writer.add_metadata("run", run)
            self._digest.metadata("run", run)
        self._writer.flush()  # header and metadata reach the file before any message
        appender = MessageAppender(self._writer)
        self._add_message = appender.add if appender.usable else self._writer.add_message
        self._add_many = appender.add_many if appender.usable else self._add_each
        stop = threading.Event()
        args = (flush_s, self._writer, self._lock, stop)
        flusher = threading.Thread(target=_flush_every, args=args, daemon=True)
        flusher.start()
        self._finalizer = weakref.finalize(
            self, _finish, self._writer, self._lock, stop, flusher, stream
        )

    @property
    def messages_written(self) -> int:
        """Messages accepted so far."""
        return self._count

    def write(
        self,
        topic: str,
        message: dict,
        *,
        log_time_ns: int,
        publish_time_ns: int | None = None,
        schema: str | None = None,
    ) -> None:
        """Append `message` to `topic`; `publish_time_ns` defaults to `log_time_ns`.

        `schema` (a schema name) overrides the contract's choice for a new topic; a
        later write naming another schema for the topic raises ValueError. Without
        `schema`, a known topic keeps the schema it was registered with.
        """
        if self._closed:
            raise ValueError(f"recorder for {self.path} is closed; open a new Recorder")
        channel_id = self._channel_ids.get(topic)
        if channel_id is None or schema is not None:
            channel_id = self._channel(topic, schema)
        data = _encode(message)
        with self._lock:
            self._add_message(
                channel_id,
                log_time_ns,
                data,
                log_time_ns if publish_time_ns is None else publish_time_ns,
            )
            self._count += 1
            if topic != SUMMARY:
                self._digest.message(topic, log_time_ns, data)

    def write_many(self, records) -> None:
        """``write(topic, message, log_time_ns=t)`` for each ``(topic, message, t)`` in
        order, taking the lock once (the environment's journal writes a tick's worth). A
        queued decision is made into its records first (records.expand); a message given
        as bytes is taken as encoded already (swarm.environment.log.offload)."""
        if self._closed:
            raise ValueError(f"recorder for {self.path} is closed; open a new Recorder")
        channel_ids = self._channel_ids
        encoded: list[tuple[str, int, int, bytes]] = []
        for topic, message, log_time_ns in expand(records):
            channel_id = channel_ids.get(topic)
            if channel_id is None:  # its channel record goes after the messages before it
                self._add_encoded(encoded)
                encoded = []
                channel_id = self._channel(topic, None)
            data = message if type(message) is bytes else _encode(message)
            encoded.append((topic, channel_id, log_time_ns, data))
        self._add_encoded(encoded)

    def _add_encoded(self, encoded: list[tuple[str, int, int, bytes]]) -> None:
        with self._lock:
            self._add_many([(channel, t, data, t) for _, channel, t, data in encoded])
            self._count += len(encoded)
            self._digest.messages([(topic, t, d) for topic, _, t, d in encoded if topic != SUMMARY])

    def _add_each(self, records) -> None:
        for channel_id, log_time_ns, data, publish_time_ns in records:
            self._writer.add_message(channel_id, log_time_ns, data, publish_time_ns)

    def _channel(self, topic: str, schema: str | None) -> int:
        name = schema or schema_name_for(topic)
        with self._lock:
            registered = self._channel_schemas.get(topic)
            if registered is not None:
                if registered != name:
                    raise ValueError(
                        f"topic {topic!r} is registered with schema {registered!r}; refusing "
                        f"a write with schema {name!r} (one schema per topic: use another topic)"
                    )
                return self._channel_ids[topic]
            schema_id = self._schema_ids.get(name)
            if schema_id is None:
                schema_id = self._writer.register_schema(name, "jsonschema", schema_body(name))
                self._schema_ids[name] = schema_id
            channel_id = self._writer.register_channel(topic, "json", schema_id)
            self._channel_schemas[topic] = name
            self._channel_ids[topic] = channel_id
        return channel_id

    def add_metadata(self, name: str, data: dict) -> None:
        """Write a metadata record (values that are not strings are JSON-encoded)."""
        if self._closed:
            raise ValueError(f"recorder for {self.path} is closed; open a new Recorder")
        record = {str(k): _as_text(v) for k, v in data.items()}
        with self._lock:
            self._writer.add_metadata(name, record)
            self._digest.metadata(name, record)

    def digest(self) -> dict:
        """The digest of everything written so far (swarm.environment.log.digest), for the summary."""
        with self._lock:
            return self._digest.record()

    def flush(self) -> None:
        """Finish the open chunk and hand it to the OS now (the flusher does it anyway)."""
        if not self._closed:
            with self._lock:
                self._writer.flush()

    def close(self) -> None:
        """Write the summary and footer and close the file; idempotent."""
        self._closed = True
        self._finalizer()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def _as_text(value: Any) -> str:
    return value if isinstance(value, str) else json.dumps(value, default=_to_json)
