"""Where a robot keeps its policy state for a crash restart (``--restart keep``).

The fault schedule may crash a robot to come back (``K@T+D``): its launcher
starts a new process for the id, which takes up the state its predecessor
decided with last. The state goes to one small JSON file per robot in the
launcher's state directory, written whole or not at all (a crash mid-write
leaves the previous one). Standard library and numpy only.
"""

from __future__ import annotations

import json
import os

import numpy as np


class StateFile:
    def __init__(self, state_dir: str, run_id: str, robot: int) -> None:
        self.robot = robot
        self.path = os.path.join(state_dir, f"{run_id}-robot-{robot}.json")

    def save(self, tick: int, state: list[float]) -> None:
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
