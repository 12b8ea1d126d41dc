"""The robot process: a thin Zenoh node around one policy of the core.

It receives its own observation, decides alone, and publishes its choice with
the state it decided with. It knows nothing of other robots: it subscribes only
to ``swarm/<run>/to/<id>/*``. Lean imports (no typer, rich or matplotlib), so
thirty of them start fast on two cores.

Lifecycle: declare a liveliness token, say hello until welcomed (the welcome
carries the run's configuration) or refused, then answer observations until
told to stop (or to ``reset``: a standing swarm's next run, joined as a new robot), killed (an injected crash), or the environment has been gone
longer than ``give_up_s``. When the environment comes back after losing it (a
cut link), or asks it to, the robot says hello again (a *rejoin*), keeping its
policy state or starting fresh (``restart``). Exit codes: ``swarm.robot.link``.
"""

from __future__ import annotations

import math
import os
import secrets
import signal
import socket
import sys
import time

import numpy as np

from swarm.environment.bus import session as bus
from swarm.environment.wire import protocol as wire
from swarm.robot import link
from swarm.robot.delay_queue import DelayQueue
from swarm.robot.errors import PolicyConfigError, PolicyLoadError
from swarm.robot.faults import FaultParams, Injector, silence
from swarm.robot.link import CRASHED_TO_RESTART, EnvLink, NoEnvironment
from swarm.robot.policy import Feedback, RobotKeys
from swarm.robot.registry import PolicySpec
from swarm.robot.restart_state import StateFile

HELLO_EVERY_S = 0.25
JOIN_POLL_S = 0.005
WARN_EVERY_S = 1.0
JOIN_TIMEOUT_S = 60.0  # as `swarm up --join-timeout-s`: start robots any time before it
GIVE_UP_S = 120.0  # how long a robot waits for an environment it lost
SKIP = 8  # observations a robot may miss (dropped by a congested link) and still go on


class Refused(Exception):
    """The environment refused this robot process (its id is taken, say); the text says why."""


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
    ) -> None:
        self.run_id, self.robot = run_id, robot
        self.session, self.connect, self.restart = session, connect, restart
        # a crash restart (the fault schedule's K@T+D): where it keeps its state, and whether
        # this process is that restart
        self.state_dir, self.restore = state_dir, restore
        self.join_timeout_s = join_timeout_s
        self._warned_at, self._unsaid = -math.inf, 0
        self._forget()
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

    def _forget(self) -> None:
        """The state of a robot that has not joined a run yet: at start, and after a reset."""
        self.kept = None
        self.join_deadline = time.monotonic() + self.join_timeout_s
        self.rejoining = False  # lost and back: saying hello again until welcomed
        self.resetting = False  # a standing swarm's run ended: join the next one
        self.next_hello = 0.0
        self.nonce = secrets.randbits(63)  # this incarnation, in every message it sends
        self.limits = wire.Limits()  # the task count is known once welcomed
        self.heard_tick = -1  # the newest tick the environment is known to have opened
        self.max_gap = 1  # how far past it an observation may be (its schedule's silences)
        self.ahead: int | None = None  # a tick too far past it, believed if the next follows
        self.spec: PolicySpec | None = None
        self.params = None  # the policy's parameters, once welcomed
        self.held = DelayQueue()  # messages delayed by injection, until due (a reset drops them)
        self.last_tick = -1
        self.last_feedback_tick = -1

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
            self.robot, os.getpid(), host, wire.software_version(), self.nonce, address, rejoin,
            self.restart,
        ).encode()  # fmt: skip

    def join(self) -> None:
        """Say hello until welcomed; NoEnvironment when the run's environment cannot be
        found (only other runs are visible, or nothing answers within the join timeout)."""
        hello = self._hello(rejoin=False)
        started, looked = time.monotonic(), False
        # Polls rather than a timed drain: a timed wait would leave a helper thread handing
        # over every later message (one thread switch more per tick; see swarm.environment.bus.session).
        next_hello = 0.0
        while self.spec is None and not self.stopped:
            now = time.monotonic()
            if now >= next_hello:
                self.pub_hello.put(hello)
                next_hello = now + HELLO_EVERY_S
            for sample in self.inbox.take_queued([]):
                self._dispatch(sample)
            if not looked and not self.link.present and now - started >= link.LOOK_S:
                looked = True  # once: a wrong --run-id is answered at once
                wrong = self.link.wrong_run(self.connect)
                if wrong is not None:
                    raise wrong
            if now >= self.join_deadline and self.spec is None and not self.stopped:
                raise NoEnvironment(self.link.no_answer(self.connect, self.join_timeout_s))
            time.sleep(JOIN_POLL_S)

    def _welcome(self, msg: wire.Welcome) -> None:
        """Load the run's policy by the name and parameters the welcome carries, or leave.

        A welcome for another process (its nonce) is ignored."""
        if msg.robot != self.robot or msg.nonce != self.nonce:
            return
        config = msg.config
        try:
            spec = PolicySpec.from_dict(config.get("policy"))
            seed, n_tasks = config.get("seed"), len(config.get("world", {}).get("loads", ()))
            if not (isinstance(seed, int) and 0 <= seed < 2**63 and 0 < n_tasks <= wire.MAX_TASKS):
                raise PolicyConfigError(f"a welcome without a seed or loads: {config!r:.100}")
            faults = Injector(FaultParams.from_dict(config.get("injection", {})), seed, self.robot)
            model = config.get("faults") or {}
            keep = isinstance(model, dict) and model.get("restart") == "keep"
            gap = silence(model)
            self.keys = RobotKeys.make(seed, np.array([self.robot]), n_tasks)
            self.state = spec.policy.initial_state(spec.params, self.keys)
        except Exception as err:  # the policy's own code runs here: whatever it raises, leave
            self._refuse(config.get("policy"), err)
            return
        self.spec, self.params, self.faults = spec, spec.params, faults
        self.kept = (
            StateFile(self.state_dir, self.run_id, self.robot) if keep and self.state_dir else None
        )
        if self.kept is not None and self.restore:
            try:
                self.state = self.kept.load(self.state.shape)
            except ValueError as err:
                self._warn(f"starts fresh: {err}")
        self.restore = False  # a later (fresh) rejoin of this process starts from scratch
        self.limits = wire.Limits(n_tasks=n_tasks)
        self.heard_tick, self.max_gap = msg.tick, gap

    def _refuse(self, policy, err: Exception) -> None:
        """Say why (on stderr, and to the environment), then leave cleanly."""
        name = policy.get("name") if isinstance(policy, dict) else None
        known = isinstance(err, PolicyLoadError | PolicyConfigError)
        why = (str(err) if known else f"{type(err).__name__}: {err}")[:500]
        print(f"robot {self.robot}: cannot run policy {name!r}: {why}; leaving", file=sys.stderr)
        self.refused = why
        tick = max(self.heard_tick, 0)
        report = wire.Report(tick, self.robot, "policy", {"error": why}, self.nonce)
        self.pub_report.put(report.encode())
        self.stopped = True

    def run(self) -> None:
        """Join, serve the run until told to stop; a ``reset`` (a standing swarm's next run)
        forgets this run and joins the next, as a robot new to it."""
        while True:
            self.join()
            self.runs += 1
            while not (self.stopped or self.resetting):
                for sample in bus.drain(self.inbox, self._wait_s()):
                    self._dispatch(sample)
                self._release_due()
                self._keep_in_touch()
            if self.stopped:
                return
            self._forget()

    def _keep_in_touch(self) -> None:
        """Leave once the environment has been gone too long; say hello again once it is back."""
        self.link.check_gone()
        if self.link.take_came_back():
            self.rejoining = True
        if self.rejoining and self.link.present and time.monotonic() >= self.next_hello:
            self.pub_hello.put(self._hello(rejoin=True))
            self.next_hello = time.monotonic() + HELLO_EVERY_S
            self.link.alarm.set(self.next_hello)

    def _wait_s(self) -> float | None:
        """Block until the next message, or until the next held (delayed) message is due;
        None when nothing is held: one thread hand-over cheaper than a timed wait
        (swarm.environment.bus.session)."""
        return self.held.wait_s()

    # --- messages -------------------------------------------------------------------------

    def _dispatch(self, sample) -> None:
        """Act on a message addressed to this robot, checked in full; ignore anything else."""
        kind = str(sample.key_expr).rsplit("/", 1)[-1]
        cls = wire.TO_ROBOTS.get(kind)
        if cls is None:
            return
        try:
            msg = cls.decode(sample.payload.to_bytes(), self.limits)
        except wire.ProtocolError as err:
            self._warn(f"ignored a bad {kind} message: {err}")
            return
        if msg.robot != self.robot:
            return  # names another robot: not for this one, whatever key it came on
        if isinstance(msg, wire.Welcome):
            if self.spec is None and self.refused is None:
                self._welcome(msg)
                self._restore(msg)
            elif self.rejoining and msg.nonce == self.nonce:
                self._rewelcome(msg)
                self._restore(msg)
        elif isinstance(msg, wire.Refuse):
            if msg.nonce == self.nonce:
                raise Refused(msg.reason)
        elif isinstance(msg, wire.Obs):
            if self.spec is not None and self._in_sequence(msg.tick):
                self.heard_tick = max(self.heard_tick, msg.tick)
                self._receive_obs(msg)
        elif isinstance(msg, wire.Kill):
            if msg.restart_after > 0:  # a crash to come back from: its launcher restarts it
                if self.kept is not None:
                    self.kept.persist()  # for its successor (--restart keep)
                os._exit(CRASHED_TO_RESTART)  # still no goodbye, no cleanup
            os.kill(os.getpid(), signal.SIGKILL)  # an injected crash: no goodbye, no cleanup
        elif isinstance(msg, wire.Control) and msg.command in ("stop", "abort"):
            self.stopped = True
            self.aborted = msg.reason if msg.command == "abort" else None
        elif isinstance(msg, wire.Control) and msg.command == "rejoin" and self.spec is not None:
            self.rejoining = True  # the environment lost this robot: say hello again
        elif isinstance(msg, wire.Control) and msg.command == "reset" and self.spec is not None:
            self.resetting = True  # the run ended, another follows: stop at once, join it

    def _in_sequence(self, tick: int) -> bool:
        """Whether to believe an observation of ``tick``, after the newest one heard of.

        Ticks come one by one, but for the silences of the fault schedule
        (swarm.robot.faults.silence) and observations the hub dropped on a congested link (its
        sends never block: swarm.environment.bus.session): up to SKIP ticks past those are believed
        at once. One further ahead is believed only when another follows it in sequence
        (an outage's end): alone it is forged or garbled, and would make the robot ignore
        the real ones after it. (Before, a single dropped observation silenced a robot for
        the rest of the run.)"""
        if tick <= self.heard_tick + self.max_gap + SKIP:
            self.ahead = None
            return True
        believed = self.ahead is not None and self.ahead < tick <= self.ahead + self.max_gap + SKIP
        self.ahead = None if believed else tick
        return believed

    def _rewelcome(self, msg: wire.Welcome) -> None:
        """Admitted again after a rejoin: counted from the environment's next tick, with the
        state it kept or (``restart`` fresh) the initial one."""
        self.rejoining = False
        if self.restart == "fresh":
            self.spec = None
            self._welcome(msg)
            if self.spec is None:  # a welcome it could not use: it has left (_refuse)
                return
        # the environment's word on where the run is (a resumed one may be behind this robot)
        self.heard_tick = msg.tick
        self.last_tick = min(self.last_tick, msg.tick)
        print(f"robot {self.robot}: rejoined the run at tick {msg.tick + 1}", file=sys.stderr)

    def _restore(self, msg: wire.Welcome) -> None:
        """After a resumed environment: take back the state of its last acknowledged choice
        and learn again from that choice's feedback (swarm.environment.hub.checkpoint)."""
        restore = msg.config.get("restore") if self.spec is not None else None
        if restore is None or msg.nonce != self.nonce:
            return
        try:
            tick = wire.TICK.check("restore.tick", restore["tick"], self.limits)
            state = wire.Numbers().check("restore.state", restore["state"], self.limits)
            state = np.asarray([state], dtype=np.float64)
            if state.shape != self.state.shape:
                raise TypeError(f"a state of shape {state.shape}, not {self.state.shape}")
        except (wire.ProtocolError, KeyError, TypeError) as err:
            self._warn(f"ignored a restore it cannot use: {err!s:.200}")
            return
        self.state = state
        self.last_feedback_tick = tick - 1
        self.last_tick = self.heard_tick = msg.tick

    def _receive_obs(self, obs: wire.Obs) -> None:
        delay = self.faults.delay_ms(obs.tick, outbound=False)
        if delay > 0:
            self.held.hold(delay, "obs", (obs, delay))
        else:
            self._act(obs, 0.0)

    def _act(self, obs: wire.Obs, obs_delay_ms: float) -> None:
        """Apply the feedback carried by the observation, then decide (docs/model.md steps 3, 5)."""
        if obs.tick <= self.last_tick:
            return  # older than what this robot already answered (reordered by delays)
        self.last_tick = obs.tick
        try:
            task = self._decide(obs)
        except Exception as err:  # the policy's own code: whatever it raises, leave cleanly
            self._refuse(self.spec.to_dict(), err)
            return
        if task is None:
            return
        state = self.state[0].tolist()
        if self.kept is not None:
            self.kept.save(obs.tick, state)
        delay = self.faults.delay_ms(obs.tick, outbound=True)
        choice = wire.Choice(obs.tick, self.robot, task, state, obs_delay_ms, delay, self.nonce)
        copies = 2 if self.faults.duplicate_choice(obs.tick) else 1
        for _ in range(copies):  # an injected duplicate: the environment must be idempotent
            if delay > 0:
                self.held.hold(delay, "choice", choice)
            else:
                self.pub_choice.put(choice.encode())

    def _decide(self, obs: wire.Obs) -> int | None:
        """Learn from the feedback the observation carries, then choose (None: a bad obs)."""
        policy, n_tasks = self.spec.policy, self.state.shape[-1]
        if obs.feedback_tick > self.last_feedback_tick and self._feedback_ok(obs, n_tasks):
            self.last_feedback_tick = obs.feedback_tick
            fb = Feedback(
                np.array([obs.feedback_performed]),
                np.array([obs.feedback_task]),
                np.array([obs.feedback_reward], dtype=np.int8),
            )
            self.state = policy.learn(self.params, self.state, fb)
        if len(obs.loads) != n_tasks:
            self._warn(f"ignored an obs of {len(obs.loads)} tasks")
            return None
        stimulus = np.asarray(obs.loads, dtype=np.float64)[None, :]
        return int(policy.choose_task(self.params, self.state, stimulus, self.keys, obs.tick)[0])

    def _feedback_ok(self, obs: wire.Obs, n_tasks: int) -> bool:
        ok = -1 <= obs.feedback_task < n_tasks and obs.feedback_reward in (0, 1)
        ok = ok and obs.feedback_performed in (-1, obs.feedback_task)
        if not ok:
            self._warn(f"ignored feedback out of range in obs {obs.tick}")
        return ok

    def _release_due(self) -> None:
        for kind, item in self.held.due():
            if kind == "obs":
                self._act(*item)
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
