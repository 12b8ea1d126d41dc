"""Where a robot keeps its policy state for a crash restart (``--restart keep``).

The fault schedule may crash a robot to come back (``K@T+D``): its launcher
starts a new process for the id, which takes up the state its predecessor
decided with last. A robot keeps that state in memory as it decides (``save``,
every tick) and writes it out only when the environment crashes it (``persist``,
just before it exits to be restarted): the one moment a successor can need it. The
file, one small JSON file per robot in the launcher's state directory, is written
whole or not at all. Writing it every tick cost 2.6 ms a tick on this machine's disk
(open, write, rename), more than a robot's whole tick: under ``--restart keep`` every
robot fell behind its observations from tick 0. Standard library and numpy only.
"""

from __future__ import annotations

import json
import os

import numpy as np


class StateFile:
    def __init__(self, state_dir: str, run_id: str, robot: int) -> None:
        self.robot = robot
        self.path = os.path.join(state_dir, f"{run_id}-robot-{robot}.json")

        self._last: tuple[int, list[float]] | None = None

    def save(self, tick: int, state: list[float]) -> None:
        """The state decided with at ``tick``: kept, to be persisted if the robot is crashed."""
        self._last = (tick, state)

    def persist(self) -> None:
        """Write the last saved state (nothing if none): the robot is about to be crashed."""
        if self._last is None:
            return
        tick, state = self._last
        with open(self.path + ".part", "w") as f:
            json.dump({"robot": self.robot, "tick": tick, "state": state}, f)
        os.replace(self.path + ".part", self.path)

    def load(self, shape: tuple[int, ...]) -> np.ndarray:
        """The kept state, of ``shape``; ValueError saying why there is none to use."""
        try:
            with open(self.path) as f:
                saved = json.load(f)
            state = np.asarray(saved["state"], dtype=np.float64)[None, :]
        except (OSError, ValueError, KeyError, TypeError) as err:
            raise ValueError(f"no usable state file ({err!s:.120})") from None
        if state.shape != shape or not np.isfinite(state).all():
            raise ValueError(f"a kept state of shape {state.shape}, not {shape}")
        return state
