"""`gridswarm reproduce CHAPTER`: a thesis chapter's numbers beside ours, as a table and as JSON.

A chapter is a package ``gridswarm.coordinator.thesis.<chapter>`` whose ``reproduce`` module has
``experiments(out: Path, quick: bool) -> list[Step]`` (named steps, each returning its rows) and
``reproduce(out, quick)`` running them all; this command runs the steps with a progress bar, prints the rows and writes
``OUT/<chapter>.json`` (one object per thesis number) so a machine can compare. The ch. 2 attack experiment is
``gridswarm attack ch2``, beside the attacker's own commands.
"""

from __future__ import annotations

import importlib
import json
from pathlib import Path
from typing import Annotated, Literal, get_args

import typer

from gridswarm.coordinator.attack.cli import attack_app
from gridswarm.coordinator.thesis.rows import Row, Step, print_rows

Chapter = Literal["ch2", "ch3", "ch4"]
CHAPTERS = get_args(Chapter)
SetOpt = Annotated[list[str] | None, typer.Option("--set", metavar="KEY=VALUE",
                                                  help="override a scenario value: dotted.key=value")]


def register(app: typer.Typer) -> None:
    @app.command()
    def reproduce(
        chapter: Annotated[Chapter, typer.Argument(help="ch2 | ch3 | ch4")],
        out: Annotated[Path, typer.Option("--out", "-o", help="folder for CHAPTER.json, figures and runs")] = Path(
            "gridswarm-reproduce"
        ),
        quick: Annotated[bool, typer.Option(help="shorter runs, for a smoke check")] = False,
    ) -> None:
        """Run every experiment of a thesis chapter; print the thesis's numbers beside ours.

        \b
        Example:
          gridswarm reproduce ch3 --quick --out repro-ch3
        """
        from gridswarm.coordinator.outputs import writable_dir
        from gridswarm.coordinator.progress import progress

        writable_dir(out, "--out")
        module = importlib.import_module(f"gridswarm.coordinator.thesis.{chapter}.reproduce")
        steps: list[Step] = module.experiments(out, quick)
        rows: list[Row] = []
        with progress(f"reproduce {chapter}", len(steps)) as bar:
            for k, (name, run) in enumerate(steps):
                bar.update(k, detail=name)
                rows += run()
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
        """DAPI vs RADAPI under a bias attack on inverter 1's y, unsigned and signed (scenarios/attack_ch2.toml).

        \b
        Example:
          gridswarm attack ch2 --out attack-ch2
        """
        from gridswarm.coordinator.thesis.ch2.attack import CONTROLLERS, run_experiment

        typer.echo(run_experiment(out, set_ or [], CONTROLLERS, mode))
