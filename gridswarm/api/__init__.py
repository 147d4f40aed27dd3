"""The Python API for notebooks and scripts: run a scenario, read a recording as arrays and tables, sweep a grid.

    import gridswarm
    run = gridswarm.run(gridswarm.Scenario.load("kuramoto").set("kuramoto.n", 16), mode="lockstep")
    run.series("kuramoto", "phase").values      # (steps, 16) numpy array
    run.plot("kuramoto", "phase")

It sits above the coordinator (pyproject's import layers) and is what the ``run``, ``demo``, ``sweep``,
``report`` and ``info`` commands call; `gridswarm` exports it lazily, so agent processes never import it.
"""

from __future__ import annotations

from gridswarm.api.display import Display
from gridswarm.api.recording import FieldSeries, Run, UnknownSeriesError, open_run
from gridswarm.api.runs import run
from gridswarm.api.scenario import Scenario
from gridswarm.api.sweeps import sweep
from gridswarm.api.tables import MissingExtraError

open = open_run  # gridswarm.open(path): the name users know from the builtin and from mcap

__all__ = ["Display", "FieldSeries", "MissingExtraError", "Run", "Scenario", "UnknownSeriesError", "open", "run",
           "sweep"]
