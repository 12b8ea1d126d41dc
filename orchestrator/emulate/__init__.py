"""The process emulator's launcher: one run from start to end (environment, robots, live view).

Owns launch (processes), run (one emulated run and its summary), live (the
watcher and its view), follow (watching a run from outside) and foxglove (the
run over the Foxglove WebSocket protocol). May import the core (the
environment's bus and settings), ``swarm.orchestrator.config``, ``provenance`` and
the simulator (the oracle's reference); never the analysis or the CLI.
"""
