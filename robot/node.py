"""The robot process: a thin Zenoh node around one policy of the core.

It receives its own observation, decides alone, and publishes its choice with
the state it decided with. It knows nothing of other robots: it subscribes only
to ``swarm/<run>/to/<id>/*``. Lean imports (no typer, rich or matplotlib), so
thirty of them start fast on two cores.

Lifecycle: declare a liveliness token, say hello until welcomed (the welcome
carries the run's configuration), then answer observations until told to stop,
killed (an injected crash), or the environment has been gone for a while.
"""

from __future__ import annotations

import heapq
import os
import signal
import socket
import sys
import threading
import time

import numpy as np
import zenoh

from environment import bus
from environment import protocol as wire
from robot.errors import PolicyConfigError, PolicyLoadError
from robot.faults import FaultParams, Injector
from robot.policy import Feedback, RobotKeys
from robot.registry import PolicySpec

HELLO_EVERY_S = 0.25
JOIN_POLL_S = 0.005
ENV_GONE_S = 5.0  # leave when the environment's token has been gone this long
REFUSED = 5  # exit code: this robot cannot run the run's policy


class Stop(Exception):
    """Raised by the signal handler to unwind the loop cleanly."""


class RobotNode:
    """One robot: its Zenoh entities, its policy state, its injected faults."""

    def __init__(self, session, run_id: str, robot: int) -> None:
        self.run_id, self.robot = run_id, robot
        self.session = session
        self.inbox = bus.declare_fifo_subscriber(session, wire.to_robot_key(run_id, robot, "*"))
        key = lambda kind: wire.robot_key(run_id, robot, kind)  # noqa: E731
        self.pub_hello = bus.declare_reliable_publisher(session, key("hello"))
        self.pub_choice = bus.declare_reliable_publisher(session, key("choice"))
        self.pub_report = bus.declare_reliable_publisher(session, key("report"))
        self.token = session.liveliness().declare_token(wire.alive_key(run_id, robot))
        self.env_seen_gone: float | None = None
        self.env_watch = session.liveliness().declare_subscriber(
            wire.alive_key(run_id, "env"), self._on_env_token, history=True
        )
        self.spec: PolicySpec | None = None
        self.params = None  # the policy's parameters, once welcomed
        self.refused: str | None = None  # why this robot cannot run the run's policy
        self.pending: list[tuple[float, int, str, object]] = []  # (due, seq, kind, item)
        self._seq = 0
        self.last_tick = -1
        self.last_feedback_tick = -1
        self.stopped = False

    def _on_env_token(self, sample) -> None:  # a Zenoh callback: no blocking, no Zenoh calls
        gone = sample.kind == zenoh.SampleKind.DELETE
        self.env_seen_gone = time.monotonic() if gone else None
        if gone:  # wake the blocked main loop later if the environment stays gone
            timer = threading.Timer(ENV_GONE_S, self._env_gone)
            timer.daemon = True
            timer.start()

    def _env_gone(self) -> None:
        gone = self.env_seen_gone
        if gone is not None and time.monotonic() - gone >= ENV_GONE_S * 0.99:
            print(f"robot {self.robot}: the environment is gone; leaving", file=sys.stderr)
            os.kill(os.getpid(), signal.SIGTERM)  # unwinds the main loop through Stop

    # --- lifecycle ------------------------------------------------------------------------

    def join(self) -> None:
        hello = wire.Hello(self.robot, os.getpid(), socket.gethostname(), _version()).encode()
        # Polls rather than a timed drain: a timed wait would leave a helper thread handing
        # over every later message (one thread switch more per tick; see environment.bus).
        next_hello = 0.0
        while self.spec is None and not self.stopped:
            if time.monotonic() >= next_hello:
                self.pub_hello.put(hello)
                next_hello = time.monotonic() + HELLO_EVERY_S
            for sample in self.inbox.take_queued([]):
                self._dispatch(sample)
            time.sleep(JOIN_POLL_S)

    def _welcome(self, msg: wire.Welcome) -> None:
        """Load the run's policy by the name and parameters the welcome carries, or leave."""
        config = msg.config
        try:
            spec = PolicySpec.from_dict(config.get("policy"))
            seed, n_tasks = config.get("seed"), len(config.get("world", {}).get("loads", ()))
            if not (isinstance(seed, int) and 0 <= seed < 2**63 and n_tasks > 0):
                raise PolicyConfigError(f"a welcome without a seed or loads: {config!r:.100}")
            faults = Injector(FaultParams.from_dict(config.get("faults", {})), seed, self.robot)
            self.keys = RobotKeys.make(seed, np.array([self.robot]), n_tasks)
            self.state = spec.policy.initial_state(spec.params, self.keys)
        except Exception as err:  # the policy's own code runs here: whatever it raises, leave
            self._refuse(config.get("policy"), err)
            return
        self.spec, self.params, self.faults = spec, spec.params, faults

    def _refuse(self, policy, err: Exception) -> None:
        """Say why (on stderr, and to the environment), then leave cleanly."""
        name = policy.get("name") if isinstance(policy, dict) else None
        known = isinstance(err, PolicyLoadError | PolicyConfigError)
        why = str(err) if known else f"{type(err).__name__}: {err}"
        print(f"robot {self.robot}: cannot run policy {name!r}: {why}; leaving", file=sys.stderr)
        self.refused = why
        self.pub_report.put(wire.Report(-1, self.robot, "policy", {"error": why}).encode())
        self.stopped = True

    def run(self) -> None:
        self.join()
        while not self.stopped:
            for sample in bus.drain(self.inbox, self._wait_s()):
                self._dispatch(sample)
            self._release_due()

    def _wait_s(self) -> float | None:
        """Block until the next message, or until the next held (delayed) message is due."""
        if not self.pending:
            return None  # one thread hand-over cheaper than a timed wait (environment.bus)
        return max(0.0, self.pending[0][0] - time.monotonic())

    # --- messages -------------------------------------------------------------------------

    def _dispatch(self, sample) -> None:
        kind = str(sample.key_expr).rsplit("/", 1)[-1]
        cls = wire.BY_KIND.get(kind)
        if cls is None:
            return
        try:
            msg = cls.decode(sample.payload.to_bytes())
        except wire.ProtocolError as err:
            print(f"robot {self.robot}: ignored a bad {kind} message: {err}", file=sys.stderr)
            return
        if isinstance(msg, wire.Welcome):
            if self.spec is None and self.refused is None:
                self._welcome(msg)
        elif isinstance(msg, wire.Obs) and self.spec is not None:
            self._receive_obs(msg)
        elif isinstance(msg, wire.Kill):
            os.kill(os.getpid(), signal.SIGKILL)  # an injected crash: no goodbye, no cleanup
        elif isinstance(msg, wire.Control) and msg.command == "stop":
            self.stopped = True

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
        try:
            task = self._decide(obs)
        except Exception as err:  # the policy's own code: whatever it raises, leave cleanly
            self._refuse(self.spec.to_dict(), err)
            return
        if task is None:
            return
        state = self.state[0].tolist()
        if self.faults.lose_choice(obs.tick):
            self._report(
                obs.tick,
                {"message": "choice", "task": task, "state": state, "obs_delay_ms": obs_delay_ms},
            )
            return
        delay = self.faults.delay_ms(obs.tick, outbound=True)
        choice = wire.Choice(obs.tick, self.robot, task, state, obs_delay_ms, delay)
        if delay > 0:
            self._hold(delay, "choice", choice)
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
            print(f"robot {self.robot}: ignored an obs of {len(obs.loads)} tasks", file=sys.stderr)
            return None
        stimulus = np.asarray(obs.loads, dtype=np.float64)[None, :]
        return int(policy.choose_task(self.params, self.state, stimulus, self.keys, obs.tick)[0])

    def _feedback_ok(self, obs: wire.Obs, n_tasks: int) -> bool:
        ok = -1 <= obs.feedback_task < n_tasks and obs.feedback_reward in (0, 1)
        ok = ok and obs.feedback_performed in (-1, obs.feedback_task)
        if not ok:
            print(
                f"robot {self.robot}: ignored feedback out of range in obs {obs.tick}",
                file=sys.stderr,
            )
        return ok

    def _report(self, tick: int, detail: dict) -> None:
        self.pub_report.put(wire.Report(tick, self.robot, "loss", detail).encode())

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
                self.env_watch,
                self.inbox,
                self.pub_hello,
                self.pub_choice,
                self.pub_report,
            )
        )


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("swarm")
    except PackageNotFoundError:
        return "0+unknown"


def run_robot(connect: str, run_id: str, robot: int, lease_ms: int | None = None) -> int:
    """The whole life of one robot process; returns its exit code."""

    def on_signal(signum, _frame):
        raise Stop(signal.Signals(signum).name)

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    session = None
    node = None
    try:
        session = bus.open_session(
            bus.make_config("client", connect=[connect], lease_ms=lease_ms), timeout_s=15.0
        )
        node = RobotNode(session, run_id, robot)
        node.run()
        return REFUSED if node.refused else 0
    except Stop:
        return 0
    except bus.BusError as err:
        print(f"robot {robot}: {err}", file=sys.stderr)
        return 3
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        if node is not None:
            node.close()
        if session is not None:
            session.close()
