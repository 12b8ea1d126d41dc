"""The pure model core the simulator and the hub share: the world's tick, random streams,
the oracle, lags and commitments, the fault model and its injected draws, the feedback.

Imports numpy and swarm.environment.errors only: no bus, log, clock or globals.
"""

__all__ = [
    "commitments",
    "faults",
    "feedback",
    "ids",
    "injection",
    "oracle",
    "streams",
    "timing",
    "world",
]
