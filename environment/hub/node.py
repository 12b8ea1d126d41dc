"""The environment process: the hub of the star, owner of the true loads, and the run's recorder.

It opens Zenoh in router mode (robots connect to it as clients), tracks who is
alive with liveliness tokens, and each tick sends every live robot its own
noisy counts with the feedback for its last counted choice, collects choices,
applies the work through the pure core (``swarm.environment.model.world``), publishes the
tick's ground truth and writes everything to the MCAP log.

Nothing here decides for a robot; nothing here imports the robot package.
"""

from __future__ import annotations

import json
import signal
import time

import numpy as np

from swarm.environment.bus import session as bus
from swarm.environment.errors import JoinTimeout
from swarm.environment.hub import checkpoint
from swarm.environment.hub.admission import Admission
from swarm.environment.hub.counters import Counters
from swarm.environment.hub.emulation import Emulation
from swarm.environment.hub.entities import HubEntities
from swarm.environment.hub.fault_duties import FaultDuties
from swarm.environment.hub.intake import Intake
from swarm.environment.hub.journal import Journal
from swarm.environment.hub.membership import Membership
from swarm.environment.log import records
from swarm.environment.log.recorder import Recorder
from swarm.environment.model import feedback, streams, world
from swarm.environment.model.commitments import Commitments
from swarm.environment.model.faults import FaultModel
from swarm.environment.model.ids import format_ids
from swarm.environment.model.injection import Injection
from swarm.environment.model.streams import Purpose
from swarm.environment.model.timing import Timing
from swarm.environment.model.world import WorldParams
from swarm.environment.wire import protocol as wire

TOKEN_GRACE_S = 1.0  # how long a hello may wait for its robot's liveliness token
NOT_STARTED = "the run did not start (not every robot joined in time, or it was interrupted)"


class EnvironmentNode(Admission, FaultDuties):
    def __init__(
        self,
        session,
        run_id: str,
        config: dict,
        emu: Emulation,
        recorder: Recorder,
        signer=None,
        resume: dict | None = None,
        entities: HubEntities | None = None,
    ):
        self.session, self.run_id, self.config, self.emu = session, run_id, config, emu
        self.signer = signer  # a secure run: the environment's credentials sign the log
        self.world = WorldParams(**config["world"])
        self.state_name = records.state_field(config)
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
        # the session's entities: this run's own, or a standing swarm's (swarm.environment.hub.entities)
        self.owns_entities = entities is None
        self.entities = entities = HubEntities(session, run_id) if entities is None else entities
        self.membership.tokens = entities.alive  # tokens seen alive before this run count too
        self.feedback: dict[int, feedback.Feedback] = {}  # id -> (tick, credited, reward, perf.)
        self.timing = Timing.from_dict(config.get("timing") or {})
        self.sent = feedback.SentObservations(depth=self.timing.obs_lag + feedback.DEPTH)
        self.counters = Counters()
        self.intake = Intake(self.membership, self.counters, self.n_tasks)
        model = FaultModel.from_dict(config.get("faults") or {})
        self.injection = Injection(model, self.seed, self.expected, emu.duplicate)
        self.crashed: dict[int, list[int]] = {}  # crash index -> its victims, until they return
        self.lost_choices: set[tuple[int, int]] = set()  # (robot, tick) logged lost
        self.decided: dict[int, tuple[int, int]] = {}  # robot -> (tick, task) of its last choice
        self.tick = -1
        self.unlinger_due = False  # robots joined whose links still linger (Admission._unlinger)
        self.last_tick_ns: int | None = None  # when the last tick closed
        self.commits = Commitments(self.timing)  # the task each robot works on
        self.events: list = []  # (robot, choice, status, counted tick) of the open tick
        self.inbox, self.wake_key, self.alarm = entities.inbox, entities.wake_key, entities.alarm
        self.journal = Journal(session, run_id, recorder, self.state_name, self.n_tasks)
        self.robots_on = [0] * self.n_tasks
        self.tokens, self.pub_world, self.obs_pubs = (
            entities.tokens,
            entities.pub_world,
            entities.obs_pubs,
        )
        self.acked: dict[int, tuple[int, list]] = {}  # id -> (tick, state) of its last counted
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
            "run_id": self.run_id,
            "algorithm": self.config["algorithm"],
            "state_name": self.state_name,
            "tick": self.tick,
            "alive": len(self.membership),
            "expected": self.expected,
            "loads": self.loads.tolist(),
            "robots_on": self.robots_on,
            **self.counters.totals(),
            **extra,
        }
        self.journal.status(body)

    # --- inbox --------------------------------------------------------------------------------

    def _handle(self, sample) -> None:
        key = str(sample.key_expr)
        if key == self.wake_key:
            return
        admitted = self.intake.admit(key, sample.payload.to_bytes(), self.tick, time.monotonic())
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
        if self._choice_lost(robot, msg):
            return
        if self.decided.get(robot) == (msg.tick, msg.task):  # a duplicate: idempotent
            self.counters.count("duplicates", robot)
            self._fault("duplicate", robot, message="choice", decided_tick=msg.tick)
            return
        code, reason = self.commits.check(robot, msg.tick, self.tick)
        if code == "future_tick":
            self.intake.reject(robot, "choice", code, reason, self.tick, time.monotonic())
            return
        self.decided[robot] = (msg.tick, msg.task)
        if code == "superseded":  # an older observation than its newest: never counted
            self.events.append((robot, msg, "dropped", None))
        else:
            sent = self.sent.get(msg.tick, robot)
            row = sent[0] if sent is not None else [0.0] * self.n_tasks
            effect = self.commits.offer(robot, msg.tick, msg.task, row, self.tick)
            self.events.append((robot, msg, "counted", effect))
        for direction, ms in (("obs", msg.obs_delay_ms), ("choice", msg.choice_delay_ms)):
            if ms > 0:
                self.counters.count("delayed", robot)
                self._fault("delay", robot, message=direction, decided_tick=msg.tick, delay_ms=ms)

    def _report(self, robot: int, msg: wire.Report) -> None:
        if msg.fault == "policy":  # the robot cannot run the run's policy, and leaves
            self._fault("policy", robot, error=self.membership.refuse(robot, msg.detail))
            return

    def _log_decision(self, robot, tick, task, state, *, in_time, **extra) -> None:
        sent = self.sent.get(tick, robot)
        flags = {"in_time": in_time, "counted_tick": self.tick, **extra}
        self.journal.decision(robot, tick, task, state, sent, **flags)

    # --- the tick -----------------------------------------------------------------------------

    def wait_for_robots(self) -> None:
        deadline = time.monotonic() + self.emu.join_timeout_s
        while missing := [r for r in self.waiting_for if r not in self.membership]:
            if time.monotonic() > deadline and self.resumed and len(self.membership):
                self._not_back(missing)  # a resumed run goes on with the robots that came back
                break
            if time.monotonic() > deadline:
                missing = format_ids(missing)
                raise JoinTimeout(
                    f"only {len(self.membership)} of {self.expected} robots joined within "
                    f"{self.emu.join_timeout_s:g} s; missing ids {missing}: start them "
                    f"('swarm robot --ids {missing}' with this --run-id) and check that they "
                    "can reach this environment (--connect; 'swarm doctor'), or lower --robots"
                )
            # messages first, then tokens: a robot's last words come before its token's end
            for sample in self.inbox.take_queued([]):  # polled: see swarm.environment.bus.alarm
                self._handle(sample)
            self._poll_liveliness()
            self._unlinger()
            self._flush_log()
            self.status("waiting")
            time.sleep(0.01)
        self.status("running", force=True)

    def step(self) -> bool:
        """One tick of docs/model.md; returns True when the run is cleared."""
        self.tick += 1
        self.resumed = False
        tick = self.tick
        self.events = []
        for sample in self.inbox.take_queued([]):  # hellos and stragglers since the last tick
            self._handle(sample)
        self._poll_liveliness()
        self._unlinger()
        self._crash_and_restart(tick)
        self.lost_choices = {k for k in self.lost_choices if k[1] >= tick - 1}
        arrived = world.arrivals(self.world, self.arrival_key, tick)
        self.loads = self.loads + arrived
        ids = self.membership.ids()
        # every robot's, members or not: a robot back from a crash decides on a lagged one
        stimulus = world.observe(self.loads, self.world.noise, self.noise_keys, tick)
        self.sent.open(tick)
        deadline = (
            time.monotonic()
            + (self.emu.timeout_ms if self.emu.lockstep else self.emu.tick_ms) / 1000
        )
        self.commits.expected = self._observe_all(tick, ids, stimulus)
        self._flush_log()  # last tick's log, while the robots decide
        self._collect(deadline)
        return self._close(tick, arrived)

    def _collect(self, deadline: float) -> None:
        """Take choices until the deadline (async) or until every live robot answered (lockstep)."""
        self.alarm.set(deadline)
        while True:
            self._poll_liveliness()
            if time.monotonic() >= deadline or (self.emu.lockstep and self.commits.complete):
                return
            for sample in bus.drain(self.inbox, None):  # woken by a message or by the alarm
                self._handle(sample)

    def _close(self, tick: int, arrived: np.ndarray) -> bool:
        ids = self.membership.ids()
        members = ids.tolist()
        working, fresh, stale = self.commits.close(tick, set(members))
        choice = np.array([working.get(r, -1) for r in members], dtype=np.int64)
        rates = None if self.rate_rows is None else self.rate_rows[ids % len(self.rate_rows)]
        work = world.apply_work(self.loads, choice, rates)
        zeros = [0.0] * self.n_tasks
        seen = [self.commits.current[r].row if r in working else zeros for r in members]
        self.feedback = feedback.after_work(tick, ids, choice, seen, work, self.n_tasks)
        self.loads = work.loads
        floor = self.timing.obs_lag + self.timing.act_lag  # the least staleness the model allows
        for robot, msg, status, effect in self.events:
            if status == "dropped":
                self.counters.count("choices_dropped", robot)
                self._log_decision(
                    robot, msg.tick, msg.task, msg.state, in_time=False, dropped=True
                )
                continue
            late = effect - msg.tick > floor
            self.acked[robot] = (msg.tick, msg.state)  # what a resumed run restores it to
            self.counters.count("choices_late" if late else "choices_in_time", robot)
            self._log_decision(
                robot,
                msg.tick,
                msg.task,
                msg.state,
                in_time=not late,
                late=late,
                counted_tick=effect,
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
            silent=len(members) - len(fresh),
            **records.staleness(stale.values(), len(set(working) - fresh)),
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
        for robot, hellos in self.membership.expire(now, 0.0 if final else TOKEN_GRACE_S):
            reason = f"robot {robot} holds no liveliness token"  # a ghost: hellos, no process
            for _ in range(hellos):
                self.intake.reject(robot, "hello", "no_token", reason, self.tick, now)
        closed = self.intake.rejections.drain(now) if final else self.intake.rejections.due(now)
        for tick, sender, detail in closed:
            self.journal.fault(tick, "rejected", sender, detail)
        self.journal.flush()

    def run(self, then: str = "stop") -> dict:
        """Wait for the robots, tick until cleared, ``max_ticks`` or an interrupt; the summary.

        ``then``: what the robots are told at the end, ``stop`` (leave) or, in a standing
        swarm with runs to come, nothing yet (``reset``: :meth:`hand_over` resets them);
        an interrupted run always stops them."""
        started = time.perf_counter()
        first_tick_ns = None
        cleared = interrupted = False
        try:
            self.wait_for_robots()
            started, first_tick_ns = time.perf_counter(), time.time_ns()
            while self.tick + 1 < self.world.max_ticks and not cleared:
                cleared = self.step()
            self.last_tick_ns = time.time_ns()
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
            if then == "stop" or interrupted or first_tick_ns is None:
                self.stop_robots(started=first_tick_ns is not None)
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
            "last_tick_ns": self.last_tick_ns,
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

    def take(self, samples: list) -> None:
        """Messages received before this node was made (a standing swarm's hellos)."""
        for sample in samples:
            self._handle(sample)
        self._unlinger()

    def close(self) -> None:
        bus.close_all((self.journal,))
        if self.owns_entities:
            self.entities.close()
