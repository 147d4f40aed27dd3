"""The Python API for notebooks and scripts: run a scenario, read a recording as arrays and tables, sweep a grid.

    import gridswarm
    run = gridswarm.run(gridswarm.Scenario.load("kuramoto").set("kuramoto.n", 16), mode="lockstep")
    run.series("kuramoto", "phase").values      # (steps, 16) numpy array
    run.plot("kuramoto", "phase")

It sits above the coordinator (pyproject's import layers) and is what the ``run``, ``demo``, ``sweep``,
``report`` and ``info`` commands call. Its names are imported when first used (PEP 562), here and in
`gridswarm`: every agent process starts through the command line, which registers `gridswarm.api.cli`, and must
not pay for the launcher, the readers or pandas.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from gridswarm.api.display import Display
    from gridswarm.api.recording import FieldSeries, Run, UnknownSeriesError
    from gridswarm.api.recording import open_run as open
    from gridswarm.api.runs import run
    from gridswarm.api.scenario import Scenario
    from gridswarm.api.sweeps import sweep
    from gridswarm.api.tables import MissingExtraError

# public name → (module, name there)
EXPORTS = {
    "Scenario": ("gridswarm.api.scenario", "Scenario"),
    "run": ("gridswarm.api.runs", "run"),
    "open": ("gridswarm.api.recording", "open_run"),  # gridswarm.open(path), as the builtin and mcap name it
    "Run": ("gridswarm.api.recording", "Run"),
    "FieldSeries": ("gridswarm.api.recording", "FieldSeries"),
    "UnknownSeriesError": ("gridswarm.api.recording", "UnknownSeriesError"),
    "sweep": ("gridswarm.api.sweeps", "sweep"),
    "MissingExtraError": ("gridswarm.api.tables", "MissingExtraError"),
    "Display": ("gridswarm.api.display", "Display"),
}
__all__ = ["Display", "FieldSeries", "MissingExtraError", "Run", "Scenario", "UnknownSeriesError", "open", "run",
           "sweep"]


def __getattr__(name: str) -> Any:
    if name not in EXPORTS:
        raise AttributeError(f"module 'gridswarm.api' has no attribute {name!r}")
    module, attribute = EXPORTS[name]
    return getattr(importlib.import_module(module), attribute)


def __dir__() -> list[str]:
    return sorted([*globals(), *__all__])
