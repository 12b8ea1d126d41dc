"""The real handlers of a real environment node and a real robot node, on real Zenoh sessions,
fed anything at all: no exception escapes, and nothing a stranger sends gets in."""

from __future__ import annotations

import msgpack
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from swarm.environment.bus import session as bus
from swarm.environment.hub.emulation import Emulation
from swarm.environment.hub.node import EnvironmentNode
from swarm.environment.log.recorder import Recorder
from swarm.environment.wire import protocol as wire
from swarm.orchestrator.config import RunConfig
from swarm.robot import node as robot_node
from tests.strategies import NONCE, msgpack_values, near_valid_bodies, near_valid_maps

RUN = "hostile"


class Sample:
    """What a FifoChannel hands a handler: a key expression and a payload."""

    def __init__(self, key: str, payload: bytes) -> None:
        self.key_expr, self._payload = key, payload

    @property
    def payload(self):
        return self

    def to_bytes(self) -> bytes:
        return self._payload


@pytest.fixture(scope="module")
def hub(tmp_path_factory):
    port = bus.free_tcp_port()
    endpoint = bus.endpoint("127.0.0.1", port)
    router = bus.open_session(bus.make_config("router", listen=[endpoint]))
    client = bus.open_session(bus.make_config("client", connect=[endpoint]))
    cfg = RunConfig(robots=4)
    recorder = Recorder(tmp_path_factory.mktemp("log") / "hostile.mcap")
    node = EnvironmentNode(router, RUN, cfg.to_dict(), Emulation(lockstep=True), recorder)
    for robot in range(2):
        node.membership.token(robot, alive=True)
    try:
        yield node, client
    finally:
        node.close()
        recorder.close()
        client.close()
        router.close()


robot_ids = st.sampled_from(["0", "1", "1", "3", "4", "99", "-1", "x", "0007", "99999999999"])
kinds = st.sampled_from(["hello", "choice", "report", "welcome", "obs", "kill", "zzz"])
keys = st.builds(lambda r, k: f"swarm/{RUN}/robot/{r}/{k}", robot_ids, kinds) | st.sampled_from(
    [f"swarm/{RUN}/robot", f"swarm/{RUN}/robot/0", f"swarm/{RUN}/alive/1", "elsewhere"]
)
payloads = (
    st.binary(max_size=200)
    | msgpack_values.map(lambda v: msgpack.packb(v, use_bin_type=True))
    | near_valid_maps()
)


def _on_its_key(prefix: str):
    """A near-valid message on the key its own robot field names: it meets the door's checks."""

    def pair(kind_body):
        kind, body = kind_body
        return f"{prefix}/{body.get('robot')}/{kind}", msgpack.packb(body, use_bin_type=True)

    return near_valid_bodies().map(pair)


samples = st.tuples(keys, payloads) | _on_its_key(f"swarm/{RUN}/robot")


@settings(max_examples=400, deadline=None, suppress_health_check=list(HealthCheck))
@given(messages=st.lists(samples, min_size=1, max_size=8))
@example(  # always: a member's hello and its choice, so the property also covers what gets in
    messages=[
        (
            f"swarm/{RUN}/robot/0/hello",
            wire.Hello(0, 1, "h", wire.software_version(), NONCE).encode(),
        ),
        (f"swarm/{RUN}/robot/0/choice", wire.Choice(0, 0, 1, [1.0] * 4, 0, 0, NONCE).encode()),
    ]
)
def test_the_environment_handlers_never_raise(hub, messages):
    node, _ = hub
    for key, payload in messages:
        node.handle(Sample(key, payload))
    node.flush_log()
    assert set(node.membership.members) <= {0, 1}  # only token holders of the run's ids
    assert all(m["nonce"] == NONCE for m in node.membership.members.values())
    assert all(0 <= r < 4 for r in node.counters.per_robot)  # strangers share one bucket


def test_the_environment_steps_on_after_anything(hub):
    node, _ = hub
    for _ in range(3):
        node.step()  # lockstep with its members silent: each tick closes at its timeout or at once
    assert node.tick >= 2 and (node.loads >= 0).all()


@pytest.fixture(scope="module")
def robot(hub):
    node, client = hub
    robot = robot_node.RobotNode(client, RUN, 1)
    robot.run_state.nonce = NONCE  # the strategies' nonce, so that some messages are for it
    welcome = wire.Welcome(1, 7, robot.run_state.nonce, RunConfig().to_dict() | {"faults": {}})
    robot._welcome(welcome)
    assert robot.run_state.params is not None
    robot.decided, act = [], robot._act  # count decisions: a rejoin may move last_tick back

    def counted_act(obs, delay_ms):
        before = robot.run_state.last_tick
        act(obs, delay_ms)
        if robot.run_state.last_tick != before:
            robot.decided.append(obs.tick)

    robot._act = counted_act
    try:
        yield robot
    finally:
        robot.close()


robot_kinds = st.sampled_from(["welcome", "refuse", "obs", "kill", "control", "other"])
robot_keys = st.builds(lambda r, k: f"swarm/{RUN}/to/{r}/{k}", robot_ids, robot_kinds)


@settings(max_examples=400, deadline=None, suppress_health_check=list(HealthCheck))
@given(
    messages=st.lists(st.tuples(robot_keys, payloads) | _on_its_key(f"swarm/{RUN}/to"), max_size=8)
)
@example(messages=[(f"swarm/{RUN}/to/1/obs", wire.Obs(8, 1, [1.0] * 4, -1, -1, 0, -1).encode())])
def test_the_robot_handlers_never_raise(robot, messages, kills):
    for key, payload in messages:
        before = len(kills)
        try:
            robot._dispatch(Sample(key, payload))
        except robot_node.Refused:  # the one way out: a refusal of this very process
            run = robot.run_state
            refuse = wire.Refuse.decode(payload, run.limits)
            assert key.endswith("/refuse") and (refuse.robot, refuse.nonce) == (1, run.nonce)
            continue
        if len(kills) > before:  # it killed itself: only on a valid kill that names it
            assert key.endswith("/kill")
            assert wire.Kill.decode(payload, robot.run_state.limits).robot == 1


@pytest.fixture(scope="module")
def kills():
    """Record the robot's self-kill instead of dying: a valid kill for robot 1 may be drawn."""
    killed = []
    mp = pytest.MonkeyPatch()
    mp.setattr(robot_node.os, "kill", lambda pid, sig: killed.append((pid, sig)))
    yield killed
    mp.undo()


def test_the_strategies_reach_past_the_doors(hub, robot):
    """The properties above are only as good as what gets through: members were admitted
    and choices counted, and the robot took observations."""
    node, _ = hub
    assert node.counters.joins >= 1
    assert 8 in robot.decided  # it decided on an observation (tick 8 is the next after 7)
