"""Where a run comes from: the versions of the software that made it, for every log's metadata."""

from __future__ import annotations

import platform
from importlib.metadata import PackageNotFoundError, version

PACKAGES = ("swarm", "eclipse-zenoh", "numpy", "msgpack", "mcap")


def versions() -> dict:
    """Python's version and each of :data:`PACKAGES`' ("unknown" where not installed)."""
    found = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            found[name] = version(name)
        except PackageNotFoundError:
            found[name] = "unknown"
    return found
