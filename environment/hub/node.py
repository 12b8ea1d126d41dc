"""The environment process's tick loop: the hub of the star, owner of the true loads.

It opens no session of its own (swarm.environment.hub.process does), and is composed of
small parts with explicit collaborators, none of which writes another's attributes:

    intake        every sample checked before a handler sees it      (hub.intake)
    roster        hellos, welcomes, refusals, leaves, revivals        (hub.roster)
    faults        crashes, restarts, what each link loses             (hub.fault_duties)
    ledger        loads, draws, sent observations, commitments, feedback (hub.ledger, pure)
    outbox        every put to a robot or a watcher                   (hub.outbox)
    journal       the log records, written while the robots decide    (hub.journal)

Each tick (docs/model.md): wait, step (open the tick, send every live robot its own noisy
counts with the feedback for its last counted choice), collect the choices, close
(apply the work through the pure core, publish and log the tick's ground truth).
Nothing here decides for a robot; nothing here imports the robot package.
"""

from __future__ import annotations

import signal
import time

from swarm.environment.bus import session as bus
from swarm.environment.errors import JoinTimeout
from swarm.environment.hub import checkpoint
from swarm.environment.hub.counters import Counters
from swarm.environment.hub.emulation import Emulation
from swarm.environment.hub.entities import INBOX_CAPACITY, HubEntities
from swarm.environment.hub.fault_duties import FaultDuties
from swarm.environment.hub.host import HostClock
from swarm.environment.hub.host import deadline as host_deadline
from swarm.environment.hub.intake import Intake
from swarm.environment.hub.journal import Journal
from swarm.environment.hub.ledger import Ledger
from swarm.environment.hub.membership import Membership
from swarm.environment.hub.memory import Trimmer
from swarm.environment.hub.numerics_check import NumericsCheck
from swarm.environment.hub.outbox import Outbox
from swarm.environment.hub.roster import Roster
from swarm.environment.log import records
from swarm.environment.log.offload import OffloadedRecorder
from swarm.environment.log.recorder import Recorder
from swarm.environment.model.faults import FaultModel
from swarm.environment.model.ids import format_ids
from swarm.environment.model.injection import Injection
from swarm.environment.model.timing import Timing
from swarm.environment.wire import protocol as wire

TOKEN_GRACE_S = 1.0  # how long a hello may wait for its robot's liveliness token
# samples taken from the inbox at once (it refills as it is read: a flood must not pile up)
INBOX_MOST, INBOX_BATCH = INBOX_CAPACITY, 512  # between ticks; while a tick collects
NOT_STARTED = "the run did not start (not every robot joined in time, or it was interrupted)"


class EnvironmentNode:
    def __init__(
        self,
        session,
        run_id: str,
        config: dict,
        emu: Emulation,
        recorder: Recorder | OffloadedRecorder,
        signer=None,
        resume: dict | None = None,
        entities: HubEntities | None = None,
    ):
        self.run_id, self.config, self.emu = run_id, config, emu
        self.signer = signer  # a secure run: the environment's credentials sign the log
        self.state_name = records.state_field(config)
        self.expected = int(config["robots"])
        timing = Timing.from_dict(config.get("timing") or {})
        self.ledger = Ledger(config, timing)
        self.membership = Membership(self.expected, wire.software_version())
        # the session's entities: this run's own, or a standing swarm's (hub.entities)
        self.owns_entities = entities is None
        self.entities = entities = HubEntities(session, run_id) if entities is None else entities
        self.membership.tokens = entities.alive  # tokens seen alive before this run count too
        self.counters = Counters()
        self.trimmer = Trimmer()
        self.intake = Intake(self.membership, self.counters, self.ledger.n_tasks)
        self.outbox = Outbox(session, run_id, entities)
        self.journal = Journal(session, run_id, recorder, self.state_name, self.ledger.n_tasks)
        model = FaultModel.from_dict(config.get("faults") or {})
        injection = Injection(model, self.ledger.seed, self.expected, emu.duplicate)
        self.roster = Roster(
            self.membership, entities.tokens, self.intake, self.counters, self.journal,
            self.outbox, self.terms, model.restart,
        )  # fmt: skip
        self.faults = FaultDuties(
            injection, self.ledger.seed, timing, self.membership, self.roster, self.outbox,
            self.counters, self.journal,
        )  # fmt: skip
        lags = timing.obs_lag + timing.act_lag
        flight = 2 * (emu.delay_ms + emu.jitter_ms)  # an observation's way and its answer's
        self.host = HostClock(emu.tick_ms, emu.lockstep, lags, flight)  # did it keep up?
        self.deadline: float | None = None  # the last asynchronous tick's
        self.numerics = NumericsCheck(self.expected)  # do the robots' hosts compute as this one?
        self.tick = -1
        self.last_tick_ns: int | None = None  # when the last tick closed
        self.robots_on = [0] * self.ledger.n_tasks
        self.checkpoint_at = time.monotonic()
        if resume is not None:
            parts = (self.ledger, self.counters, self.membership, self.faults)
            self.tick, members = checkpoint.restore(resume, *parts)
            restores = {r: self.ledger.restore_for(r) for r in self.ledger.acked}
            self.roster.resume(members, restores)

    @property
    def loads(self):
        return self.ledger.loads

    def terms(self) -> dict:
        """The run's terms as a welcome carries them: the model's config and the injection."""
        return {**self.config, "injection": self.emu.injection()}

    def verdict(self, recent: bool = False) -> dict:
        """The host's verdict (hub.host): over the run, or its last ticks (the live view)."""
        c = self.counters
        answered = c.choices_in_time + c.choices_late + c.choices_dropped + c.lost_choices
        return self.host.verdict(time.monotonic(), c.obs_sent, answered, recent)

    def status(self, phase: str, force: bool = False, **extra) -> None:
        if not (force or self.journal.status_due()):
            return
        if phase == "running":
            extra.setdefault("host", self.verdict(recent=True))
        body = {
            "phase": phase,
            "run_id": self.run_id,
            "algorithm": self.config["algorithm"],
            "state_name": self.state_name,
            "tick": self.tick,
            "alive": len(self.membership),
            "expected": self.expected,
            "loads": self.ledger.loads.tolist(),
            "robots_on": self.robots_on,
            **self.counters.totals(),
            **extra,
        }
        self.journal.status(body)

    # --- inbox --------------------------------------------------------------------------------

    def handle(self, sample) -> None:
        key = str(sample.key_expr)
        if key == self.entities.wake_key:
            return
        now = time.monotonic()
        if not self.intake.within_budget(key, self.tick, now):
            return  # a flood: dropped unread, counted
        admitted = self.intake.admit(key, sample.payload.to_bytes(), self.tick, now)
        if admitted is None:
            return
        robot, kind, msg = admitted
        if kind == "hello":
            self.numerics.hello(robot, msg.host, msg.numerics, self.journal, self.tick)
            self.roster.hello(robot, msg, self.tick)
        elif kind == "other_version":
            self.roster.other_version(robot, msg)
        elif kind == "lost":
            self.roster.invite(robot, "the environment lost this robot (a cut link?)")
        elif kind == "choice":
            self._choice(robot, msg)
        else:
            self.roster.report(robot, msg, self.tick)

    def _choice(self, robot: int, msg: wire.Choice) -> None:
        for _ in range(self.ledger.answer(robot, msg.tick)):  # passed over for a newer one
            self.counters.count("obs_superseded", robot)
        taken = self.ledger.taken(robot, msg)  # a copy of one taken is never lost on its own
        if not taken and self.faults.choice_lost(robot, msg.tick):  # lost: counts for nothing
            if msg.tick == self.tick - self.ledger.timing.obs_lag:  # its answer to this tick
                self.ledger.commits.unanswered(robot)  # (not a late copy of an older one)
            if self.faults.first_loss(robot, msg.tick, self.tick):
                self._log_decision(robot, msg, in_time=False, lost=True)
            return
        status, reason = self.ledger.offer(robot, msg, self.tick)
        if status == "duplicate":
            self.counters.count("duplicates", robot)
            detail = {"message": "choice", "decided_tick": msg.tick}
            self.journal.fault(self.tick, "duplicate", robot, detail)
            return
        if status == "future_tick":
            self.intake.reject(robot, "choice", status, reason, self.tick, time.monotonic())
            return
        for direction, ms in (("obs", msg.obs_delay_ms), ("choice", msg.choice_delay_ms)):
            if ms > 0:
                self.counters.count("delayed", robot)
                detail = {"message": direction, "decided_tick": msg.tick, "delay_ms": ms}
                self.journal.fault(self.tick, "delay", robot, detail)

    def _log_decision(self, robot: int, msg: wire.Choice, *, in_time: bool, **extra) -> None:
        sent = self.ledger.sent.get(msg.tick, robot)
        if sent is not None:  # the observation as it was sent: its feedback the robot's own
            sent = (sent[0], self.faults.own(robot, sent[1]))
        flags = {"in_time": in_time, **extra}
        if not extra.get("lost"):  # a lost choice never counted: it has no counted tick
            flags.setdefault("counted_tick", self.tick)
        self.journal.decision(robot, msg.tick, msg.task, msg.state, sent, **flags)

    def _poll(self) -> None:
        """Liveliness news: the members that left are settled in the books."""
        for robot in self.roster.poll(self.tick):
            self.ledger.forget(robot)

    def _pump(self) -> None:
        """Messages first, then tokens: a robot's last words come before its token's end."""
        for sample in self.entities.inbox.take_queued([], INBOX_MOST):  # polled: see bus.alarm
            self.handle(sample)
        self._poll()

    # --- the tick -----------------------------------------------------------------------------

    def wait_for_robots(self) -> None:
        deadline = time.monotonic() + self.emu.join_timeout_s
        while missing := [r for r in self.roster.waiting_for if r not in self.membership]:
            resumed = self.roster.restores is not None
            if time.monotonic() > deadline and resumed and len(self.membership):
                self.roster.not_back(missing, self.tick)  # a resumed run goes on without them
                break
            if time.monotonic() > deadline:
                missing = format_ids(missing)
                raise JoinTimeout(
                    f"only {len(self.membership)} of {self.expected} robots joined within "
                    f"{self.emu.join_timeout_s:g} s; missing ids {missing}: start them "
                    f"('swarm robot --ids {missing}' with this --run-id) and check that they "
                    "can reach this environment (--connect; 'swarm doctor'), or lower --robots"
                )
            self._pump()
            self.roster.unlinger()
            self.flush_log()
            self.status("waiting")
            time.sleep(0.01)
        self.status("running", force=True)

    def step(self) -> bool:
        """One tick of docs/model.md; returns True when the run is cleared."""
        self.tick += 1
        self.host.tick(time.monotonic(), time.thread_time())
        self.roster.started()
        self.ledger.open()
        tick = self.tick
        self._pump()  # hellos and stragglers since the last tick
        self.roster.unlinger()
        emu = self.emu
        for robot in self.faults.crash_and_restart(tick, emu.lockstep, emu.join_timeout_s, self._pump):  # fmt: skip
            self.ledger.forget(robot)
        arrived, stimulus = self.ledger.observe(tick)
        ids = self.membership.ids()
        now = time.monotonic()
        if emu.lockstep:
            deadline = now + emu.timeout_ms / 1000
        else:  # a fixed-rate clock (hub.host.deadline)
            deadline = self.deadline = host_deadline(self.deadline, now, emu.tick_ms / 1000)
        sent = self.faults.send_observations(
            tick, ids, stimulus, self.ledger.sent, self.ledger.feedback
        )
        self.ledger.commits.await_answers(sent)
        self.host.sent(len(sent))
        self.ledger.owe(sent, tick - self.ledger.timing.obs_lag)
        self.flush_log()  # last tick's log, while the robots decide
        self._collect(deadline)
        return self._close(tick, arrived)

    def _collect(self, deadline: float) -> None:
        """Take choices until the deadline (async) or until every live robot answered (lockstep)."""
        self.entities.alarm.set(deadline)
        while True:
            self._poll()
            if time.monotonic() >= deadline or (self.emu.lockstep and self.ledger.commits.complete):
                return
            for sample in bus.drain(self.entities.inbox, None, INBOX_BATCH):  # or by the alarm
                self.handle(sample)

    def _close(self, tick: int, arrived) -> bool:
        ids = self.membership.ids()
        closed = self.ledger.close(tick, ids)
        for d in closed.decisions:
            if d.dropped:
                self.counters.count("choices_dropped", d.robot)
                self._log_decision(d.robot, d.msg, in_time=False, dropped=True)
                continue
            self.counters.count("choices_late" if d.late else "choices_in_time", d.robot)
            delay_ms = d.msg.obs_delay_ms + d.msg.choice_delay_ms
            self.host.decision(d.counted_tick - d.msg.tick, delay_ms)
            flags = {"late": d.late, "counted_tick": d.counted_tick}
            self._log_decision(d.robot, d.msg, in_time=not d.late, **flags)
        work = closed.work
        body = records.world(
            tick,
            self.ledger.loads,
            arrived,
            work.done,
            work.robots_on,
            len(ids),
            wasted=int(work.wasted),
            idle=len(ids) - closed.busy,
            silent=closed.silent,
            **records.staleness(closed.staleness, closed.persisted),
        )
        self.journal.record(records.WORLD, body)
        self.robots_on = body["robots_on"]
        self.outbox.world(body)
        if time.monotonic() - self.checkpoint_at >= checkpoint.EVERY_S:
            self.checkpoint_at = time.monotonic()
            parts = (self.ledger, self.counters, self.membership, self.faults)
            self.journal.record(checkpoint.TOPIC, checkpoint.snapshot(tick, *parts))
            bus.unlinger_sockets()  # watchers' links too (docs/lan.md)
        self.status("running")
        return self.ledger.cleared(tick)

    def flush_log(self, final: bool = False) -> None:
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
        self.trimmer.note(self.counters.rejected, now)  # a flood's memory, back once it is over

    def run(self, then: str = "stop") -> dict:
        """Wait for the robots, tick until cleared, ``max_ticks`` or an interrupt; the summary.

        ``then``: what the robots are told at the end, ``stop`` (leave) or, in a standing
        swarm with runs to come, nothing yet (``reset``: hub.standing resets them); an
        interrupted run always stops them."""
        started = time.perf_counter()
        first_tick_ns = None
        cleared = interrupted = False
        try:
            self.wait_for_robots()
            started, first_tick_ns = time.perf_counter(), time.time_ns()
            while self.tick + 1 < self.ledger.world.max_ticks and not cleared:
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
            self.flush_log(final=True)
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
            "loads": self.ledger.loads.tolist(),
            **self.counters.totals(),
            "per_robot": {str(k): dict(v) for k, v in sorted(self.counters.per_robot.items())},
            "host": self.verdict(),
        }

    def stop_robots(self, started: bool = True) -> None:
        """``stop`` (a normal end) the robots, or ``abort`` them if the run never started."""
        command, reason = ("stop", "run finished") if started else ("abort", NOT_STARTED)
        for robot in sorted(set(self.membership.members) | self.outbox.addressed()):
            self.outbox.send(robot, "control", wire.Control(robot, command, reason))

    def take(self, samples: list) -> None:
        """Messages received before this node was made (a standing swarm's hellos)."""
        for sample in samples:
            self.handle(sample)
        self.roster.unlinger()

    def __enter__(self) -> EnvironmentNode:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def close(self) -> None:
        self.journal.close()
        if self.owns_entities:
            self.entities.close()
