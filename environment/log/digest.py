"""A run log's digest: a running SHA-256 over its metadata and every message, in write order.

The recorder feeds it as it writes; a reader recomputes it from the file. The
``/summary`` record carries it (and, in a secure run, the environment's
signature of it), so a log that lost or changed a single message, or its run
configuration, no longer matches. Frames are length-prefixed, so no two logs
hash alike by moving bytes between fields. Standard library only.
"""

from __future__ import annotations

import hashlib
import struct

VERSION = b"swarm-log-digest-v1"
SUMMARY = "/summary"  # the record that carries the digest; never part of it


class LogDigest:
    def __init__(self) -> None:
        self._messages = hashlib.sha256()
        self._metadata: dict[str, dict[str, str]] = {}
        self._topic_frames: dict[str, bytes] = {}  # topic -> its length-prefixed bytes
        self.count = 0

    def metadata(self, name: str, values: dict[str, str]) -> None:
        self._metadata[name] = dict(values)

    def message(self, topic: str, log_time_ns: int, data: bytes) -> None:
        self.messages(((topic, log_time_ns, data),))

    def messages(self, records) -> None:
        """``message(topic, t, data)`` for each ``(topic, t, data)``: one hash update for the
        batch (a hash of the frames joined is the hash of them one by one)."""
        frames, heads, pack = [], self._topic_frames, _TIME_LENGTH.pack
        for topic, log_time_ns, data in records:
            head = heads.get(topic)
            if head is None:
                t = topic.encode()
                head = heads[topic] = struct.pack(">I", len(t)) + t
            frames += (head, pack(log_time_ns, len(data)), data)
        self._messages.update(b"".join(frames))
        self.count += len(records)

    def hexdigest(self) -> str:
        meta = hashlib.sha256()
        for name in sorted(self._metadata):
            meta.update(_text(name))
            for key, value in sorted(self._metadata[name].items()):
                meta.update(_text(key) + _text(value))
        final = hashlib.sha256(VERSION)
        final.update(meta.digest() + self._messages.digest() + struct.pack(">Q", self.count))
        return final.hexdigest()

    def record(self) -> dict:
        """What the summary carries: the digest, the messages and the metadata it covers."""
        return {
            "sha256": self.hexdigest(),
            "messages": self.count,
            "metadata": sorted(self._metadata),
        }


_TIME_LENGTH = struct.Struct(">QI")


def _text(value: str) -> bytes:
    data = str(value).encode()
    return struct.pack(">I", len(data)) + data
