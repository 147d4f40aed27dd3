"""`gridswarm compose SCENARIO.toml [--out FILE]`: write the docker-compose file that runs a scenario."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated

import typer

from gridswarm.errors import UsageError

DOCKERFILE = Path("docker/Dockerfile")  # relative to the build context, as the compose file names it


def checkout() -> Path | None:
    """The gridswarm checkout this command runs from (it holds docker/Dockerfile), or None for an installed wheel."""
    root = Path(__file__).resolve().parents[2]
    return root if (root / DOCKERFILE).is_file() else None


def build_context(out: Path | None, context: str) -> str:
    """The build context, relative to the compose file (``out``; None: printed, for the current folder), that
    holds docker/Dockerfile: the one given if it does; by default the checkout's, wherever the compose file goes;
    else refused, naming what to pass."""
    here = out.resolve().parent if out is not None else Path.cwd()
    if (here / context / DOCKERFILE).is_file():
        return context
    root = checkout()
    if context == "." and root is not None:
        return os.path.relpath(root, here)
    raise UsageError(f"--context {context}: {here / context / DOCKERFILE} does not exist; pass --context with the "
                     "gridswarm checkout (the folder holding docker/Dockerfile), relative to the compose file")



def register(app: typer.Typer) -> None:
    @app.command()
    def compose(
        scenario: Annotated[Path, typer.Argument(help="scenario TOML file", exists=True, dir_okay=False)],
        out: Annotated[Path | None, typer.Option("--out", "-o", help="compose file to write (default: stdout)")] = None,
        context: Annotated[str, typer.Option(help="docker build context, relative to the compose file")] = ".",
        stack: Annotated[bool, typer.Option("--stack", help="the Docker Swarm stack file of the same services "
                                                            "(docker stack deploy -c FILE NAME)")] = False,
    ) -> None:
        """Write a docker-compose file for a scenario: router, coordinator, recorder, one service per family.

        \b
        Example:
          gridswarm compose scenarios/kuramoto.toml --out docker-compose.kuramoto.yml
        """
        from gridswarm.coordinator.compose.generate import compose_text
        from gridswarm.coordinator.outputs import writable_file

        if out is not None:
            writable_file(out, "--out")
        context = build_context(out, context)
        text = compose_text(scenario, out, context, stack)
        if out is None:
            typer.echo(text, nl=False)
        else:
            out.write_text(text)
            typer.echo(f"wrote {out}", err=True)
