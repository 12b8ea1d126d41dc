"""The robots: the policy contract and its policies (pure numpy), where policies are found,
their conformance suite, and the thin Zenoh node that runs one.

The pure core (policy, selection, threshold, automata, ant, testbed, and a robot's own
rules: gate, step) imports numpy and swarm.environment.model.streams only; node imports
the wire (swarm.environment.wire: protocol, terms; bus) and never the orchestrator.
"""
