"""gridswarm: multi-agent networked control over Eclipse Zenoh, one OS process per device agent.

The Python API (`gridswarm.api`) is exported here: `Scenario`, `run`, `open`, `Run`, `sweep`. Each is imported
when first used (PEP 562), so an agent process — which imports ``gridswarm.runtime`` — starts without the
launcher, the recording readers, matplotlib or pandas.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from gridswarm.api import FieldSeries, MissingExtraError, Run, Scenario, UnknownSeriesError, open, run, sweep

__all__ = ["FieldSeries", "MissingExtraError", "Run", "Scenario", "UnknownSeriesError", "open", "run", "sweep"]


def __getattr__(name: str) -> Any:
    if name not in __all__:
        raise AttributeError(f"module 'gridswarm' has no attribute {name!r}")
    return getattr(importlib.import_module("gridswarm.api"), name)


def __dir__() -> list[str]:
    return sorted([*globals(), *__all__])
