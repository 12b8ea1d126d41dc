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

from environment import bus, checkpoint, feedback, records, streams, world
from environment import protocol as wire
from environment.admission import Admission
from environment.alarm import Alarm
from environment.door import Door
from environment.emulation import Emulation, crash_victims
from environment.errors import JoinTimeout
from environment.journal import Journal
from environment.membership import Membership, id_ranges
from environment.recorder import Recorder
from environment.streams import Purpose
from environment.tally import DROPPED, IN_TIME, LATE, Counters, Tally
from environment.world import WorldParams

NOT_STARTED = "the run did not start (not every robot joined in time, or it was interrupted)"


class EnvironmentNode(Admission):
    def __init__(
        self,
        session,
        run_id: str,
        config: dict,
        emu: Emulation,
        recorder: Recorder,
        signer=None,
        resume: dict | None = None,
    ):
        self.session, self.run_id, self.config, self.emu = session, run_id, config, emu
        self.signer = signer  # a secure run: the environment's credentials sign the log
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
        tasks, robots = np.arange(self.n_tasks), np.arange(self.expected)[:, None]
        self.noise_keys = streams.stream_key(self.seed, 0, Purpose.NOISE, robot=robots, task=tasks)
        self.membership = Membership(self.expected, wire.software_version())
        self.feedback: dict[int, tuple[int, int, int]] = {}  # id -> (tick, task, reward)
        self.sent = feedback.SentObservations()
        self.counters = Counters()
        self.door = Door(self.membership, self.counters, self.n_tasks)
        self.tick = -1
        self.tally = Tally(-1, True, self.n_tasks)  # before the first tick: nothing counts
        self.events: list = []  # choices accepted while the tick is open
        self.liveliness: collections.deque = collections.deque()
        self.inbox = bus.declare_fifo_subscriber(session, f"{wire.PREFIX}/{run_id}/robot/**")
        self.wake_key = f"{wire.PREFIX}/{run_id}/robot/env/wake"
        self.alarm = Alarm(session, self.wake_key)
        self.journal = Journal(session, run_id, recorder, self.algorithm, self.n_tasks)
        self.robots_on = [0] * self.n_tasks
        self.token = session.liveliness().declare_token(wire.alive_key(run_id, "env"))
        self.version_token = session.liveliness().declare_token(wire.version_key(run_id))
        self.alive_sub = session.liveliness().declare_subscriber(
            f"{wire.PREFIX}/{run_id}/alive/*", self._on_liveliness, history=True
        )
        self.pub_world = bus.declare_hub_publisher(session, wire.topic_key(run_id, "world"))
        self.obs_pubs: dict[int, zenoh.Publisher] = {}
        self.acked: dict[
            int, tuple[int, list]
        ] = {}  # id -> (tick, state) of its last counted choice
        self.checkpoint_at = time.monotonic()
        self.waiting_for = list(range(self.expected))  # who must be in before the first tick
        self.resumed = resume is not None  # until the first tick: robots get their state back
        if resume is not None:
            self.waiting_for = checkpoint.restore(self, resume)

    # --- helpers ------------------------------------------------------------------------------

    def _fault(self, kind: str, robot: int | None = None, **detail) -> None:
        self.journal.fault(self.tick, kind, robot, detail)

    def _send(self, robot: int, kind: str, msg: wire.Message) -> None:
        self.session.put(
            wire.to_robot_key(self.run_id, robot, kind),
            msg.encode(),
            **bus.HUB_PUT,  # never blocks on one robot's dead link (docs/lan.md)
        )

    def status(self, phase: str, force: bool = False, **extra) -> None:
        if not (force or self.journal.status_due()):
            return
        body = {
            "phase": phase,
            "tick": self.tick,
            "alive": len(self.membership),
            "expected": self.expected,
            "loads": self.loads.tolist(),
            "robots_on": self.robots_on,
            **self.counters.totals(),
            **extra,
        }
        self.journal.status(body)

    def _on_liveliness(self, sample) -> None:  # a Zenoh callback: queue it and wake the loop
        self.liveliness.append(sample)
        self.alarm.poke()

    # --- inbox --------------------------------------------------------------------------------

    def _handle(self, sample) -> None:
        key = str(sample.key_expr)
        if key == self.wake_key:
            return
        admitted = self.door.admit(key, sample.payload.to_bytes(), self.tick, time.monotonic())
        if admitted is None:
            return
        robot, kind, msg = admitted
        if kind == "hello":
            self._hello(robot, msg)
        elif kind == "other_version":
            self._other_version(robot, msg)
        elif kind == "lost":
            self._invite(robot, "the environment lost this robot (a cut link?)")
        elif kind == "choice":
            self._choice(robot, msg)
        else:
            self._report(robot, msg)

    def _choice(self, robot: int, msg: wire.Choice) -> None:
        code, reason = self.tally.check(robot, msg.tick, msg.task, self.membership)
        if reason is not None:
            self.door.reject(robot, "choice", code, reason, self.tick, time.monotonic())
            return
        status = self.tally.offer(robot, msg.tick, msg.task)
        self.events.append((robot, msg, status))
        for direction, ms in (("obs", msg.obs_delay_ms), ("choice", msg.choice_delay_ms)):
            if ms > 0:
                self.counters.count("delayed", robot)
                self._fault("delay", robot, message=direction, decided_tick=msg.tick, delay_ms=ms)

    def _report(self, robot: int, msg: wire.Report) -> None:
        what = msg.detail.get("message")
        if what is None:
            reason = "a loss report must say which message was lost (detail.message)"
            self.door.reject(robot, "report", "missing_field", reason, self.tick, time.monotonic())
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
        self.tally = Tally(self.tick, True, self.n_tasks)  # nothing counts before the first tick
        while missing := [r for r in self.waiting_for if r not in self.membership]:
            if time.monotonic() > deadline and self.resumed and len(self.membership):
                self._not_back(missing)  # a resumed run goes on with the robots that came back
                break
            if time.monotonic() > deadline:
                missing = id_ranges(missing)
                raise JoinTimeout(
                    f"only {len(self.membership)} of {self.expected} robots joined within "
                    f"{self.emu.join_timeout_s:g} s; missing ids {missing}: start them "
                    f"('swarm robot --ids {missing}' with this --run-id) and check that they "
                    "can reach this environment (--connect; 'swarm doctor'), or lower --robots"
                )
            self._poll_liveliness()
            for sample in self.inbox.take_queued([]):  # polled: see environment.alarm
                self._handle(sample)
            self._flush_log()
            self.status("waiting")
            time.sleep(0.01)
        self.status("running", force=True)

    def step(self) -> bool:
        """One tick of docs/model.md; returns True when the run is cleared."""
        self.tick += 1
        self.resumed = False
        tick = self.tick
        self.tally = Tally(tick, self.emu.lockstep, self.n_tasks)
        self.events = []
        self._poll_liveliness()
        for sample in self.inbox.take_queued([]):  # hellos and stragglers since the last tick
            self._handle(sample)
        self._inject_crashes(tick)
        arrived = world.arrivals(self.world, self.arrival_key, tick)
        self.loads = self.loads + arrived
        ids = self.membership.ids()
        stimulus = world.observe(self.loads, self.world.noise, self.noise_keys[ids], tick)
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
                pub = self.obs_pubs[robot] = bus.declare_hub_publisher(
                    self.session, wire.to_robot_key(self.run_id, robot, "obs")
                )
            pub.put(wire.Obs(tick, robot, row, *fb).encode())
            self.counters.obs_sent += 1
        self._flush_log()  # last tick's log, while the robots decide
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
            if status != DROPPED:
                self.acked[robot] = (msg.tick, msg.state)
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
        if time.monotonic() - self.checkpoint_at >= checkpoint.EVERY_S:
            self.checkpoint_at = time.monotonic()
            self.journal.record(checkpoint.TOPIC, checkpoint.snapshot(self))
            bus.unlinger_sockets()  # watchers' links too (docs/lan.md)
        self.status("running")
        return bool(world.is_cleared(self.world, self.loads, tick))

    def _flush_log(self, final: bool = False) -> None:
        """Write the queued records, and the rejections of every window that has closed."""
        now = time.monotonic()
        closed = self.door.rejections.drain(now) if final else self.door.rejections.due(now)
        for tick, sender, detail in closed:
            self.journal.fault(tick, "rejected", sender, detail)
        self.journal.flush()

    def _inject_crashes(self, tick: int) -> None:
        for crash in self.emu.crashes:
            if crash.tick != tick:
                continue
            for robot in crash_victims(self.seed, tick, crash.count, list(self.membership.members)):
                self._send(robot, "kill", wire.Kill(robot, tick))
                self.membership.kill(robot, tick)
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
            started, first_tick_ns = time.perf_counter(), time.time_ns()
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
            self._flush_log(final=True)
            self.journal.recorder.add_metadata("robots", self.membership.record())
            self.journal.seal(summary, self.signer)
            self.stop_robots(started=first_tick_ns is not None)
            self.status("done", force=True, summary=summary)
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

    def stop_robots(self, started: bool = True) -> None:
        """``stop`` (a normal end) the robots, or ``abort`` them if the run never started."""
        command, reason = ("stop", "run finished") if started else ("abort", NOT_STARTED)
        for robot in sorted(set(self.membership.members) | set(self.obs_pubs)):
            self._send(robot, "control", wire.Control(robot, command, reason))

    def close(self) -> None:
        bus.close_all(
            (
                self.alarm,
                self.inbox,
                self.alive_sub,
                self.token,
                self.version_token,
                self.pub_world,
                self.journal,
                *self.obs_pubs.values(),
            )
        )
