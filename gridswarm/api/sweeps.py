"""`gridswarm.sweep`: a grid of runs of one scenario, one row per point with every metric of the family.

The grid is the command line's (`coordinator.sweep.grid`): axes ``delay``, ``loss``, ``jitter`` (emulated on
every communication link) or any dotted key of the scenario, one or two of them, each value a number in SI
units or a string with its unit (``"100ms"``, ``"10%"``); everything it refuses is refused before the first
point runs. ``gridswarm sweep`` is `sweep_grid` with a table and a heat map after it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from gridswarm.api.display import Display, progress
from gridswarm.api.runs import as_scenario
from gridswarm.api.scenario import Scenario
from gridswarm.api.tables import pandas
from gridswarm.config.scenario import Mode

if TYPE_CHECKING:
    import pandas as pd

    from gridswarm.coordinator.sweep.grid import Axis


def axes_of(grid: Mapping[str, Sequence[float | str]]) -> list[Axis]:
    """``{"delay": [0, "100ms"], "kuramoto.coupling": [1, 2]}`` → the grid's axes, values read as the CLI's."""
    from gridswarm.coordinator.sweep.grid import SweepError, parse_axis

    axes = []
    for name, values in grid.items():
        if isinstance(values, str | bytes) or not isinstance(values, Sequence) or not values:
            raise SweepError(f"grid axis {name!r}: expected a list of values, got {values!r}")
        axes.append(parse_axis(f"{name}={','.join(v if isinstance(v, str) else repr(v) for v in values)}"))
    return axes


def sweep_grid(scenario: Scenario | str | Path, axes: list[Axis], mode: Mode, out: Path, metric: str = "",
               progress_display: Display = "auto", out_flag: str = "out=") -> dict[str, Any]:
    """Every point of ``axes`` run into a folder of ``out``; the result as ``sweep.json`` holds it (axes, metric,
    values over the grid, every point's metrics). ``metric``: the one the grid's ``values`` map (default: the
    family's own). Nothing is created before the grid is checked; ``out_flag`` is how an error names ``out``."""
    import tempfile

    from gridswarm.coordinator.outputs import writable_dir
    from gridswarm.coordinator.sweep.grid import SweepError, check_grid, run_grid
    from gridswarm.family import family

    sc = as_scenario(scenario)
    fam = family(sc.family)
    chosen = metric or fam.default_metric
    if not chosen:
        raise SweepError(f"family {fam.name!r} has no default metric; name one (metric=, --metric)")
    with tempfile.TemporaryDirectory(prefix="gridswarm-scenario-") as scratch:
        path = sc.path
        if path is None:  # a scenario read out of a recording: its text as a file for the points to load
            path = Path(scratch) / "scenario.toml"
            path.write_text(sc.text)
        check_grid(path, axes, chosen, sc.overrides)  # before a folder, a progress bar or a run
        writable_dir(out, out_flag)
        total = math.prod(len(a.values) for a in axes)
        with progress(f"sweep {chosen}", total, progress_display) as bar:
            done: list[dict[str, float]] = []

            def point_done(point: dict[str, float]) -> None:
                done.append(point)
                bar.update(len(done), detail=", ".join(f"{k} = {v:g}" for k, v in point.items()))

            return run_grid(path, axes, mode, out, chosen, on_point=point_done, overrides=sc.overrides)


def sweep(
    scenario: Scenario | str | Path,
    grid: Mapping[str, Sequence[float | str]],
    mode: Mode = "engine",
    out: str | Path | None = None,
    metric: str = "",
    progress_display: Display = "auto",
) -> pd.DataFrame:
    """Run ``scenario`` at every point of ``grid`` (axis → values, one or two axes) in ``mode``; a DataFrame with
    one row per point: the axis values, every scalar metric of the family and, with ``out``, the point's run
    folder (``out`` also gets ``sweep.json``). Without ``out`` the runs go to a temporary folder, removed once
    the table is made. ``metric`` names the metric mapped over the grid in ``attrs["values"]`` (default: the
    family's own).
    """
    import json
    import tempfile

    pd_ = pandas()  # before any run: a sweep that cannot make its table does not start
    axes = axes_of(grid)
    with tempfile.TemporaryDirectory(prefix="gridswarm-sweep-") as temporary:
        folder = Path(out) if out is not None else Path(temporary)
        result = sweep_grid(scenario, axes, mode, folder, metric, progress_display)
        (folder / "sweep.json").write_text(json.dumps(result, indent=2))
    rows = [{**p["point"], **{k: v for k, v in p["metrics"].items() if _scalar(v)},
             **({"folder": p["folder"]} if out is not None else {})} for p in result["points"]]
    table = pd_.DataFrame(rows)
    table.attrs.update(metric=result["metric"], values=result["values"])
    return table


def _scalar(value: Any) -> bool:
    return isinstance(value, int | float | str | bool) or value is None
