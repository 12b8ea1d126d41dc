"""The bus: Zenoh configs, sessions and publishers (session), subscribers drained by the
caller's loop (fifo), wakes (alarm), and who is alive (liveliness).

Imports zenoh, the wire and security (certificate paths); robot processes import it too.
"""

__all__ = ["alarm", "fifo", "liveliness", "session"]
