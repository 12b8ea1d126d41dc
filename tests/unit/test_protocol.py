"""The wire's schemas: valid messages round-trip; anything else is a ProtocolError, never a crash."""

from __future__ import annotations

import math

import msgpack
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarm.environment.hub.membership import AGAIN, INVITE_EVERY_S, JOINED, Membership
from swarm.environment.hub.rejections import Rejections
from swarm.environment.log.digest import LogDigest
from swarm.environment.model.ids import format_ids
from swarm.environment.wire import protocol as wire
from tests.strategies import LIMITS, VALID, msgpack_values, near_valid_maps


@pytest.mark.parametrize("msg", VALID, ids=lambda m: type(m).__name__)
def test_valid_messages_round_trip(msg):
    assert type(msg).decode(msg.encode(), LIMITS) == msg


def _body(msg, **changes) -> bytes:
    body = {**msg.__dict__, "v": wire.VERSION, **changes}
    return msgpack.packb(body, use_bin_type=True)


CHOICE = VALID[1]


@pytest.mark.parametrize(
    "payload,code",
    [
        (b"\xc1", "not_msgpack"),
        (msgpack.packb([1, 2]), "not_map"),
        (_body(CHOICE, v=1), "bad_version"),
        (_body(CHOICE, extra=1), "unknown_key"),
        (msgpack.packb({"v": wire.VERSION, "tick": 1}), "missing_field"),
        (_body(CHOICE, task="zero"), "wrong_type"),
        (_body(CHOICE, task=True), "wrong_type"),
        (_body(CHOICE, task=4), "out_of_range"),  # tasks 0..3
        (_body(CHOICE, robot=10), "out_of_range"),  # robots 0..9
        (_body(CHOICE, tick=-1), "out_of_range"),
        (_body(CHOICE, state=[1.0, 2.0, 3.0]), "wrong_length"),
        (_body(CHOICE, state=[1.0, math.nan, 3.0, 4.0]), "out_of_range"),
        (_body(CHOICE, state=[1.0, math.inf, 3.0, 4.0]), "out_of_range"),
        (_body(CHOICE, state=["a", "b", "c", "d"]), "wrong_type"),
        (_body(CHOICE, obs_delay_ms=-1.0), "out_of_range"),
        (b"\x00" * (wire.MAX_PAYLOAD + 1), "too_large"),
    ],
)
def test_a_bad_payload_is_refused_with_its_code(payload, code):
    with pytest.raises(wire.ProtocolError) as raised:
        wire.Choice.decode(payload, LIMITS)
    assert raised.value.code == code


@pytest.mark.parametrize(
    "fault,detail,code",
    [
        ("policy", {"error": "x", "robot": 2}, "unknown_key"),  # once crashed the environment
        ("policy", {"error": "x", "kind": "x", "tick": 1}, "unknown_key"),
        ("policy", {"error": 5}, "wrong_type"),
        ("policy", "a string", "wrong_type"),
        ("loss", {"message": "obs"}, "out_of_range"),  # losses are the environment's to inject
    ],
)
def test_a_report_detail_has_known_keys_only(fault, detail, code):
    with pytest.raises(wire.ProtocolError) as raised:
        wire.Report.decode(_body(VALID[3], fault=fault, detail=detail), LIMITS)
    assert raised.value.code == code


def test_huge_ids_and_texts_are_refused():
    hello = VALID[0]
    for robot in (10**10, 2**63 - 1, -1):
        with pytest.raises(wire.ProtocolError, match="robot"):
            wire.Hello.decode(_body(hello, robot=robot), LIMITS)
    with pytest.raises(wire.ProtocolError) as raised:
        wire.Hello.decode(_body(hello, host="x" * 5000), LIMITS)
    assert raised.value.code == "too_long"
    # any id below the hard cap is readable, so the environment can refuse it by name
    assert wire.Hello.decode(_body(hello, robot=7), wire.Limits(n_robots=5)).robot == 7


def test_keys_and_their_ids():
    assert wire.parse_robot_key("swarm/r/robot/12/choice") == (12, "choice")
    assert wire.parse_robot_key("swarm/r/alive/3") == (3, "alive")
    for key in ("swarm/r/robot/x/choice", "swarm/r/robot/99999999/hello", "swarm/r/robot/١/hello"):
        with pytest.raises(wire.ProtocolError):
            wire.parse_robot_key(key)
    with pytest.raises(wire.ProtocolError) as raised:
        wire.decode_from_robot("swarm/r/robot/4/choice", CHOICE.encode(), LIMITS)
    assert raised.value.code == "id_mismatch"  # choice of robot 3 on robot 4's key


payloads = (
    st.binary(max_size=200)
    | msgpack_values.map(lambda v: msgpack.packb(v, use_bin_type=True))
    | near_valid_maps()
)


@settings(max_examples=600, suppress_health_check=[HealthCheck.too_slow])
@given(payload=payloads, cls=st.sampled_from(list(wire.BY_KIND.values())))
def test_no_payload_makes_decode_raise_anything_but_a_protocol_error(payload, cls):
    for limits in (None, LIMITS):
        try:
            msg = cls.decode(payload, limits)
        except wire.ProtocolError as err:
            assert err.code and str(err)
            continue
        assert isinstance(msg, cls)
        assert type(msg).decode(msg.encode(), limits) == msg  # what passes is well formed


def _both_paths(cls, payload, limits):
    """(fast, generic) outcome of decoding ``payload``: the message, or the error's code."""
    outcomes = []
    for fast in (True, False):
        saved = dict(wire._FAST_DECODE)
        if not fast:
            wire._FAST_DECODE.clear()
        try:
            outcomes.append(cls.decode(payload, limits))
        except wire.ProtocolError as err:
            outcomes.append(err.code)
        finally:
            wire._FAST_DECODE.update(saved)
    return outcomes


per_tick = st.sampled_from([m for m in VALID if type(m) in wire._FAST_DECODE])


@st.composite
def per_tick_bodies(draw):
    """A valid observation or choice, some fields replaced by edge values or random ones."""
    msg = draw(per_tick)
    body = {**msg.__dict__, "v": wire.VERSION}
    edge = st.sampled_from(
        [-1, 0, 1, 2, 3, 4, 9, 10, 2**62, 2**62 + 1, 2**63 - 1, -(2**63), 0.0, -0.0, 1.5,
         math.inf, -math.inf, math.nan, 3_600_000.0, 3_600_001, True, False, None, "1",
         [], [1.0] * 4, [1, 2, 3, 4], [0.0, -1.0, 2.0, 3.0], [math.inf] * 4, [1.0] * 5,
         [1.0, "a", 2.0, 3.0], [True] * 4, 3.0]
    )  # fmt: skip
    for name in draw(st.lists(st.sampled_from(sorted(body) + ["extra"]), max_size=3)):
        action = draw(st.sampled_from(("edge", "random", "drop")))
        if action == "drop":
            body.pop(name, None)
        else:
            body[name] = draw(edge if action == "edge" else msgpack_values)
    return type(msg), msgpack.packb(body, use_bin_type=True)


@settings(max_examples=600, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=per_tick_bodies(), payload=payloads)
def test_the_inline_checks_of_obs_and_choice_agree_with_the_schemas(case, payload):
    """swarm.environment.wire.protocol's inline decode of the per-tick messages accepts exactly what the
    field schemas accept, with the same values (and leaves the refusals to them)."""
    cls, near = case
    for data in (near, payload):
        for limits in (None, LIMITS, wire.Limits(n_tasks=2, n_robots=4)):
            fast, generic = _both_paths(cls, data, limits)
            assert fast == generic
            if isinstance(fast, wire.Message):
                assert fast.__dict__ == generic.__dict__
                assert [type(v) for v in fast.__dict__.values()] == [
                    type(v) for v in generic.__dict__.values()
                ]


# --- membership, rejections, the digest -------------------------------------------------------


def test_membership_admits_token_holders_once_and_refuses_claimants():
    m = Membership(capacity=3)
    assert m.admit(1, 11, {"pid": 1, "host": "a"})[0] == "no_token"
    m.token(1, alive=True)
    m.token(7, alive=True)  # outside the run: ignored
    assert m.admit(1, 11, {"pid": 1, "host": "a"}) == (JOINED, None)
    assert m.admit(1, 11, {"pid": 1, "host": "a"}) == (AGAIN, None)
    code, reason = m.admit(1, 12, {"pid": 2, "host": "b"})
    assert code == "id_taken" and "pid 1 on a" in reason and m.members[1]["nonce"] == 11
    assert m.admit(7, 1, {})[0] == "unknown_id" and m.admit(-1, 1, {})[0] == "unknown_id"
    assert m.is_member(1, 11) and not m.is_member(1, 12) and not m.is_member(2, 11)
    m.kill(1)
    assert m.admit(1, 13, {"pid": 3, "host": "c"})[0] == "killed"
    assert "nonce" not in m.record()[1]


def test_a_robot_that_left_rejoins_and_its_timeline_says_so():
    m = Membership(capacity=3, version="1.0")
    m.token(2, alive=True)
    info = {"pid": 5, "host": "b", "version": "1.0", "address": "10.0.0.2", "joined_tick": 0}
    assert m.admit(2, 21, info) == (JOINED, None)
    assert not m.rejoining(2, 21)  # a member
    assert m.remove(2, tick=40, reason="liveliness token gone")
    assert m.rejoining(2, 21) and not m.rejoining(2, 22)  # only its last process is recognised
    assert m.invite(2, now_s=10.0) and not m.invite(2, now_s=10.0 + INVITE_EVERY_S / 2)
    assert m.invite(2, now_s=10.0 + INVITE_EVERY_S)
    again = {**info, "joined_tick": 45, "rejoin": True, "restart": "fresh"}
    assert m.admit(2, 21, again) == (JOINED, None)
    timeline = m.record()[2]["timeline"]
    assert [e["event"] for e in timeline] == ["join", "leave", "join"]
    assert [e["tick"] for e in timeline] == [0, 40, 45]
    assert timeline[2]["rejoin"] and timeline[2]["restart"] == "fresh"
    assert timeline[0]["address"] == "10.0.0.2" and "nonce" not in timeline[0]
    assert m.record()[2]["joined_tick"] == 45 and "nonce" not in m.record()[2]
    assert not m.invite(1, now_s=99.0)  # never joined: nothing to rejoin
    m.kill(2, tick=50)
    assert not m.rejoining(2, 21) and m.timeline[2][-1]["reason"] == "crashed (injected)"
    assert m.missing() == [0, 1, 2]


def test_another_swarm_version_is_refused_naming_both():
    m = Membership(capacity=2, version="1.0")
    m.token(0, alive=True)
    code, reason = m.admit(0, 1, {"pid": 1, "host": "a", "version": "0.9"})
    assert code == "bad_version" and "swarm 1.0" in reason and "swarm 0.9" in reason


def test_id_ranges_read_as_a_human_would_write_them():
    assert format_ids([0, 1, 2, 5, 7, 8]) == "0-2,5,7-8"
    assert format_ids([3]) == "3" and format_ids([]) == ""


def test_a_hello_of_another_wire_version_is_read_only_to_say_why():
    old = msgpack.packb({"v": 2, "robot": 4, "nonce": 9, "version": "0.0.1", "pid": 1})
    assert wire.peek_hello(old) == {"robot": 4, "nonce": 9, "v": 2, "version": "0.0.1"}
    for bad in (b"\xc1", msgpack.packb([1]), msgpack.packb({"v": 2, "robot": "4"}), b"x" * 70000):
        assert wire.peek_hello(bad) is None
    with pytest.raises(wire.ProtocolError) as err:
        wire.Hello.decode(old)
    assert err.value.code == "bad_version"
    refuse = msgpack.packb({"v": 99, "robot": 4, "nonce": 9, "reason": "wire version mismatch"})
    assert wire.Refuse.decode(refuse).reason == "wire version mismatch"  # any version reads it


@pytest.mark.parametrize("run_id", ["lab1", "a", "lab-1.b_2", "x" * 64])
def test_run_ids_that_name_a_run(run_id):
    assert wire.check_run_id(run_id) == run_id


@pytest.mark.parametrize("run_id", ["lab 1", "", "-x", "a/b", "a*", "x" * 65, "é", None, 3])
def test_run_ids_that_cannot(run_id):
    with pytest.raises(ValueError, match="a run id uses"):
        wire.check_run_id(run_id)


def test_rejections_are_bounded_whatever_strangers_send():
    r = Rejections(window_s=1.0)
    for i in range(10_000):
        r.add(None, f"kind{i}", "wrong_type", "x" * 1000, tick=5, now_s=100.0 + i * 1e-5)
        r.add(2, "choice", "not_member" if i % 2 else "long_gone", "why", tick=5, now_s=100.0)
    assert r.due(100.5) == []
    closed = r.due(101.2)
    assert len(closed) == 2  # one window per sender and kind ("other" for invented kinds)
    by = {sender: detail for _, sender, detail in closed}
    assert by[None]["count"] == 10_000 and by[None]["message"] == "other"
    assert len(by[None]["examples"]["wrong_type"]) <= 200
    assert by[2]["codes"] == {"long_gone": 5000, "not_member": 5000}
    assert r.drain(102.0) == []


def test_the_digest_sees_every_byte_and_frame():
    def digest(*messages, meta=None):
        d = LogDigest()
        for name, values in (meta or {}).items():
            d.metadata(name, values)
        for m in messages:
            d.message(*m)
        return d.hexdigest()

    base = digest(("/a", 1, b"xy"), ("/b", 2, b"z"), meta={"run": {"seed": "1"}})
    assert base == digest(("/a", 1, b"xy"), ("/b", 2, b"z"), meta={"run": {"seed": "1"}})
    for changed in (
        digest(("/a", 1, b"xy"), ("/b", 2, b"Z"), meta={"run": {"seed": "1"}}),
        digest(("/a", 1, b"x"), ("/b", 2, b"yz"), meta={"run": {"seed": "1"}}),  # bytes moved
        digest(("/a", 1, b"xy"), ("/b", 3, b"z"), meta={"run": {"seed": "1"}}),
        digest(("/b", 2, b"z"), ("/a", 1, b"xy"), meta={"run": {"seed": "1"}}),  # reordered
        digest(("/a", 1, b"xy"), meta={"run": {"seed": "1"}}),  # one lost
        digest(("/a", 1, b"xy"), ("/b", 2, b"z"), meta={"run": {"seed": "2"}}),
    ):
        assert changed != base


@pytest.mark.parametrize("msg", VALID, ids=lambda m: type(m).__name__)
def test_encode_writes_the_fields_in_order_then_the_version(msg):
    """The wire bytes are the msgpack map of the dataclass's fields, in order, then "v",
    whether the message was built or decoded (on either decode path)."""
    import dataclasses

    body = {f.name: getattr(msg, f.name) for f in dataclasses.fields(msg)}
    reference = msgpack.packb({**body, "v": wire.VERSION}, use_bin_type=True)
    assert msg.encode() == reference
    fast, generic = _both_paths(type(msg), reference, LIMITS)
    assert fast.encode() == generic.encode() == reference


@given(
    tick=st.integers(0, wire.MAX_TICK),
    robot=st.integers(0, wire.MAX_ROBOTS - 1),
    loads=st.lists(st.floats(0.0, 1e300), min_size=1, max_size=8),
    feedback=st.tuples(
        st.integers(-1, 10**9), st.integers(-1, 7), st.integers(0, 1), st.integers(-1, 7)
    ),
    tag=st.integers(0, 2**63 - 1),
)
def test_the_hubs_observation_packing_is_the_messages_encoding(tick, robot, loads, feedback, tag):
    assert (
        wire.Obs.pack(tick, robot, loads, feedback, tag)
        == wire.Obs(tick, robot, loads, *feedback, tag).encode()
    )


@given(
    st.lists(
        st.tuples(st.sampled_from(["/a", "/b/c", "/é"]), st.integers(0, 2**64 - 1), st.binary()),
        max_size=20,
    )
)
def test_a_batch_of_messages_digests_as_one_by_one(records):
    one, batch = LogDigest(), LogDigest()
    for r in records:
        one.message(*r)
    batch.messages(records)
    assert batch.hexdigest() == one.hexdigest() and batch.count == one.count == len(records)
