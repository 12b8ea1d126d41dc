"""The robot process: a thin Zenoh node around one policy of the core.

It receives its own observation, decides alone, and publishes its choice with
the state it decided with. It knows nothing of other robots: it subscribes only
to ``swarm/<run>/to/<id>/*``. Lean imports (no typer, rich or matplotlib), so
thirty of them start fast on two cores.

Lifecycle: declare a liveliness token, say hello until welcomed (the welcome
carries the run's configuration) or refused, then answer observations until
told to stop, killed (an injected crash), or the environment has been gone
longer than ``give_up_s``. When the environment comes back after losing it (a
cut link), or asks it to, the robot says hello again (a *rejoin*), keeping its
policy state or starting fresh (``restart``). Exit codes: ``robot.link``.
"""

from __future__ import annotations

import heapq
import math
import os
import secrets
import signal
import socket
import sys
import time

import numpy as np

from environment import bus, pki
from environment import protocol as wire
from robot import link
from robot import policy as core
from robot.faults import FaultParams, Injector
from robot.link import EnvLink, NoEnvironment

HELLO_EVERY_S = 0.25
JOIN_POLL_S = 0.005
WARN_EVERY_S = 1.0
JOIN_TIMEOUT_S = 60.0  # as `swarm up --join-timeout-s`: start robots any time before it
GIVE_UP_S = 120.0  # how long a robot waits for an environment it lost


class Stop(Exception):
    """Raised by the signal handler to unwind the loop cleanly."""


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
    ) -> None:
        self.run_id, self.robot = run_id, robot
        self.session, self.connect, self.restart = session, connect, restart
        self.join_deadline = time.monotonic() + join_timeout_s
        self.join_timeout_s = join_timeout_s
        self.rejoining = False  # lost and back: saying hello again until welcomed
        self.next_hello = 0.0
        self.nonce = secrets.randbits(63)  # this process's incarnation, in every message it sends
        self.limits = wire.Limits()  # the task count is known once welcomed
        self.heard_tick = -1  # the newest tick the environment is known to have opened
        self._warned_at, self._unsaid = -math.inf, 0
        self.inbox = bus.declare_fifo_subscriber(session, wire.to_robot_key(run_id, robot, "*"))
        key = lambda kind: wire.robot_key(run_id, robot, kind)  # noqa: E731
        self.pub_hello = bus.declare_reliable_publisher(session, key("hello"))
        self.pub_choice = bus.declare_reliable_publisher(session, key("choice"))
        self.pub_report = bus.declare_reliable_publisher(session, key("report"))
        self.token = session.liveliness().declare_token(wire.alive_key(run_id, robot))
        self.link = EnvLink(session, run_id, wire.to_robot_key(run_id, robot, "wake"), give_up_s)
        self.params: core.PolicyParams | None = None
        self.pending: list[tuple[float, int, str, object]] = []  # (due, seq, kind, item)
        self._seq = 0
        self.last_tick = -1
        self.last_feedback_tick = -1
        self.stopped = False
        self.aborted: str | None = None  # why the run ended before it started (an abort)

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
        # over every later message (one thread switch more per tick; see environment.bus).
        next_hello = 0.0
        while self.params is None and not self.stopped:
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
            if now >= self.join_deadline:
                raise NoEnvironment(self.link.no_answer(self.connect, self.join_timeout_s))
            time.sleep(JOIN_POLL_S)

    def _welcome(self, msg: wire.Welcome) -> None:
        """Take the run's configuration; a welcome that is not for this process, or whose
        configuration cannot be used, is ignored (the robot goes on saying hello)."""
        if msg.robot != self.robot or msg.nonce != self.nonce:
            return
        try:
            config = msg.config
            seed = config["seed"]
            if not (isinstance(seed, int) and 0 <= seed < 2**63):
                raise ValueError(f"seed must be an integer in [0, 2**63): {seed!r:.40}")
            params = core.PolicyParams(**config["policy"])
            if params.n_tasks > wire.MAX_TASKS:
                raise ValueError(f"{params.n_tasks} tasks, at most {wire.MAX_TASKS}")
            faults = FaultParams.from_dict(config.get("faults", {}))
        except (KeyError, TypeError, ValueError) as err:
            self._warn(f"ignored a welcome it cannot use: {err!s:.200}")
            return
        self.keys = core.RobotKeys.make(seed, np.array([self.robot]), params.n_tasks)
        self.state = core.initial_state(params, self.keys)
        self.faults = Injector(faults, seed, self.robot)
        self.limits = wire.Limits(n_tasks=params.n_tasks)
        self.heard_tick = msg.tick
        self.params = params

    def run(self) -> None:
        self.join()
        while not self.stopped:
            for sample in bus.drain(self.inbox, self._wait_s()):
                self._dispatch(sample)
            self._release_due()
            self._keep_in_touch()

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
        """Block until the next message, or until the next held (delayed) message is due."""
        if not self.pending:
            return None  # one thread hand-over cheaper than a timed wait (environment.bus)
        return max(0.0, self.pending[0][0] - time.monotonic())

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
            if self.params is None:
                self._welcome(msg)
                self._restore(msg)
            elif self.rejoining and msg.nonce == self.nonce:
                self._rewelcome(msg)
                self._restore(msg)
        elif isinstance(msg, wire.Refuse):
            if msg.nonce == self.nonce:
                raise Refused(msg.reason)
        elif isinstance(msg, wire.Obs):
            # Ticks come one by one: an observation beyond the next one is forged or garbled,
            # and acting on it would make the robot ignore every real one after it.
            if self.params is not None and msg.tick <= self.heard_tick + 1:
                self.heard_tick = max(self.heard_tick, msg.tick)
                self._receive_obs(msg)
        elif isinstance(msg, wire.Kill):
            os.kill(os.getpid(), signal.SIGKILL)  # an injected crash: no goodbye, no cleanup
        elif isinstance(msg, wire.Control) and msg.command in ("stop", "abort"):
            self.stopped = True
            self.aborted = msg.reason if msg.command == "abort" else None
        elif isinstance(msg, wire.Control) and msg.command == "rejoin" and self.params is not None:
            self.rejoining = True  # the environment lost this robot: say hello again

    def _rewelcome(self, msg: wire.Welcome) -> None:
        """Admitted again after a rejoin: counted from the environment's next tick, with the
        state it kept or (``restart`` fresh) the initial one."""
        self.rejoining = False
        if self.restart == "fresh":
            self.params = None
            self._welcome(msg)
            if self.params is None:  # a welcome it could not use: keep asking
                self.rejoining = True
                return
        # the environment's word on where the run is (a resumed one may be behind this robot)
        self.heard_tick = msg.tick
        self.last_tick = min(self.last_tick, msg.tick)
        print(f"robot {self.robot}: rejoined the run at tick {msg.tick + 1}", file=sys.stderr)

    def _restore(self, msg: wire.Welcome) -> None:
        """After a resumed environment: take back the state of its last acknowledged choice
        and learn again from that choice's feedback (environment.checkpoint)."""
        restore = msg.config.get("restore") if self.params is not None else None
        if restore is None or msg.nonce != self.nonce:
            return
        try:
            tick = wire.TICK.check("restore.tick", restore["tick"], self.limits)
            state = wire.Numbers().check("restore.state", restore["state"], self.limits)
        except (wire.ProtocolError, KeyError, TypeError) as err:
            self._warn(f"ignored a restore it cannot use: {err!s:.200}")
            return
        self.state = np.asarray([state], dtype=np.float64)
        self.last_feedback_tick = tick - 1
        self.last_tick = self.heard_tick = msg.tick

    def _receive_obs(self, obs: wire.Obs) -> None:
        if self.faults.lose_obs(obs.tick):
            self._report(obs.tick, {"message": "obs"})
            return
        delay = self.faults.delay_ms(obs.tick, outbound=False)
        if delay > 0:
            self._hold(delay, "obs", (obs, delay))
        else:
            self._act(obs, 0.0)

    def _act(self, obs: wire.Obs, obs_delay_ms: float) -> None:
        """Apply the feedback carried by the observation, then decide (docs/model.md steps 3, 5)."""
        if obs.tick <= self.last_tick:
            return  # older than what this robot already answered (reordered by delays)
        self.last_tick = obs.tick
        if obs.feedback_tick > self.last_feedback_tick:
            self.last_feedback_tick = obs.feedback_tick
            self.state = core.learn(
                self.params,
                self.state,
                np.array([obs.feedback_task]),
                np.array([obs.feedback_reward]),
            )
        stimulus = np.asarray(obs.loads, dtype=np.float64)[None, :]
        task = int(core.choose_task(self.params, self.state, stimulus, self.keys, obs.tick)[0])
        state = self.state[0].tolist()
        if self.faults.lose_choice(obs.tick):
            self._report(
                obs.tick,
                {"message": "choice", "task": task, "state": state, "obs_delay_ms": obs_delay_ms},
            )
            return
        delay = self.faults.delay_ms(obs.tick, outbound=True)
        choice = wire.Choice(obs.tick, self.robot, task, state, obs_delay_ms, delay, self.nonce)
        if delay > 0:
            self._hold(delay, "choice", choice)
        else:
            self.pub_choice.put(choice.encode())

    def _report(self, tick: int, detail: dict) -> None:
        self.pub_report.put(wire.Report(tick, self.robot, "loss", detail, self.nonce).encode())

    def _hold(self, delay_ms: float, kind: str, item) -> None:
        self._seq += 1
        heapq.heappush(self.pending, (time.monotonic() + delay_ms / 1000.0, self._seq, kind, item))

    def _release_due(self) -> None:
        now = time.monotonic()
        while self.pending and self.pending[0][0] <= now:
            _, _, kind, item = heapq.heappop(self.pending)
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


def run_robot(
    connect: str,
    run_id: str,
    robot: int,
    lease_ms: int | None = None,
    tls: pki.TlsFiles | None = None,
    *,
    join_timeout_s: float = JOIN_TIMEOUT_S,
    give_up_s: float = GIVE_UP_S,
    restart: str = "keep",
    report=None,
) -> int:
    """The whole life of one robot process; returns its exit code (``robot.link``: 0 a
    normal end of run, 3 no bus, 4 refused, 5 no environment, 130 interrupted). ``tls``: its
    certificate, for a secure run. ``report(robot, code, text)`` is told why it ended
    (default: one line on stderr)."""

    def on_signal(signum, _frame):
        raise Stop(signal.Signals(signum).name)

    def say(code: int, text: str) -> int:
        if report is not None:
            report(robot, code, text)
        elif text:
            print(f"robot {robot}: {text}", file=sys.stderr)
        return code

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    session = None
    node = None
    try:
        session = bus.open_session(
            bus.make_config("client", connect=[connect], lease_ms=lease_ms, tls=tls),
            timeout_s=join_timeout_s,
        )
        node = RobotNode(
            session, run_id, robot, connect=connect, join_timeout_s=join_timeout_s,
            give_up_s=give_up_s, restart=restart,
        )  # fmt: skip
        node.run()
        if node.aborted is not None:
            return say(link.EXIT_NO_ENV, f"the environment ended the run: {node.aborted}")
        return say(link.EXIT_OK, "")
    except Stop:
        return say(link.EXIT_INTERRUPTED, "")
    except Refused as err:
        return say(link.EXIT_REFUSED, f"the environment refused it: {err}")
    except NoEnvironment as err:
        return say(link.EXIT_NO_ENV, str(err))
    except bus.BusError as err:
        return say(link.EXIT_NO_BUS, str(err))
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        if node is not None:
            node.close()
        if session is not None:
            session.close()
