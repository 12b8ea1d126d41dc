"""The batch simulator: R repetitions of a configuration, vectorised over runs and robots.

Owns ``simulate``/``simulate_many`` (engine, batch, workers), the simulated run log
(``log``) and the ``swarm sim --json`` summary. May import the core
(``environment``'s pure modules, ``swarm.robot.policy``) and ``swarm.orchestrator.config``/``stats``/
``provenance``; never the emulator, the analysis or the CLI.
"""

from swarm.orchestrator.sim.batch import SimResult, TickRecord, task_major
from swarm.orchestrator.sim.engine import simulate, simulate_many

__all__ = ["SimResult", "TickRecord", "simulate", "simulate_many", "task_major"]
