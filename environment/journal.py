"""The environment's journal: log records queued during a tick, written while robots decide.

Writing a record (JSON, MCAP) costs more than making it; the environment makes
them as things happen and writes them right after sending the next tick's
observations, off the path between the last choice and the next observation.
Faults are also published on ``swarm/<run>/fault`` for watchers.
"""

from __future__ import annotations

import json
import time

from environment import bus, records
from environment import protocol as wire
from environment.recorder import Recorder


class Journal:
    def __init__(self, session, run_id: str, recorder: Recorder, state_name: str, n_tasks: int):
        self.recorder, self.state_name, self.n_tasks = recorder, state_name, n_tasks
        self.pub_fault = bus.declare_reliable_publisher(session, wire.topic_key(run_id, "fault"))
        self._queued: list[tuple[str, dict, int]] = []

    def record(self, topic: str, body: dict) -> None:
        self._queued.append((topic, body, time.time_ns()))

    def fault(self, tick: int, kind: str, robot: int | None = None, **detail) -> None:
        self.record(records.FAULT, records.fault(tick, kind, robot, **detail))

    def decision(self, robot: int, tick: int, task: int, state, sent, **flags) -> None:
        """A robot's decision for ``tick``: the observation it answered (``sent``, if still
        known), the state it decided with (if well formed) and its choice with ``flags``."""
        if sent is not None:
            row, (fb_tick, credited, reward, performed) = sent
            fb = {"performed": performed, "credited": credited, "reward": reward}
            obs = records.obs(tick, row, feedback_tick=fb_tick, **fb)
            self.record(records.robot_topic(robot, "obs"), obs)
        if isinstance(state, list) and len(state) == self.n_tasks:
            body = records.state(tick, self.state_name, state)
            self.record(records.robot_topic(robot, "state"), body)
        self.record(records.robot_topic(robot, "choice"), records.choice(tick, task, **flags))

    def flush(self) -> None:
        for topic, body, t_ns in self._queued:
            self.recorder.write(topic, body, log_time_ns=t_ns)
            if topic == records.FAULT:
                self.pub_fault.put(json.dumps(body))
        self._queued.clear()

    def write_now(self, topic: str, body: dict) -> None:
        self.flush()
        self.recorder.write(topic, body, log_time_ns=time.time_ns())

    def close(self) -> None:
        self.flush()
        self.pub_fault.undeclare()
