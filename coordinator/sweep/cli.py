"""`gridswarm sweep SCENARIO --grid delay=0,100ms --grid loss=0,10%`: a grid of runs, a table and a heat map."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from gridswarm.config.scenario import Mode


def register(app: typer.Typer) -> None:
    @app.command()
    def sweep(
        scenario: Annotated[Path, typer.Argument(help="scenario TOML file", exists=True, dir_okay=False)],
        grid: Annotated[list[str], typer.Option(metavar="NAME=V1,V2,…",
                                                help="axis name=v1,v2,… (delay, loss, jitter, or a dotted key)")],
        metric: Annotated[str, typer.Option(help="the family's metric to map (default: the family's own)")] = "",
        mode: Annotated[Mode, typer.Option(help="engine | lockstep | realtime")] = "engine",
        out: Annotated[Path, typer.Option("--out", "-o", help="folder for the runs, sweep.json, sweep.png")] = Path(
            "gridswarm-sweep"
        ),
    ) -> None:
        """Run the grid (with a progress bar); write sweep.json, a table and a heat map of the metric.

        \b
        Example:
          gridswarm sweep scenarios/kuramoto.toml --grid delay=0,100ms,250ms --grid loss=0,10% --out sweep1
        """
        import math

        from rich.console import Console
        from rich.table import Table

        from gridswarm.config.scenario import load_scenario
        from gridswarm.coordinator.outputs import writable_dir
        from gridswarm.coordinator.progress import progress
        from gridswarm.coordinator.sweep.grid import SweepError, check_grid, heat_map, parse_axis, run_grid
        from gridswarm.family import family

        axes = [parse_axis(g) for g in grid]
        fam = family(load_scenario(scenario).run.family)
        chosen = metric or fam.default_metric
        if not chosen:
            raise SweepError(f"family {fam.name!r} has no default metric; pass --metric")
        check_grid(scenario, axes, chosen)  # before a progress bar or a run
        writable_dir(out, "--out")
        with progress(f"sweep {chosen}", math.prod(len(a.values) for a in axes)) as bar:
            result = run_grid(scenario, axes, mode, out, chosen, on_point=lambda point: bar.advance(
                detail=", ".join(f"{k} = {v:g}" for k, v in point.items())))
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
