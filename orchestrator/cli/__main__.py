"""`python -m orchestrator.cli`: the `swarm` command."""

from orchestrator.cli.swarm import main

main()
