"""`swarm analyze`, `swarm compare`, `swarm log verify` and `swarm log recover`: run logs in,
measures and verdicts out.

A thin edge over swarm.orchestrator.analysis: it expands paths, turns a path that is no
run log into one line on stderr with exit code 2, and a damaged or altered log (or, with
``--pki``, one the authority did not sign) into one line with exit code 1, and prints:
tables that fit the terminal, CSV, Markdown, or one JSON object (``--format``; ``--json``
is ``--format json``).
"""

from __future__ import annotations

import json
import sys
import warnings
from pathlib import Path
from typing import Annotated

import typer

from swarm.orchestrator import analysis
from swarm.orchestrator.analysis.logread import DamagedLogError, LogError, TornLogWarning
from swarm.orchestrator.cli.sheets import Format

log_app = typer.Typer(help="Run log tools.", no_args_is_help=True)

FormatOpt = Annotated[
    Format | None,
    typer.Option(
        "--format",
        help="table (fits the terminal's width), csv, json or markdown.",
        show_default="table",
    ),
]
JsonOpt = Annotated[bool, typer.Option("--json", help="The same as --format json.")]
PkiOpt = Annotated[
    Path | None,
    typer.Option(
        "--pki",
        help="A secure run's certificates: the log must be signed by this authority's env.",
    ),
]


def output_format(fmt: Format | None, json_out: bool) -> Format:
    """--format, with --json as its alias; the two may not disagree."""
    if json_out and fmt not in (None, Format.json):
        raise typer.BadParameter(
            f"--json means --format json; drop one of them (got --format {fmt.value})",
            param_hint="'--json'",
        )
    return Format.json if json_out else fmt or Format.table


def _fail(message: str, code: int = 2) -> typer.Exit:
    print(f"swarm: error: {message}", file=sys.stderr)
    return typer.Exit(code)


def _authority(pki_dir: Path | None) -> Path | None:
    """--pki DIR: the authority's ca.pem in it (exit 2 if it is not there)."""
    if pki_dir is None:
        return None
    ca = pki_dir / "ca.pem"
    if not ca.is_file():
        raise _fail(f"{ca} is missing: pass the directory 'swarm pki init' wrote (--pki)")
    return ca


def _unreadable(path: Path, message: str) -> typer.Exit:
    """A log the analysis cannot read: exit 1 with the verifier's verdict where its bytes
    were damaged or altered (a flipped byte in its configuration, say), else exit 2."""
    from swarm.orchestrator.analysis.verify import ALTERED, DAMAGED, verify_log

    try:
        verdict = verify_log(path)
    except LogError:
        return _fail(message)
    return _fail(verdict.text, 1) if verdict.status in (ALTERED, DAMAGED) else _fail(message)


def expand(paths: list[Path]) -> list[Path]:
    """Files as given; a directory stands for the .mcap files in it (sorted)."""
    out = []
    for p in paths:
        if p.is_dir():
            found = sorted(p.glob("*.mcap"))
            if not found:
                raise _fail(f"{p} holds no .mcap run logs; pass log files or a directory of them")
            out += found
        else:
            out.append(p)
    return out


def analyse_paths(paths: list[Path], *, with_series: bool = True, ca=None) -> list[dict]:
    """The measures of every run; exit 2 with one line naming the first file that is no run
    log, 1 for the first damaged one (or with ``ca``, one that authority did not sign)."""
    runs, read = [], set()
    for path in expand(paths):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", TornLogWarning)  # said below, on one line
                run = analysis.read_run(path, ca)
            if run.segments:  # a resumed run: its segments are one run, counted once
                if tuple(run.segments) in read:
                    continue
                read.add(tuple(run.segments))
            runs.append(analysis.run_measures(run, with_series=with_series))
        except DamagedLogError as err:
            raise _fail(str(err), 1) from None
        except LogError as err:
            raise _unreadable(path, str(err)) from None
        except (ValueError, KeyError, TypeError, IndexError) as err:
            raise _unreadable(
                path,
                f"{path} is not a readable swarm run log ({type(err).__name__}: {err}); "
                "pass a log written by `swarm up` or `swarm sim --out`",
            ) from None
        verdict = run.verdict
        if ca is not None and not (verdict.ok and verdict.signature_checked):
            raise _fail(f"{verdict.text} (--pki: only logs its authority signed are read)", 1)
        if run.torn:
            print(f"swarm: warning: {run.torn}", file=sys.stderr)
        elif run.verdict is not None and run.verdict.ok is False:
            print(f"swarm: warning: {run.verdict.text}", file=sys.stderr)
    return runs


def analyze(
    paths: Annotated[
        list[Path],
        typer.Argument(
            help="Run logs (.mcap), or directories of them.",
            metavar="RUN.mcap...",
            show_default=False,
        ),
    ],
    fmt: FormatOpt = None,
    json_out: JsonOpt = False,
    plot: Annotated[
        Path | None,
        typer.Option(help="Draw the load curves and robots per task (mean and band) to this PNG."),
    ] = None,
    pki_dir: PkiOpt = None,
) -> None:
    """Measures of each run and their mean with a 95% interval: makespan, optimum, waste, switches, policies, faults."""
    fmt = output_format(fmt, json_out)
    if plot is not None and not plot.parent.is_dir():
        raise _fail(f"cannot write {plot}: {plot.parent} is not a directory (--plot)")
    ca = _authority(pki_dir)
    runs = analyse_paths(paths, ca=ca)
    _warn_host(runs)
    result = {"n": len(runs), "runs": runs, "mean": analysis.aggregate(runs)}
    result["pki"] = None if ca is None else str(ca)
    if plot is not None:
        from swarm.orchestrator.analysis.plots import plot_runs
        from swarm.orchestrator.cli.summaries import policy_label

        loads, robots = analysis.curves(runs)
        first = runs[0]
        title = f"{policy_label(first)}, {first['robots']} robots, noise {first['noise']:g}"
        plot_runs(loads, robots, plot, title + (f" ({len(runs)} logs)" if len(runs) > 1 else ""))
        result["plot"] = str(plot)
    from swarm.orchestrator.cli import tables

    if fmt is Format.json:
        print(json.dumps(result))
    elif fmt is Format.csv:
        sys.stdout.write(tables.analysis_csv(result))
    elif fmt is Format.markdown:
        sys.stdout.write(tables.analysis_markdown(result))
    else:
        tables.print_analysis(result)


def _warn_host(runs: list[dict]) -> None:
    """On stderr: the emulated runs whose machine did not keep the time they asked for."""
    slow = [r for r in runs if r.get("host_kept_up") is False]
    if slow:
        names = ", ".join(Path(r["file"]).name for r in slow[:3]) + (
            " ..." if len(slow) > 3 else ""
        )
        typer.echo(
            f"warning: the machine did not keep the time asked in {len(slow)} of {len(runs)} "
            f"runs ({names}): their staleness and lateness are partly the host's, not the "
            "model's ('host' in --format json); run them again with a larger --tick-ms",
            err=True,
        )


def compare(
    a: Annotated[Path, typer.Argument(help="Baseline: a run log or a directory of them.")],
    b: Annotated[Path, typer.Argument(help="Changed: a run log or a directory of them.")],
    fmt: FormatOpt = None,
    json_out: JsonOpt = False,
    pki_dir: PkiOpt = None,
) -> None:
    """The difference B - A of every measure, with its 95% Welch interval."""
    from swarm.orchestrator.stats import welch

    fmt = output_format(fmt, json_out)
    ca = _authority(pki_dir)
    runs_a = analyse_paths([a], with_series=False, ca=ca)
    runs_b = analyse_paths([b], with_series=False, ca=ca)
    emulated = any(r["source"] == "emulator" for r in runs_a + runs_b)
    faults = any(r.get("optimum_faults") is not None for r in runs_a + runs_b)
    timed = any(r.get("optimum_timing") is not None for r in runs_a + runs_b)
    measures = (
        analysis.MEASURES
        + (analysis.FAULT_MEASURES if faults else ())
        + (analysis.TIMING_MEASURES if timed else ())
        + (analysis.EMULATED_MEASURES if emulated else ())
    )
    rows = []
    for key, label, lower_better in measures:
        xa = [float(r[key]) for r in runs_a if r.get(key) is not None]
        xb = [float(r[key]) for r in runs_b if r.get(key) is not None]
        if not xa or not xb:
            continue
        diff = welch(xa, xb)
        rows.append(
            {
                "measure": key,
                "label": label,
                "a": sum(xa) / len(xa),
                "b": sum(xb) / len(xb),
                "n_a": len(xa),
                "n_b": len(xb),
                "difference": diff["estimate"],
                "ci95": diff["ci95"],
                "significant": diff["significant"],
                "reading": _reading(diff, lower_better),
            }
        )
    result = {"a": str(a), "b": str(b), "n_a": len(runs_a), "n_b": len(runs_b), "measures": rows}
    result["pki"] = None if ca is None else str(ca)
    from swarm.orchestrator.cli import tables

    if fmt is Format.json:
        print(json.dumps(result))
    elif fmt is Format.csv:
        sys.stdout.write(tables.comparison_csv(result))
    elif fmt is Format.markdown:
        sys.stdout.write(tables.comparison_markdown(result))
    else:
        tables.print_comparison(result)


def _reading(diff: dict, lower_better: bool | None) -> str:
    if diff["significant"] is None:
        return "no interval: 1 run"
    if not diff["significant"]:
        return "no clear difference"
    if lower_better is None:
        return "higher" if diff["estimate"] > 0 else "lower"
    better = (diff["estimate"] < 0) == lower_better
    return "better" if better else "worse"


@log_app.command("verify")
def verify(
    path: Annotated[Path, typer.Argument(help="A run log (.mcap).", show_default=False)],
    pki_dir: PkiOpt = None,
) -> None:
    """Say whether a run log is complete and unaltered (its digest), and signed (with --pki,
    by that authority); exit 1 for any other verdict, damage included."""
    from swarm.orchestrator.analysis.verify import verify_log

    ca = _authority(pki_dir)
    try:
        verdict = verify_log(path, ca)
    except LogError as err:
        raise _fail(str(err)) from None
    print(verdict.text)
    if verdict.ok is not True:
        raise typer.Exit(1)


@log_app.command("recover")
def recover(
    src: Annotated[Path, typer.Argument(help="A torn (or intact) run log.")],
    dst: Annotated[Path, typer.Argument(help="Where to write the valid, indexed copy.")],
    force: Annotated[bool, typer.Option("--force", help="Replace DST if it exists.")] = False,
) -> None:
    """Rewrite a run log cut short (a killed run, no footer) as a valid indexed MCAP file."""
    from swarm.orchestrator.analysis.logread import recover as rewrite

    try:
        count = rewrite(src, dst, overwrite=force)
    except LogError as err:
        raise _fail(str(err)) from None
    except FileExistsError as err:
        raise _fail(f"{err}".replace("pass overwrite=True", "pass --force")) from None
    except (ValueError, OSError) as err:
        raise _fail(f"cannot recover {src} into {dst}: {err}") from None
    print(f"recovered {count} messages from {src} into {dst}")
