"""Field schemas for the wire: how each field of a message is checked before anyone reads it.

Each schema checks a value's type, then its range given what the receiver knows
of its run (:class:`Limits`), and raises :class:`ProtocolError` with a ``code``
naming the fault. ``swarm.environment.wire.protocol`` declares one schema per message with
these. Standard library only: robot processes load it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

MAX_TEXT = 256  # characters of any text field
MAX_TASKS = 1024
MAX_TICK = 2**62
MAX_DELAY_MS = 3_600_000.0


class ProtocolError(ValueError):
    """A payload that is not a valid message of the expected type; the text says why.

    ``code`` is a short name of the fault (``not_msgpack``, ``wrong_type``,
    ``out_of_range``, ...), the same for every message with that fault.
    """

    def __init__(self, message: str, code: str = "invalid") -> None:
        super().__init__(message)
        self.code = code


@dataclass(frozen=True)
class Limits:
    """What a receiver knows of its run, for the checks that depend on it (None: not yet)."""

    n_tasks: int | None = None
    n_robots: int | None = None


def _is_int(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _is_number(x) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


class Field:
    """How one field is checked: its type, then its range given the receiver's limits."""

    def check(self, name: str, value, limits: Limits):
        raise NotImplementedError


class Int(Field):
    def __init__(self, lo: int, hi: int, hi_from: str | None = None) -> None:
        self.lo, self.hi, self.hi_from = lo, hi, hi_from  # hi_from: a Limits field, exclusive

    def check(self, name, value, limits):
        if not _is_int(value):
            raise ProtocolError(f"field {name!r} must be an integer: {value!r:.60}", "wrong_type")
        hi = self.hi
        known = getattr(limits, self.hi_from) if self.hi_from else None
        if known is not None:
            hi = min(hi, known - 1)
        if not self.lo <= value <= hi:
            raise ProtocolError(
                f"field {name!r} must be in [{self.lo}, {hi}]: {value!r:.60}", "out_of_range"
            )
        return value


class Bool(Field):
    def check(self, name, value, limits):
        if not isinstance(value, bool):
            raise ProtocolError(
                f"field {name!r} must be true or false: {value!r:.60}", "wrong_type"
            )
        return value


class Float(Field):
    def __init__(self, lo: float, hi: float) -> None:
        self.lo, self.hi = lo, hi

    def check(self, name, value, limits):
        if not _is_number(value):
            raise ProtocolError(f"field {name!r} must be a number: {value!r:.60}", "wrong_type")
        if not (math.isfinite(value) and self.lo <= value <= self.hi):
            raise ProtocolError(
                f"field {name!r} must be finite, in [{self.lo}, {self.hi}]: {value!r:.60}",
                "out_of_range",
            )
        return float(value)


class Text(Field):
    def __init__(self, choices: tuple[str, ...] | None = None, max_len: int = MAX_TEXT) -> None:
        self.choices, self.max_len = choices, max_len

    def check(self, name, value, limits):
        if not isinstance(value, str):
            raise ProtocolError(f"field {name!r} must be text: {value!r:.60}", "wrong_type")
        if len(value) > self.max_len:
            raise ProtocolError(
                f"field {name!r} is {len(value)} characters, at most {self.max_len}", "too_long"
            )
        if self.choices is not None and value not in self.choices:
            raise ProtocolError(
                f"field {name!r} must be one of {', '.join(self.choices)}: {value!r:.60}",
                "out_of_range",
            )
        return value


class Numbers(Field):
    """A list of finite numbers, one per task (when the receiver knows the task count)."""

    def __init__(self, lo: float = -math.inf, hi: float = math.inf) -> None:
        self.lo, self.hi = lo, hi

    def check(self, name, value, limits):
        if not isinstance(value, list) or not all(_is_number(v) for v in value):
            raise ProtocolError(f"field {name!r} must be a list of numbers", "wrong_type")
        want = limits.n_tasks
        if (want is not None and len(value) != want) or not 0 < len(value) <= MAX_TASKS:
            raise ProtocolError(
                f"field {name!r} has {len(value)} values, expected {want or '1..'}",
                "wrong_length",
            )
        if not all(math.isfinite(v) and self.lo <= v <= self.hi for v in value):
            raise ProtocolError(
                f"field {name!r} must hold finite numbers in [{self.lo}, {self.hi}]",
                "out_of_range",
            )
        return [float(v) for v in value]


class Map(Field):
    """A map with known keys only, each checked by its own field schema; all optional."""

    def __init__(self, fields: dict[str, Field]) -> None:
        self.fields = fields

    def known(self, name, value) -> dict:
        """``value`` if it is a map of known keys only; ProtocolError saying why not."""
        if not isinstance(value, dict):
            raise ProtocolError(f"field {name!r} must be a map: {value!r:.60}", "wrong_type")
        unknown = [k for k in value if k not in self.fields]
        if unknown:
            raise ProtocolError(f"field {name!r} has unknown keys {unknown!r:.80}", "unknown_key")
        return value

    def check(self, name, value, limits):
        value = self.known(name, value)
        return {k: self.fields[k].check(f"{name}.{k}", v, limits) for k, v in value.items()}


class Maybe(Field):
    """None, or what ``field`` accepts."""

    def __init__(self, field: Field) -> None:
        self.field = field

    def check(self, name, value, limits):
        return None if value is None else self.field.check(name, value, limits)


class ListOf(Field):
    """A list of what ``field`` accepts, as a tuple: ``min_len`` to ``max_len`` items, or
    one per task (``per_task``, when the receiver knows the task count)."""

    def __init__(
        self, field: Field, min_len: int = 0, max_len: int = MAX_TASKS, per_task: bool = False
    ) -> None:
        self.field, self.min_len, self.max_len, self.per_task = field, min_len, max_len, per_task

    def check(self, name, value, limits):
        if not isinstance(value, list | tuple):  # a tuple: terms made in this process
            raise ProtocolError(f"field {name!r} must be a list: {value!r:.60}", "wrong_type")
        want = limits.n_tasks if self.per_task else None
        if (want is not None and len(value) != want) or not (
            self.min_len <= len(value) <= self.max_len
        ):
            expected = want if want is not None else f"{self.min_len}..{self.max_len}"
            raise ProtocolError(
                f"field {name!r} has {len(value)} items, expected {expected}", "wrong_length"
            )
        return tuple(self.field.check(f"{name}[{i}]", v, limits) for i, v in enumerate(value))


class Record(Map):
    """A map with known keys only, each checked by its own field schema, made into ``cls``
    (a dataclass): the keys in ``required`` must be there, the others take its defaults."""

    def __init__(self, cls: type, fields: dict[str, Field], required: tuple[str, ...] = ()) -> None:
        super().__init__(fields)
        self.cls, self.required = cls, required

    def check(self, name, value, limits):
        value = self.known(name, value)
        missing = [k for k in self.required if k not in value]
        if missing:
            raise ProtocolError(f"field {name!r} lacks {', '.join(missing)}", "missing_field")
        return self.cls(
            **{k: self.fields[k].check(f"{name}.{k}", v, limits) for k, v in value.items()}
        )


class AnyMap(Field):
    """A map of anything msgpack can hold; the receiver validates what it reads from it."""

    def check(self, name, value, limits):
        if not isinstance(value, dict):
            raise ProtocolError(f"field {name!r} must be a map: {value!r:.60}", "wrong_type")
        return value
