"""The CLI's model and policy options, as two option groups, and their parsing into a RunConfig.

`swarm sim` and `swarm up` take the same options: :class:`PolicyOptions` and
:class:`ModelOptions` declare them once (swarm.orchestrator.cli.groups), with the
defaults of the domain classes; :func:`build_config` turns them, the fault and the
timing groups into one RunConfig. This module is the CLI edge: it turns text into
typed values and domain errors into one-line usage errors that name the option.
"""

from __future__ import annotations

import dataclasses
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import typer

from swarm.environment.errors import ConfigError
from swarm.environment.hub.emulation import Emulation
from swarm.environment.model.world import WorldParams
from swarm.orchestrator.cli.fault_options import FaultOptions, TimingOptions
from swarm.orchestrator.config import ORACLE, RunConfig
from swarm.robot.errors import PolicyConfigError, PolicyLoadError
from swarm.robot.registry import PolicySpec

MODEL = "Model"
POLICY = "Policy (see 'swarm policy list' and 'swarm policy show NAME')"
AlgorithmOpt = Annotated[
    str,
    typer.Option(
        help="Task-selection policy: a registered name, package.module:Name, or oracle (the "
        "central allocator, sim only). Registered: see the list below.",
        rich_help_panel=POLICY,
    ),
]
SelectionOpt = Annotated[
    str | None,
    typer.Option(
        help="Selection rule of policies that have one: max or random (default: the policy's).",
        rich_help_panel=POLICY,
    ),
]
ParamOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--param",
        metavar="NAME=VALUE",
        help="A policy parameter, e.g. --param learning_rate=0.1. Repeatable.",
        rich_help_panel=POLICY,
    ),
]
ParamFileOpt = Annotated[
    Path | None,
    typer.Option(
        help="A TOML file of policy parameters (name = value); --param overrides it.",
        rich_help_panel=POLICY,
    ),
]
RobotsOpt = Annotated[int, typer.Option(min=1, help="Number of robots N.", rich_help_panel=MODEL)]
LOADS_HELP = "Initial loads per task, comma-separated integers >= 0."
LOADS_DEFAULT = ",".join(str(load) for load in WorldParams.loads)
LoadsOpt = Annotated[str, typer.Option(help=LOADS_HELP, rich_help_panel=MODEL)]
NoiseOpt = Annotated[
    float,
    typer.Option(
        min=0.0, help="Perception noise: std of S in s = L(1+S) (eq. 11).", rich_help_panel=MODEL
    ),
]
ArrivalsOpt = Annotated[
    str | None,
    typer.Option(
        help="Dynamic mode: initial Poisson rate lambda0, one value or one per task (eq. 13).",
        rich_help_panel=MODEL,
    ),
]
DecayOpt = Annotated[
    float,
    typer.Option(
        min=0.0,
        help="Dynamic mode: alpha in lambda(t) = max(0, lambda0 - alpha t).",
        rich_help_panel=MODEL,
    ),
]
SeedOpt = Annotated[
    int, typer.Option(min=0, max=2**63 - 1, help="Run seed; every draw derives from it.")
]
MaxTicksOpt = Annotated[
    int, typer.Option(min=1, help="Stop a run that has not cleared after this many ticks.")
]
SigmaOpt = Annotated[
    float | None,
    typer.Option(
        help="RTM threshold step sigma (eqs. 2-3): --param sigma.", rich_help_panel=POLICY
    ),
]
ThetaMinOpt = Annotated[
    float | None,
    typer.Option(help="RTM lowest threshold: --param theta_min.", rich_help_panel=POLICY),
]
ThetaMaxOpt = Annotated[
    float | None,
    typer.Option(help="RTM highest threshold: --param theta_max.", rich_help_panel=POLICY),
]
SteepnessOpt = Annotated[
    float | None,
    typer.Option(help="RTM steepness n > 1 (eq. 1): --param steepness.", rich_help_panel=POLICY),
]
LearningRateOpt = Annotated[
    float | None,
    typer.Option(
        help="LA learning rate lambda in (0, 1) (eqs. 5-6): --param learning_rate.",
        rich_help_panel=POLICY,
    ),
]
WorkRatesOpt = Annotated[
    str | None,
    typer.Option(
        help="Heterogeneous team: work rates per task as rows 'a,b,c,d;e,f,g,h' cycled over robots (0 = cannot).",
        rich_help_panel=MODEL,
    ),
]


@dataclass(frozen=True)
class PolicyOptions:
    """--algorithm and its parameters: the named options, --param, --param-file."""

    algorithm: AlgorithmOpt = RunConfig.algorithm
    selection: SelectionOpt = None
    sigma: SigmaOpt = None
    theta_min: ThetaMinOpt = None
    theta_max: ThetaMaxOpt = None
    steepness: SteepnessOpt = None
    learning_rate: LearningRateOpt = None
    param: ParamOpt = None
    param_file: ParamFileOpt = None

    def named(self) -> dict[str, object]:
        """The options that set the policy parameter of their name (kept from before --param)."""
        return {
            f.name: getattr(self, f.name)
            for f in dataclasses.fields(self)
            if f.name not in ("algorithm", "param", "param_file")
        }

    def spec(self) -> PolicySpec:
        values = policy_values(param=self.param, param_file=self.param_file, **self.named())
        return policy_spec(self.algorithm, values)


@dataclass(frozen=True)
class ModelOptions:
    """The world and the team: robots, loads, noise, arrivals, work rates, the tick limit."""

    robots: RobotsOpt = RunConfig.robots
    loads: LoadsOpt = LOADS_DEFAULT
    noise: NoiseOpt = WorldParams.noise
    arrivals: ArrivalsOpt = None
    arrival_decay: DecayOpt = WorldParams.arrival_decay
    max_ticks: MaxTicksOpt = WorldParams.max_ticks
    work_rates: WorkRatesOpt = None


_INTS = re.compile(r"^\s*\d+\s*(,\s*\d+\s*)*$")
_NUMBERS = re.compile(r"^\s*[0-9.eE+]+\s*(,\s*[0-9.eE+]+\s*)*$")


def parse_loads(text: str) -> tuple[int, ...]:
    if not _INTS.match(text):
        raise typer.BadParameter(
            f"expected comma-separated integers >= 0 such as 100,200,300,400, got {text!r}",
            param_hint="'--loads'",
        )
    return tuple(int(x) for x in text.split(","))


def parse_rates(text: str | None) -> tuple[float, ...] | None:
    if text is None:
        return None
    try:
        if not _NUMBERS.match(text):
            raise ValueError(text)
        return tuple(float(x) for x in text.split(","))
    except ValueError:
        raise typer.BadParameter(
            f"expected one number >= 0 or one per task (e.g. 10 or 10,10,20,20), got {text!r}",
            param_hint="'--arrivals'",
        ) from None


def parse_work_rates(text: str | None) -> tuple[tuple[int, ...], ...] | None:
    if text is None:
        return None
    rows = [r for r in text.split(";") if r.strip()]
    if not rows or not all(_INTS.match(r) for r in rows):
        raise typer.BadParameter(
            f"expected rows of integers >= 0 separated by ';', e.g. '1,1,1,1;2,0,1,1', got {text!r}",
            param_hint="'--work-rates'",
        )
    return tuple(tuple(int(x) for x in r.split(",")) for r in rows)


def option_name(message: str) -> str:
    """Rewrite a domain error's field names ('max_ticks') as the CLI's (--max-ticks)."""
    classes = (RunConfig, WorldParams, Emulation)
    names = {f.name for cls in classes for f in dataclasses.fields(cls)} | {"crash"}
    names |= set(PolicyOptions().named())
    for name in names:
        message = message.replace(f"'{name}'", "--" + name.replace("_", "-"))
    return re.sub(r"'([a-z_][a-z0-9_]*)' must", r"--param \1 must", message)


def parse_params(pairs: list[str] | None) -> dict[str, str]:
    out = {}
    for pair in pairs or ():
        name, eq, value = pair.partition("=")
        if not eq or not name.strip():
            raise typer.BadParameter(
                f"expected NAME=VALUE such as learning_rate=0.1, got {pair!r}",
                param_hint="'--param'",
            )
        out[name.strip()] = value.strip()
    return out


def read_param_file(path: Path | None) -> dict:
    if path is None:
        return {}
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except OSError as err:
        raise typer.BadParameter(
            f"cannot read {path}: {err.strerror}", param_hint="'--param-file'"
        ) from None
    except tomllib.TOMLDecodeError as err:
        raise typer.BadParameter(
            f"{path} is not valid TOML ({err}); write one name = value per line",
            param_hint="'--param-file'",
        ) from None


def policy_spec(algorithm: str, values: dict) -> PolicySpec:
    """The policy of ``--algorithm`` with the parameters given; usage errors name the option."""
    name = "threshold" if algorithm == ORACLE else algorithm
    try:
        spec = PolicySpec.make(name)
    except PolicyLoadError as err:
        raise typer.BadParameter(str(err), param_hint="'--algorithm'") from None
    if algorithm == ORACLE:
        return spec  # the oracle has no policy of its own; these values are not used
    try:
        return PolicySpec.make(name, values)
    except PolicyConfigError as err:
        raise typer.BadParameter(option_name(str(err))) from None


def policy_values(
    *, param: list[str] | None, param_file: Path | None, **options: object
) -> dict[str, object]:
    """The policy parameters given: the file's, then the named options', then --param's."""
    values = dict(read_param_file(param_file))
    values.update({k: v for k, v in options.items() if v is not None})
    values.update(parse_params(param))
    return values


def build_config(
    policy: PolicyOptions,
    model: ModelOptions,
    faults: FaultOptions,
    timing: TimingOptions,
    *,
    runs: int,
    seed: int,
) -> tuple[RunConfig, dict | None]:
    """Parse and validate the groups into the run's configuration, and the fault scenario
    file's contents (for the log); a bad value raises typer.BadParameter naming the option."""
    load_values = parse_loads(model.loads)
    spec = policy.spec()
    try:
        world = WorldParams(
            loads=load_values,
            noise=model.noise,
            arrivals=parse_rates(model.arrivals),
            arrival_decay=model.arrival_decay,
            max_ticks=model.max_ticks,
        )
        cfg = RunConfig(
            world=world,
            policy=spec,
            algorithm=policy.algorithm if policy.algorithm == ORACLE else spec.name,
            robots=model.robots,
            runs=runs,
            seed=seed,
            work_rates=parse_work_rates(model.work_rates),
        )
    except ConfigError as err:
        raise typer.BadParameter(option_name(str(err))) from None
    fault_model, scenario = faults.build()
    return cfg.with_(faults=fault_model, timing=timing.build()), scenario
