"""The state a robot keeps for a crash restart: in memory every tick, on disk only when it
is crashed (a file written every tick made every robot fall behind its observations)."""

from __future__ import annotations

import os

import numpy as np
import pytest

from swarm.robot.restart_state import StateFile


def test_saving_writes_nothing_and_persisting_writes_the_last_state(tmp_path):
    kept = StateFile(str(tmp_path), "lab", 3)
    kept.persist()  # nothing saved yet: nothing to write
    assert os.listdir(tmp_path) == []
    for tick in range(50):
        kept.save(tick, [float(tick), 2.0, 3.0])
    assert os.listdir(tmp_path) == []  # no file operation on a robot's tick
    kept.persist()
    assert StateFile(str(tmp_path), "lab", 3).load((1, 3)).tolist() == [[49.0, 2.0, 3.0]]


def test_a_kept_state_of_another_shape_or_none_is_refused(tmp_path):
    kept = StateFile(str(tmp_path), "lab", 1)
    with pytest.raises(ValueError, match="no usable state file"):
        kept.load((1, 3))
    kept.save(7, [1.0, np.nan, 3.0])
    kept.persist()
    with pytest.raises(ValueError, match="kept state"):
        kept.load((1, 3))
