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
        """Rebuild a complete, indexed MCAP from a recording whose writer was killed.

        \b
        Example:
          gridswarm recover runs/k1/run.mcap --out runs/k1/run.fixed.mcap
        """
        from gridswarm.coordinator.outputs import writable_file
        from gridswarm.coordinator.record.reader import checked_recording
        from gridswarm.coordinator.record.recover import recover as rebuild

        target = writable_file(out or recording.with_suffix(".recovered.mcap"), "--out")
        counts = rebuild(checked_recording(recording), target)
        typer.echo(json.dumps({"out": str(target), **counts}))
