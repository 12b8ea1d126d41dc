"""The hub: the environment process that owns the true loads, composed of small parts (the
tick loop, the intake, membership, fault duties, journal, checkpoints, a standing swarm).

Imports every other room of the environment; nothing outside the orchestrator imports it.
"""

__all__ = [
    "admission",
    "checkpoint",
    "counters",
    "emulation",
    "entities",
    "fault_duties",
    "intake",
    "journal",
    "membership",
    "node",
    "process",
    "rejections",
    "standing",
]
