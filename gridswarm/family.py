"""Device families: the contract every model plugs into, and how the runners find them.

A family is metadata around pure, vectorized functions (the physics a plain function, metadata in a small
wrapper). It builds a `Population` from a scenario (ids, per-row parameters, scenario-wide settings, initial
state, who listens to whom on each channel) and steps n rows at once. The in-process engine calls `Family.step`
with all N rows, an agent process with its own row (a shard host with its few rows) — the same function with the
same settings, so the runners agree to the last bit.

Shapes: ``x`` (n, …) state rows; ``u[channel][field]`` (1, N) the newest value of every agent as this process
knows it (broadcast against the rows); ``mask[channel]`` (n, N) True where row i listens to j *and* has a value
from j; ``p[name]`` (n, …) parameter rows; ``settings`` one `Settings` for the whole population. `Family.fields`
returns what each row publishes, per channel.

A family may also run a `Utility` in the coordinator: a pure function of every agent's published fields of step
k−1 that sets references for step k (a centralized controller, a load-following loop, an aggregate). And it names
the metrics of a run, computed from a `Series` (arrays of what the run published), for reports and sweeps.
"""

from __future__ import annotations

import importlib
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar, Generic, Protocol, TypeVar

import numpy as np
from pydantic import BaseModel

from gridswarm.batch import batch_type
from gridswarm.errors import GridswarmError, UnknownAgentError, UnknownFamilyError
from gridswarm.graphs import Dense, Listens
from gridswarm.series import Series
from gridswarm.wire import MessageType

if TYPE_CHECKING:
    from gridswarm.config.scenario import Scenario

Array = np.ndarray
Inputs = Mapping[str, Mapping[str, Array]]  # channel → field → (1, N)
Published = dict[str, dict[str, Array]]  # channel → field → (n,)


@dataclass(frozen=True, eq=False)
class Settings:
    """Scenario-wide constants of a population: one value for every row (a control law, a seed, a coupling gain,
    the population's size). A family subclasses it with typed, frozen fields; this base has none. Every runner
    hands the population's one instance to `Family.step`, so no row can disagree with another about them."""


S = TypeVar("S", bound=Settings)


@dataclass(frozen=True, eq=False)
class Tracking:
    """What a run was asked for against what it delivered, sample by sample (`Family.tracking`): ``requested``
    and ``delivered`` (T,) in ``unit``, NaN where nothing was requested; ``signal`` (T,) the raw quantity the
    delivered one is measured on (e.g. P_agg, whose windowed peak is tracked), in the same unit."""

    quantity: str  # what is tracked, in words: "peak of P_agg over one period"
    unit: str
    t: Array  # s of simulated time
    requested: Array
    delivered: Array
    signal: Array
    signal_name: str


@dataclass(frozen=True)
class Population:
    """Everything the runners need about N agents of one family; row i is agent ``ids[i]``.

    ``listens[channel]`` is a `gridswarm.graphs.Listens`: row i True at j when agent i uses agent j's messages on
    that channel, written for the rows a process asks for (an (N, N) bool array given here is wrapped whole).
    ``params`` holds what may differ from agent to agent (one row each); ``settings`` what the scenario fixes for
    all of them.
    """

    ids: tuple[str, ...]
    params: Mapping[str, Array]  # each of shape (N, …)
    x0: Array  # (N, …) initial state
    listens: Mapping[str, Listens]  # channel → who listens to whom, (N, N)
    settings: Settings = field(default_factory=Settings)

    def __post_init__(self) -> None:
        n = len(self.ids)
        wrapped = {ch: a if isinstance(a, Listens) else Dense(np.asarray(a)) for ch, a in self.listens.items()}
        object.__setattr__(self, "listens", wrapped)  # frozen: set once, here
        if self.x0.shape[0] != n or any(a.shape != (n, n) for a in wrapped.values()):
            raise ValueError("population arrays do not match the number of ids")
        if any(v.shape[0] != n for v in self.params.values()):
            raise ValueError("every parameter needs one row per agent")

    @property
    def n(self) -> int:
        return len(self.ids)

    def index(self, agent_id: str) -> int:
        try:
            return self.ids.index(agent_id)
        except ValueError:
            raise UnknownAgentError(agent_id, self.ids) from None

    def rows(self, rows: list[int]) -> dict[str, Array]:
        """Parameters of some agents, ready for the vectorized model."""
        idx = np.asarray(rows)
        return {k: v[idx] for k, v in self.params.items()}

    def in_neighbours(self, channel: str, rows: list[int]) -> list[int]:
        """Agents any of ``rows`` listens to on ``channel``."""
        return [int(j) for j in np.flatnonzero(self.listens[channel][rows].any(axis=0))]

    def dense_listens(self) -> dict[str, Array]:
        """Every channel's whole (N, N) matrix: the mask of a runner that steps all N rows at once."""
        return {ch: a.dense() for ch, a in self.listens.items()}


class Utility(Protocol):
    """Coordinator-side logic of a family (optional)."""

    def refs(self, k: int, t: float, published: Published, refs: Mapping[str, float]) -> dict[str, float]:
        """References for the step from k−1 to k, given every agent's published fields of step k−1 (rows in
        population order) and the timeline's references for that step. Must be a deterministic function of the
        published fields of steps 0…k−1; it is called once per k, in order (so it may keep a window of history)."""
        ...


class Family(ABC, Generic[S]):
    """What a device family provides; every family subclasses this, and every member below exists on each.

    Required (no default): ``name``; ``channels`` — channel → message type, published every step in this order;
    ``coupled`` — channel → the body fields neighbours use (empty: nobody listens on it); ``Params`` — the
    pydantic model of the scenario table named after the family; `population`, `step`, `fields`.

    Optional, with defaults: ``physical`` — channels that carry physics, not communication, so impairment rules
    that name no channel spare them (default: none); `utility` — the coordinator-side logic (default: none);
    ``metric_names`` / ``default_metric`` / `metrics` — what a run of the family is judged by (default: no
    metrics, so a sweep refuses the family); `phases` — the same result phase by phase, and `tracking` — requested
    against delivered over time (default: none).
    """

    name: ClassVar[str]
    channels: ClassVar[Mapping[str, MessageType]]
    coupled: ClassVar[Mapping[str, tuple[str, ...]]]
    Params: ClassVar[type[BaseModel]]
    physical: ClassVar[frozenset[str]] = frozenset()
    metric_names: ClassVar[tuple[str, ...]] = ()  # the keys `metrics` returns, known before any run
    default_metric: ClassVar[str | None] = None  # one of metric_names: what a sweep maps unless told otherwise

    @abstractmethod
    def population(self, scenario: Scenario) -> Population:
        """The N agents of ``scenario`` (validated against ``Params``); its ``settings`` of the type `step` takes."""

    @abstractmethod
    def step(
        self, x: Array, u: Inputs, mask: Mapping[str, Array], refs: Mapping[str, float], p: Mapping[str, Array],
        settings: S, t: float, dt: float,
    ) -> Array:
        """Next state (n, …) of n rows from time ``t`` over ``dt`` (both s of simulated time). ``x`` (n, …) their
        states; ``u[channel][field]`` (1, N) the newest value heard from every agent; ``mask[channel]`` (n, N)
        True where row i listens to j and has heard it; ``refs`` the references of this step (units per family);
        ``p[name]`` (n, …) the rows' parameters; ``settings`` the population's."""

    @abstractmethod
    def fields(self, x: Array, p: Mapping[str, Array]) -> Published:
        """Published body fields of n rows, per channel, each of shape (n,) (or (n, k) for an array field)."""

    def utility(self, scenario: Scenario, population: Population) -> Utility | None:
        """The coordinator's part of this family for this scenario; None: it only relays the timeline."""
        return None

    def metrics(self, series: Series, population: Population) -> dict[str, float]:
        """Scalar results of one run, keyed by ``metric_names`` (units in each family's docstring), from the
        series of what its agents published; NaN where a metric has no value in this run (e.g. never settled)."""
        return {}

    def tracking(self, series: Series, population: Population) -> Tracking | None:
        """Requested against delivered over the run, for families that follow a reference (a report draws it);
        default: None, nothing is followed."""
        return None

    def phases(self, series: Series, population: Population) -> list[dict[str, Any]]:
        """The run phase by phase (one dict per stretch of constant references, JSON-safe: None where a value
        does not apply), for families whose result is read that way (load following); default: none. Keys with
        a unit end in it (``_kw``, ``_pct``, ``_s``)."""
        return []


def check_family(fam: Family, module: str) -> None:
    """Refuse a family whose declarations contradict each other, saying what to fix."""
    problems = [f"coupled channel {ch!r} is not among its channels" for ch in fam.coupled if ch not in fam.channels]
    problems += [f"physical channel {ch!r} is not among its channels" for ch in fam.physical
                 if ch not in fam.channels]
    if fam.default_metric is not None and fam.default_metric not in fam.metric_names:
        problems.append(f"default_metric {fam.default_metric!r} is not in metric_names {list(fam.metric_names)}")
    if problems:
        raise GridswarmError(f"family {fam.name!r} ({module}): {'; '.join(problems)}")


_LOADED: dict[str, Family] = {}
_REGISTRY = "gridswarm.agents"  # imported by name: the kernel depends on no model


def _registry() -> dict[str, str]:
    return dict(importlib.import_module(_REGISTRY).FAMILIES)


def families() -> list[str]:
    """Names of the registered families (``gridswarm.agents.FAMILIES``)."""
    return sorted(_registry())


def family(name: str) -> Family:
    """The family called ``name``, imported on first use from the module the registry names."""
    if name not in _LOADED:
        registry = _registry()
        if name not in registry:
            raise UnknownFamilyError(name, sorted(registry))
        fam = vars(importlib.import_module(registry[name])).get("FAMILY")
        if not isinstance(fam, Family) or fam.name != name:
            raise GridswarmError(f"{registry[name]} is registered for family {name!r} but defines no such FAMILY")
        check_family(fam, registry[name])
        for message_type in fam.channels.values():
            batch_type(message_type)  # decodable before any shard has sent one
        _LOADED[name] = fam
    return _LOADED[name]


def bodies(fields: Mapping[str, Array]) -> list[dict[str, Any]]:
    """One message body per row from a channel's field columns."""
    names = list(fields)
    columns = [fields[n].tolist() for n in names]
    return [dict(zip(names, row, strict=True)) for row in zip(*columns, strict=True)]
