"""Lockstep tick rate of a Zenoh hub with N robot processes: the floors, and the emulator.

Measured side by side in one run, at each robot count (default 10, 30, 100, 300):

- ``bare``: the bare-Zenoh floor script (``--bare-floor``, by default
  benchmarks/zenoh_floor_bare.py, a copy of the one issue 11 measures against), run as
  a subprocess: default Zenoh settings, no project code;
- ``floor/<wait>``: the same lockstep through this project's bus layer
  (``swarm.environment.bus.session``): a router-mode hub on tcp/127.0.0.1:<free port> and N do-nothing
  robot processes; each tick the hub publishes one small msgpack observation to every
  robot (``bench/<run>/robot/<id>/obs``) and waits for all N replies. ``timed``: robots
  wait with a timed ``bus.drain`` (a pump thread hands each sample over); ``blocking``:
  robots block in the channel, the hub in its own (woken by an ``Alarm``), as the
  emulator's robots and environment do;
- ``emulator``: the real ``swarm up --lockstep`` (the installed ``swarm`` command), with
  its robots' memory (RSS and PSS).

Each row has ticks/s, tick p50/p99, start-up (launch to first timed tick), and CPU per
tick of the hub and of one robot in the steady state (robust when other work shares the
machine, as ticks/s is not). Then the fractions: emulator / each floor.

    python benchmarks/bench_emulator.py                               # 10,30,100,300
    python benchmarks/bench_emulator.py --robots 30 --ticks 500
    python benchmarks/bench_emulator.py --robots 30 --measure emulator,emulator-pki  # --pki cost

The same file is the floor robot (``--floor-robot``), so a robot imports only the
standard library, zenoh, msgpack and swarm.environment.bus.session. Issue 11's standing swarm (item 1:
run-to-run overhead, the emulated paper grid's wall time) adds its measures to MEASURES
(see "Standing swarm" below).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import re
import shutil
import signal
import subprocess
import sys
import time
import uuid

import msgpack
import zenoh

from swarm.environment.bus import session as bus  # noqa: E402

WARMUP_TICKS = 50
REPLY_TIMEOUT_S = 10.0
READY_TIMEOUT_S = 120.0
STOP_GRACE_S = 5.0
TASKS = 3
ROBOT_WAITS = ("timed", "blocking")
BENCH_DIR = os.path.dirname(os.path.abspath(__file__))
BARE_FLOOR = os.path.join(BENCH_DIR, "zenoh_floor_bare.py")  # a copy; --bare-floor for another
BARE_TIMEOUT_S = 300.0
ENTRY_POINT = """import sys
from {module} import main
if __name__ == "__main__":
    sys.exit(main())
"""  # the `swarm` console script, as pip writes it


class BenchError(Exception):
    """The benchmark could not run (robots not ready, replies missing)."""


def measure_floor(
    robots: int, ticks: int, *, warmup: int = WARMUP_TICKS, robot_wait: str = "timed"
) -> dict:
    """Lockstep ticks/s of a bare hub and `robots` do-nothing robot processes.

    `robot_wait` is how both sides wait: "timed" (robots: `bus.drain` with a
    timeout, as a robot that also watches for shutdown does; the hub too) or
    "blocking" (`bus.drain(..., None)`, one thread hand-over less per message;
    the hub is woken by an `Alarm` at its deadline, as the environment is).
    """
    if robots < 1 or ticks < 1 or warmup < 0:
        raise ValueError(f"need robots >= 1, ticks >= 1, warmup >= 0: {robots}, {ticks}, {warmup}")
    if robot_wait not in ROBOT_WAITS:
        raise ValueError(f"'robot_wait' must be one of {'|'.join(ROBOT_WAITS)}: {robot_wait!r}")
    from swarm.environment.bus.alarm import Alarm

    run = uuid.uuid4().hex[:8]
    hub_endpoint = bus.endpoint("127.0.0.1", bus.free_tcp_port())
    session = bus.open_session(bus.make_config("router", listen=[hub_endpoint]))
    children: list[subprocess.Popen] = []
    ready: set[int] = set()
    asked = False
    alarm = None
    try:
        alive = bus.declare_liveliness_subscriber(session, f"bench/{run}/robot/*/alive")
        choices = bus.declare_fifo_subscriber(session, f"bench/{run}/robot/*/choice")
        observations = [
            bus.declare_reliable_publisher(session, f"bench/{run}/robot/{robot}/obs")
            for robot in range(robots)
        ]
        if robot_wait == "blocking":  # a wake on the choices' own key space, as the hub's
            alarm = Alarm(session, f"bench/{run}/robot/wake/choice")
        started = time.perf_counter()
        for robot in range(robots):
            with _sigint_deferred():  # a Ctrl-C inside Popen would lose track of the child
                children.append(_spawn_floor_robot(hub_endpoint, run, robot, robot_wait))
        _wait_ready(alive, observations, children, ready)
        for tick in range(warmup):
            _floor_tick(observations, choices, tick, alarm)
        startup_s = time.perf_counter() - started  # to the first timed tick, as the emulator's
        tick_s = []
        cpu_before = time.process_time()
        robot_cpu = _cpu_s(children[0].pid)
        for tick in range(warmup, warmup + ticks):
            tick_started = time.perf_counter()
            _floor_tick(observations, choices, tick, alarm)
            tick_s.append(time.perf_counter() - tick_started)
        hub_cpu_s = time.process_time() - cpu_before
        robot_cpu = _cpu_s(children[0].pid) - robot_cpu
        for publisher in observations:
            publisher.put(msgpack.packb({"stop": True}))
        asked = True
        row = _summary(f"floor/{robot_wait}", robots, tick_s, startup_s, hub_cpu_s)
        row["hub_ms_tick"] = 1e3 * hub_cpu_s / ticks
        row["robot_ms_tick"] = 1e3 * robot_cpu / ticks
        return row
    finally:
        if alarm is not None:
            alarm.close()
        _stop_children(children, ready, asked=asked)
        session.close()


def measure_bare(
    robots: int,
    ticks: int,
    *,
    warmup: int = WARMUP_TICKS,
    script: str = BARE_FLOOR,
    timeout_s: float = BARE_TIMEOUT_S,
):
    """The bare-Zenoh floor script (``python SCRIPT N TICKS``, which prints 'floor ticks/s: X')
    run as a subprocess; its own warm-up (20 ticks) and readiness wait. Start-up is its
    wall time less the timed ticks (spawning, imports, readiness, its 0.5 s pause).

    Its robots do not retry a failed ``zenoh.open``, and it waits for every one of them:
    a robot that could not connect (Zenoh's accept_pending of 100, or its open timeout, in
    a start-up storm) leaves it waiting for ever. After ``timeout_s`` its process group
    is ended and the row says ``bare (failed)``, with how many robots had exited."""
    started = time.perf_counter()
    proc = subprocess.Popen(
        [sys.executable, script, str(robots), str(ticks)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        exited = sum(1 for line in _zombies_of(proc.pid))
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        return _failed_row("bare (failed)", robots, f"{exited} robots exited; {err[-200:]!r}")
    wall_s = time.perf_counter() - started
    found = re.search(r"floor ticks/s:\s*([0-9.]+)", out)
    if proc.returncode != 0 or found is None:
        return _failed_row("bare (failed)", robots, f"exit {proc.returncode}: {err[-200:]!r}")
    rate = float(found.group(1))
    nan = float("nan")
    return {
        "measure": "bare",
        "robots": robots,
        "ticks": ticks,
        "ticks_per_s": rate,
        "tick_p50_ms": nan,
        "tick_p99_ms": nan,
        "startup_s": wall_s - (ticks + 20) / rate,
        "hub_cpu_s": nan,
    }


def _zombies_of(pid: int) -> list[int]:
    """Children of ``pid`` that have exited (not yet reaped)."""
    dead = []
    for child in _children_of().get(pid, []):
        try:
            with open(f"/proc/{child}/stat") as f:
                if f.read().rsplit(")", 1)[1].split()[0] == "Z":
                    dead.append(child)
        except OSError:
            continue
    return dead


def _failed_row(measure: str, robots: int, why: str) -> dict:
    print(f"{measure} at {robots} robots: {why}", file=sys.stderr, flush=True)
    nan = float("nan")
    return {
        "measure": measure,
        "robots": robots,
        "ticks": 0,
        "ticks_per_s": nan,
        "tick_p50_ms": nan,
        "tick_p99_ms": nan,
        "startup_s": nan,
        "hub_cpu_s": nan,
    }


def measure_emulator(
    robots: int,
    ticks: int,
    *,
    warmup: int = WARMUP_TICKS,
    secure: bool = False,
    source: str | None = None,
) -> dict:
    """Lockstep ticks/s of the real `swarm up`, and the resident memory of its robot processes.

    ``secure``: a secure run (``--pki``: mutual TLS, access control, a signed log), with
    certificates made by ``swarm pki init`` first (not timed). ``source``: run the swarm
    of another source tree (another commit's, unpacked: ``git archive C | tar -x -C DIR``)
    through the same ``swarm`` entry point, to compare two versions side by side
    (the row is ``emulator-base``).

    Runs ``swarm up --lockstep`` with loads large enough that nothing clears
    before ``warmup + ticks`` ticks; tick times come from the /world log times,
    the start-up time from launching the command to its first tick, the
    memory from /proc of every robot process (children of the forkserver) while
    it runs: VmRSS, and PSS, which shares copy-on-write pages fairly.
    """
    import json
    import tempfile

    from swarm.orchestrator.analysis.logread import iter_messages

    total = warmup + ticks
    load = robots * total
    tmp = tempfile.mkdtemp(prefix="bench-emulator-")
    env = None
    from source_tree import cli_module, pythonpath, swarm_command

    command = swarm_command()
    if source is not None:
        env = {**os.environ, "PYTHONPATH": pythonpath(source)}
        command = [sys.executable, os.path.join(tmp, "swarm")]  # as pip writes the entry point
        with open(command[1], "w") as f:
            f.write(ENTRY_POINT.format(module=cli_module(source)))
    cmd = [
        *command,
        "up",
        "--robots",
        str(robots),
        "--lockstep",
        "--quiet",
        "--json",
        "--max-ticks",
        str(total),
        "--loads",
        ",".join([str(load)] * 4),
        "--log-dir",
        tmp,
        "--run-id",
        "bench",
        "--seed",
        "1",
    ]
    if secure:
        pki_dir = os.path.join(tmp, "pki")
        init = [sys.executable, "-m", "swarm.orchestrator.cli", "pki", "init", pki_dir]
        subprocess.run([*init, "--robots", str(robots)], check=True, capture_output=True, env=env)
        cmd += ["--pki", pki_dir]
    launched_ns = time.time_ns()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, start_new_session=True, env=env)
    memory: dict[int, tuple[float, float]] = {}
    env_cpu_s = 0.0
    cpu_samples: list[tuple] = []  # (time, hub CPU, one robot's CPU, the log writer's CPU)
    try:
        env_pid, robot_pids, writer_pid = None, [], None
        memory_at = 0.0
        while proc.poll() is None:
            # scanning /proc costs CPU the run needs: only until every robot is found; then
            # each robot's memory once a second, and two CPU counters every 0.1 s
            complete = env_pid is not None and len(robot_pids) >= robots
            if not complete:
                env_pid, robot_pids, writer_pid = _emulator_processes(proc.pid)
            if time.monotonic() >= memory_at:
                memory_at = time.monotonic() + 1.0
                for pid in robot_pids:
                    rss, pss = _memory_mb(pid)
                    if rss:
                        memory[pid] = max(memory.get(pid, (0.0, 0.0)), (rss, pss))
            if env_pid:
                env_cpu_s = max(env_cpu_s, _cpu_s(env_pid))
                if robot_pids:
                    writer_cpu = _cpu_s(writer_pid) if writer_pid else 0.0
                    cpu_samples.append(
                        (time.time_ns(), env_cpu_s, _cpu_s(robot_pids[0]), writer_cpu)
                    )
            time.sleep(0.2 if len(robot_pids) < robots else 0.1)
        out = proc.stdout.read()
        summary = json.loads(out.strip().splitlines()[-1])
        times = [
            m.log_time_ns for m in iter_messages(os.path.join(tmp, "bench.mcap"), topics="/world")
        ]
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
            proc.wait(30)
        shutil.rmtree(tmp, ignore_errors=True)
    name = "emulator-pki" if secure else "emulator"
    name = name if source is None else f"{name}-base"
    if not summary.get("first_tick_ns") or len(times) < warmup + 2:  # it never started
        return _failed_row(f"{name} (failed)", robots, f"{len(times)} ticks, {summary!r:.300}")
    tick_s = [(b - a) / 1e9 for a, b in zip(times[warmup:], times[warmup + 1 :], strict=False)]
    startup_s = (summary["first_tick_ns"] - launched_ns) / 1e9  # from the command to tick 0
    row = _summary(name, robots, tick_s, startup_s, env_cpu_s)
    row.update(_cpu_per_tick(cpu_samples, times[warmup:]))
    rss = sorted(m[0] for m in memory.values())
    pss = sorted(m[1] for m in memory.values())
    row["robot_rss_mb"] = rss[len(rss) // 2] if rss else float("nan")
    row["robot_pss_mb"] = pss[len(pss) // 2] if pss else float("nan")
    row["robots_sampled"] = len(memory)
    return row


def _cpu_per_tick(samples: list[tuple], times: list[int]) -> dict:
    """CPU ms per tick of the hub, of one robot and of the hub's log writer (a process of its
    own since issue 24; 0 for a tree without one) between the first and last samples taken
    while the timed ticks ran (log times ``times``)."""
    inside = [s for s in samples if times and times[0] <= s[0] <= times[-1]]
    if len(inside) < 2:
        return {}
    (t0, hub0, robot0, writer0), (t1, hub1, robot1, writer1) = inside[0], inside[-1]
    ticks = sum(1 for t in times if t0 <= t <= t1)
    if ticks < 1:
        return {}
    return {
        "hub_ms_tick": 1e3 * (hub1 - hub0) / ticks,
        "robot_ms_tick": 1e3 * (robot1 - robot0) / ticks,
        "writer_ms_tick": 1e3 * (writer1 - writer0) / ticks,
    }


def _children_of() -> dict[int, list[int]]:
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    parent = int(f.read().rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                continue
            children.setdefault(parent, []).append(int(entry))
    return children


def _cmdline(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def _emulator_processes(root: int) -> tuple[int | None, list[int], int | None]:
    """The environment's pid, the robots' pids below `swarm up` (pid `root`), and the
    environment's log writer's (swarm.environment.log.offload; None for a tree without
    one), from one scan of /proc."""
    children = _children_of()
    env_pid, robots, writer = None, [], None
    for child in children.get(root, []):
        line = _cmdline(child)
        if "-m swarm.environment" in line:
            env_pid = child
            for grandchild in children.get(child, []):
                if "swarm.environment.log.offload" in _cmdline(grandchild):
                    writer = grandchild
        elif "forkserver" in line:
            robots.extend(children.get(child, []))
    return env_pid, robots, writer


def _memory_mb(pid: int) -> tuple[float, float]:
    rss = pss = 0.0
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    rss = int(line.split()[1]) / 1024
        with open(f"/proc/{pid}/smaps_rollup") as f:
            for line in f:
                if line.startswith("Pss:"):
                    pss = int(line.split()[1]) / 1024
    except OSError:
        pass
    return rss, pss


def _cpu_s(pid: int) -> float:
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return 0.0


MEASURES = {
    "bare": measure_bare,
    "floor": measure_floor,
    "emulator": measure_emulator,
    "emulator-pki": lambda robots, ticks, **kw: measure_emulator(robots, ticks, secure=True, **kw),
}

# --- Standing swarm (issue 11, item 1) ---------------------------------------------------------
# `--measure standing`: 10 runs of one standing swarm (`swarm up --runs R`) and, beside them,
# a fresh swarm's start-up, by benchmarks/bench_standing.py (which also times the emulated
# paper grid both ways: run it for that).


def measure_standing(robots: int, ticks: int, *, warmup: int = WARMUP_TICKS) -> dict:
    import tempfile
    from pathlib import Path

    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from bench_standing import run_to_run

    with tempfile.TemporaryDirectory(prefix="bench-standing-") as tmp:
        r = run_to_run(robots, 10, 1, Path(tmp))
    nan = float("nan")
    return {
        "measure": "standing",
        "robots": robots,
        "ticks_per_s": r["ticks_per_s"],
        "tick_p50_ms": nan,
        "tick_p99_ms": nan,
        "startup_s": r["first_start_s"],
        "gap_median_ms": 1000 * r["gap_median_s"],
        "gap_max_ms": 1000 * r["gap_max_s"],
        "fresh_start_s": r["fresh_start_median_s"],
    }


MEASURES["standing"] = measure_standing


def measure_grid(runs: int) -> dict:
    """The paper grid emulated (`--grid-runs`): its wall time and ticks (bench_standing)."""
    import tempfile
    from pathlib import Path

    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from bench_standing import paper_grid

    with tempfile.TemporaryDirectory(prefix="bench-grid-") as tmp:
        g = paper_grid(runs, Path(tmp), baseline=False)
    nan = float("nan")
    return {
        "measure": "grid",
        "robots": 0,
        "ticks_per_s": g["ticks"] / g["standing_wall_s"],
        "tick_p50_ms": nan,
        "tick_p99_ms": nan,
        "startup_s": nan,
        "grid_runs": runs,
        "grid_n_runs": g["runs"],
        "grid_ticks": g["ticks"],
        "grid_wall_s": g["standing_wall_s"],
    }


def _floor_tick(observations: list, choices: bus.FifoSubscriber, tick: int, alarm=None) -> None:
    """One tick; the hub waits with a timed drain, or (``alarm``) blocks in its channel and is
    woken by the alarm at the deadline, as the environment does."""
    for robot, publisher in enumerate(observations):
        publisher.put(msgpack.packb({"tick": tick, "robot": robot, "stimulus": [0.5, 0.3, 0.2]}))
    replied: set[int] = set()
    deadline = time.monotonic() + REPLY_TIMEOUT_S
    if alarm is not None:
        alarm.set(deadline)
    while len(replied) < len(observations):
        if alarm is None:
            samples = bus.drain(choices, REPLY_TIMEOUT_S)
        else:
            samples = [] if time.monotonic() >= deadline else bus.drain(choices, None)
        if not samples:
            missing = sorted(set(range(len(observations))) - replied)
            raise BenchError(f"tick {tick}: no reply within {REPLY_TIMEOUT_S} s from {missing}")
        for sample in samples:
            if not sample.payload.to_bytes():  # the alarm's wake
                continue
            choice = msgpack.unpackb(sample.payload.to_bytes())
            if choice["tick"] != tick:
                raise BenchError(f"tick {tick}: robot {choice['robot']} replied for {choice}")
            replied.add(choice["robot"])


def _spawn_floor_robot(hub_endpoint: str, run: str, robot: int, wait: str) -> subprocess.Popen:
    command = [sys.executable, os.path.abspath(__file__), "--floor-robot", "--wait", wait]
    command += ["--connect", hub_endpoint, "--run", run, "--id", str(robot)]
    command += ["--hub-pid", str(os.getpid())]
    # Own session: a Ctrl-C reaches the hub only, which then stops the robots in order.
    return subprocess.Popen(command, start_new_session=True)


def _wait_ready(
    alive: bus.FifoSubscriber, observations: list, children: list, ready: set[int]
) -> None:
    """Every robot's liveliness token is seen (ids into `ready`), every obs publisher routed."""
    deadline = time.monotonic() + READY_TIMEOUT_S
    while len(ready) < len(children):
        if time.monotonic() > deadline:
            raise BenchError(
                f"only {len(ready)}/{len(children)} robots ready after {READY_TIMEOUT_S} s"
            )
        dead = [child.args for child in children if child.poll() is not None]
        if dead:
            raise BenchError(f"{len(dead)} robot(s) exited during startup, e.g. {dead[0]}")
        for sample in bus.drain(alive, 0.05):
            if sample.kind == zenoh.SampleKind.PUT:
                ready.add(int(str(sample.key_expr).split("/")[-2]))
    while not all(publisher.matching_status for publisher in observations):
        if time.monotonic() > deadline:
            raise BenchError("robots are alive but their obs subscriptions are not routed yet")
        time.sleep(0.005)


def _stop_children(children: list[subprocess.Popen], ready: set[int], *, asked: bool) -> None:
    """Wait (if asked to stop), SIGINT, wait up to STOP_GRACE_S, SIGKILL; Ctrl-C can't cut it short.

    A robot not yet ready gets SIGTERM instead of SIGINT: it has no session worth
    closing, and a KeyboardInterrupt during its imports only prints a traceback.
    """
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        if asked:
            _wait_all(children, STOP_GRACE_S)
        for robot, child in enumerate(children):
            if child.poll() is None:
                child.send_signal(signal.SIGINT if robot in ready else signal.SIGTERM)
        _wait_all(children, STOP_GRACE_S)
        for child in children:
            if child.poll() is None:
                child.kill()
                child.wait()
    finally:
        signal.signal(signal.SIGINT, previous)


@contextlib.contextmanager
def _sigint_deferred():
    """Hold a Ctrl-C back until the block is done, then raise it."""
    pending: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda signum, _frame: pending.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if pending:
        raise KeyboardInterrupt


def _wait_all(children: list[subprocess.Popen], timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    for child in children:
        try:
            child.wait(timeout=max(deadline - time.monotonic(), 0.0))
        except subprocess.TimeoutExpired:
            return


def _summary(
    measure: str, robots: int, tick_s: list[float], startup_s: float, cpu_s: float
) -> dict:
    ordered = sorted(tick_s)
    total_s = sum(tick_s)
    return {
        "measure": measure,
        "robots": robots,
        "ticks": len(tick_s),
        "ticks_per_s": len(tick_s) / total_s,
        "tick_p50_ms": 1e3 * ordered[len(ordered) // 2],
        "tick_p99_ms": 1e3 * ordered[min(len(ordered) - 1, int(0.99 * len(ordered)))],
        "startup_s": startup_s,
        "hub_cpu_s": cpu_s,
    }


def run_floor_robot(
    hub_endpoint: str, run: str, robot: int, wait: str = "timed", hub_pid: int | None = None
) -> None:
    """A do-nothing robot: on each obs, reply with the tick and a task. Exits on stop or Ctrl-C."""
    _die_with_parent()
    parent = os.getppid()
    if hub_pid is not None and parent != hub_pid:
        return  # the hub died before we could ask to die with it
    # Started from a background shell job, SIGINT would be inherited as ignored; the hub
    # stops robots with SIGINT, so make it raise KeyboardInterrupt here whatever happened.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    timeout_s = 1.0 if wait == "timed" else None
    session = bus.open_session(bus.make_config("client", connect=[hub_endpoint]))
    try:
        observations = bus.declare_fifo_subscriber(session, f"bench/{run}/robot/{robot}/obs")
        choices = bus.declare_reliable_publisher(session, f"bench/{run}/robot/{robot}/choice")
        # Kept referenced: a dropped token is undeclared at once.
        _token = session.liveliness().declare_token(f"bench/{run}/robot/{robot}/alive")
        while os.getppid() == parent:  # an orphan stops itself
            for sample in bus.drain(observations, timeout_s):
                obs = msgpack.unpackb(sample.payload.to_bytes())
                if obs.get("stop"):
                    return
                task = obs["tick"] % TASKS
                choices.put(msgpack.packb({"tick": obs["tick"], "robot": robot, "task": task}))
    finally:
        session.close()


def _die_with_parent() -> None:
    """Ask Linux to SIGTERM this robot when the hub dies, even if it is blocked in a wait."""
    if sys.platform == "linux":
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def _print_pairs(results: list[dict]) -> None:
    """For repeated emulator/baseline pairs: medians, and the median of the paired ratios."""
    import statistics

    for robots in sorted({row["robots"] for row in results}):
        new = [r for r in results if r["robots"] == robots and r["measure"] == "emulator"]
        base = [r for r in results if r["robots"] == robots and r["measure"] == "emulator-base"]
        if len(new) < 2 or len(new) != len(base):
            continue
        ratios = [a["ticks_per_s"] / b["ticks_per_s"] for a, b in zip(new, base, strict=True)]
        med = {
            name: statistics.median(r[key] for r in rows)
            for name, rows in (("new", new), ("base", base))
            for key in ("ticks_per_s",)
        }
        cpu = {
            name: statistics.median(
                r["hub_ms_tick"] + r.get("writer_ms_tick", 0.0) + robots * r["robot_ms_tick"]
                for r in rows
            )
            for name, rows in (("new", new), ("base", base))
        }
        print(
            f"{len(new)} pairs at {robots} robots: emulator {med['new']:.1f} ticks/s median, "
            f"baseline {med['base']:.1f}; paired ratio median {statistics.median(ratios):.2f} "
            f"(range {min(ratios):.2f}-{max(ratios):.2f}); CPU a tick (hub + robots) "
            f"{cpu['new']:.2f} ms against {cpu['base']:.2f} ms"
        )


HUB_US_ROBOT_TICK, ROBOT_US_TICK = 60.0, 150.0  # issue 24's budget at 30 robots


def _print_budget(results: list[dict]) -> None:
    """CPU per robot-tick: the hub's (with its log writer) over the robots, one robot's per
    tick, against issue 24's budget and beside the floors' own."""
    for row in results:
        hub, robot = row.get("hub_ms_tick"), row.get("robot_ms_tick")
        if hub is None or robot is None or hub != hub:
            continue
        writer = row.get("writer_ms_tick", 0.0)
        per_robot = 1e3 * (hub + writer) / row["robots"]
        print(
            f"{row['measure']} at {row['robots']} robots: hub {per_robot:.0f} us a robot-tick "
            f"({1e3 * hub / row['robots']:.0f} its own thread and Zenoh's, "
            f"{1e3 * writer / row['robots']:.0f} its log writer; budget {HUB_US_ROBOT_TICK:.0f}), "
            f"robot {1e3 * robot:.0f} us a tick (budget {ROBOT_US_TICK:.0f})"
        )


def _print_table(results: list[dict]) -> None:
    nan = float("nan")
    header = f"{'measure':<16}{'robots':>7}{'ticks/s':>10}{'p50 ms':>9}{'p99 ms':>9}"
    header += f"{'startup s':>11}{'hub ms/tick':>13}{'robot ms/tick':>15}"
    print(header + f"{'robot RSS MB':>14}{'robot PSS MB':>14}")
    for row in results:
        if row["measure"] == "grid":
            continue  # its own line below
        print(
            f"{row['measure']:<16}{row['robots']:>7}{row['ticks_per_s']:>10.1f}"
            f"{row['tick_p50_ms']:>9.2f}{row['tick_p99_ms']:>9.2f}"
            f"{row['startup_s']:>11.2f}{row.get('hub_ms_tick', nan):>13.3f}"
            f"{row.get('robot_ms_tick', nan):>15.3f}"
            f"{row.get('robot_rss_mb', nan):>14.1f}{row.get('robot_pss_mb', nan):>14.1f}"
        )
    for row in results:
        if not row["measure"].startswith("emulator"):
            continue
        for base in results:
            if base["robots"] != row["robots"]:
                continue
            if base["measure"] in ("floor/timed", "floor/blocking", "bare") or (
                row["measure"] == "emulator-pki" and base["measure"] == "emulator"
            ):
                ratio = row["ticks_per_s"] / base["ticks_per_s"]
                print(
                    f"{row['measure']} / {base['measure']} at {row['robots']} robots: {ratio:.2f}"
                )
    for row in results:
        if row["measure"] == "standing":
            print(
                f"standing swarm at {row['robots']} robots, 10 runs: last tick to next first tick "
                f"{row['gap_median_ms']:.0f} ms median, {row['gap_max_ms']:.0f} ms max; "
                f"a fresh swarm's start-up {row['fresh_start_s']:.2f} s"
            )
    for row in results:
        if row["measure"] == "grid":
            print(
                f"paper grid --runs {row['grid_runs']} --emulate: {row['grid_n_runs']} runs, "
                f"{row['grid_ticks']} ticks in {row['grid_wall_s']:.1f} s "
                f"({row['ticks_per_s']:.0f} ticks/s, a standing swarm per robot count)"
            )
    _print_budget(results)
    _print_pairs(results)
    print(f"load average {' '.join(f'{x:.1f}' for x in os.getloadavg())}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", default="10,30,100,300", help="comma-separated robot counts")
    parser.add_argument("--ticks", type=int, default=300, help="timed ticks per robot count")
    parser.add_argument(
        "--ticks-large", type=int, default=100, help="timed ticks from 300 robots up (slower)"
    )
    parser.add_argument(
        "--bare-floor",
        default=BARE_FLOOR,
        help="the bare-Zenoh floor script (python SCRIPT N TICKS prints 'floor ticks/s: X'); "
        "default: benchmarks/zenoh_floor_bare.py, a copy of the shared one",
    )
    parser.add_argument("--warmup", type=int, default=WARMUP_TICKS, help="untimed ticks first")
    parser.add_argument(
        "--measure",
        default="bare,floor,emulator",
        help=f"comma-separated, of {', '.join(MEASURES)}",
    )
    parser.add_argument(
        "--robot-wait", default="both", help="floor robots wait for obs: timed|blocking|both"
    )
    parser.add_argument(
        "--baseline",
        metavar="DIR",
        help="also run the emulator of the source tree DIR (another commit, unpacked) after "
        "each emulator row: the row emulator-base",
    )
    parser.add_argument(
        "--repeat",
        type=int,
        default=1,
        help="with --baseline: K alternating pairs of emulator and baseline runs at each "
        "count, summed up as medians and the median of the paired ratios (this machine's "
        "speed drifts by tens of percent from one run to the next)",
    )
    parser.add_argument(
        "--grid-runs",
        type=int,
        default=0,
        help="also time the paper grid emulated with this --runs (a standing swarm per robot "
        "count, as `swarm experiment paper --emulate`); 0: not",
    )
    parser.add_argument("--floor-robot", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--connect", help=argparse.SUPPRESS)
    parser.add_argument("--run", help=argparse.SUPPRESS)
    parser.add_argument("--id", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--wait", default="timed", help=argparse.SUPPRESS)
    parser.add_argument("--hub-pid", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.floor_robot:
        try:
            run_floor_robot(args.connect, args.run, args.id, args.wait, args.hub_pid)
        except KeyboardInterrupt:
            return 130
        return 0
    measures = [m.strip() for m in args.measure.split(",") if m.strip()]
    if not measures or any(m not in MEASURES for m in measures):
        parser.error(f"--measure must be among {', '.join(MEASURES)}: {args.measure!r}")
    waits = ROBOT_WAITS if args.robot_wait == "both" else (args.robot_wait,)
    if any(wait not in ROBOT_WAITS for wait in waits):
        parser.error(f"--robot-wait must be timed|blocking|both: {args.robot_wait!r}")
    try:
        counts = [int(item) for item in args.robots.split(",") if item.strip()]
    except ValueError:
        parser.error(f"--robots must be comma-separated integers: {args.robots!r}")
    if not counts or min(counts) < 1 or args.ticks < 1 or args.warmup < 0:
        parser.error("need --robots >= 1 each, --ticks >= 1, --warmup >= 0")
    results = []
    try:
        for robots in counts:
            ticks = args.ticks if robots < 300 else args.ticks_large
            for measure in measures:
                if measure == "floor":
                    for wait in waits:
                        results.append(
                            measure_floor(robots, ticks, warmup=args.warmup, robot_wait=wait)
                        )
                elif measure == "bare":
                    results.append(measure_bare(robots, ticks, script=args.bare_floor))
                else:
                    results.append(MEASURES[measure](robots, ticks, warmup=args.warmup))
                if measure == "emulator" and args.baseline:
                    kw = dict(warmup=args.warmup, source=args.baseline)
                    results.append(measure_emulator(robots, ticks, **kw))
                    for _ in range(args.repeat - 1):  # alternating, as the first pair
                        results.append(measure_emulator(robots, ticks, warmup=args.warmup))
                        results.append(measure_emulator(robots, ticks, **kw))
            print(f"# {robots} robots done", file=sys.stderr, flush=True)
        if args.grid_runs > 0:
            results.append(measure_grid(args.grid_runs))
    except KeyboardInterrupt:
        print("interrupted; robots stopped", file=sys.stderr)
        return 130
    except (BenchError, bus.BusError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    finally:
        if results:
            _print_table(results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
