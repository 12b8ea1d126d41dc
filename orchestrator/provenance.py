"""Where a run comes from: the versions of the software that made it, for every log's metadata."""

from __future__ import annotations

import platform
from importlib.metadata import PackageNotFoundError, version

from swarm.environment.wire.protocol import DISTRIBUTION

# the name each is logged under, and its distribution's
PACKAGES = {"swarm": DISTRIBUTION, **{n: n for n in ("eclipse-zenoh", "numpy", "msgpack", "mcap")}}


def versions() -> dict:
    """Python's version and each of :data:`PACKAGES`' ("unknown" where not installed)."""
    found = {"python": platform.python_version()}
    for name, distribution in PACKAGES.items():
        try:
            found[name] = version(distribution)
        except PackageNotFoundError:
            found[name] = "unknown"
    return found
