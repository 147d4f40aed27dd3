"""``gridswarm report`` and ``gridswarm info``: what a recording holds, computed from it alone."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

McapArg = Annotated[Path, typer.Argument(help="a recording (run.mcap)", exists=True, dir_okay=False)]


def report(
    mcap: McapArg,
    out: Annotated[Path, typer.Option("--out", "-o", help="folder for report.md, report.json and the plots")],
    json_: Annotated[bool, typer.Option("--json", help="print the metrics as JSON")] = False,
) -> None:
    """Metrics, tables and plots computed from the recording alone: the family's result (phase by phase where
    it has phases, e.g. demand against delivered power for TCLs), one quantity per figure with its unit.

    \b
    Example:
      gridswarm report gridswarm-demo/run.mcap -o gridswarm-demo/report
    """
    from gridswarm.coordinator.outputs import writable_dir
    from gridswarm.coordinator.record.reader import checked_recording
    from gridswarm.coordinator.report.write import write_report

    checked_recording(mcap)
    metrics = write_report(mcap, writable_dir(out, "--out"))
    typer.echo(json.dumps(metrics, indent=2) if json_ else f"{out / 'report.md'}")


def info(
    mcap: McapArg,
    json_: Annotated[bool, typer.Option("--json", help="print as JSON")] = False,
) -> None:
    """Agents, channels, counts, duration and scenario of a recording.

    \b
    Example:
      gridswarm info gridswarm-demo/run.mcap
    """
    from gridswarm.coordinator.record.reader import checked_recording
    from gridswarm.coordinator.report.info import format_info, recording_info

    data = recording_info(checked_recording(mcap))
    typer.echo(json.dumps(data, indent=2) if json_ else format_info(data))


def register(app: typer.Typer) -> None:
    app.command()(report)
    app.command()(info)
