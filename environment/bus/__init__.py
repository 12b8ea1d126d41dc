"""The bus: Zenoh configs, sessions and publishers (session), subscribers drained by the
caller's loop (fifo), wakes (alarm), who is alive (liveliness), closing what one declared
(owner), Zenoh's runtime threads and its links' linger (runtime).

Imports zenoh, the wire and security (certificate paths); robot processes import it too.
"""

__all__ = ["alarm", "fifo", "liveliness", "owner", "runtime", "session"]
