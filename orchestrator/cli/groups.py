"""Option groups: a dataclass whose fields are Typer options, declared once and taken by a
command as one parameter.

    @dataclass(frozen=True)
    class TimingOptions:
        obs_lag: ObsLagOpt = Timing.obs_lag
        act_lag: ActLagOpt = Timing.act_lag

    @grouped
    def sim(*, runs: RunsOpt = 10, timing: TimingOptions) -> None:
        ...  # timing: a TimingOptions of --obs-lag and --act-lag

:func:`grouped` shows Typer the command with each group parameter replaced, in its place, by
the group's fields (their names, ``Annotated`` options and defaults), and calls the command
with each group built from what Typer parsed. A command that needs another default or help
text for a field takes a subclass that declares that field again: a dataclass field keeps
its place, so the options keep their order in ``--help``.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import typing
from collections.abc import Callable

KEYWORD = inspect.Parameter.KEYWORD_ONLY


def is_group(annotation: object) -> bool:
    return isinstance(annotation, type) and dataclasses.is_dataclass(annotation)


def group_parameters(group: type) -> list[inspect.Parameter]:
    """The options of ``group``, in the order of its fields, as keyword parameters."""
    hints = typing.get_type_hints(group, include_extras=True)
    params = []
    for field in dataclasses.fields(group):
        default = inspect.Parameter.empty if field.default is dataclasses.MISSING else field.default
        annotation = hints[field.name]
        params.append(
            inspect.Parameter(field.name, KEYWORD, default=default, annotation=annotation)
        )
    return params


def grouped(command: Callable) -> Callable:
    """``command`` as Typer should see it: its group parameters expanded into their options."""
    hints = typing.get_type_hints(command, include_extras=True)
    params: list[inspect.Parameter] = []
    groups: dict[str, tuple[type, list[str]]] = {}
    for param in inspect.signature(command).parameters.values():
        annotation = hints.get(param.name, param.annotation)
        if is_group(annotation):
            fields = group_parameters(annotation)
            groups[param.name] = (annotation, [f.name for f in fields])
            params += fields
        else:
            params.append(param.replace(kind=KEYWORD, annotation=annotation))
    names = [p.name for p in params] + list(groups)
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise TypeError(f"{command.__name__}: names given twice (options, groups): {twice}")

    @functools.wraps(command)
    def run(**values):
        for name, (group, fields) in groups.items():
            values[name] = group(**{f: values.pop(f) for f in fields})
        return command(**values)

    run.__signature__ = inspect.Signature(params)  # type: ignore[attr-defined]
    run.__annotations__ = {p.name: p.annotation for p in params}
    return run
