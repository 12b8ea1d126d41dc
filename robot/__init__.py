"""The robots: the policy contract and its policies (pure numpy), where policies are found,
their conformance suite, and the thin Zenoh node that runs one.

The pure core (policy, selection, threshold, automata, ant, testbed) imports numpy and
swarm.environment.model.streams only; node imports the wire (swarm.environment.wire.protocol, bus) and never
the orchestrator.
"""
