"""Messages the environment refused, counted per sender and kind, logged once a second at most.

A flood of bad messages must not become a flood of log records: each (sender,
message kind) has one open window; every rejection in it adds to its counts, and
a closed window becomes one ``/fault`` record of kind ``rejected`` with the count,
the count per fault code and one example text per code. Senders are robot ids
of the run, or ``None`` for anyone else (an unknown id, a key that is no
robot's), so the number of windows is bounded whatever strangers send.

Pure bookkeeping: the caller passes the clock.
"""

from __future__ import annotations

from dataclasses import dataclass, field

KINDS = ("hello", "choice", "report")  # any other kind a stranger invents counts as "other"
EXAMPLE_CHARS = 200


@dataclass
class Window:
    tick: int
    opened_s: float
    count: int = 0
    codes: dict[str, int] = field(default_factory=dict)
    examples: dict[str, str] = field(default_factory=dict)


class Rejections:
    def __init__(self, window_s: float = 1.0) -> None:
        self.window_s = window_s
        self._open: dict[tuple[int | None, str], Window] = {}

    def add(
        self, sender: int | None, kind: str, code: str, reason: str, tick: int, now_s: float
    ) -> None:
        kind = kind if kind in KINDS else "other"
        window = self._open.get((sender, kind))
        if window is None:
            window = self._open[(sender, kind)] = Window(tick, now_s)
        window.count += 1
        window.codes[code] = window.codes.get(code, 0) + 1
        window.examples.setdefault(code, reason[:EXAMPLE_CHARS])

    def due(self, now_s: float) -> list[tuple[int, int | None, dict]]:
        """The windows open for ``window_s`` or more, as (tick, sender, detail); they close."""
        ready = [k for k, w in self._open.items() if now_s - w.opened_s >= self.window_s]
        return [self._close(k, now_s) for k in ready]

    def drain(self, now_s: float) -> list[tuple[int, int | None, dict]]:
        """Every open window, closed now (the end of a run)."""
        return [self._close(k, now_s) for k in list(self._open)]

    def _close(self, key: tuple[int | None, str], now_s: float) -> tuple[int, int | None, dict]:
        sender, kind = key
        w = self._open.pop(key)
        detail = {
            "message": kind,
            "count": w.count,
            "codes": w.codes,
            "examples": w.examples,
            "window_s": round(now_s - w.opened_s, 3),
        }
        return w.tick, sender, detail
