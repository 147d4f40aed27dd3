"""gridswarm: multi-agent networked control over Eclipse Zenoh, one OS process per device agent.

The public API (`gridswarm.api`) is exported here lazily (PEP 562): ``gridswarm.run``, ``gridswarm.open``,
``gridswarm.sweep``, ``gridswarm.Scenario``, ``gridswarm.Run`` import the launcher, readers and plotting only
when first used, so an agent process — which imports ``gridswarm.runtime`` — starts without them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from gridswarm.api import FieldSeries, Run, Scenario, open, run, sweep

__all__ = ["FieldSeries", "Run", "Scenario", "open", "run", "sweep"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        import importlib

        return getattr(importlib.import_module("gridswarm.api"), name)
    raise AttributeError(f"module 'gridswarm' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *__all__])
