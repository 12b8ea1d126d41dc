"""Helpers for end-to-end tests: the real `swarm` command in a subprocess, cleaned up always."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import pytest

from swarm.orchestrator.analysis.logread import LogError, TornLogWarning, iter_messages

SWARM = [sys.executable, "-m", "swarm.orchestrator.cli"]
SCAN_S = 0.25  # how often a wait notes the processes below the one it waits for


def _descendants(pid: int) -> set[int]:
    """Every live process below ``pid`` (read from /proc; no psutil needed)."""
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        children.setdefault(int(fields[1]), []).append(int(entry))
    found, todo = set(), [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            if child not in found:
                found.add(child)
                todo.append(child)
    return found


HUB = b"-m\x00swarm.environment\x00"  # the environment's command line, not its log writer's


def environments(pid: int) -> list[int]:
    """The environment (hub) processes below ``pid``: `python -m swarm.environment`, not its
    log writer (`-m swarm.environment.log.offload`)."""
    found = []
    for child in _descendants(pid):
        with contextlib.suppress(OSError), open(f"/proc/{child}/cmdline", "rb") as f:
            if HUB in f.read():
                found.append(child)
    return found


def live_worlds(path: Path) -> list[dict]:
    """The /world records of a log still being written (torn until its run ends, as it should be)."""
    if not path.exists():
        return []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TornLogWarning)
        try:
            return [m.data for m in iter_messages(path, topics="/world")]
        except LogError:  # created a moment ago, its header not written yet
            return []


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _read(f) -> str:
    f.flush()
    f.seek(0)
    return f.read()


class Swarm:
    """Runs `swarm ...` in its own process group; kills whatever is left at teardown."""

    def __init__(self, tmp_path: Path, python: str = sys.executable) -> None:
        self.tmp_path = tmp_path
        self.command = [python, *SWARM[1:]]  # another environment's python: its own packages
        self.procs: list[subprocess.Popen] = []
        self.seen: set[int] = set()

    def start(
        self, *args: str, netns: str | None = None, env: dict | None = None, stdout=None
    ) -> subprocess.Popen:
        """`swarm *args` in its own process group; ``env`` adds to the environment, ``stdout``
        (a file descriptor, e.g. a pty) replaces the output file."""
        n = len(list(self.tmp_path.glob("swarm-*.out")))  # two Swarms may share tmp_path
        # files, not pipes: nothing blocks; closed in kill_all at teardown
        out = open(self.tmp_path / f"swarm-{n}.out", "w+")  # noqa: SIM115
        err = open(self.tmp_path / f"swarm-{n}.err", "w+")  # noqa: SIM115
        prefix = ["ip", "netns", "exec", netns] if netns else []  # a test host of our own
        proc = subprocess.Popen(
            [*prefix, *self.command, *args],
            stdout=out if stdout is None else stdout,
            stderr=err,
            text=True,
            start_new_session=True,
            cwd=self.tmp_path,
            env=None if env is None else {**os.environ, **env},
        )
        proc.files = (out, err)
        self.procs.append(proc)
        return proc

    def wait(self, proc: subprocess.Popen, timeout: float = 120) -> subprocess.CompletedProcess:
        """Wait for ``proc``, noting every process below it on the way (to check none is left)."""
        deadline = time.monotonic() + timeout
        scanned = 0.0
        while proc.poll() is None:
            if time.monotonic() - scanned >= SCAN_S:  # reading all of /proc costs CPU the
                self.seen |= _descendants(proc.pid)  # processes under test need
                scanned = time.monotonic()
            if time.monotonic() > deadline:
                stderr = _read(proc.files[1])
                self.kill_all()
                pytest.fail(f"{' '.join(proc.args)} timed out after {timeout} s\n{stderr[-3000:]}")
            time.sleep(0.05)
        return subprocess.CompletedProcess(
            proc.args, proc.returncode, _read(proc.files[0]), _read(proc.files[1])
        )

    def run(
        self, *args: str, timeout: float = 120, env: dict | None = None
    ) -> subprocess.CompletedProcess:
        return self.wait(self.start(*args, env=env), timeout)

    def up_json(self, *args: str, timeout: float = 120) -> dict:
        done = self.run(
            "up", "--json", "--log-dir", str(self.tmp_path / "logs"), *args, timeout=timeout
        )
        assert done.returncode == 0, done.stderr[-3000:]
        return json.loads(done.stdout.strip().splitlines()[-1])

    def kill_all(self) -> None:
        for proc in self.procs:
            self.seen |= _descendants(proc.pid)
            if proc.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(10)
        for pid in self.seen:
            if _alive(pid):
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)

        for proc in self.procs:
            for f in proc.files:
                f.close()

    def leftovers(self, grace_s: float = 3.0) -> list[int]:
        """Processes seen below our commands that are still alive after ``grace_s``
        (a helper whose parent just exited may need a moment to see it and go)."""
        pids = set(self.seen)
        for proc in self.procs:
            pids |= _descendants(proc.pid)
        deadline = time.monotonic() + grace_s
        while True:
            alive = sorted(p for p in pids if _alive(p))
            if not alive or time.monotonic() > deadline:
                return alive
            time.sleep(0.1)


@pytest.fixture
def swarm(tmp_path):
    s = Swarm(tmp_path)
    yield s
    s.kill_all()


def fresh_venv(root: Path, parent_site: str, *, its_pth_files: bool) -> Path:
    """A new virtualenv at ``root`` (no pip of its own) that sees the packages of the
    running one's site-packages ``parent_site``: with ``its_pth_files``, that directory's
    .pth files run too (the editable swarm is visible), else it is a plain path (only the
    dependencies are). Returns its python."""
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(root)], check=True)
    python = root / "bin" / "python"
    code = "import sysconfig; print(sysconfig.get_paths()['purelib'])"
    site = subprocess.run([python, "-c", code], check=True, capture_output=True, text=True)
    line = f"import site; site.addsitedir({parent_site!r})" if its_pth_files else parent_site
    Path(site.stdout.strip(), "_swarm_parent.pth").write_text(line + "\n")
    return python
