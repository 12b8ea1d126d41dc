"""The `swarm` command line: one module per command, Typer options, rich output.

The top of the house: may import every other orchestrator package, and nothing imports it.
Each command only parses, builds a typed config, calls into the packages and prints.
"""

from swarm.orchestrator.cli.swarm import app, main

__all__ = ["app", "main"]
