"""The CLI's shared model options (Annotated Typer types) and their parsing into a RunConfig.

`swarm sim` and `swarm up` take the same model options; they are declared once
here. This module is the CLI edge: it turns text into typed values and domain
errors into one-line usage errors that name the option.
"""

from __future__ import annotations

import dataclasses
import re
import tomllib
from pathlib import Path
from typing import Annotated

import typer

from swarm.environment.errors import ConfigError
from swarm.environment.hub.emulation import Emulation
from swarm.environment.model.world import WorldParams
from swarm.orchestrator.config import ORACLE, RunConfig
from swarm.orchestrator.emulate.foxglove import DEFAULT_BIND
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
LoadsOpt = Annotated[
    str,
    typer.Option(
        help="Initial loads per task, comma-separated integers >= 0.", rich_help_panel=MODEL
    ),
]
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


# options that set a policy parameter of the same name (kept from before --param)
PARAMETER_OPTIONS = ("selection", "sigma", "theta_min", "theta_max", "steepness", "learning_rate")


def option_name(message: str) -> str:
    """Rewrite a domain error's field names ('max_ticks') as the CLI's (--max-ticks)."""
    classes = (RunConfig, WorldParams, Emulation)
    names = {f.name for cls in classes for f in dataclasses.fields(cls)} | {"crash"}
    names |= set(PARAMETER_OPTIONS)
    for name in names:
        message = message.replace(f"'{name}'", "--" + name.replace("_", "-"))
    return re.sub(r"'([a-z_][a-z0-9_]*)' must", r"--param \1 must", message)


MODEL_OPTIONS = (
    "algorithm",
    "selection",
    "robots",
    "loads",
    "noise",
    "arrivals",
    "arrival_decay",
    "seed",
    "max_ticks",
    "sigma",
    "theta_min",
    "theta_max",
    "steepness",
    "learning_rate",
    "work_rates",
    "param",
    "param_file",
)


def model_options(values: dict) -> dict:
    """The model options among a command's parameters (pass it ``locals()``)."""
    return {name: values[name] for name in MODEL_OPTIONS}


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
    *,
    algorithm: str,
    selection: str | None,
    robots: int,
    loads: str,
    noise: float,
    arrivals: str | None,
    arrival_decay: float,
    runs: int,
    seed: int,
    max_ticks: int,
    sigma: float | None,
    theta_min: float | None,
    theta_max: float | None,
    steepness: float | None,
    learning_rate: float | None,
    work_rates: str | None,
    param: list[str] | None = None,
    param_file: Path | None = None,
) -> RunConfig:
    """Parse and validate; a bad value raises typer.BadParameter naming the option."""
    load_values = parse_loads(loads)
    values = policy_values(
        param=param,
        param_file=param_file,
        selection=selection,
        sigma=sigma,
        theta_min=theta_min,
        theta_max=theta_max,
        steepness=steepness,
        learning_rate=learning_rate,
    )
    spec = policy_spec(algorithm, values)
    try:
        world = WorldParams(
            loads=load_values,
            noise=noise,
            arrivals=parse_rates(arrivals),
            arrival_decay=arrival_decay,
            max_ticks=max_ticks,
        )
        return RunConfig(
            world=world,
            policy=spec,
            algorithm=algorithm if algorithm == ORACLE else spec.name,
            robots=robots,
            runs=runs,
            seed=seed,
            work_rates=parse_work_rates(work_rates),
        )
    except ConfigError as err:
        raise typer.BadParameter(option_name(str(err))) from None


_HOST_PORT = re.compile(r"^(?P<host>[A-Za-z0-9.\-]+|\[[0-9A-Fa-f:]+\]):(?P<port>\d{1,5})$")


def check_run_id(run_id: str) -> str:
    from swarm.environment.wire.protocol import check_run_id as check

    try:
        return check(run_id)
    except ValueError as err:
        raise typer.BadParameter(str(err), param_hint="'--run-id'") from None


def pki_files(pki_dir: Path, names: list[str], connect: str | None = None):
    """The TLS files of each of ``names`` in a run's PKI directory (those of the first are
    returned); a usage error naming --pki if one is missing, or --connect if ``connect`` is
    not a TLS endpoint (a secure run is reached over TLS only)."""
    from swarm.environment.errors import PkiError
    from swarm.environment.security import pki

    try:
        files = [pki.files(pki_dir, name) for name in names]
    except PkiError as err:
        raise typer.BadParameter(str(err), param_hint="'--pki'") from None
    if connect is not None and not connect.startswith("tls/"):
        raise typer.BadParameter(
            f"a secure run is reached over TLS: use tls/HOST:PORT, got {connect!r}",
            param_hint="'--connect'",
        )
    return files[0] if files else None


def parse_host_port(text: str, option: str) -> tuple[str, int]:
    """``HOST:PORT`` (an IPv6 host in brackets) to (host, port); a usage error names ``option``."""
    match = _HOST_PORT.match(text)
    if match is None or int(match["port"]) > 65535:
        raise typer.BadParameter(
            f"expected HOST:PORT such as 127.0.0.1:7447 (port 0: any free one), got {text!r}",
            param_hint=f"'{option}'",
        )
    return match["host"].strip("[]"), int(match["port"])


FOXGLOVE_DEFAULT = DEFAULT_BIND
FoxgloveOpt = Annotated[
    str | None,
    typer.Option(
        metavar="[HOST:PORT]",
        help="Serve the run live over the Foxglove WebSocket protocol (Foxglove, Lichtblick: "
        f"open a connection to ws://HOST:PORT); alone: {FOXGLOVE_DEFAULT}, loopback only. "
        "Channels and schemas as in the run's log.",
        show_default=False,
    ),
]
