"""Recording tools on the command line: `gridswarm recover`, `gridswarm export`."""

from __future__ import annotations

import json
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer


class ExportEncoding(StrEnum):
    protobuf = "protobuf"
    json = "json"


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

    @app.command("export")
    def export_(
        recording: Annotated[Path, typer.Argument(help="a run.mcap", exists=True, dir_okay=False)],
        encoding: Annotated[ExportEncoding, typer.Option(
            help="protobuf: Foxglove and Rerun's MCAP loader decode every field; json: with the jsonschema schemas")]
        = ExportEncoding.protobuf,
        out: Annotated[Path | None, typer.Option("--out", "-o", help="default: RECORDING.ENCODING.mcap")] = None,
    ) -> None:
        """Write a recording with protobuf or json messages (msgpack stays on the wire and in run.mcap).

        \b
        Example:
          gridswarm export runs/k1/run.mcap --encoding protobuf -o k1.pb.mcap
        """
        from gridswarm.coordinator.record.export import export

        target = out or recording.with_suffix(f".{encoding.value}.mcap")
        typer.echo(json.dumps(export(recording, target, encoding.value)))  # errors: the CLI's one error path
