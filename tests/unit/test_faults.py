"""The fault schedule (environment/faults.py): parsing, and draws that are pure functions of the
seed, the same for one robot as for its row of a batch."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm.environment.errors import ConfigError
from swarm.environment.model.faults import (
    Crash,
    FaultModel,
    Links,
    Partition,
    crash_victims,
    link_keys,
    partitioned,
)


def test_specs_parse_and_bad_ones_say_how():
    assert Crash.parse("3@50") == Crash(3, 50, None)
    assert Crash.parse(" 3 @ 50 + 20 ") == Crash(3, 50, 20) and Crash(3, 50, 20).restart_tick == 70
    assert Partition.parse("0-2,7@10-20") == Partition(10, 20, robots=(0, 1, 2, 7))
    assert Partition.parse("30%@5-15") == Partition(5, 15, fraction=0.3)
    for bad in ("3at5", "3@", "-1@4", "2@5+0"):
        with pytest.raises(ConfigError, match="crash"):
            Crash.parse(bad)
    for bad in ("0-9", "9-3@1-5", "0-3@5-5", "150%@1-4", "x@1-2"):
        with pytest.raises(ConfigError, match="partition"):
            Partition.parse(bad)
    with pytest.raises(ConfigError, match="too high"):
        FaultModel(loss=0.6, burst=1.0)  # runs of exactly one tick lose at most half
    with pytest.raises(ConfigError, match="restart"):
        FaultModel(restart="later")
    model = FaultModel(0.1, 5.0, (Partition.parse("1@2-3"),), (Crash.parse("2@4+1"),), "keep")
    assert FaultModel.from_dict(model.to_dict()) == model


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**63 - 1),
    loss=st.floats(0.01, 0.45),
    burst=st.none() | st.floats(1.0, 20.0),
    runs=st.integers(1, 3),
    robots=st.integers(1, 9),
)
def test_links_are_pure_and_a_robot_sees_its_batch_row(seed, loss, burst, runs, robots):
    model = FaultModel(loss=loss, burst=burst)
    batch = Links(model, link_keys(seed, np.arange(runs)[:, None], np.arange(robots)))
    again = Links(model, link_keys(seed, np.arange(runs)[:, None], np.arange(robots)))
    one = Links(model, link_keys(seed, runs - 1, [robots - 1]))  # the last robot of the last run
    for tick in range(30):
        lost = batch.lost(tick)
        assert lost.shape == (2, runs, robots)
        np.testing.assert_array_equal(lost, again.lost(tick))
        np.testing.assert_array_equal(lost[:, runs - 1, robots - 1 :], one.lost(tick))


@pytest.mark.parametrize("loss,burst", [(0.1, None), (0.1, 1.0), (0.2, 5.0), (0.3, 20.0)])
def test_the_chain_loses_its_share_in_runs_of_its_mean_length(loss, burst):
    links = Links(FaultModel(loss=loss, burst=burst), link_keys(7, 0, np.arange(2000)))
    lost = np.stack([links.lost(t)[0] for t in range(400)])  # (T, robots)
    assert abs(lost.mean() - loss) < 0.01
    flat = np.concatenate([np.r_[False, lost[:, r], False] for r in range(lost.shape[1])])
    starts, ends = np.flatnonzero(~flat[:-1] & flat[1:]), np.flatnonzero(flat[:-1] & ~flat[1:])
    mean_run = (ends - starts).mean()
    expected = 1 / (1 - loss) if burst is None else burst
    assert abs(mean_run - expected) / expected < 0.05


def test_partitions_and_crashes_are_chosen_by_the_seed():
    model = FaultModel(partitions=(Partition.parse("30%@5-10"), Partition.parse("0,1@8-9")))
    assert not partitioned(model, 3, 0, 20, 4).any()
    cut = partitioned(model, 3, 0, 20, 5)
    assert cut.sum() == 6 and np.array_equal(cut, partitioned(model, 3, 0, 20, 9))
    assert not np.array_equal(cut, partitioned(model, 4, 0, 20, 5))  # another seed, others
    assert (
        partitioned(model, 3, 0, 20, 8)[[0, 1]].all() and not partitioned(model, 3, 0, 20, 10).any()
    )
    victims = crash_victims(3, 7, 4, list(range(10)))
    assert len(victims) == 4 and victims == crash_victims(3, 7, 4, list(range(10)))
    assert set(crash_victims(3, 7, 2, victims)) <= set(victims)
    assert crash_victims(3, 7, 20, [5, 2]) == [2, 5] and crash_victims(3, 7, 0, [1]) == []
