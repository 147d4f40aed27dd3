"""`gridswarm sweep SCENARIO --grid delay=0,100ms --grid loss=0,10%`: a grid of runs, a table and a heat map."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer


def register(app: typer.Typer) -> None:
    @app.command()
    def sweep(
        scenario: Annotated[Path, typer.Argument(help="scenario TOML file", exists=True, dir_okay=False)],
        grid: Annotated[list[str], typer.Option(help="axis name=v1,v2,… (delay, loss, jitter, or a dotted key)")],
        metric: Annotated[str, typer.Option(help="the family's metric to map (default: the family's own)")] = "",
        mode: Annotated[str, typer.Option(help="engine | lockstep | realtime")] = "engine",
        out: Annotated[Path, typer.Option("--out", "-o", help="folder for the runs, sweep.json, sweep.png")] = Path(
            "gridswarm-sweep"
        ),
    ) -> None:
        """Run the grid (with a progress bar); write sweep.json, a table and a heat map of the metric."""
        from rich.console import Console
        from rich.progress import Progress
        from rich.table import Table

        from gridswarm.config.scenario import load_scenario
        from gridswarm.coordinator.sweep.grid import SweepError, check_grid, heat_map, parse_axis, run_grid
        from gridswarm.errors import GridswarmError
        from gridswarm.family import family

        try:
            axes = [parse_axis(g) for g in grid]
            fam = family(load_scenario(scenario).run.family)
            chosen = metric or fam.default_metric
            if not chosen:
                raise SweepError(f"family {fam.name!r} has no default metric; pass --metric")
            check_grid(scenario, axes, chosen)  # before a progress bar or a run
            total = 1
            for a in axes:
                total *= len(a.values)
            with Progress() as progress:
                task = progress.add_task(f"sweep {chosen}", total=total)
                result = run_grid(scenario, axes, mode, out, chosen, on_point=lambda _: progress.advance(task))
        except GridswarmError as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(1) from None
        out.mkdir(parents=True, exist_ok=True)
        (out / "sweep.json").write_text(json.dumps(result, indent=2))
        heat_map(result, out / "sweep.png")
        table = Table(title=f"{chosen} ({mode})")
        for a in axes:
            table.add_column(a.name)
        table.add_column(chosen, justify="right")
        for p in result["points"]:
            table.add_row(*(f"{p['point'][a.name]:g}" for a in axes), f"{p['metrics'][chosen]:.4g}")
        Console().print(table)
        typer.echo(f"→ {out / 'sweep.json'}, {out / 'sweep.png'}")
