"""The fault schedule both backends share: lost messages, partitions, crashes and restarts.

A :class:`FaultModel` is part of a run's configuration. Every fault is a pure
function of (seed, run, purpose, robot, tick), so the batch simulator and the
environment process compute the same schedule, array for array, and a
lockstep emulated run with faults equals the simulated one:

- **loss** per link direction (the observation to a robot, its choice back):
  i.i.d. with probability ``loss``, or, with ``burst`` B, a two-state
  Gilbert-Elliott chain per robot and direction whose stationary loss is
  ``loss`` and whose mean loss run is B ticks;
- **partitions** ``SPEC@T1-T2``: those robots exchange nothing with the
  environment during ticks [T1, T2); SPEC a set of ids or a fraction of the
  robots, chosen by the seed;
- **crashes** ``K@T[+D]``: K live robots, chosen by the seed, die at the start of
  tick T; with ``+D`` they come back at tick T + D as new processes, with their
  initial state (``restart = "fresh"``) or the state they had (``"keep"``).

Pure numpy and :mod:`swarm.environment.model.streams`; no clock, no bus.
"""

from __future__ import annotations

import math
import re
from dataclasses import asdict, dataclass, field

import numpy as np

from swarm.environment.errors import ConfigError
from swarm.environment.model import streams
from swarm.environment.model.ids import parse_ids
from swarm.environment.model.streams import Purpose

RESTARTS = ("fresh", "keep")
_CRASH = re.compile(r"^\s*(\d+)\s*@\s*(\d+)\s*(?:\+\s*(\d+)\s*)?$")
_PARTITION = re.compile(r"^\s*([0-9,\s-]+|\d+(?:\.\d+)?\s*%)\s*@\s*(\d+)\s*-\s*(\d+)\s*$")


@dataclass(frozen=True)
class Crash:
    """Kill ``count`` live robots at the start of tick ``tick``; back after ``restart_after``."""

    count: int
    tick: int
    restart_after: int | None = None  # ticks; None: they stay dead

    def __post_init__(self) -> None:
        if self.count < 0 or self.tick < 0:
            raise ConfigError(f"'crash' needs K >= 0 robots at tick T >= 0: {self}")
        if self.restart_after is not None and self.restart_after < 1:
            raise ConfigError(f"'crash' restarts D >= 1 ticks later: {self.restart_after}")

    @classmethod
    def parse(cls, text: str) -> Crash:
        match = _CRASH.match(text)
        if match is None:
            raise ConfigError(
                f"'crash' must be K@T or K@T+D (kill K robots at tick T, back D ticks later), "
                f"e.g. 3@50 or 3@50+20: {text!r}"
            )
        return cls(int(match[1]), int(match[2]), None if match[3] is None else int(match[3]))

    @property
    def restart_tick(self) -> int | None:
        return None if self.restart_after is None else self.tick + self.restart_after


@dataclass(frozen=True)
class Partition:
    """Robots ``robots`` (or a ``fraction`` of all, chosen by the seed) cut off in [start, end)."""

    start: int
    end: int
    robots: tuple[int, ...] = ()
    fraction: float | None = None

    def __post_init__(self) -> None:
        if not 0 <= self.start < self.end:
            raise ConfigError(f"'partition' needs ticks T1 < T2: {self.start}-{self.end}")
        if self.fraction is not None and not 0 < self.fraction <= 1:
            raise ConfigError(f"'partition' fraction must be in (0%, 100%]: {self.fraction}")
        if self.fraction is None and not self.robots:
            raise ConfigError("'partition' names no robots")
        object.__setattr__(self, "robots", tuple(sorted(set(int(r) for r in self.robots))))

    @classmethod
    def parse(cls, text: str) -> Partition:
        match = _PARTITION.match(text)
        if match is None:
            raise ConfigError(
                f"'partition' must be SPEC@T1-T2 with SPEC ids (0-9, 3,5,7) or a fraction "
                f"(30%), e.g. 0-9@100-150: {text!r}"
            )
        spec, start, end = match[1].strip(), int(match[2]), int(match[3])
        if spec.endswith("%"):
            return cls(start, end, fraction=float(spec[:-1]) / 100)
        return cls(start, end, robots=tuple(parse_ids(spec, "'partition' ids", text)))


@dataclass(frozen=True)
class FaultModel:
    """The faults of a run; the default has none."""

    loss: float = 0.0  # stationary probability that a message is lost, per link direction
    burst: float | None = None  # mean loss run in ticks (Gilbert-Elliott); None: i.i.d.
    partitions: tuple[Partition, ...] = field(default_factory=tuple)
    crashes: tuple[Crash, ...] = field(default_factory=tuple)
    restart: str = "fresh"

    def __post_init__(self) -> None:
        if not 0 <= self.loss < 1:
            raise ConfigError(f"'loss' must be a probability in [0, 1): {self.loss}")
        if self.burst is not None:
            if not (1 <= self.burst < math.inf):
                raise ConfigError(f"'burst' (mean loss run, ticks) must be >= 1: {self.burst}")
            top = self.burst / (1 + self.burst)
            if self.loss > top:
                raise ConfigError(
                    f"'loss' {self.loss} is too high for 'burst' {self.burst:g}: a chain with "
                    f"mean loss runs of {self.burst:g} ticks loses at most {top:.3f}"
                )
        if self.restart not in RESTARTS:
            raise ConfigError(f"'restart' must be one of {', '.join(RESTARTS)}: {self.restart!r}")
        object.__setattr__(self, "partitions", tuple(_as(Partition, p) for p in self.partitions))
        object.__setattr__(self, "crashes", tuple(_as(Crash, c) for c in self.crashes))

    @property
    def any(self) -> bool:
        return bool(self.loss or self.partitions or self.crashes)

    def crashes_at(self, tick: int) -> list[Crash]:
        return [c for c in self.crashes if c.tick == tick]

    def restarts_at(self, tick: int) -> list[Crash]:
        return [c for c in self.crashes if c.restart_tick == tick]

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> FaultModel:
        return cls(**data)


def _as(cls, value):
    return value if isinstance(value, cls) else cls(**value)


# --- the schedule -----------------------------------------------------------------------------


class Links:
    """Which messages are lost, tick by tick, for some robots of some runs.

    ``keys`` come from :func:`link_keys`: one per link direction (observation,
    choice) and robot, with a leading run axis in a batch. A Gilbert-Elliott
    chain needs its own previous state, so :meth:`lost` must be called for every
    tick in order (the first call draws the stationary state of tick 0).

    :meth:`per_run` makes the links of a batch whose runs have models of their own
    (the simulator steps every fault level of a sweep as one batch): the same
    rule, its parameters an array over the run axis, so each run's draws and
    losses are those its own model makes alone.
    """

    def __init__(self, model: FaultModel, keys: np.ndarray) -> None:
        self.keys = keys  # (2, ..., N)
        self._rule(model.loss, model.burst is not None, model.burst or 1.0)
        self.bad: np.ndarray | None = None  # the chains' state after the last tick

    @classmethod
    def per_run(cls, models, keys: np.ndarray) -> Links:
        """Links for keys (2, R, N) whose run r follows ``models[r]``."""
        links = cls(FaultModel(), keys)
        column = (len(models), 1)  # against (2, R, N)
        loss = np.array([m.loss for m in models], dtype=np.float64).reshape(column)
        chained = np.array([m.burst is not None for m in models]).reshape(column)
        burst = np.array([m.burst or 1.0 for m in models], dtype=np.float64).reshape(column)
        links._rule(loss, chained, burst)
        return links

    def _rule(self, loss, chained, burst) -> None:
        """The loss rule, scalars or (R, 1) arrays: the same floating-point operations on
        either, so a run's losses do not depend on what else is in its batch."""
        self.loss, self.chained = loss, chained
        self.lossy, self.any_chain = bool(np.any(loss > 0)), bool(np.any(chained))
        self.leave = 1.0 / burst  # bad -> good: mean run B
        self.enter = loss / (1.0 - loss) * self.leave  # good -> bad: stationary share p

    def lost(self, tick: int) -> np.ndarray:
        """(2, ..., N) bool: [0] the observation of ``tick`` is lost, [1] the choice is."""
        if not self.lossy:
            return np.zeros(self.keys.shape, dtype=bool)
        u = streams.uniform(self.keys, tick)
        drawn = u < self.loss  # i.i.d.; a chain's state at tick 0 (stationary)
        if not self.any_chain:
            return drawn
        if self.bad is None:
            self.bad = drawn
        else:
            self.bad = np.where(self.bad, u >= self.leave, u < self.enter)
        return np.where(self.chained, self.bad, drawn)  # a copy: bad is the chains' own

    def keep(self, rows) -> None:
        """Forget every run but ``rows`` (the batch simulator drops cleared runs)."""
        self.keys = self.keys[:, rows]
        if self.bad is not None:
            self.bad = self.bad[:, rows]
        for name in ("loss", "chained", "leave", "enter"):
            value = getattr(self, name)
            if np.ndim(value):
                setattr(self, name, value[rows])


def link_keys(seed: int, run, robots) -> np.ndarray:
    """(2, ..., N) keys of the two link directions of ``robots`` (run scalar or (R, 1))."""
    ids = np.asarray(robots, dtype=np.int64)
    return np.stack(
        [
            streams.stream_key(seed, run, p, robot=ids)
            for p in (Purpose.LOSS_OBS, Purpose.LOSS_CHOICE)
        ]
    )


def partitioned(model: FaultModel, seed: int, run: int, n_robots: int, tick: int) -> np.ndarray:
    """(N,) bool: the robots cut off from the environment during ``tick``."""
    cut = np.zeros(n_robots, dtype=bool)
    for index, part in enumerate(model.partitions):
        if part.start <= tick < part.end:
            cut |= partition_members(part, index, seed, run, n_robots)
    return cut


def partition_members(
    part: Partition, index: int, seed: int, run: int, n_robots: int
) -> np.ndarray:
    """(N,) bool: who partition number ``index`` cuts off (a fraction: the lowest draws)."""
    members = np.zeros(n_robots, dtype=bool)
    if part.fraction is None:
        ids = [r for r in part.robots if r < n_robots]
        members[ids] = True
        return members
    count = min(n_robots, round(part.fraction * n_robots))
    ids = np.arange(n_robots)
    draw = streams.uniform(streams.stream_key(seed, run, Purpose.PARTITION, robot=ids), index)
    members[np.argsort(draw, kind="stable")[:count]] = True
    return members


def crash_victims(seed: int, tick: int, count: int, alive, run: int = 0) -> list[int]:
    """``count`` of the ``alive`` robot ids, chosen by the seed (the lowest CRASH draws)."""
    if count <= 0 or len(alive) == 0:
        return []
    ids = np.asarray(sorted(alive))
    draw = streams.uniform(streams.stream_key(seed, run, Purpose.CRASH, robot=ids), tick)
    return sorted(int(i) for i in ids[np.argsort(draw, kind="stable")[:count]])
