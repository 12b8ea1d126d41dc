"""`python -m swarm.orchestrator.cli`: the `swarm` command."""

from swarm.orchestrator.cli.swarm import main

main()
