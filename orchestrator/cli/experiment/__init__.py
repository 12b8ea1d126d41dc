"""`swarm experiment`: one module per experiment (`paper`, `faults`, `latency`); the options,
the parsing, the progress bar and the report header they share are in `common`."""

import typer

from swarm.orchestrator.cli.experiment import faults, latency, paper

app = typer.Typer(help="Reproduce published experiments.", no_args_is_help=True)
app.command("paper")(paper.paper)
app.command("faults")(faults.faults)
app.command("latency")(latency.latency)

__all__ = ["app"]
