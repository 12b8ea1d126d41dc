"""Run logs on real files: the recorder's contract, torn files, recovery."""

from __future__ import annotations

import gc
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from swarm.environment.log.recorder import Recorder
from swarm.orchestrator.analysis.logread import (
    LogError,
    LogMessage,
    TornLogWarning,
    iter_messages,
    read_metadata,
    recover,
)

REPO = Path(__file__).resolve().parents[2]

MESSAGES = [
    ("/world", {"tick": 0, "loads": [5, 3], "arrivals": [1, 0], "work": [0.5, 1.0],
                "robots_on": [1, 1], "alive": 2}),
    ("/robot/0/choice", {"tick": 0, "task": 1, "in_time": True}),
    ("/robot/1/choice", {"tick": 0, "task": -1, "in_time": False, "late": True,
                         "received_tick": 1}),
    ("/robot/0/state", {"tick": 0, "thresholds": [0.5, 2.25]}),
    ("/robot/1/state", {"tick": 0, "probabilities": [0.25, 0.75]}),
    ("/robot/0/obs", {"tick": 0, "loads": [5.1, 2.9], "reward": None}),
    ("/robot/1/obs", {"tick": 0, "loads": [4.9, 3.2], "performed": -1, "feedback_tick": 0}),
    ("/fault", {"tick": 0, "kind": "crash", "robot": 1, "detail": {"signal": "SIGKILL"}}),
    ("/fault", {"tick": 0, "kind": "loss", "robot": None, "detail": "link down"}),
    ("/notes", {"text": "anything"}),
]  # fmt: skip
SCHEMA_OF = {
    "/world": "swarm.World",
    "/robot/0/choice": "swarm.Choice",
    "/robot/1/choice": "swarm.Choice",
    "/robot/0/state": "swarm.State",
    "/robot/1/state": "swarm.State",
    "/robot/0/obs": "swarm.Obs",
    "/robot/1/obs": "swarm.Obs",
    "/fault": "swarm.Fault",
    "/notes": "swarm.Any",
}


def write_log(path: Path, messages=MESSAGES, **kwargs) -> None:
    with Recorder(path, **kwargs) as rec:
        for i, (topic, message) in enumerate(messages):
            rec.write(topic, message, log_time_ns=1_000 + i, publish_time_ns=500 + i)
        assert rec.messages_written == len(messages)


def read_all(path: Path, **kwargs) -> list[LogMessage]:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # an intact file must read without a warning
        return list(iter_messages(path, **kwargs))


def test_round_trip_keeps_messages_times_and_metadata(tmp_path):
    path = tmp_path / "run.mcap"
    config = {"robots": 2, "tasks": [1, 2], "policy": "threshold"}
    write_log(path, metadata=config)
    got = read_all(path)
    assert [(m.topic, m.data) for m in got] == MESSAGES
    assert [(m.log_time_ns, m.publish_time_ns) for m in got] == [
        (1_000 + i, 500 + i) for i in range(len(MESSAGES))
    ]
    assert read_metadata(path) == {"run": {"robots": "2", "tasks": "[1, 2]", "policy": "threshold"}}


def test_channels_are_json_under_jsonschema_one_schema_per_name(tmp_path):
    path = tmp_path / "run.mcap"
    write_log(path)
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    channels = {c.topic: c for c in summary.channels.values()}
    assert {t: summary.schemas[c.schema_id].name for t, c in channels.items()} == SCHEMA_OF
    assert {c.message_encoding for c in channels.values()} == {"json"}
    assert sorted(s.name for s in summary.schemas.values()) == sorted(set(SCHEMA_OF.values()))
    for schema in summary.schemas.values():
        assert schema.encoding == "jsonschema"
        body = json.loads(schema.data)
        assert body["type"] == "object"
        assert body["additionalProperties"] is True
        assert isinstance(body["properties"], dict)  # Foxglove needs it, even empty
    assert {c.compression for c in summary.chunk_indexes} == {"zstd"}


def test_topic_filter(tmp_path):
    path = tmp_path / "run.mcap"
    write_log(path)
    assert [m.data for m in read_all(path, topics="/fault")] == [
        m for t, m in MESSAGES if t == "/fault"
    ]
    chosen = read_all(path, topics=["/robot/0/choice", "/robot/1/choice"])
    assert [m.topic for m in chosen] == ["/robot/0/choice", "/robot/1/choice"]


def test_refuses_a_schema_change_on_a_topic(tmp_path):
    with Recorder(tmp_path / "run.mcap") as rec:
        rec.write("/custom", {"a": 1}, log_time_ns=1, schema="swarm.Custom")
        rec.write("/custom", {"a": 2}, log_time_ns=2, schema="swarm.Custom")
        rec.write("/custom", {"a": 3}, log_time_ns=3)  # no schema: the topic's own
        with pytest.raises(ValueError, match=r"'/custom'.*'swarm\.Custom'.*'swarm\.Other'"):
            rec.write("/custom", {"a": 4}, log_time_ns=4, schema="swarm.Other")
        rec.write("/world", {"tick": 0}, log_time_ns=5)
        with pytest.raises(ValueError, match=r"'swarm\.World'.*'swarm\.Choice'"):
            rec.write("/world", {"tick": 1}, log_time_ns=6, schema="swarm.Choice")
    assert [m.data["a"] for m in read_all(tmp_path / "run.mcap", topics="/custom")] == [1, 2, 3]


def test_numpy_values_encode(tmp_path):
    path = tmp_path / "run.mcap"
    message = {
        "tick": np.int64(7),
        "loads": np.array([1, 2, 3], dtype=np.int32),
        "work": np.array([0.5, 0.25]),
        "reward": np.uint8(1),
        "in_time": np.bool_(True),
        "noise": np.float32(0.5),
        "grid": np.zeros((2, 2), dtype=np.int16),
    }
    with Recorder(path, metadata={"seed": np.int64(3), "mean": np.float64(0.5)}) as rec:
        rec.write("/world", message, log_time_ns=1)
    [got] = read_all(path)
    assert got.data == {
        "tick": 7,
        "loads": [1, 2, 3],
        "work": [0.5, 0.25],
        "reward": 1,
        "in_time": True,
        "noise": 0.5,
        "grid": [[0, 0], [0, 0]],
    }
    assert read_metadata(path) == {"run": {"seed": "3", "mean": "0.5"}}


def test_an_unencodable_value_is_refused_by_name(tmp_path):
    with Recorder(tmp_path / "run.mcap") as rec, pytest.raises(TypeError, match="object"):
        rec.write("/world", {"tick": object()}, log_time_ns=1)


def test_close_is_idempotent_and_final(tmp_path):
    rec = Recorder(tmp_path / "run.mcap")
    rec.write("/world", {"tick": 0}, log_time_ns=1)
    rec.close()
    rec.close()
    with pytest.raises(ValueError, match="closed"):
        rec.write("/world", {"tick": 1}, log_time_ns=2)
    assert len(read_all(tmp_path / "run.mcap")) == 1


def test_flusher_saves_messages_while_the_writer_is_idle(tmp_path):
    path = tmp_path / "run.mcap"
    with Recorder(path, flush_s=0.05) as rec:
        for tick in range(10):
            rec.write("/world", {"tick": tick}, log_time_ns=tick)
        deadline = time.monotonic() + 10
        seen: list[LogMessage] = []
        while len(seen) < 10 and time.monotonic() < deadline:
            time.sleep(0.05)
            with pytest.warns(TornLogWarning):  # still open: no footer yet
                seen = list(iter_messages(path))
        assert [m.data["tick"] for m in seen] == list(range(10))


CHILD = """
import sys, time
from swarm.environment.log.recorder import Recorder
rec = Recorder(sys.argv[1], metadata={"run": "crash"}, flush_s=0.2)
t0 = time.monotonic()
tick = 0
while time.monotonic() - t0 < 30:
    rec.write("/world", {"tick": tick, "loads": [tick, 1, 2]}, log_time_ns=tick)
    rec.write("/robot/0/choice", {"tick": tick, "task": 1, "in_time": True}, log_time_ns=tick)
    tick += 1
    if tick % 20 == 0:  # a report, and a breath: the test reads all of it back thrice
        print(f"{time.monotonic() - t0:.4f} {tick}", flush=True)
        time.sleep(0.001)
"""


@pytest.mark.slow
def test_a_killed_run_keeps_what_was_flushed_and_recovers(tmp_path):
    path = tmp_path / "killed.mcap"
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]),
    }
    reports: list[tuple[float, int]] = []  # (child's clock, ticks fully written)
    with subprocess.Popen(
        [sys.executable, "-c", CHILD, str(path)], stdout=subprocess.PIPE, text=True, env=env
    ) as child:
        try:
            for line in child.stdout:
                elapsed_s, ticks = line.split()
                reports.append((float(elapsed_s), int(ticks)))
                if reports[-1][0] >= 1.5:
                    break
        finally:
            child.send_signal(signal.SIGKILL)
    assert reports and reports[-1][0] >= 1.5, "the child stopped before it was killed"
    killed_s, ticks_reported = reports[-1]  # the kill came after this report
    floor = max(n for t, n in reports if t <= killed_s - 0.5)
    assert floor > 0

    with pytest.warns(TornLogWarning, match=r"torn.*swarm log recover") as caught:
        got = list(iter_messages(path))
    assert len(caught) == 1
    ticks = [m.data["tick"] for m in got if m.topic == "/world"]
    assert ticks == list(range(len(ticks)))  # a prefix, nothing skipped
    assert floor <= len(ticks)
    assert floor < ticks_reported  # the bound is below what was written: it means something
    assert read_metadata(path) == {"run": {"run": "crash"}}

    fixed = tmp_path / "fixed.mcap"
    assert recover(path, fixed) == len(got)
    with open(fixed, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count == len(got)
        assert sum(1 for _ in reader.iter_messages()) == len(got)
    assert read_all(fixed) == got
    assert read_metadata(fixed) == read_metadata(path)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(cut=st.integers(min_value=0, max_value=10**6), extra=st.integers(0, 1))
def test_a_log_cut_anywhere_reads_as_a_prefix_and_recovers(cut, extra):
    with tempfile.TemporaryDirectory() as tmp:
        whole, torn, fixed = (Path(tmp) / n for n in ("whole.mcap", "torn.mcap", "fixed.mcap"))
        messages = [("/world", {"tick": i}) for i in range(300)] + MESSAGES * extra
        write_log(whole, messages, metadata={"a": 1}, chunk_size=512)
        data = whole.read_bytes()
        torn.write_bytes(data[: 8 + cut % (len(data) - 8)])
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            got = [(m.topic, m.data) for m in iter_messages(torn)]
        assert got == messages[: len(got)]
        assert [w.category for w in caught] == [TornLogWarning]
        assert caught[0].filename == __file__  # points at the reader's caller
        assert recover(torn, fixed) == len(got)
        assert [(m.topic, m.data) for m in read_all(fixed)] == got


json_values = st.one_of(
    st.integers(min_value=-(2**63), max_value=2**64),
    st.floats(allow_nan=False, allow_infinity=False),
    st.text(max_size=20),
)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.dictionaries(st.text(max_size=10), json_values, max_size=6), max_size=20))
def test_arbitrary_dicts_round_trip(messages):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "run.mcap"
        write_log(path, [("/any", m) for m in messages])
        assert [m.data for m in read_all(path)] == messages


def test_non_finite_floats_are_written_as_null(tmp_path):
    path = tmp_path / "run.mcap"
    write_log(path, [("/any", {"a": float("inf"), "b": float("nan"), "c": 1.5})])
    assert [m.data for m in read_all(path)] == [{"a": None, "b": None, "c": 1.5}]


def test_recover_refuses_to_overwrite_unless_told(tmp_path):
    src, dst = tmp_path / "run.mcap", tmp_path / "fixed.mcap"
    write_log(src)
    dst.write_bytes(b"precious")
    with pytest.raises(FileExistsError, match="fixed.mcap.*overwrite=True"):
        recover(src, dst)
    assert dst.read_bytes() == b"precious"
    assert recover(src, dst, overwrite=True) == len(MESSAGES)  # an intact source works too
    assert [(m.topic, m.data) for m in read_all(dst)] == MESSAGES
    with pytest.raises(ValueError, match="over its source"):
        recover(src, src, overwrite=True)
    assert not list(tmp_path.glob("*.partial"))


@pytest.mark.parametrize(
    ("content", "match"),
    [(None, "no such run log"), (b"", "empty"), (b"tick,load\n0,3\n", "not an MCAP run log")],
)
def test_a_path_that_is_no_log_says_so(tmp_path, content, match):
    path = tmp_path / "run.mcap"
    if content is not None:
        path.write_bytes(content)
    for read in (lambda: iter_messages(path), lambda: read_metadata(path)):  # no next()
        with pytest.raises(LogError, match=match) as error:
            read()
        assert "run.mcap" in str(error.value)
    with pytest.raises(LogError, match=match):
        recover(path, tmp_path / "fixed.mcap")


def test_a_forgotten_recorder_still_finishes_its_file(tmp_path):
    rec = Recorder(tmp_path / "run.mcap")
    rec.write("/world", {"tick": 0}, log_time_ns=1)
    del rec
    gc.collect()
    assert [m.data for m in read_all(tmp_path / "run.mcap")] == [{"tick": 0}]


def _log_bytes(path, fast: bool, many: bool) -> tuple[bytes, dict]:
    items = []
    for i in range(3000):  # several chunks, times out of order, a few topics
        topic = f"/robot/{i % 7}/choice" if i % 3 else "/world"
        items.append(
            (topic, {"tick": i, "task": i % 4, "in_time": True}, 10**9 + (i * 7919) % 3001)
        )
    recorder = Recorder(path, chunk_size=4096, flush_s=3600)  # no flush by the clock
    if not fast:
        recorder._add_message = recorder._writer.add_message  # the mcap library's own path
    if many:
        for k in range(0, len(items), 91):
            recorder.write_many(items[k : k + 91])
    else:
        for topic, body, t_ns in items:
            recorder.write(topic, body, log_time_ns=t_ns)
    digest = recorder.digest()
    recorder.close()
    return Path(path).read_bytes(), digest


@pytest.mark.parametrize("many", [False, True])
def test_the_fast_message_path_writes_the_same_bytes_as_mcap(tmp_path, many):
    """The recorder's own message appender (swarm.environment.log.mcap_append.MessageAppender) is in use,
    and gives the file the mcap writer's add_message gives, byte for byte, statistics and
    indexes included; write_many is write, record by record."""
    probe = Recorder(tmp_path / "probe.mcap")
    assert probe._add_message != probe._writer.add_message  # the fast path applies here
    probe.close()
    reference = _log_bytes(tmp_path / "slow.mcap", fast=False, many=False)
    assert _log_bytes(tmp_path / "fast.mcap", fast=True, many=many) == reference
    with open(tmp_path / "fast.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary.statistics.message_count == 3000
