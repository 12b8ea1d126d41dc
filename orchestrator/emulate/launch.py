"""Starting and stopping the processes of an emulated run.

The environment is a subprocess (``python -m swarm.environment``). Robots are started
from a ``forkserver`` multiprocessing context whose server preloads the robot
module (numpy, msgpack, zenoh imported, no session opened): each robot is still
its own OS process with its own Zenoh session, opened after the fork, but
thirty of them no longer each pay the imports on two cores. Shutdown escalates:
ask (stop message or SIGINT), wait, SIGKILL. Nothing is left behind.
"""

from __future__ import annotations

import contextlib
import json
import multiprocessing
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
import types
from collections.abc import Iterable

_CONTEXT = None


def _robot_context():
    global _CONTEXT
    if _CONTEXT is None:
        _CONTEXT = multiprocessing.get_context("forkserver")
        _CONTEXT.set_forkserver_preload(["swarm.orchestrator.emulate.preload"])
    return _CONTEXT


@contextlib.contextmanager
def _main_left_alone():
    """While a robot process is started: its forkserver child does not run this process's
    ``__main__`` again.

    multiprocessing tells each child to import the parent's main module (as
    ``__mp_main__``) before it unpickles its target: for ``swarm up`` that is the whole
    command line (typer, rich and every subcommand), about 0.3 s of CPU and 10+ MB of
    private memory per robot, paid by every robot on two cores. The robot's target lives
    in this module, so the child needs nothing from ``__main__``; a bare stand-in, with no
    ``__spec__`` or ``__file__``, makes multiprocessing leave it out.
    """
    main = sys.modules.get("__main__")
    sys.modules["__main__"] = types.ModuleType("__main__")
    try:
        yield
    finally:
        if main is not None:
            sys.modules["__main__"] = main


def _stop_forkserver() -> None:
    """End the forkserver (and the resource tracker it started) now rather than when this
    process exits: they would outlive a caller that goes on, e.g. an experiment or a test.
    ``_stop`` is the standard library's own shutdown hook for both."""
    from multiprocessing import forkserver, resource_tracker

    for helper in (forkserver._forkserver, resource_tracker._resource_tracker):
        stop = getattr(helper, "_stop", None)
        if stop is not None:
            stop()


def _robot_main(
    connect: str, run_id: str, robot: int, lease_ms: int | None, pki_dir, options: dict, reports
) -> None:
    from swarm.environment.security import pki
    from swarm.environment.security.acl import robot_name
    from swarm.robot.link import same_words
    from swarm.robot.process import run_robot

    def report(robot: int, code: int, text: str) -> None:
        # one small write to a pipe shared by all robots: atomic (under PIPE_BUF)
        reports.send((robot, code, same_words(robot, text)[:1500]))

    tls = None if pki_dir is None else pki.files(pki_dir, robot_name(robot))
    kwargs = dict(options, report=None if reports is None else report)
    sys.exit(run_robot(connect, run_id, robot, lease_ms, tls, **kwargs))


class RobotFleet:
    """The robot processes this machine runs for one run (``pki_dir``: a secure run's
    certificates, each robot presenting its own). ``options``: run_robot's keyword options
    (join_timeout_s, give_up_s, restart). With ``grouped``, each robot's last words come
    back to this process (``last_words``) instead of going to stderr one robot at a time.

    A robot that exits with CRASHED_TO_RESTART was crashed by the run's fault
    schedule to come back: :meth:`revive` starts a new process for its id, which
    finds the state its predecessor kept in the fleet's state directory."""

    def __init__(
        self,
        connect: str,
        run_id: str,
        lease_ms: int | None = None,
        pki_dir: str | None = None,
        *,
        options: dict | None = None,
        grouped: bool = False,
    ) -> None:
        self.connect, self.run_id, self.lease_ms = connect, run_id, lease_ms
        self.pki_dir, self.options = pki_dir, dict(options or {})
        self.processes: dict[int, multiprocessing.Process] = {}
        self._state = tempfile.TemporaryDirectory(prefix="swarm-robots-")  # gone with the fleet
        self.restarts = 0
        # a pipe rather than a queue: no semaphore for the resource tracker to lose
        self._inbox, self._reports = (
            _robot_context().Pipe(duplex=False) if grouped else (None, None)
        )
        self.words: dict[int, tuple[int, str]] = {}

    def start(self, ids: Iterable[int], restore: bool = False) -> None:
        ctx = _robot_context()
        options = {**self.options, "state_dir": self._state.name, "restore": restore}
        for robot in ids:
            args = (self.connect, self.run_id, robot, self.lease_ms, self.pki_dir)
            proc = ctx.Process(
                target=_robot_main,
                args=(*args, options, self._reports),
                name=f"robot-{robot}",
                daemon=False,
            )
            with _main_left_alone():
                proc.start()
            self.processes[robot] = proc

    def revive(self) -> list[int]:
        """Start again every robot whose injected crash is one to come back from."""
        from swarm.robot.process import CRASHED_TO_RESTART

        due = [r for r, p in self.processes.items() if p.exitcode == CRASHED_TO_RESTART]
        if due:
            self.start(due, restore=True)
            self.restarts += len(due)
        return due

    def last_words(self) -> dict[str, list[int]]:
        """What the robots that ended said, each text with the ids that said it."""
        while self._inbox is not None and self._inbox.poll():
            robot, code, text = self._inbox.recv()
            self.words[robot] = (code, text)
        grouped: dict[str, list[int]] = {}
        for robot, (_, text) in sorted(self.words.items()):
            if text:
                grouped.setdefault(text, []).append(robot)
        return grouped

    def alive(self) -> int:
        return sum(p.is_alive() for p in self.processes.values())

    def wait(self, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        for proc in self.processes.values():
            proc.join(max(0.0, deadline - time.monotonic()))
        return self.alive() == 0

    def stop(self, grace_s: float = 5.0) -> dict[int, int | None]:
        """SIGINT the ones still running, wait, SIGKILL the rest; returns exit codes."""
        for proc in self.processes.values():
            if proc.is_alive():
                send_signal(proc.pid, signal.SIGINT)
        if not self.wait(grace_s):
            for proc in self.processes.values():
                if proc.is_alive():
                    proc.kill()
            self.wait(5.0)
        _stop_forkserver()
        self._state.cleanup()
        return {robot: p.exitcode for robot, p in self.processes.items()}


class EnvironmentProcess:
    """The environment subprocess."""

    def __init__(self, listen: str, run_id: str, spec_path: str, log_path: str) -> None:
        cmd = [
            sys.executable,
            "-m",
            "swarm.environment",
            "--listen",
            listen,
            "--run-id",
            run_id,
            "--spec",
            spec_path,
            "--log",
            log_path,
            "--parent-pid",
            str(os.getpid()),
        ]
        # stdout carries only SUMMARY lines (one per run); errors go straight to the user's
        # stderr. Read as it comes, so a standing swarm's runs can be followed as they end.
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
        self.lines: list[str] = []
        self._taken = 0
        self._reader = threading.Thread(target=self._read, name="environment-stdout", daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def poll(self) -> int | None:
        return self.proc.poll()

    def finish(self, timeout_s: float) -> int:
        """Wait for it to end by itself, then SIGINT, then SIGKILL; collect its output."""
        for sig, wait_s in ((None, timeout_s), (signal.SIGINT, 10.0), (signal.SIGKILL, 5.0)):
            if sig is not None and self.proc.poll() is None:
                send_signal(self.proc.pid, sig)
            try:
                self.proc.wait(timeout=wait_s)
                break
            except subprocess.TimeoutExpired:
                continue
        self._reader.join(5.0)
        self.proc.stdout.close()
        return self.proc.returncode

    def summary(self) -> dict | None:
        """The last run's summary (None: it printed none)."""
        every = self.summaries()
        return every[-1] if every else None

    def summaries(self) -> list[dict]:
        """Every run's summary so far, in order (a standing swarm prints one per run)."""
        prefix = "SUMMARY "
        return [json.loads(x[len(prefix) :]) for x in list(self.lines) if x.startswith(prefix)]

    def new_summaries(self) -> list[dict]:
        """The summaries printed since the last call."""
        every = self.summaries()
        new, self._taken = every[self._taken :], len(every)
        return new


def send_signal(pid: int, sig: int) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.kill(pid, sig)
