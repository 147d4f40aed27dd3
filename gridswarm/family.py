"""Device families: the contract every model plugs into, and the registry the runners look them up in.

A family is metadata around pure, vectorized functions (STYLE.md §1): it builds a `Population` from a scenario
(ids, parameters, initial state, who listens to whom) and steps n rows of it at once. The in-process engine
calls `step` with all N rows, an agent process with its own single row — the same function, so the two agree
to the last bit.
"""

from __future__ import annotations

import importlib
import importlib.util
import pkgutil
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, Protocol

import numpy as np
from pydantic import BaseModel

from gridswarm.errors import UnknownAgentError, UnknownFamilyError
from gridswarm.wire import MessageType

if TYPE_CHECKING:
    from gridswarm.config import Scenario

Array = np.ndarray


@dataclass(frozen=True)
class Population:
    """Everything the runners need about N agents of one family, row i = agent ``ids[i]``.

    ``listens[i, j]`` is True when agent i uses agent j's state (j is an in-neighbour of i).
    """

    ids: tuple[str, ...]
    params: Mapping[str, Array]  # each of shape (N, …)
    x0: Array  # (N, …) initial state
    listens: Array  # (N, N) bool

    def __post_init__(self) -> None:
        n = len(self.ids)
        if self.listens.shape != (n, n) or self.x0.shape[0] != n:
            raise ValueError("population arrays do not match the number of ids")

    @property
    def n(self) -> int:
        return len(self.ids)

    def index(self, agent_id: str) -> int:
        try:
            return self.ids.index(agent_id)
        except ValueError:
            raise UnknownAgentError(agent_id, self.ids) from None

    def row(self, i: int) -> dict[str, Array]:
        """Parameters of agent i as arrays of one row, ready for the vectorized model."""
        return {k: v[i : i + 1] for k, v in self.params.items()}

    def in_neighbours(self, i: int) -> list[int]:
        return [int(j) for j in np.flatnonzero(self.listens[i])]

    def listeners(self, i: int) -> list[int]:
        return [int(j) for j in np.flatnonzero(self.listens[:, i])]


class Family(Protocol):
    """What a device family provides. ``Params`` validates the scenario table named after the family."""

    name: ClassVar[str]
    channel: ClassVar[str]  # the channel its state goes out on
    state_type: ClassVar[MessageType]
    coupled: ClassVar[tuple[str, ...]]  # body fields neighbours use
    Params: ClassVar[type[BaseModel]]

    def population(self, scenario: Scenario) -> Population: ...

    def step(
        self, x: Array, u: Mapping[str, Array], mask: Array, refs: Mapping[str, float], p: Mapping[str, Array],
        t: float, dt: float,
    ) -> Array:
        """Next state of n rows. ``u[f][i, j]`` is neighbour j's field f as row i sees it; ``mask[i, j]`` says
        whether row i has a value from j at all (False for non-neighbours and not-yet-heard neighbours)."""
        ...

    def fields(self, x: Array, p: Mapping[str, Array]) -> dict[str, Array]:
        """Published body fields of n rows, each of shape (n,)."""
        ...


_LOADED: dict[str, Family] = {}


def families() -> list[str]:
    """Families are found by convention: a module ``gridswarm.agents.<name>`` defining ``FAMILY``."""
    import gridswarm.agents as package

    names = []
    for info in pkgutil.iter_modules(package.__path__):
        if not info.name.startswith("_") and not info.ispkg:
            module = importlib.import_module(f"{package.__name__}.{info.name}")
            if getattr(module, "FAMILY", None) is not None:
                names.append(module.FAMILY.name)
    return sorted(names)


def family(name: str) -> Family:
    """The family called ``name`` (``gridswarm.agents.<name>.FAMILY``), imported on first use."""
    if name not in _LOADED:
        if not name.isidentifier() or importlib.util.find_spec(f"gridswarm.agents.{name}") is None:
            raise UnknownFamilyError(name, families())
        fam = getattr(importlib.import_module(f"gridswarm.agents.{name}"), "FAMILY", None)
        if fam is None:
            raise UnknownFamilyError(name, families())
        _LOADED[name] = fam
    return _LOADED[name]


def body_of(fam: Family, x: Array, p: Mapping[str, Array]) -> list[dict[str, Any]]:
    """One message body per row."""
    cols = fam.fields(x, p)
    names = list(cols)
    values = [cols[n].tolist() for n in names]
    return [dict(zip(names, row, strict=True)) for row in zip(*values, strict=True)]
