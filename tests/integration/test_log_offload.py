"""The hub's log writer process (swarm.environment.log.offload): the same log as the
in-process recorder, its errors back in the hub, and a whole log when the hub dies."""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
import time
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarm.environment.log import records
from swarm.environment.log.digest import SUMMARY
from swarm.environment.log.offload import LogWriterError, OffloadedRecorder
from swarm.environment.log.recorder import Recorder
from swarm.orchestrator.analysis.logread import iter_messages, read_metadata
from swarm.orchestrator.analysis.verify import verify_log

floats = st.floats(allow_nan=False, allow_infinity=False, width=64)
feedback = st.tuples(st.integers(-1, 50), st.integers(-1, 3), st.integers(0, 1), st.integers(-1, 3))
decisions = st.tuples(
    st.integers(0, 40),  # robot
    st.integers(0, 10**6),  # tick
    st.integers(-1, 3),  # task
    st.one_of(st.none(), st.lists(floats, min_size=4, max_size=4)),  # state, well formed or not
    st.one_of(st.none(), st.tuples(st.lists(floats, min_size=4, max_size=4), feedback)),
    st.sampled_from(["thresholds", "probabilities"]),
    st.fixed_dictionaries(
        {"in_time": st.booleans()},
        optional={"late": st.booleans(), "counted_tick": st.integers(0, 10**6)},
    ),
)
plain = st.tuples(
    st.sampled_from(["/world", "/fault", "/notes"]),
    st.dictionaries(st.sampled_from("abcdef"), st.one_of(st.integers(-(2**62), 2**62), floats)),
)


def write_both(tmp_path, ticks) -> tuple:
    """The same calls into a Recorder and an OffloadedRecorder: their two files."""
    paths = tmp_path / "inproc.mcap", tmp_path / "offload.mcap"
    for path, kind in zip(paths, (Recorder, OffloadedRecorder), strict=True):
        with kind(path, metadata={"robots": 3, "seed": 7}) as log:
            t = 1_000
            for tick in ticks:
                queued = []
                for item in tick:
                    t += 1
                    if len(item) == 7:
                        queued.append((records.DECISION, item, t))
                    else:
                        queued.append((item[0], item[1], t))
                log.write_many(queued)
            log.add_metadata("robots", {"0": {"host": "a"}})
            digest = log.digest()
            log.write(SUMMARY, {"digest": digest}, log_time_ns=t + 1)
    return paths


def messages(path) -> list:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # whole files: no torn-log warning
        return [(m.topic, m.log_time_ns, m.publish_time_ns, m.data) for m in iter_messages(path)]


@settings(
    max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(ticks=st.lists(st.lists(st.one_of(decisions, plain), max_size=8), max_size=6))
def test_the_writer_process_writes_the_recorders_log(tmp_path, ticks):
    inproc, offload = write_both(tmp_path, ticks)
    assert messages(offload) == messages(inproc)
    assert read_metadata(offload) == read_metadata(inproc)
    assert verify_log(offload).ok is verify_log(inproc).ok is True  # sealed by its digest


def test_a_decision_is_its_three_records():
    sent = ([1.5, 2.0, 3.0, 4.0], (6, 2, 1, 2))
    body = (4, 7, 2, [0.5, 0.5, 0.5, 0.5], sent, "thresholds", {"in_time": True})
    got = list(records.expand([(records.DECISION, body, 99)]))
    assert [topic for topic, _, _ in got] == ["/robot/4/obs", "/robot/4/state", "/robot/4/choice"]
    assert got[0][1] == {
        "tick": 7, "loads": [1.5, 2.0, 3.0, 4.0], "performed": 2, "credited": 2, "reward": 1,
        "feedback_tick": 6,
    }  # fmt: skip
    assert got[1][1] == {"tick": 7, "thresholds": [0.5, 0.5, 0.5, 0.5]}
    assert got[2][1] == {"tick": 7, "task": 2, "in_time": True}
    assert {t for _, _, t in got} == {99}


def test_numpy_values_and_huge_integers_are_logged_as_in_process(tmp_path):
    ticks = [[("/world", {"loads": np.array([1, 2]), "n": np.int64(3), "big": 2**70})]]
    inproc, offload = write_both(tmp_path, ticks)
    assert messages(offload) == messages(inproc)


def test_a_record_it_cannot_encode_fails_in_the_hub(tmp_path):
    with OffloadedRecorder(tmp_path / "x.mcap") as log:
        with pytest.raises(TypeError):
            log.write_many([("/notes", {"bad": object()}, 1)])
        log.write_many([("/notes", {"good": 1}, 2)])
    assert [m[0] for m in messages(tmp_path / "x.mcap")] == ["/notes"]


def test_a_file_it_cannot_open_fails_at_once(tmp_path):
    with pytest.raises(OSError, match="No such file"):
        OffloadedRecorder(tmp_path / "missing" / "x.mcap")


def test_a_dead_writer_is_said_and_the_log_kept(tmp_path):
    log = OffloadedRecorder(tmp_path / "x.mcap")
    log.write_many([("/notes", {"n": 1}, 1)])
    log.flush()
    log._proc.kill()  # noqa: SLF001 - the writer dies under the hub
    log._proc.wait()  # noqa: SLF001
    with pytest.raises(LogWriterError, match="exited"):
        for n in range(10_000):  # the pipe's buffer takes a few writes before it breaks
            log.write_many([("/notes", {"n": n}, n)])
        log.digest()


HUB = textwrap.dedent(
    """
    import os, sys
    from swarm.environment.log.offload import OffloadedRecorder
    log = OffloadedRecorder(sys.argv[1], metadata={"run": "killed"})
    for tick in range(200):
        log.write_many([("/world", {"tick": tick}, 1000 + tick)])
    log.flush()
    print("written", flush=True)
    os.kill(os.getpid(), 9)  # the hub dies: no close, no footer from it
    """
)


def test_a_killed_hub_leaves_a_whole_log(tmp_path):
    path = tmp_path / "run.mcap"
    hub = subprocess.run(
        [sys.executable, "-c", HUB, str(path)], capture_output=True, text=True, timeout=60
    )
    assert hub.returncode == -signal.SIGKILL and "written" in hub.stdout
    got = None
    for _ in range(200):  # the writer ends on its own once its pipe is closed
        if _footer(path):
            got = messages(path)
            break
        time.sleep(0.05)
    assert got is not None, "the writer did not finish the log"
    assert [m[3] for m in got] == [{"tick": t} for t in range(200)]


def _footer(path) -> bool:
    with open(path, "rb") as f:
        data = f.read()
    return data.endswith(b"\x89MCAP0\r\n")
