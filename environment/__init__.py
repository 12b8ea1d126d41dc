"""The environment: the world the robots share (its pure model), the wire and bus they share
it over, the run's log, its security, and the hub process that owns the true loads.

    model      the pure model core: loads, arrivals, noise, work, feedback, lags, faults
    wire       the messages on the bus: schemas, checked decoding, key expressions
    bus        Zenoh configs, sessions, draining, wakes, liveliness
    log        the MCAP log contract: record bodies, the recorder, digests, segments
    security   certificates (PKI) and Zenoh access control
    hub        the environment process: the tick loop and the parts it is composed of

``errors`` is the one error base, imported by every room. model, wire, log and security
import nothing else of the environment; bus imports wire and security; the hub imports
them all; ``swarm.robot`` never imports the hub. tests/unit/test_layout.py checks it.
"""

__all__ = ["bus", "errors", "hub", "log", "model", "security", "wire"]
