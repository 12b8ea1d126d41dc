"""Robot ids as text, both ways: ``0-2,5,7-8`` for ``[0, 1, 2, 5, 7, 8]``.

The one codec for every id list a user writes or reads (a partition's ids, `swarm robot
--ids`, the robots a message names). Pure; the standard library only.
"""

from __future__ import annotations

from swarm.environment.errors import ConfigError


def format_ids(ids) -> str:
    """``[0, 1, 2, 5, 7, 8]`` as ``0-2,5,7-8`` (sorted; ``""`` for none)."""
    out: list[tuple[int, int]] = []
    for i in sorted(ids):
        if out and out[-1][1] == i - 1:
            out[-1] = (out[-1][0], i)
        else:
            out.append((i, i))
    return ",".join(f"{a}" if a == b else f"{a}-{b}" for a, b in out)


def parse_ids(text: str, what: str = "robot ids", whole: str | None = None) -> list[int]:
    """``0-9,12,20-21`` as the sorted list of its ids; ``what`` names them in the error, which
    quotes ``whole`` (the text the ids came in, e.g. a partition spec) or ``text``."""
    quoted = repr(text if whole is None else whole)
    ids: set[int] = set()
    for part in (p.strip() for p in text.split(",")):
        if not part:
            continue
        lo, _, hi = part.partition("-")
        if not lo.strip().isdigit() or (hi and not hi.strip().isdigit()):
            raise ConfigError(f"{what} must look like 0-9 or 3,5,7: {quoted}")
        a, b = int(lo), int(hi or lo)
        if b < a:
            raise ConfigError(f"{what} have an empty range {part!r}: {quoted}")
        ids.update(range(a, b + 1))
    if not ids:
        raise ConfigError(f"no {what} in {quoted}")
    return sorted(ids)
