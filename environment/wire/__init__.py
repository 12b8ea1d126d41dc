"""The wire: one frozen dataclass per message (protocol), field schemas, the per-tick
messages' inline codec, the run's terms a welcome carries, and the run's key expressions.

Imports msgpack and swarm.environment.errors only; robots and the hub both speak it.
"""

__all__ = ["keys", "protocol", "schema", "terms", "tick_codec"]
