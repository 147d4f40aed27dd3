"""`gridswarm reproduce CHAPTER`: a thesis chapter's numbers beside ours, as a table and as JSON.

A chapter is a module ``gridswarm.coordinator.reproduce_<chapter>`` with
``reproduce(out: Path, quick: bool) -> list[Row]``; this command runs it, prints the rows and writes
``OUT/<chapter>.json`` (one object per thesis number) so a machine can compare.
"""

from __future__ import annotations

import importlib
import importlib.util
import json
from pathlib import Path
from typing import Annotated

import typer

from gridswarm.coordinator.thesis.rows import Row, print_rows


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
        module = f"gridswarm.coordinator.reproduce_{chapter}"
        if not chapter.isidentifier() or importlib.util.find_spec(module) is None:
            known = sorted(
                p.stem.removeprefix("reproduce_") for p in Path(__file__).parent.glob("reproduce_*.py")
            )
            typer.echo(f"error: no chapter {chapter!r}; available: {', '.join(known) or 'none yet'}", err=True)
            raise typer.Exit(2)
        out.mkdir(parents=True, exist_ok=True)
        rows: list[Row] = importlib.import_module(module).reproduce(out, quick)
        (out / f"{chapter}.json").write_text(json.dumps([r.as_dict() for r in rows], indent=2))
        print_rows(chapter, rows)
        typer.echo(f"{len(rows)} rows → {out / (chapter + '.json')}")
