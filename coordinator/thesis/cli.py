"""`gridswarm reproduce CHAPTER`: a thesis chapter's numbers beside ours, as a table and as JSON.

A chapter is a package ``gridswarm.coordinator.thesis.<chapter>`` whose ``reproduce`` module has
``reproduce(out: Path, quick: bool) -> list[Row]``; this command runs it, prints the rows and writes
``OUT/<chapter>.json`` (one object per thesis number) so a machine can compare. The ch. 2 attack experiment is
``gridswarm attack ch2``, beside the attacker's own commands.
"""

from __future__ import annotations

import importlib
import json
from pathlib import Path
from typing import Annotated

import typer

from gridswarm.coordinator.attack.cli import attack_app
from gridswarm.coordinator.thesis.rows import Row, print_rows

CHAPTERS = ("ch2", "ch3", "ch4")
SetOpt = Annotated[list[str] | None, typer.Option("--set", help="override a scenario value: dotted.key=value")]


def register(app: typer.Typer) -> None:
    @app.command()
    def reproduce(
        chapter: Annotated[str, typer.Argument(help="ch2 | ch3 | ch4")],
        out: Annotated[Path, typer.Option("--out", "-o", help="folder for CHAPTER.json, figures and runs")] = Path(
            "gridswarm-reproduce"
        ),
        quick: Annotated[bool, typer.Option(help="shorter runs, for a smoke check")] = False,
    ) -> None:
        """Run every experiment of a thesis chapter; print the thesis's numbers beside ours."""
        if chapter not in CHAPTERS:
            typer.echo(f"error: no chapter {chapter!r}; available: {', '.join(CHAPTERS)}", err=True)
            raise typer.Exit(2)
        out.mkdir(parents=True, exist_ok=True)
        module = importlib.import_module(f"gridswarm.coordinator.thesis.{chapter}.reproduce")
        rows: list[Row] = module.reproduce(out, quick)
        (out / f"{chapter}.json").write_text(json.dumps([r.as_dict() for r in rows], indent=2))
        print_rows(chapter, rows)
        typer.echo(f"{len(rows)} rows → {out / (chapter + '.json')}")

    @attack_app.command()
    def ch2(
        out: Annotated[Path, typer.Option("--out", "-o", help="folder for every run and attack_ch2.json/.md")] = Path(
            "gridswarm-attack-ch2"),
        mode: Annotated[str, typer.Option(help="mode of the unsigned attacked runs: lockstep | realtime")] = "lockstep",
        set_: SetOpt = None,
    ) -> None:
        """DAPI vs RADAPI under a bias attack on inverter 1's y, unsigned and signed (scenarios/attack_ch2.toml)."""
        from gridswarm.coordinator.thesis.ch2.attack import CONTROLLERS, run_experiment
        from gridswarm.errors import GridswarmError

        try:
            table = run_experiment(out, set_ or [], CONTROLLERS, mode)
        except GridswarmError as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(1) from None
        typer.echo(table)
