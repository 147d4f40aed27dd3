"""``gridswarm report`` and ``gridswarm info``: what a recording holds, computed from it alone."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from gridswarm.errors import GridswarmError

McapArg = Annotated[Path, typer.Argument(help="a recording (run.mcap)", exists=True, dir_okay=False)]


def _fail(exc: BaseException) -> None:
    typer.echo(f"error: {exc}", err=True)
    raise typer.Exit(1)


def report(
    mcap: McapArg,
    out: Annotated[Path, typer.Option("--out", "-o", help="folder for report.md, report.json and the plots")],
    json_: Annotated[bool, typer.Option("--json", help="print the metrics as JSON")] = False,
) -> None:
    """Metrics, tables and plots computed from the recording alone."""
    from gridswarm.coordinator.report.write import write_report

    try:
        metrics = write_report(mcap, out)
    except GridswarmError as exc:
        _fail(exc)
    typer.echo(json.dumps(metrics, indent=2) if json_ else f"{out / 'report.md'}")


def info(
    mcap: McapArg,
    json_: Annotated[bool, typer.Option("--json", help="print as JSON")] = False,
) -> None:
    """Agents, channels, counts, duration and scenario of a recording."""
    from gridswarm.coordinator.report.info import format_info, recording_info

    try:
        data = recording_info(mcap)
    except GridswarmError as exc:
        _fail(exc)
    typer.echo(json.dumps(data, indent=2) if json_ else format_info(data))


def register(app: typer.Typer) -> None:
    app.command()(report)
    app.command()(info)
