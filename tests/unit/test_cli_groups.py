"""Option groups (orchestrator/cli/groups.py): a dataclass of Typer options, expanded in place
into a command's signature by @grouped, and built again from what Typer parsed."""

from __future__ import annotations

import inspect
from dataclasses import dataclass
from typing import Annotated

import pytest
import typer
from typer.testing import CliRunner

from swarm.orchestrator.cli import fault_options, options
from swarm.orchestrator.cli.groups import grouped

LevelOpt = Annotated[int, typer.Option(min=0, help="A level.")]


@dataclass(frozen=True)
class Pair:
    level: LevelOpt = 1
    name: Annotated[str, typer.Option(help="A name.")] = "a"


@dataclass(frozen=True)
class HighPair(Pair):
    level: LevelOpt = 5  # another default, the same place


def _app(command) -> typer.Typer:
    app = typer.Typer()
    app.command()(command)
    app.command("other", hidden=True)(lambda: None)  # two commands: each is named
    return app


def test_a_group_expands_in_place_and_comes_back_built():
    seen = []

    @grouped
    def cmd(*, first: Annotated[int, typer.Option()] = 0, pair: Pair, last: bool = False):
        seen.append((first, pair, last))

    assert list(inspect.signature(cmd).parameters) == ["first", "level", "name", "last"]
    result = CliRunner().invoke(_app(cmd), ["cmd", "--level", "3", "--last"])
    assert result.exit_code == 0, result.output
    assert seen == [(0, Pair(level=3, name="a"), True)]


def test_a_subclass_changes_a_default_and_keeps_the_order():
    seen = []

    @grouped
    def cmd(*, pair: HighPair):
        seen.append(pair)

    assert list(inspect.signature(cmd).parameters) == ["level", "name"]
    assert CliRunner().invoke(_app(cmd), ["cmd"]).exit_code == 0
    assert seen == [HighPair(level=5, name="a")]
    bad = CliRunner().invoke(_app(cmd), ["cmd", "--level", "-1"])
    assert bad.exit_code == 2  # the field's range holds


def test_an_option_given_twice_is_refused():
    with pytest.raises(TypeError, match="level"):

        @grouped
        def cmd(*, level: LevelOpt = 0, pair: Pair):
            pass


def test_the_shared_groups_take_their_defaults_from_the_domain():
    from swarm.environment.model.timing import Timing
    from swarm.environment.model.world import WorldParams
    from swarm.orchestrator.config import RunConfig

    model, world = options.ModelOptions(), WorldParams()
    assert model.loads == ",".join(map(str, world.loads))
    assert (model.noise, model.arrival_decay, model.max_ticks) == (
        world.noise,
        world.arrival_decay,
        world.max_ticks,
    )
    assert model.robots == RunConfig().robots
    assert fault_options.TimingOptions().build() == Timing()
    assert fault_options.FaultOptions().build() == (fault_options.FaultModel(), None)
