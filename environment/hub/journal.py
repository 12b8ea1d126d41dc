"""The environment's journal: log records queued during a tick, written while robots decide.

Writing a record (JSON, MCAP) costs more than making it; the environment makes
them as things happen and writes them right after sending the next tick's
observations, off the path between the last choice and the next observation.
Faults are also published on ``swarm/<run>/fault`` for watchers.
"""

from __future__ import annotations

import json
import time

from swarm.environment.bus import session as bus
from swarm.environment.bus.owner import Owner
from swarm.environment.log import records
from swarm.environment.log.digest import SUMMARY
from swarm.environment.log.offload import OffloadedRecorder
from swarm.environment.log.recorder import Recorder
from swarm.environment.wire import protocol as wire

STATUS_EVERY_S = 0.125  # watchers draw from the status alone, not every /world


class Journal:
    def __init__(
        self,
        session,
        run_id: str,
        recorder: Recorder | OffloadedRecorder,
        state_name: str,
        n_tasks: int,
    ):
        self.recorder, self.state_name, self.n_tasks = recorder, state_name, n_tasks
        # to watchers: never blocks the hub on a watcher's dead link (the log is the record)
        self._owner = owner = Owner()
        self.pub_fault = owner.own(bus.declare_hub_publisher(session, wire.topic_key(run_id, "fault")))  # fmt: skip
        self.pub_status = owner.own(bus.declare_hub_publisher(session, wire.topic_key(run_id, "status")))  # fmt: skip
        self._status_at = 0.0
        self._queued: list[tuple[str, dict, int]] = []
        self._faults = False  # a fault record is queued

    def record(self, topic: str, body: dict) -> None:
        self._queued.append((topic, body, time.time_ns()))
        if topic == records.FAULT:
            self._faults = True  # flush publishes it to watchers too

    def fault(self, tick: int, kind: str, robot: int | None = None, detail: dict | None = None):
        self.record(records.FAULT, records.fault(tick, kind, robot, detail))

    def decision(self, robot: int, tick: int, task: int, state, sent, **flags) -> None:
        """A robot's decision for ``tick``: the observation it answered (``sent``, if still
        known), the state it decided with (if well formed) and its choice with ``flags``;
        queued compact, made into its three records by the log writer (records.expand)."""
        values = state if isinstance(state, list) and len(state) == self.n_tasks else None
        body = (robot, tick, task, values, sent, self.state_name, flags)
        self._queued.append((records.DECISION, body, time.time_ns()))

    def flush(self) -> None:
        if not self._queued:
            return
        self.recorder.write_many(self._queued)
        if self._faults:
            for topic, body, _ in self._queued:
                if topic == records.FAULT:
                    self.pub_fault.put(json.dumps(body))
            self._faults = False
        self._queued.clear()

    def seal(self, summary: dict, signer=None) -> None:
        """Write everything queued, then ``summary`` with the digest of the whole log before
        it, signed with ``signer``'s key (swarm.environment.security.pki) in a secure run."""
        self.flush()
        digest = self.recorder.digest()
        summary["digest"] = digest
        if signer is not None:
            from swarm.environment.security import pki

            summary["signature"] = pki.sign(bytes.fromhex(digest["sha256"]), signer)
        self.recorder.write(SUMMARY, summary, log_time_ns=time.time_ns())

    def status_due(self) -> bool:
        return time.monotonic() - self._status_at >= STATUS_EVERY_S

    def status(self, body: dict) -> None:
        """Publish the run's status for watchers (about 8 a second; see status_due)."""
        self._status_at = time.monotonic()
        self.pub_status.put(json.dumps(body))

    def close(self) -> None:
        self.flush()
        self._owner.close()
