"""`python -m orchestrator.cli`: the `swarm` command."""

from orchestrator.cli.app import main

main()
