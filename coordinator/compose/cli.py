"""`gridswarm compose SCENARIO.toml [--out FILE]`: write the docker-compose file that runs a scenario."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def register(app: typer.Typer) -> None:
    @app.command()
    def compose(
        scenario: Annotated[Path, typer.Argument(help="scenario TOML file", exists=True, dir_okay=False)],
        out: Annotated[Path | None, typer.Option("--out", "-o", help="compose file to write (default: stdout)")] = None,
        context: Annotated[str, typer.Option(help="docker build context, relative to the compose file")] = ".",
        stack: Annotated[bool, typer.Option("--stack", help="the Docker Swarm stack file of the same services "
                                                            "(docker stack deploy -c FILE NAME)")] = False,
    ) -> None:
        """Write a docker-compose file for a scenario: router, coordinator, recorder, one service per family."""
        from gridswarm.coordinator.compose.generate import compose_text
        from gridswarm.errors import GridswarmError

        try:
            text = compose_text(scenario, out, context, stack)
        except GridswarmError as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(1) from None
        if out is None:
            typer.echo(text, nl=False)
        else:
            out.write_text(text)
            typer.echo(f"wrote {out}", err=True)
