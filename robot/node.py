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
import json
import math
import os
import secrets
import signal
import socket
import sys
import threading
import time

import numpy as np
import zenoh

from environment import bus, pki
from environment import protocol as wire
from robot.errors import PolicyConfigError, PolicyLoadError
from robot.faults import FaultParams, Injector
from robot.policy import Feedback, RobotKeys
from robot.registry import PolicySpec

HELLO_EVERY_S = 0.25
JOIN_POLL_S = 0.005
ENV_GONE_S = 5.0  # leave when the environment's token has been gone this long
WARN_EVERY_S = 1.0
REFUSED = 5  # exit code: this robot cannot run the run's policy
CRASHED_TO_RESTART = 75  # exit code of an injected crash its launcher restarts (robot.node)


class Stop(Exception):
    """Raised by the signal handler to unwind the loop cleanly."""


class Refused(Exception):
    """The environment refused this robot process (its id is taken, say); the text says why."""


class RobotNode:
    """One robot: its Zenoh entities, its policy state, its injected faults."""

    def __init__(
        self, session, run_id: str, robot: int, state_dir: str | None = None, restore=False
    ) -> None:
        self.run_id, self.robot = run_id, robot
        self.state_dir, self.restore, self.keep_state = state_dir, restore, False
        self.session = session
        self.nonce = secrets.randbits(63)  # this process's incarnation, in every message it sends
        self.limits = wire.Limits()  # the task count is known once welcomed
        self.heard_tick = -1  # the newest tick the environment is known to have opened
        self.max_gap = 1  # how far past it an observation may be (its schedule's silences)
        self._warned_at, self._unsaid = -math.inf, 0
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

    def join(self) -> None:
        host = socket.gethostname()[: wire.MAX_TEXT]
        hello = wire.Hello(self.robot, os.getpid(), host, _version(), self.nonce).encode()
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
            gap = _silence(model)
            self.keys = RobotKeys.make(seed, np.array([self.robot]), n_tasks)
            self.state = spec.policy.initial_state(spec.params, self.keys)
        except Exception as err:  # the policy's own code runs here: whatever it raises, leave
            self._refuse(config.get("policy"), err)
            return
        self.spec, self.params, self.faults = spec, spec.params, faults
        self.keep_state = keep and self.state_dir is not None
        if self.keep_state and self.restore:
            self._restore_state()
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
        elif isinstance(msg, wire.Refuse):
            if msg.nonce == self.nonce:
                raise Refused(msg.reason)
        elif isinstance(msg, wire.Obs):
            # Ticks come one by one, but for the silences of the fault schedule (_silence):
            # one further ahead is forged or garbled, and would make the robot ignore the
            # real ones after it.
            if self.spec is not None and msg.tick <= self.heard_tick + self.max_gap:
                self.heard_tick = max(self.heard_tick, msg.tick)
                self._receive_obs(msg)
        elif isinstance(msg, wire.Kill):
            if msg.restart_after > 0:  # a crash to come back from: its launcher restarts it
                os._exit(CRASHED_TO_RESTART)  # still no goodbye, no cleanup
            os.kill(os.getpid(), signal.SIGKILL)  # an injected crash: no goodbye, no cleanup
        elif isinstance(msg, wire.Control) and msg.command == "stop":
            self.stopped = True

    def _receive_obs(self, obs: wire.Obs) -> None:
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
        if self.keep_state:
            self._save_state(obs.tick, state)
        delay = self.faults.delay_ms(obs.tick, outbound=True)
        choice = wire.Choice(obs.tick, self.robot, task, state, obs_delay_ms, delay, self.nonce)
        copies = 2 if self.faults.duplicate_choice(obs.tick) else 1
        for _ in range(copies):  # an injected duplicate: the environment must be idempotent
            if delay > 0:
                self._hold(delay, "choice", choice)
            else:
                self.pub_choice.put(choice.encode())

    def _state_file(self) -> str:
        return os.path.join(self.state_dir, f"{self.run_id}-robot-{self.robot}.json")

    def _save_state(self, tick: int, state: list[float]) -> None:
        """The state it decides with, where a restarted process of this robot finds it
        (``--restart keep``); written whole or not at all."""
        path = self._state_file()
        with open(path + ".part", "w") as f:
            json.dump({"robot": self.robot, "tick": tick, "state": state}, f)
        os.replace(path + ".part", path)

    def _restore_state(self) -> None:
        try:
            with open(self._state_file()) as f:
                saved = json.load(f)
            state = np.asarray(saved["state"], dtype=np.float64)[None, :]
            if state.shape != self.state.shape or not np.isfinite(state).all():
                raise ValueError(f"a state of shape {state.shape}")
        except (OSError, ValueError, KeyError, TypeError) as err:
            self._warn(f"starts fresh: no usable state file to restore ({err!s:.120})")
            return
        self.state = state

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


LOSS_SILENCE = 1000  # ticks: far beyond any loss run a model of loss would draw


def _silence(model) -> int:
    """The longest run of ticks the fault schedule may send this robot nothing, plus one:
    an observation further ahead than that is forged or garbled (and, believed, would make
    the robot ignore every real one until the forged tick). Raises on a malformed model."""
    if not isinstance(model, dict):
        raise TypeError(f"faults must be a map: {model!r:.60}")
    gap = 1 + (LOSS_SILENCE if model.get("loss") else 0)
    for part in model.get("partitions") or ():
        gap += int(part["end"]) - int(part["start"])
    return min(gap, 10**6)


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("swarm")
    except PackageNotFoundError:
        return "0+unknown"


def run_robot(
    connect: str,
    run_id: str,
    robot: int,
    lease_ms: int | None = None,
    tls: pki.TlsFiles | None = None,
    state_dir: str | None = None,
    restore: bool = False,
) -> int:
    """The whole life of one robot process; returns its exit code (0 a normal end, 3 no bus,
    4 refused by the environment, 5 it cannot run the policy, 75 an injected crash to restart).
    ``tls``: its certificate, for a secure run; ``state_dir``: where it keeps its state for a
    restart (``--restart keep``), and ``restore``: it is that restart."""

    def on_signal(signum, _frame):
        raise Stop(signal.Signals(signum).name)

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    session = None
    node = None
    try:
        session = bus.open_session(
            bus.make_config("client", connect=[connect], lease_ms=lease_ms, tls=tls),
            timeout_s=15.0,
        )
        node = RobotNode(session, run_id, robot, state_dir, restore)
        node.run()
        return REFUSED if node.refused else 0
    except Stop:
        return 0
    except Refused as err:
        print(f"robot {robot}: the environment refused it: {err}", file=sys.stderr)
        return 4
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
