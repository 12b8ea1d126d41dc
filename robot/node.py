"""The robot process: a thin Zenoh node around one policy of the core.

It receives its own observation, decides alone, and publishes its choice with
the state it decided with. It knows nothing of other robots: it subscribes only
to ``swarm/<run>/to/<id>/*``. Lean imports (no typer, rich or matplotlib), so
thirty of them start fast on two cores.

Lifecycle: declare a liveliness token, say hello until welcomed (the welcome
carries the run's terms, read and checked by swarm.environment.wire.terms) or
refused, then answer observations until told to stop (or to ``reset``: a standing
swarm's next run, joined as a new robot), killed (an injected crash), or the
environment has been gone longer than ``give_up_s``. When the environment comes
back after losing it (a cut link), or asks it to, the robot says hello again (a
*rejoin*), keeping its policy state or starting fresh (``restart``).

The rules are the core's: which observations it believes (swarm.robot.gate), how it
learns and decides (swarm.robot.step); what it knows of a run is one
:class:`swarm.robot.run_state.RunState`, made fresh per run. How the process ends, and
its exit code, is swarm.robot.process's.
"""

from __future__ import annotations

import math
import os
import signal
import socket
import sys
import time

import numpy as np

from swarm.environment.bus import session as bus
from swarm.environment.model.numerics import fingerprint
from swarm.environment.wire import protocol as wire
from swarm.robot import link
from swarm.robot.contract import check_state
from swarm.robot.errors import Crashed, PolicyBroken, PolicyConfigError, PolicyLoadError, Refused
from swarm.robot.faults import Injector, silence
from swarm.robot.gate import Gate, backlog
from swarm.robot.link import EnvLink, NoEnvironment
from swarm.robot.policy import RobotKeys
from swarm.robot.registry import PolicySpec
from swarm.robot.restart_state import StateFile
from swarm.robot.run_state import RunState
from swarm.robot.step import learn, step

HELLO_EVERY_S = 0.25
JOIN_POLL_S = 0.005
WARN_EVERY_S = 1.0
JOIN_TIMEOUT_S = 60.0  # as `swarm up --join-timeout-s`: start robots any time before it
GIVE_UP_S = 120.0  # how long a robot waits for an environment it lost
INBOX_MOST = 1000  # samples read at once: a flood on its keys must not pile up unread


class RobotNode:
    """One robot: its Zenoh entities, its policy state, its injected faults."""

    def __init__(
        self,
        session,
        run_id: str,
        robot: int,
        *,
        connect: str = "",
        join_timeout_s: float = JOIN_TIMEOUT_S,
        give_up_s: float = GIVE_UP_S,
        restart: str = "keep",
        state_dir: str | None = None,
        restore: bool = False,
        policies: tuple[str, ...] = (),
    ) -> None:
        self.run_id, self.robot = run_id, robot
        self.policies = tuple(policies)  # the package.module:Name paths its host chose
        self.session, self.connect, self.restart = session, connect, restart
        # a crash restart (the fault schedule's K@T+D): where it keeps its state, and whether
        # this process is that restart
        self.state_dir, self.restore = state_dir, restore
        self.join_timeout_s = join_timeout_s
        self._warned_at, self._unsaid = -math.inf, 0
        self.run_state = self._fresh_run()
        self.inbox = bus.declare_fifo_subscriber(session, wire.to_robot_key(run_id, robot, "*"))
        key = lambda kind: wire.robot_key(run_id, robot, kind)  # noqa: E731
        self.pub_hello = bus.declare_reliable_publisher(session, key("hello"))
        self.pub_choice = bus.declare_reliable_publisher(session, key("choice"))
        self.pub_report = bus.declare_reliable_publisher(session, key("report"))
        self.token = session.liveliness().declare_token(wire.alive_key(run_id, robot))
        self.link = EnvLink(session, run_id, wire.to_robot_key(run_id, robot, "wake"), give_up_s)
        self.refused: str | None = None  # why this robot cannot run the run's policy
        self.stopped = False
        self.aborted: str | None = None  # why the run ended before it started (an abort)
        self.runs = 0  # runs this process took part in (a standing swarm resets it between)
        self.tag, self.untagged = None, 0  # its hub's (welcome; kept across resets), drops

    def _fresh_run(self) -> RunState:
        """A robot that has not joined a run yet: at start, and after a reset."""
        return RunState(join_deadline=time.monotonic() + self.join_timeout_s)

    def _warn(self, text: str) -> None:
        """One line on stderr, at most one a second: a flood of bad messages is one count."""
        now = time.monotonic()
        if now - self._warned_at < WARN_EVERY_S:
            self._unsaid += 1
            return
        more = f" (and {self._unsaid} more since)" if self._unsaid else ""
        print(f"robot {self.robot}: {text}{more}", file=sys.stderr)
        self._warned_at, self._unsaid = now, 0

    # --- lifecycle ------------------------------------------------------------------------

    def _hello(self, rejoin: bool) -> bytes:
        host = socket.gethostname()[: wire.MAX_TEXT]
        address = link.local_address(self.connect)
        return wire.Hello(
            self.robot, os.getpid(), host, wire.software_version(), self.run_state.nonce, address,
            rejoin, self.restart, fingerprint(),
        ).encode()  # fmt: skip

    def join(self) -> None:
        """Say hello until welcomed; NoEnvironment when the run's environment cannot be
        found (only other runs are visible, or nothing answers within the join timeout)."""
        run, hello = self.run_state, self._hello(rejoin=False)
        started, looked = time.monotonic(), False
        # Polls rather than a timed drain: a timed wait would leave a helper thread handing
        # over every later message (one thread switch more per tick; see swarm.environment.bus.session).
        next_hello = 0.0
        while run.spec is None and not self.stopped:
            now = time.monotonic()
            if now >= next_hello:
                self.pub_hello.put(hello)
                next_hello = now + HELLO_EVERY_S
            for sample in self.inbox.take_queued([], INBOX_MOST):
                self._dispatch(sample)
            if not looked and not self.link.present and now - started >= link.LOOK_S:
                looked = True  # once: a wrong --run-id is answered at once
                wrong = self.link.wrong_run(self.connect)
                if wrong is not None:
                    raise wrong
            if now >= run.join_deadline and run.spec is None and not self.stopped:
                raise NoEnvironment(self.link.no_answer(self.connect, self.join_timeout_s))
            time.sleep(JOIN_POLL_S)

    def run(self) -> None:
        """Join, serve the run until told to stop; a ``reset`` (a standing swarm's next run)
        forgets this run and joins the next, as a robot new to it."""
        while True:
            self.join()
            self._answer_ready()  # an observation that came with the welcome
            self.runs += 1
            while not (self.stopped or self.run_state.resetting):
                for sample in bus.drain(self.inbox, self.run_state.held.wait_s(), INBOX_MOST):
                    self._dispatch(sample)
                self._release_due()
                self._answer_ready()
                self._keep_in_touch()
            if self.stopped:
                return
            self.run_state = self._fresh_run()

    def _keep_in_touch(self) -> None:
        """Leave once the environment has been gone too long; say hello again once it is back."""
        run = self.run_state
        self.link.check_gone()
        if self.link.take_came_back():
            run.rejoining = True
        if run.rejoining and self.link.present and time.monotonic() >= run.next_hello:
            self.pub_hello.put(self._hello(rejoin=True))
            run.next_hello = time.monotonic() + HELLO_EVERY_S
            self.link.alarm.set(run.next_hello)

    # --- messages -------------------------------------------------------------------------

    def _dispatch(self, sample) -> None:
        """Act on a message addressed to this robot, checked in full; ignore anything else."""
        kind = str(sample.key_expr).rsplit("/", 1)[-1]
        cls = wire.TO_ROBOTS.get(kind)
        if cls is None:
            return
        run = self.run_state
        try:
            msg = cls.decode(sample.payload.to_bytes(), run.limits)
        except wire.ProtocolError as err:
            self._warn(f"ignored a bad {kind} message: {err}")
            return
        if msg.robot != self.robot:
            return  # names another robot: not for this one, whatever key it came on
        if isinstance(msg, wire.TAGGED) and msg.tag != self.tag:  # not from its hub (or early)
            self.untagged += 1
            if self.tag is not None:
                self._warn(f"ignored a {kind} without its environment's tag (a stranger's?)")
            return
        if isinstance(msg, wire.Obs):
            if run.spec is not None:
                believed, run.gate = run.gate.see(msg.tick)
                if believed:
                    self._receive_obs(msg)
            return
        self._answer_ready()  # what waited comes before what follows it (a stop, a kill)
        if isinstance(msg, wire.Welcome):
            self._welcome(msg)
        elif isinstance(msg, wire.Refuse):
            if msg.nonce == run.nonce:
                raise Refused(msg.reason)
        elif isinstance(msg, wire.Kill):
            if msg.restart_after > 0:  # a crash to come back from: its launcher restarts it
                if run.kept is not None:
                    run.kept.persist()  # for its successor (--restart keep)
                raise Crashed(msg.restart_after)  # still no goodbye, no cleanup
            os.kill(os.getpid(), signal.SIGKILL)  # an injected crash: no goodbye, no cleanup
        elif isinstance(msg, wire.Control) and msg.command in ("stop", "abort"):
            self.stopped = True
            self.aborted = msg.reason if msg.command == "abort" else None
        elif isinstance(msg, wire.Control) and msg.command == "rejoin" and run.spec is not None:
            run.rejoining = True  # the environment lost this robot: say hello again
        elif isinstance(msg, wire.Control) and msg.command == "reset" and run.spec is not None:
            run.resetting = True  # the run ended, another follows: stop at once, join it

    # --- a welcome ------------------------------------------------------------------------

    def _welcome(self, msg: wire.Welcome) -> None:
        """A welcome for this process (its nonce): the first of the run, or one after a
        rejoin; its terms are read and checked first, and terms it cannot take make it leave."""
        run = self.run_state
        first = run.spec is None and self.refused is None
        if msg.nonce != run.nonce or not (first or run.rejoining):
            return
        self.tag = msg.tag  # what its hub's messages carry from now on (protocol.md)
        bus.unlinger_sockets()  # a link made again since (a rejoin) must not linger either
        try:
            terms = msg.terms()
        except wire.ProtocolError as err:
            policy = msg.config.get("policy") if isinstance(msg.config, dict) else None
            self._refuse(policy.get("name") if isinstance(policy, dict) else None, err)
            return
        if first:
            self._take(msg, terms)
        else:
            self._rewelcome(msg, terms)
        self._restore(msg, terms)

    def _take(self, msg: wire.Welcome, terms: wire.Terms) -> None:
        """Load the run's policy by the name and parameters the terms carry, or leave."""
        run = self.run_state
        try:
            spec = PolicySpec.from_dict(terms.policy.as_dict(), paths=self.policies)
            keys = RobotKeys.make(terms.seed, np.array([self.robot]), terms.n_tasks)
            state = spec.policy.initial_state(spec.params, keys)
            check_state(spec, "initial_state", state, keys.shape, 0, (self.robot,))
        except Exception as err:  # the policy's own code runs here: whatever it raises, leave
            self._refuse(terms.policy.name, err)
            return
        run.terms, run.spec, run.keys, run.state = terms, spec, keys, state
        run.faults = Injector(terms.injection, terms.seed, self.robot)
        keep = terms.keeps_state and self.state_dir
        run.kept = StateFile(self.state_dir, self.run_id, self.robot) if keep else None
        if run.kept is not None and self.restore:
            try:
                run.state = run.kept.load(run.state.shape)
            except ValueError as err:
                self._warn(f"starts fresh: {err}")
        self.restore = False  # a later (fresh) rejoin of this process starts from scratch
        run.limits = wire.Limits(n_tasks=terms.n_tasks)
        run.gate = Gate(msg.tick, silence(terms.faults), run.gate.ahead)

    def _refuse(self, name: str | None, err: Exception) -> None:
        """Say why (on stderr, and to the environment), then leave cleanly."""
        known = PolicyLoadError | PolicyConfigError | PolicyBroken | wire.ProtocolError
        why = (str(err) if isinstance(err, known) else f"{type(err).__name__}: {err}")[:500]
        # a policy that ran and returned what no policy may: its error says it all
        said = why if isinstance(err, PolicyBroken) else f"cannot run policy {name!r}: {why}"
        print(f"robot {self.robot}: {said}; leaving", file=sys.stderr)
        self.refused = why
        tick, nonce = max(self.run_state.gate.heard, 0), self.run_state.nonce
        self.pub_report.put(wire.Report(tick, self.robot, "policy", {"error": why}, nonce).encode())
        self.stopped = True

    def _rewelcome(self, msg: wire.Welcome, terms: wire.Terms) -> None:
        """Admitted again after a rejoin: counted from the environment's next tick, with the
        state it kept or (``restart`` fresh) the initial one."""
        run = self.run_state
        run.rejoining = False
        if self.restart == "fresh":
            run.spec = None
            self._take(msg, terms)
            if run.spec is None:  # a welcome it could not use: it has left (_refuse)
                return
        # the environment's word on where the run is (a resumed one may be behind this robot)
        run.gate = run.gate.at(msg.tick)
        run.last_tick = min(run.last_tick, msg.tick)
        print(f"robot {self.robot}: rejoined the run at tick {msg.tick + 1}", file=sys.stderr)

    def _restore(self, msg: wire.Welcome, terms: wire.Terms) -> None:
        """After a resumed environment: take back the state of its last acknowledged choice
        and learn again from that choice's feedback (swarm.environment.hub.checkpoint)."""
        run = self.run_state
        if run.spec is None:
            return
        if terms.unusable_restore:
            self._warn(f"ignored a restore it cannot use: {terms.unusable_restore}")
            return
        if terms.restore is None:
            return
        state = np.asarray([terms.restore.state], dtype=np.float64)
        if state.shape != run.state.shape:
            self._warn(f"ignored a restore it cannot use: a state of shape {state.shape}")
            return
        run.state = state
        run.learned = terms.restore.tick - 1
        run.last_tick = msg.tick
        run.gate = run.gate.at(msg.tick)

    # --- a tick ---------------------------------------------------------------------------

    def _receive_obs(self, obs: wire.Obs) -> None:
        delay = self.run_state.faults.delay_ms(obs.tick, outbound=False)
        if delay > 0:
            self.run_state.held.hold(delay, "obs", (obs, delay))
        else:
            self.run_state.ready.append((obs, 0.0))

    def _answer_ready(self) -> None:
        """Newest first: of the observations that waited together, learn from each one's
        feedback in order and answer the newest only, so a robot that fell behind catches
        up at once instead of answering a backlog (the environment counts the ones passed
        over as superseded). One at a time, as in lockstep, it answers each."""
        run = self.run_state
        if not run.ready:
            return
        waiting, run.ready = run.ready, []
        delays = {id(obs): delay for obs, delay in waiting}
        learn, newest = backlog([obs for obs, _ in waiting], run.last_tick)
        for obs in learn:
            self._learn_only(obs)
        if newest is not None:
            self._act(newest, delays[id(newest)])

    def _learn_only(self, obs: wire.Obs) -> None:
        run = self.run_state
        run.last_tick, run.passed_over = obs.tick, run.passed_over + 1
        try:
            run.state, run.learned, warnings = learn(
                run.spec.policy, run.spec.params, run.state, run.learned, obs, self.robot,
                run.spec,
            )  # fmt: skip
        except Exception as err:  # the policy's own code: whatever it raises, leave cleanly
            self._refuse(run.spec.loads_as, err)
            return
        for text in warnings:
            self._warn(text)

    def _act(self, obs: wire.Obs, obs_delay_ms: float) -> None:
        """Apply the feedback carried by the observation, then decide (swarm.robot.step)."""
        run = self.run_state
        if obs.tick <= run.last_tick:
            return  # older than what this robot already answered (reordered by delays)
        run.last_tick = obs.tick
        try:
            done = step(
                run.spec.policy, run.spec.params, run.keys, run.state, run.learned, obs,
                self.robot, run.spec,
            )  # fmt: skip
        except Exception as err:  # the policy's own code: whatever it raises, leave cleanly
            self._refuse(run.spec.loads_as, err)
            return
        run.state, run.learned = done.state, done.learned
        for text in done.warnings:
            self._warn(text)
        if done.task is None:
            return
        state = run.state[0].tolist()
        if run.kept is not None:
            run.kept.save(obs.tick, state)
        delay = run.faults.delay_ms(obs.tick, outbound=True)
        choice = wire.Choice(obs.tick, self.robot, done.task, state, obs_delay_ms, delay, run.nonce)
        copies = 2 if run.faults.duplicate_choice(obs.tick) else 1
        for _ in range(copies):  # an injected duplicate: the environment must be idempotent
            if delay > 0:
                run.held.hold(delay, "choice", choice)
            else:
                self.pub_choice.put(choice.encode())

    def _release_due(self) -> None:
        for kind, item in self.run_state.held.due():
            if kind == "obs":
                self.run_state.ready.append(item)
            else:
                self.pub_choice.put(item.encode())

    def close(self) -> None:
        bus.close_all(
            (
                self.token,
                *self.link.close(),
                self.inbox,
                self.pub_hello,
                self.pub_choice,
                self.pub_report,
            )
        )
