"""Recording tools on the command line: `gridswarm recover`."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer


def register(app: typer.Typer) -> None:
    @app.command()
    def recover(
        recording: Annotated[Path, typer.Argument(help="a run.mcap, possibly cut short", exists=True, dir_okay=False)],
        out: Annotated[Path | None, typer.Option("--out", "-o", help="default: RECORDING.recovered.mcap")] = None,
    ) -> None:
        """Rebuild a complete, indexed MCAP from a recording whose writer was killed."""
        from gridswarm.coordinator.record.recover import recover as rebuild

        target = out or recording.with_suffix(".recovered.mcap")
        counts = rebuild(recording, target)
        typer.echo(json.dumps({"out": str(target), **counts}))
