"""What one owner declared on the bus, closed with it: an ExitStack of Zenoh entities.

An owner (the hub's session-wide entities, the journal, a watcher) declares each entity
through :meth:`Owner.own` and closes them all, in reverse order, with one ``close()``
or at the end of a ``with`` block; an error closing one does not stop the rest (the
session's own close does what is left). Zenoh and the standard library only.
"""

from __future__ import annotations

import contextlib


def close_quietly(entity) -> None:
    """Undeclare a Zenoh entity (or close an object with ``close``), errors suppressed."""
    with contextlib.suppress(Exception):  # closing anyway; the session's close does the rest
        (entity.close if hasattr(entity, "close") else entity.undeclare)()


class Owner(contextlib.ExitStack):
    def own(self, entity):
        """``entity``, closed with this owner."""
        self.callback(close_quietly, entity)
        return entity

    def own_all(self, entities: dict) -> dict:
        """A dict of entities filled later (e.g. per-robot publishers), each closed with this
        owner; returns it."""
        self.callback(lambda: [close_quietly(e) for e in entities.values()])
        return entities
