"""The paper's policies: eqs. 1-3 and 5-9 with both selection rules, as docs/model.md reads them."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from swarm.environment.model import streams
from swarm.robot import automata, threshold
from swarm.robot import selection as core
from swarm.robot.policy import Feedback, RobotKeys
from swarm.robot.registry import REGISTRY, PolicySpec

K = 4
finite = st.floats(0.0, 1e4, allow_nan=False)


@given(
    p_rows=hnp.arrays(np.float64, (6, K), elements=st.floats(0.01, 1.0)),
    tasks=hnp.arrays(np.int64, (20, 6), elements=st.integers(-1, K - 1)),
    rewards=hnp.arrays(np.int8, (20, 6), elements=st.integers(0, 1)),
    lam=st.floats(0.01, 0.99),
)
def test_automata_rows_stay_on_the_simplex(p_rows, tasks, rewards, lam):
    p = p_rows / p_rows.sum(axis=1, keepdims=True)
    for task, reward in zip(tasks, rewards, strict=True):
        before = p
        p = automata.update_probabilities(p, task, reward, lam)
        assert np.all(p >= 0) and np.all(p <= 1)
        np.testing.assert_allclose(p.sum(axis=1), 1.0, atol=1e-12)
        unchanged = (reward == 0) | (task < 0)
        np.testing.assert_array_equal(p[unchanged], before[unchanged])  # inaction


def test_automata_reward_moves_toward_the_chosen_task():
    p = np.full((1, K), 0.25)
    p = automata.update_probabilities(p, np.array([2]), np.array([1]), 0.2)
    np.testing.assert_allclose(p[0], [0.2, 0.2, 0.4, 0.2])  # 0.25 + 0.2 * 0.75 = 0.4


@given(
    theta=hnp.arrays(np.float64, (5, K), elements=st.floats(1.0, 100.0)),
    performed=hnp.arrays(np.int64, (30, 5), elements=st.integers(-1, K - 1)),
    sigma=st.floats(0.0, 50.0),
)
def test_thresholds_stay_in_bounds(theta, performed, sigma):
    for task in performed:
        theta = threshold.update_thresholds(theta, task, sigma, 1.0, 100.0)
        assert np.all(theta >= 1.0) and np.all(theta <= 100.0)


def test_thresholds_fall_for_the_performed_task_and_rise_for_the_others():
    theta = np.array([[50.0, 50.0, 50.0, 1.0], [50.0, 50.0, 50.0, 100.0]])
    out = threshold.update_thresholds(theta, np.array([0, -1]), 1.0, 1.0, 100.0)
    np.testing.assert_array_equal(out, [[49.0, 51.0, 51.0, 2.0], [51.0, 51.0, 51.0, 100.0]])


@given(
    s=hnp.arrays(np.float64, (3, K), elements=finite),
    t=hnp.arrays(np.float64, (3, K), elements=st.floats(1, 100)),
)
def test_response_is_eq_1(s, t):
    T = threshold.response(s, t, 2.0)
    np.testing.assert_allclose(T, s**2 / (s**2 + t**2))
    assert np.all((T >= 0) & (T <= 1)) and np.all(T[s == 0] == 0)


def test_max_rule_takes_the_highest_and_idles_on_zero():
    keys = RobotKeys.make(0, np.arange(3), K)
    scores = np.array([[0.1, 0.7, 0.2, 0.0], [0.0, 0.0, 0.0, 0.0], [0.3, 0.3, 0.1, 0.3]])
    choice = core.select_max(scores, keys.tie_break, 0, may_idle=True)
    assert choice[0] == 1 and choice[1] == -1 and choice[2] in (0, 1, 3)


def test_max_rule_breaks_ties_uniformly():
    n = 40_000
    keys = RobotKeys.make(9, np.arange(n), K)
    choice = core.select_max(np.full((n, K), 0.25), keys.tie_break, 5, may_idle=False)
    counts = np.bincount(choice, minlength=K) / n
    assert np.all(np.abs(counts - 0.25) < 0.01)


def test_random_rule_samples_by_inversion_with_leftover_idle():
    n = 100_000
    keys = RobotKeys.make(4, np.arange(n), K)
    # RTM: sum T < 1, so the leftover mass 0.4 is "do nothing"
    choice = core.select_random(
        np.tile([0.1, 0.2, 0.0, 0.3], (n, 1)), keys.select, 1, may_idle=True
    )
    freq = np.array([np.mean(choice == j) for j in (-1, 0, 1, 2, 3)])
    np.testing.assert_allclose(freq, [0.4, 0.1, 0.2, 0.0, 0.3], atol=0.005)
    # RTM with sum T > 1 normalises by the sum; LA never idles
    choice = core.select_random(
        np.tile([1.0, 1.0, 0.0, 2.0], (n, 1)), keys.select, 2, may_idle=True
    )
    np.testing.assert_allclose(
        np.bincount(choice, minlength=K) / n, [0.25, 0.25, 0, 0.5], atol=0.005
    )
    choice = core.select_random(
        np.tile([0.5, 0.0, 0.25, 0.25], (n, 1)), keys.select, 3, may_idle=False
    )
    assert choice.min() >= 0
    np.testing.assert_allclose(
        np.bincount(choice, minlength=K) / n, [0.5, 0, 0.25, 0.25], atol=0.005
    )


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**63 - 1),
    algorithm=st.sampled_from(REGISTRY.names()),
    selection=st.sampled_from(["max", "random"]),
    robot=st.integers(0, 7),
    run=st.integers(0, 2),
    tick=st.integers(0, 1000),
)
def test_one_robot_call_equals_its_row_of_the_batch(seed, algorithm, selection, robot, run, tick):
    spec = PolicySpec.make(algorithm, {"selection": selection} if RULED(algorithm) else None)
    pol, params = spec.policy, spec.params
    batch_keys = RobotKeys.make(seed, np.arange(8), K, run=np.arange(3))
    one_keys = RobotKeys.make(seed, np.array([robot]), K, run=run)
    batch_state = pol.initial_state(params, batch_keys)
    one_state = pol.initial_state(params, one_keys)
    np.testing.assert_array_equal(one_state[0], batch_state[run, robot])
    rng = np.random.default_rng(seed % 1000)
    for t in range(tick, tick + 3):
        stimulus = rng.uniform(0, 200, size=(3, 8, K)) * (rng.uniform(size=(3, 8, K)) > 0.2)
        batch_choice = pol.choose_task(params, batch_state, stimulus, batch_keys, t)
        one_choice = pol.choose_task(params, one_state, stimulus[run, robot][None], one_keys, t)
        assert one_choice[0] == batch_choice[run, robot]
        reward = (rng.uniform(size=(3, 8)) > 0.5).astype(np.int8) * (batch_choice >= 0)
        performed = np.where(rng.uniform(size=(3, 8)) > 0.3, batch_choice, -1)
        batch_fb = Feedback(performed, batch_choice, reward)
        one_fb = Feedback(*(x[run, robot][None] for x in (performed, batch_choice, reward)))
        batch_state = pol.learn(params, batch_state, batch_fb)
        one_state = pol.learn(params, one_state, one_fb)
        np.testing.assert_array_equal(one_state[0], batch_state[run, robot])


def RULED(name: str) -> bool:
    return "selection" in {f for f in REGISTRY.get(name).params.__dataclass_fields__}


@settings(max_examples=60, deadline=None)
@given(
    scores=hnp.arrays(
        np.float64, (3, K), elements=st.sampled_from([0.0, 0.25, 0.5, 0.9, 1.0, 2.0])
    ),
    performed=hnp.arrays(np.int64, (3,), elements=st.integers(-1, K - 1)),
    reward=hnp.arrays(np.int8, (3,), elements=st.integers(0, 1)),
    may_idle=st.booleans(),
    tick=st.integers(0, 10**6),
)
def test_the_compact_path_for_few_robots_equals_the_batch_path(
    scores, performed, reward, may_idle, tick
):
    """A robot process takes the compact path, the simulator the batch path: same bits."""
    big = 200  # rows: past SMALL_CELLS, so the batch path runs
    keys = RobotKeys.make(3, np.arange(big * 3), K)
    small_keys = RobotKeys.make(3, np.arange(3), K)
    tiled = np.tile(scores, (big, 1))
    for select, key, small_key in (
        (core.select_max, keys.tie_break, small_keys.tie_break),
        (core.select_random, keys.select, small_keys.select),
    ):
        np.testing.assert_array_equal(
            select(scores, small_key, tick, may_idle), select(tiled, key, tick, may_idle)[:3]
        )
    theta = np.tile(np.array([[1.0, 50.0, 99.5, 100.0]]), (3, 1)) + scores
    np.testing.assert_array_equal(
        threshold.update_thresholds(theta, performed, 1.0, 1.0, 100.0),
        threshold.update_thresholds(
            np.tile(theta, (big, 1)), np.tile(performed, big), 1.0, 1.0, 100.0
        )[:3],
    )
    p = (scores + 0.1) / (scores + 0.1).sum(axis=1, keepdims=True)
    np.testing.assert_array_equal(
        automata.update_probabilities(p, performed, reward, 0.2),
        automata.update_probabilities(
            np.tile(p, (big, 1)), np.tile(performed, big), np.tile(reward, big), 0.2
        )[:3],
    )


# A robot process's (1, K) call takes the Python-float path; the same input through the numpy
# path must give the same bits, edge values included (ties, zeros, signed zeros, inf, NaN).
edgy = st.sampled_from([0.0, -0.0, 0.25, 0.5, 1.0, 1e-300, 1e300, np.inf, -np.inf, np.nan])


@settings(max_examples=300, deadline=None)
@given(
    scores=hnp.arrays(
        np.float64, st.sampled_from([(1, K), (3, K), (2, 2, 3), (1, 1)]), elements=edgy
    ),
    may_idle=st.booleans(),
    tick=st.integers(0, 2**40),
    seed=st.integers(0, 2**63 - 1),
)
def test_the_python_float_path_of_one_robot_equals_the_numpy_path(scores, may_idle, tick, seed):
    lead, n_tasks = scores.shape[:-1], scores.shape[-1]
    ids = np.arange(int(np.prod(lead))).reshape(lead) if lead else np.array(0)
    tie_key = streams.stream_key(seed, 0, streams.Purpose.TIE_BREAK, robot=ids[..., None],
                                 task=np.arange(n_tasks))  # fmt: skip
    key = streams.stream_key(seed, 0, streams.Purpose.SELECT, robot=ids)
    for tiny, small, k in (
        (core._select_max_tiny, core._select_max_small, tie_key),
        (core._select_random_tiny, core._select_random_small, key),
    ):
        fast = tiny(scores, k, tick, may_idle)
        if fast is not None:  # None: it hands a NaN to the numpy path
            np.testing.assert_array_equal(fast, small(scores, k, tick, may_idle))
            assert fast.dtype == np.int64 and fast.shape == lead
    finite_scores = np.nan_to_num(scores, nan=0.5, posinf=7.0, neginf=0.0)
    for tiny, small, k in (
        (core._select_max_tiny, core._select_max_small, tie_key),
        (core._select_random_tiny, core._select_random_small, key),
    ):
        np.testing.assert_array_equal(
            tiny(finite_scores, k, tick, may_idle), small(finite_scores, k, tick, may_idle)
        )


@settings(max_examples=300, deadline=None)
@given(
    state=hnp.arrays(np.float64, st.sampled_from([(1, K), (3, K), (2, 1)]), elements=edgy),
    data=st.data(),
    sigma=st.sampled_from([0.0, 0.5, 1.0, 3.0]),
    lam=st.floats(0.01, 0.99),
)
def test_the_python_float_learning_of_one_robot_equals_the_numpy_path(state, data, sigma, lam):
    lead, n_tasks = state.shape[:-1], state.shape[-1]
    task = data.draw(hnp.arrays(np.int64, lead, elements=st.integers(-1, n_tasks - 1)))
    reward = data.draw(hnp.arrays(np.int8, lead, elements=st.integers(0, 1)))
    m = 64 // state.size + 1  # copies along the first axis: past the small paths
    tiled, tasks, rewards = (np.concatenate([x] * m, axis=0) for x in (state, task, reward))
    rows = lead[0]
    np.testing.assert_array_equal(
        threshold.update_thresholds(state, task, sigma, 1.0, 100.0),
        threshold.update_thresholds(tiled, tasks, sigma, 1.0, 100.0)[:rows],
    )
    np.testing.assert_array_equal(
        automata.update_probabilities(state, task, reward, lam),
        automata.update_probabilities(tiled, tasks, rewards, lam)[:rows],
    )
    out = state.copy()  # out= updates in place and returns it
    assert threshold.update_thresholds(out, task, sigma, 1.0, 100.0, out=out) is out
