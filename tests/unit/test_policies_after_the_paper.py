"""The built-in policies beyond the paper: L_R-P, L_R-epsilon-P, the ant rule, proportional.

Their invariants as Hypothesis properties (probabilities on the simplex, the ant's
commitment a marked task or none, choices only among tasks with load), and their
update rules against the textbook formulas.
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from swarm.robot import ant, automata
from swarm.robot.errors import PolicyConfigError
from swarm.robot.policy import Feedback, RobotKeys
from swarm.robot.registry import PolicySpec

K = 4
simplex_rows = hnp.arrays(np.float64, (6, K), elements=st.floats(0.01, 1.0)).map(
    lambda p: p / p.sum(axis=1, keepdims=True)
)


@settings(max_examples=80, deadline=None)
@given(
    p=simplex_rows,
    tasks=hnp.arrays(np.int64, (30, 6), elements=st.integers(-1, K - 1)),
    rewards=hnp.arrays(np.int8, (30, 6), elements=st.integers(0, 1)),
    name=st.sampled_from(["lrp", "lrep"]),
    lam=st.floats(0.01, 0.99),
    epsilon=st.floats(0.01, 0.99),
)
def test_reward_penalty_rows_stay_on_the_simplex(p, tasks, rewards, name, lam, epsilon):
    values = {"learning_rate": lam} | ({"epsilon": epsilon} if name == "lrep" else {})
    spec = PolicySpec.make(name, values)
    for task, reward in zip(tasks, rewards, strict=True):
        reward = reward * (task >= 0)
        before = p
        p = spec.policy.learn(spec.params, p, Feedback(np.full(6, -1), task, reward))
        assert np.all(p >= 0) and np.all(p <= 1)
        np.testing.assert_allclose(p.sum(axis=1), 1.0, atol=1e-12)
        idle = task < 0
        np.testing.assert_array_equal(p[idle], before[idle])
        rows = np.flatnonzero(~idle)
        chosen = before[rows, task[rows]], p[rows, task[rows]]
        up = reward[rows] == 1
        assert np.all(chosen[1][up] >= chosen[0][up])  # a reward moves toward the task
        assert np.all(chosen[1][~up] <= chosen[0][~up])  # a penalty moves away from it


def test_reward_penalty_steps_are_the_textbook_ones():
    p = np.array([[0.25, 0.25, 0.25, 0.25], [0.25, 0.25, 0.25, 0.25], [0.4, 0.2, 0.3, 0.1]])
    task, reward = np.array([2, 2, -1]), np.array([1, 0, 0])
    out = automata.update_reward_penalty(p, task, reward, 0.2, 0.2)
    np.testing.assert_allclose(out[0], [0.2, 0.2, 0.4, 0.2])  # as L_R-I on a reward
    b = 0.2  # penalty: p_i (1 - b); others b / (K - 1) + (1 - b) p_k
    np.testing.assert_allclose(out[1], [b / 3 + 0.8 * 0.25] * 2 + [0.8 * 0.25, b / 3 + 0.2])
    np.testing.assert_array_equal(out[2], p[2])
    eps = PolicySpec.make("lrep", {"learning_rate": 0.2, "epsilon": 0.1})
    assert eps.params.penalty_rate() == pytest.approx(0.02)
    one = automata.update_reward_penalty(np.ones((1, 1)), np.array([0]), np.array([0]), 0.2, 0.2)
    np.testing.assert_array_equal(one, [[1.0]])  # K = 1: nowhere else to go


@settings(max_examples=50, deadline=None)
@given(
    p=simplex_rows,
    task=hnp.arrays(np.int64, (6,), elements=st.integers(-1, K - 1)),
    lam=st.floats(0.01, 0.99),
)
def test_on_a_reward_reward_penalty_is_reward_inaction_bit_for_bit(p, task, lam):
    reward = (task >= 0).astype(np.int8)
    np.testing.assert_array_equal(
        automata.update_reward_penalty(p, task, reward, lam, lam),
        automata.update_probabilities(p, task, reward, lam),
    )


@settings(max_examples=80, deadline=None)
@given(
    credited=hnp.arrays(np.int64, (20, 7), elements=st.integers(-1, K - 1)),
    rewards=hnp.arrays(np.int8, (20, 7), elements=st.integers(0, 1)),
    stimuli=hnp.arrays(np.float64, (20, 7, K), elements=st.sampled_from([0.0, 0.4, 3.0, 250.0])),
    leave=st.floats(0.0, 1.0),
    join=st.sampled_from(ant.JOINS),
    seed=st.integers(0, 2**63 - 1),
)
def test_the_ant_is_on_one_task_or_none_and_joins_only_tasks_with_load(
    credited, rewards, stimuli, leave, join, seed
):
    spec = PolicySpec.make("ant", {"leave": leave, "join": join})
    keys = RobotKeys.make(seed, np.arange(7), K)
    state = spec.policy.initial_state(spec.params, keys)
    assert np.all(state == 0)
    for tick, (c, r, s) in enumerate(zip(credited, rewards, stimuli, strict=True)):
        choice = spec.policy.choose_task(spec.params, state, s, keys, tick)
        assert np.all((choice >= -1) & (choice < K))
        picked = choice >= 0
        assert np.all(s[picked, choice[picked]] > 0)  # never a task that shows no load
        assert np.all(picked == (s.sum(axis=1) > 0))  # idle only when nothing is perceived
        on = state.max(axis=1) > 0
        stay = on & (s[np.arange(7), state.argmax(axis=1)] > 0) & (state.max(axis=1) == ant.ON)
        np.testing.assert_array_equal(choice[stay], state.argmax(axis=1)[stay])
        r = r * (c >= 0)
        state = spec.policy.learn(spec.params, state, Feedback(c, c, r))
        assert set(np.unique(state)) <= {0.0, ant.SURPLUS, ant.ON}
        assert np.all((state > 0).sum(axis=1) == (c >= 0))  # one task marked, the credited
        marked = c >= 0
        np.testing.assert_array_equal(state[marked, c[marked]], np.where(r[marked], 1.0, 0.5))


def test_a_robot_told_of_surplus_leaves_with_probability_leave():
    n = 40_000
    spec = PolicySpec.make("ant", {"leave": 0.1})
    keys = RobotKeys.make(3, np.arange(n), K)
    state = np.zeros((n, K))
    state[:, 1] = ant.SURPLUS
    s = np.tile([100.0, 50.0, 0.0, 0.0], (n, 1))
    choice = spec.policy.choose_task(spec.params, state, s, keys, 7)
    left = choice != 1
    assert abs(left.mean() - 0.1 * (1 - 50 / 150)) < 0.006  # leavers may rejoin task 1
    assert np.all(choice[left] == 0)
    done = np.tile([100.0, 0.0, 0.0, 0.0], (n, 1))  # its task shows no load: it leaves
    assert np.all(spec.policy.choose_task(spec.params, state, done, keys, 7) == 0)


def test_proportional_picks_a_task_in_proportion_to_its_perceived_load():
    n = 100_000
    spec = PolicySpec.make("proportional")
    keys = RobotKeys.make(5, np.arange(n), K)
    s = np.tile([10.0, 0.0, 30.0, 60.0], (n, 1))
    state = spec.policy.initial_state(spec.params, keys)
    choice = spec.policy.choose_task(spec.params, state, s, keys, 2)
    np.testing.assert_allclose(np.bincount(choice, minlength=K) / n, [0.1, 0, 0.3, 0.6], atol=0.005)
    nothing = spec.policy.choose_task(spec.params, state, np.zeros((n, K)), keys, 2)
    assert np.all(nothing == -1)


@given(
    weights=hnp.arrays(
        np.float64, (5, 6), elements=st.sampled_from([0.0, 1e-300, 0.5, 1.0, 7.0, 1e300])
    ),
    u=hnp.arrays(np.float64, (5,), elements=st.floats(0.0, 1.0, exclude_max=True)),
)
def test_sampling_by_weight_picks_only_a_task_with_weight(weights, u):
    choice = ant.by_weight(weights, u, 6)
    has = weights.sum(axis=1) > 0
    np.testing.assert_array_equal(choice >= 0, has)
    rows = np.flatnonzero(has)
    assert np.all(weights[rows, choice[rows]] > 0)


@pytest.mark.parametrize(
    "name,values,needle",
    [
        ("ant", {"leave": 1.5}, "'leave' must be a probability"),
        ("ant", {"join": "nearest"}, "'join' must be one of load, uniform"),
        ("lrep", {"epsilon": 0.0}, "'epsilon' must be in (0, 1)"),
        ("lrp", {"learning_rate": 1.0}, "'learning_rate' must be in (0, 1)"),
        ("proportional", {"selection": "max"}, "has no parameter 'selection'"),
    ],
)
def test_bad_parameters_are_refused_with_their_name(name, values, needle):
    with pytest.raises(PolicyConfigError, match=None) as err:
        PolicySpec.make(name, values)
    assert needle in str(err.value)
