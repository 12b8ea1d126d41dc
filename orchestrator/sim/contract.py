"""What the simulator checks of a policy's every call: the contract's shapes, types and ranges.

A policy that breaks it gets a clear error naming it and ``swarm policy check``.
"""

from __future__ import annotations

import numpy as np

from swarm.robot.errors import PolicyLoadError


def check_choice(name: str, choice, shape: tuple[int, ...], n_tasks: int) -> None:
    """A policy's choices must be integers in -1..K-1, one per robot: else a clear error."""
    ok = isinstance(choice, np.ndarray) and choice.shape == shape and choice.dtype.kind in "iu"
    if ok and choice.size and not (choice.min() >= -1 and choice.max() < n_tasks):
        ok = False
    if not ok:
        got = (
            f"{choice.dtype} {choice.shape}, values {choice.min()}..{choice.max()}"
            if isinstance(choice, np.ndarray) and choice.size
            else repr(choice)[:80]
        )
        raise PolicyLoadError(
            f"policy {name!r} chose outside the contract (integers in -1..{n_tasks - 1} of "
            f"shape {shape}): {got}; run 'swarm policy check {name}'"
        )


def check_state(name: str, call: str, state, shape: tuple[int, ...]) -> None:
    if not (isinstance(state, np.ndarray) and state.shape == shape and state.dtype == np.float64):
        got = f"{state.dtype} {state.shape}" if isinstance(state, np.ndarray) else repr(state)[:80]
        raise PolicyLoadError(
            f"policy {name!r}: {call} returned a state outside the contract (float64 of shape "
            f"{shape}): {got}; run 'swarm policy check {name}'"
        )
