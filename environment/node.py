"""The environment process: the hub of the star, owner of the true loads, and the run's recorder.

It opens Zenoh in router mode (robots connect to it as clients), tracks who is
alive with liveliness tokens, and each tick sends every live robot its own
noisy counts with the feedback for its last counted choice, collects choices,
applies the work through the pure core (``environment.world``), publishes the
tick's ground truth and writes everything to the MCAP log.

Nothing here decides for a robot; nothing here imports the robot package.
"""

from __future__ import annotations

import collections
import json
import signal
import time

import numpy as np
import zenoh

from environment import bus, feedback, records, streams, world
from environment import protocol as wire
from environment.alarm import Alarm
from environment.emulation import Emulation, crash_victims
from environment.journal import Journal
from environment.membership import Membership
from environment.recorder import Recorder
from environment.streams import Purpose
from environment.tally import DROPPED, IN_TIME, LATE, Counters, Tally
from environment.world import WorldParams

STATUS_EVERY_S = 0.125  # watchers draw from the status alone, not every /world


class EnvironmentNode:
    def __init__(self, session, run_id: str, config: dict, emu: Emulation, recorder: Recorder):
        self.session, self.run_id, self.config, self.emu = session, run_id, config, emu
        self.world = WorldParams(**config["world"])
        self.algorithm = config["algorithm"]
        self.seed = int(config["seed"])
        self.expected = int(config["robots"])
        rows = config.get("work_rates")
        self.rate_rows = None if rows is None else np.asarray(rows, dtype=np.int64)
        self.n_tasks = self.world.n_tasks
        self.loads = np.asarray(self.world.loads, dtype=np.int64)
        self.arrival_key = streams.stream_key(
            self.seed, 0, Purpose.ARRIVAL, task=np.arange(self.n_tasks)
        )
        self._noise_keys = np.empty((0, self.n_tasks), dtype=np.uint64)
        self.membership = Membership()
        self.feedback: dict[int, tuple[int, int, int]] = {}  # id -> (tick, task, reward)
        self.sent = feedback.SentObservations()
        self.counters = Counters()
        self.tick = -1
        self.tally: Tally | None = None
        self.events: list = []  # choices accepted while the tick is open
        self.liveliness: collections.deque = collections.deque()
        self.inbox = bus.declare_fifo_subscriber(session, f"{wire.PREFIX}/{run_id}/robot/**")
        self.wake_key = f"{wire.PREFIX}/{run_id}/robot/env/wake"
        self.alarm = Alarm(session, self.wake_key)
        self.journal = Journal(session, run_id, recorder, self.algorithm, self.n_tasks)
        self.robots_on = [0] * self.n_tasks
        self.token = session.liveliness().declare_token(wire.alive_key(run_id, "env"))
        self.alive_sub = session.liveliness().declare_subscriber(
            f"{wire.PREFIX}/{run_id}/alive/*", self._on_liveliness, history=True
        )
        self.pub_world = bus.declare_reliable_publisher(session, wire.topic_key(run_id, "world"))
        self.pub_status = bus.declare_reliable_publisher(session, wire.topic_key(run_id, "status"))
        self.obs_pubs: dict[int, zenoh.Publisher] = {}
        self._status_at = 0.0

    # --- helpers ------------------------------------------------------------------------------

    def _now(self) -> int:
        return time.time_ns()

    def _fault(self, kind: str, robot: int | None = None, **detail) -> None:
        self.journal.fault(self.tick, kind, robot, **detail)

    def _send(self, robot: int, kind: str, msg: wire.Message) -> None:
        self.session.put(
            wire.to_robot_key(self.run_id, robot, kind),
            msg.encode(),
            congestion_control=zenoh.CongestionControl.BLOCK,
        )

    def noise_keys(self, ids: np.ndarray) -> np.ndarray:
        needed = int(ids.max(initial=-1)) + 1
        if needed > len(self._noise_keys):
            size = max(needed, 2 * len(self._noise_keys), 64)
            self._noise_keys = streams.stream_key(
                self.seed,
                0,
                Purpose.NOISE,
                robot=np.arange(size)[:, None],
                task=np.arange(self.n_tasks),
            )
        return self._noise_keys[ids]

    def status(self, phase: str, force: bool = False, **extra) -> None:
        now = time.monotonic()
        if not force and now - self._status_at < STATUS_EVERY_S:
            return
        self._status_at = now
        body = {
            "phase": phase,
            "run_id": self.run_id,
            "algorithm": self.algorithm,
            "tick": self.tick,
            "alive": len(self.membership),
            "expected": self.expected,
            "loads": self.loads.tolist(),
            "robots_on": self.robots_on,
            **self.counters.totals(),
            **extra,
        }
        self.pub_status.put(json.dumps(body))

    def _on_liveliness(self, sample) -> None:  # a Zenoh callback: queue it and wake the loop
        self.liveliness.append(sample)
        self.alarm.poke()

    # --- membership ---------------------------------------------------------------------------

    def _poll_liveliness(self) -> None:
        while self.liveliness:
            sample = self.liveliness.popleft()
            try:
                robot, _ = wire.parse_robot_key(str(sample.key_expr))
            except wire.ProtocolError:
                continue  # the environment's own token, or a stranger's
            if sample.kind == zenoh.SampleKind.DELETE and robot in self.membership:
                self._remove(robot)
                self.counters.count("leaves", robot)
                self._fault("leave", robot, reason="liveliness token gone")

    def _remove(self, robot: int) -> None:
        self.membership.remove(robot)
        self.feedback.pop(robot, None)
        if self.tally is not None:
            self.tally.forget(robot)

    def _hello(self, robot: int, msg: wire.Hello) -> None:
        if robot in self.membership.killed:
            return
        info = {"pid": msg.pid, "host": msg.host, "version": msg.version}
        if self.membership.admit(robot, {**info, "joined_tick": self.tick + 1}):
            self.counters.count("joins", robot)
            self._fault("join", robot, pid=msg.pid, host=msg.host, version=msg.version)
        self._send(robot, "welcome", wire.Welcome(robot, self.tick, self._robot_config()))

    def _robot_config(self) -> dict:
        return {**self.config, "faults": self.emu.faults()}

    # --- inbox --------------------------------------------------------------------------------

    def _reject(self, robot: int | None, key: str, reason: str) -> None:
        self.counters.count("rejected", robot)
        self._fault("rejected", robot, key=key, reason=reason)

    def _handle(self, sample) -> None:
        key = str(sample.key_expr)
        if key == self.wake_key:
            return
        try:
            robot, kind, msg = wire.decode_from_robot(key, sample.payload.to_bytes())
        except wire.ProtocolError as err:
            self._reject(None, key, str(err))
            return
        if msg.robot != robot:
            self._reject(robot, key, f"robot id {msg.robot} does not match its key ({robot})")
        elif kind == "hello":
            self._hello(robot, msg)
        elif kind == "choice":
            self._choice(robot, key, msg)
        else:
            self._report(robot, key, msg)

    def _choice(self, robot: int, key: str, msg: wire.Choice) -> None:
        reason = self.tally.check(robot, msg.tick, msg.task, self.membership)
        if reason is None and len(msg.state) != self.n_tasks:
            reason = f"state has {len(msg.state)} values, expected {self.n_tasks}"
        if reason is not None:
            self._reject(robot, key, reason)
            return
        status = self.tally.offer(robot, msg.tick, msg.task)
        self.events.append((robot, msg, status))
        for direction, ms in (("obs", msg.obs_delay_ms), ("choice", msg.choice_delay_ms)):
            if ms > 0:
                self.counters.count("delayed", robot)
                self._fault("delay", robot, message=direction, decided_tick=msg.tick, delay_ms=ms)

    def _report(self, robot: int, key: str, msg: wire.Report) -> None:
        what = msg.detail.get("message")
        if msg.fault != "loss" or what not in ("obs", "choice"):
            self._reject(robot, key, f"unknown report {msg.fault!r}/{what!r}")
            return
        self.counters.count("lost_obs" if what == "obs" else "lost_choices", robot)
        self._fault(
            "loss",
            robot,
            message=what,
            decided_tick=msg.tick,
            **{k: v for k, v in msg.detail.items() if k != "message"},
        )
        if what == "choice":
            task = msg.detail.get("task", -1)
            self._log_decision(
                robot, msg.tick, task, msg.detail.get("state"), in_time=False, lost=True
            )

    def _log_decision(self, robot, tick, task, state, *, in_time, **extra) -> None:
        sent = self.sent.get(tick, robot)
        flags = {"in_time": in_time, "counted_tick": self.tick, **extra}
        self.journal.decision(robot, tick, task, state, sent, **flags)

    # --- the tick -----------------------------------------------------------------------------

    def wait_for_robots(self) -> None:
        deadline = time.monotonic() + self.emu.join_timeout_s
        self.tally = Tally(-1, True, self.n_tasks)
        while len(self.membership) < self.expected:
            if time.monotonic() > deadline:
                raise TimeoutError(
                    f"only {len(self.membership)} of {self.expected} robots joined within "
                    f"{self.emu.join_timeout_s:g} s: check that the robots can reach this "
                    f"environment (--connect), or lower --robots"
                )
            for sample in self.inbox.take_queued([]):  # polled: see environment.alarm
                self._handle(sample)
            self._poll_liveliness()
            self.journal.flush()
            self.status("waiting")
            time.sleep(0.01)
        self.status("running", force=True)

    def step(self) -> bool:
        """One tick of docs/model.md; returns True when the run is cleared."""
        self.tick += 1
        tick = self.tick
        self.tally = Tally(tick, self.emu.lockstep, self.n_tasks)
        self.events = []
        for sample in self.inbox.take_queued([]):  # hellos and stragglers since the last tick
            self._handle(sample)
        self._poll_liveliness()
        self._inject_crashes(tick)
        arrived = world.arrivals(self.world, self.arrival_key, tick)
        self.loads = self.loads + arrived
        ids = self.membership.ids()
        stimulus = world.observe(self.loads, self.world.noise, self.noise_keys(ids), tick)
        self.sent.open(tick)
        deadline = (
            time.monotonic()
            + (self.emu.timeout_ms if self.emu.lockstep else self.emu.tick_ms) / 1000
        )
        self.tally.expected = set(ids.tolist())
        for i, robot in enumerate(ids.tolist()):
            fb = self.feedback.get(robot, feedback.NONE)
            row = stimulus[i].tolist()
            self.sent.put(tick, robot, row, fb)
            pub = self.obs_pubs.get(robot)
            if pub is None:
                pub = self.obs_pubs[robot] = bus.declare_reliable_publisher(
                    self.session, wire.to_robot_key(self.run_id, robot, "obs")
                )
            pub.put(wire.Obs(tick, robot, row, *fb).encode())
            self.counters.obs_sent += 1
        self.journal.flush()  # last tick's log, while the robots decide
        self._collect(deadline)
        return self._close(tick, arrived)

    def _collect(self, deadline: float) -> None:
        """Take choices until the deadline (async) or until every live robot answered (lockstep)."""
        self.alarm.set(deadline)
        while True:
            self._poll_liveliness()
            if time.monotonic() >= deadline or (self.emu.lockstep and self.tally.complete):
                return
            for sample in bus.drain(self.inbox, None):  # woken by a message or by the alarm
                self._handle(sample)

    def _close(self, tick: int, arrived: np.ndarray) -> bool:
        ids = self.membership.ids()
        counted = self.tally.counted
        choice = np.array(
            [counted[r].task if r in counted else -1 for r in ids.tolist()], dtype=np.int64
        )
        rates = None if self.rate_rows is None else self.rate_rows[ids % len(self.rate_rows)]
        work = world.apply_work(self.loads, choice, rates)
        self.feedback = feedback.after_work(
            self.algorithm, tick, ids, choice, counted, self.sent, work, self.n_tasks
        )
        self.loads = work.loads
        for robot, msg, status in self.events:
            final = counted.get(robot)
            if status != DROPPED and (final is None or final.decided_tick != msg.tick):
                status = DROPPED  # superseded by a fresher choice, or the robot left
            name = {IN_TIME: "choices_in_time", LATE: "choices_late", DROPPED: "choices_dropped"}[
                status
            ]
            self.counters.count(name, robot)
            self._log_decision(
                robot,
                msg.tick,
                msg.task,
                msg.state,
                in_time=status == IN_TIME,
                late=status == LATE,
                dropped=status == DROPPED,
            )
        busy = int((choice >= 0).sum())
        body = records.world(
            tick,
            self.loads,
            arrived,
            work.done,
            work.robots_on,
            len(ids),
            wasted=int(work.wasted),
            idle=len(ids) - busy,
            silent=int(len(ids) - sum(r in counted for r in ids.tolist())),
        )
        self.journal.record(records.WORLD, body)
        self.robots_on = body["robots_on"]
        self.pub_world.put(json.dumps(body))
        self.status("running")
        return bool(world.is_cleared(self.world, self.loads, tick))

    def _inject_crashes(self, tick: int) -> None:
        for crash in self.emu.crashes:
            if crash.tick != tick:
                continue
            for robot in crash_victims(self.seed, tick, crash.count, list(self.membership.members)):
                self._send(robot, "kill", wire.Kill(robot, tick))
                self.membership.kill(robot)
                self._remove(robot)
                self.counters.count("crashes", robot)
                self._fault("crash", robot, injected=True)

    def run(self) -> dict:
        """Wait for the robots, tick until cleared, ``max_ticks`` or an interrupt; the summary."""
        started = time.perf_counter()
        first_tick_ns = None
        cleared = interrupted = False
        try:
            self.wait_for_robots()
            started, first_tick_ns = time.perf_counter(), self._now()
            while self.tick + 1 < self.world.max_ticks and not cleared:
                cleared = self.step()
        except KeyboardInterrupt:
            interrupted = True  # Ctrl-C or SIGTERM: end the run here, keep the log whole
        finally:
            signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second one must not cut this short
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
            wall = time.perf_counter() - started
            summary = self.summary(cleared, wall, first_tick_ns)
            summary["interrupted"] = interrupted
            self.journal.write_now("/summary", summary)
            self.journal.recorder.add_metadata("robots", self.membership.joined)
            self.stop_robots()
            # with the config, so a watcher from anywhere can put the oracle beside the makespan
            log = self.journal.recorder.path
            self.status("done", force=True, summary=summary, config=self.config, log=log)
        return summary

    def summary(self, cleared: bool, wall_s: float, first_tick_ns: int) -> dict:
        ticks = self.tick + 1
        return {
            "run_id": self.run_id,
            "cleared": cleared,
            "makespan": ticks if cleared else None,
            "ticks": ticks,
            "wall_s": wall_s,
            "ticks_per_s": ticks / wall_s if wall_s > 0 else None,
            "first_tick_ns": first_tick_ns,
            "alive": len(self.membership),
            "loads": self.loads.tolist(),
            **self.counters.totals(),
            "per_robot": {str(k): dict(v) for k, v in sorted(self.counters.per_robot.items())},
        }

    def stop_robots(self) -> None:
        stop = wire.Control("stop", "run finished")
        for robot in sorted(set(self.membership.members) | set(self.obs_pubs)):
            self._send(robot, "control", stop)

    def close(self) -> None:
        bus.close_all(
            (
                self.alarm,
                self.inbox,
                self.alive_sub,
                self.token,
                self.pub_world,
                self.journal,
                self.pub_status,
                *self.obs_pubs.values(),
            )
        )
