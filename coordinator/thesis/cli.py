"""`gridswarm reproduce CHAPTER`: a thesis chapter's numbers beside ours, as a table and as JSON.

A chapter is a package ``gridswarm.coordinator.thesis.<chapter>`` whose ``reproduce`` module has
``experiments(out: Path, quick: bool, runner: str) -> list[Step]`` (named steps, each returning its rows) and
``RUNNERS`` (the runners it offers, the fastest first: the default); this command runs the steps with a progress bar,
prints the rows and writes ``OUT/<chapter>.json`` (one object per row, each with its ``kind`` and ``runner``) so a
machine can compare. The ch. 2 attack experiment is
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
from gridswarm.errors import UsageError

Chapter = Literal["ch2", "ch3", "ch4"]
CHAPTERS = get_args(Chapter)
RunnerName = Literal["engine", "lockstep", "realtime"]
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
        runner: Annotated[RunnerName | None, typer.Option(
            help="engine: in process (the default: the fastest, the same numbers); lockstep: every experiment as "
                 "agent processes over Zenoh, metrics from the recording, plus max |lockstep − engine| per "
                 "experiment; realtime: the delay and fault experiments on the wall clock beside lockstep")] = None,
        only: Annotated[list[str] | None, typer.Option(
            "--only", metavar="TEXT", help="only the steps whose name contains TEXT (any case; repeatable)")] = None,
    ) -> None:
        """Run every experiment of a thesis chapter; print the thesis's numbers beside ours.

        \b
        Example:
          gridswarm reproduce ch3 --quick --out repro-ch3
          gridswarm reproduce ch2 --runner lockstep --quick --only "Table 2.1"
        """
        from gridswarm.coordinator.outputs import writable_dir
        from gridswarm.coordinator.progress import progress

        module = importlib.import_module(f"gridswarm.coordinator.thesis.{chapter}.reproduce")
        offered: tuple[str, ...] = module.RUNNERS
        chosen = runner or offered[0]
        if chosen not in offered:
            raise UsageError(f"--runner {chosen}: {chapter} offers {' | '.join(offered)}")
        writable_dir(out, "--out")
        steps: list[Step] = module.experiments(out, quick, chosen)
        if only:
            steps = [s for s in steps if any(text.casefold() in s.name.casefold() for text in only)]
            if not steps:
                names = "; ".join(s.name for s in module.experiments(out, quick, chosen))
                raise UsageError(f"--only {' / '.join(only)} matches no step of {chapter}: {names}")
        rows: list[Row] = []
        with progress(f"reproduce {chapter} ({chosen})", len(steps)) as bar:
            for k, step in enumerate(steps):
                bar.update(k, detail=step.name)
                rows += step.rows()
        (out / f"{chapter}.json").write_text(json.dumps([r.as_dict() for r in rows], indent=2))
        print_rows(chapter, rows)
        typer.echo(f"{len(rows)} rows → {out / (chapter + '.json')}")

    @app.command("reproduce-summary")
    def reproduce_summary(
        folder: Annotated[Path, typer.Argument(help="folder holding ch2.json, ch3.json, ch4.json")] = Path(
            "docs/thesis"),
        readme: Annotated[Path, typer.Option(help="README whose generated block to rewrite")] = Path("README.md"),
        check: Annotated[bool, typer.Option(help="only say whether the README's block is up to date")] = False,
    ) -> None:
        """Count, per chapter, which thesis numbers reproduce under which reading (from the JSON) into the README.

        \b
        Example:
          gridswarm reproduce ch2 --out docs/thesis && gridswarm reproduce-summary docs/thesis
        """
        from gridswarm.coordinator.thesis.summary import replace_section, section

        if not readme.is_file():
            raise UsageError(f"--readme {readme}: no such file")
        text = readme.read_text()
        new = replace_section(text, section(folder))
        if check:
            if new != text:
                raise UsageError(f"{readme}: its thesis summary differs from {folder}/*.json (run without --check)")
            typer.echo(f"{readme}: up to date with {folder}/*.json")
            return
        readme.write_text(new)
        typer.echo(f"{readme}: thesis summary from {folder}/*.json")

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
