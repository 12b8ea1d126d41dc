"""The fault and the timing options `swarm sim`, `swarm up` and `swarm experiment` share, as
two option groups (swarm.orchestrator.cli.groups), and the TOML scenario file.

    --loss P [--burst B]  --partition SPEC@T1-T2 (repeatable)  --crash K@T[+D] (repeatable)
    --restart fresh|keep  --faults FILE.toml
    --obs-lag L  --act-lag A  --on-silence persist|idle  --max-staleness K

A scenario file names a schedule with the same keys (``loss``, ``burst``,
``partition = ["0-9@100-150"]``, ``crash = ["3@50+20"]``, ``restart``, and an
optional ``name``); options given on the command line override it. The result
is a :class:`swarm.environment.model.faults.FaultModel`, part of the run's configuration;
the timing options make its :class:`swarm.environment.model.timing.Timing`.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import typer

from swarm.environment.errors import ConfigError
from swarm.environment.model.faults import Crash, FaultModel, Partition
from swarm.environment.model.timing import Timing

FAULTS = "Faults (simulator and emulator alike)"

LossOpt = Annotated[
    float | None,
    typer.Option(
        min=0.0,
        max=0.99,
        help="Probability that each observation, and each choice, is lost (per link direction).",
        rich_help_panel=FAULTS,
    ),
]
BurstOpt = Annotated[
    float | None,
    typer.Option(
        min=1.0,
        help="Bursty loss: mean loss run in ticks (a Gilbert-Elliott chain per robot); "
        "without it, losses are independent.",
        rich_help_panel=FAULTS,
    ),
]
PartitionOpt = Annotated[
    list[str] | None,
    typer.Option(
        help="SPEC@T1-T2: robots SPEC (0-9, 3,5,7, or 30% chosen by the seed) exchange nothing "
        "with the environment in ticks [T1, T2). Repeatable.",
        rich_help_panel=FAULTS,
    ),
]
CrashOpt = Annotated[
    list[str] | None,
    typer.Option(
        help="K@T[+D]: K robots (chosen by the seed) die at tick T; with +D they come back D "
        "ticks later as new processes. Repeatable.",
        rich_help_panel=FAULTS,
    ),
]
RestartOpt = Annotated[
    str | None,
    typer.Option(
        help="What a restarted robot starts from: fresh (its initial state) or keep (the state "
        "it had).",
        rich_help_panel=FAULTS,
    ),
]
FaultsFileOpt = Annotated[
    Path | None,
    typer.Option(
        "--faults",
        help="A TOML scenario: loss, burst, partition, crash, restart (the options override it).",
        rich_help_panel=FAULTS,
    ),
]


@dataclass(frozen=True)
class FaultOptions:
    """The fault schedule: each option left out (None) comes from --faults, else the default."""

    loss: LossOpt = None
    burst: BurstOpt = None
    partition: PartitionOpt = None
    crash: CrashOpt = None
    restart: RestartOpt = None
    faults_file: FaultsFileOpt = None

    def build(self) -> tuple[FaultModel, dict | None]:
        """The run's fault model, and the scenario file's contents (for the log); usage errors
        name the option."""
        scenario = read_scenario(self.faults_file)
        spec = {k: v for k, v in scenario.items() if k != "name"}
        given = {"loss": self.loss, "burst": self.burst}
        given |= {"partition": self.partition, "crash": self.crash}
        spec.update({k: v for k, v in given.items() if v is not None})
        if self.restart is not None:
            spec["restart"] = self.restart
        unknown = sorted(set(spec) - {"loss", "burst", "partition", "crash", "restart"})
        if unknown:
            raise typer.BadParameter(
                f"unknown keys {unknown} in {self.faults_file}: use loss, burst, partition, "
                "crash, restart (and name)",
                param_hint="'--faults'",
            )
        try:
            model = FaultModel(
                loss=float(spec.get("loss", FaultModel.loss)),
                burst=None if spec.get("burst") is None else float(spec["burst"]),
                partitions=tuple(Partition.parse(str(p)) for p in _listed(spec.get("partition"))),
                crashes=tuple(Crash.parse(str(c)) for c in _listed(spec.get("crash"))),
                restart=str(spec.get("restart", FaultModel.restart)),
            )
        except ConfigError as err:
            text = str(err)
            names = ("partition", "crash", "restart", "burst", "loss")
            hint = next((f"'--{k}'" for k in names if f"'{k}'" in text), "'--faults'")
            raise typer.BadParameter(text, param_hint=hint) from None
        except (TypeError, ValueError) as err:
            raise typer.BadParameter(
                f"{self.faults_file}: {err}", param_hint="'--faults'"
            ) from None
        return model, (scenario or None)


def _listed(value) -> list:
    if value is None:
        return []
    return list(value) if isinstance(value, list | tuple) else [value]


def read_scenario(path: Path | None) -> dict:
    if path is None:
        return {}
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except OSError as err:
        raise typer.BadParameter(
            f"cannot read {path}: {err.strerror}", param_hint="'--faults'"
        ) from None
    except tomllib.TOMLDecodeError as err:
        raise typer.BadParameter(f"{path} is not TOML: {err}", param_hint="'--faults'") from None


TIMING = "Staleness (simulator and lockstep emulator alike)"
ObsLagOpt = Annotated[
    int,
    typer.Option(
        min=0,
        max=1000,
        help="A robot decides at tick t on the observation of tick t - L.",
        rich_help_panel=TIMING,
    ),
]
ActLagOpt = Annotated[
    int,
    typer.Option(
        min=0, max=1000, help="A choice takes effect A ticks later.", rich_help_panel=TIMING
    ),
]
OnSilenceOpt = Annotated[
    str,
    typer.Option(
        help="A robot with no fresh choice this tick: persist (works on its commitment) or idle.",
        rich_help_panel=TIMING,
    ),
]
MaxStalenessOpt = Annotated[
    int | None,
    typer.Option(
        min=0,
        help="A commitment decided on an observation older than K ticks turns into idling.",
        rich_help_panel=TIMING,
    ),
]


@dataclass(frozen=True)
class TimingOptions:
    """Commitments and lags: the run's Timing."""

    obs_lag: ObsLagOpt = Timing.obs_lag
    act_lag: ActLagOpt = Timing.act_lag
    on_silence: OnSilenceOpt = Timing.on_silence
    max_staleness: MaxStalenessOpt = Timing.max_staleness

    def build(self) -> Timing:
        """The run's Timing; a usage error names the option."""
        try:
            return Timing(**dataclasses.asdict(self))
        except ConfigError as err:
            names = [f.name for f in dataclasses.fields(self)]
            name = next((k for k in names if f"'{k}'" in str(err)), "on_silence")
            raise typer.BadParameter(
                str(err), param_hint="'--" + name.replace("_", "-") + "'"
            ) from None
