"""First-order Kuramoto network — the runtime's test vehicle (thesis eq. 3.2).

    φ̇_i = ω_i + (K / N) Σ_{j≠i} a_ij sin(φ_j − φ_i)

Each agent integrates its own phase over one step by classical RK4 with its neighbours' phases held at the
values of the previous step (zero-order hold, as a sampled networked controller sees them). The engine does
the same for all N rows at once, so engine and lockstep runs agree exactly.

Metrics (`KuramotoFamily.metrics`): the order parameter R = |mean_j e^{iφ_j}| ∈ [0, 1] at the last sample
(``R_final``) and averaged over the last tenth of the run (``R_last_tenth``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import ClassVar, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from gridswarm.agents.integrate import rk4
from gridswarm.circular import order_parameter
from gridswarm.family import Array, Family, Inputs, Population, Published, Settings
from gridswarm.graphs import listens
from gridswarm.names import agent_id
from gridswarm.series import Series
from gridswarm.wire import Field as WireField
from gridswarm.wire import MessageType, register

TWO_PI = 2.0 * math.pi

STATE = register(
    MessageType(
        "kuramoto.state",
        {
            "phase": WireField("float", lo=0.0, hi=TWO_PI, doc="φ_i, rad, wrapped to [0, 2π)"),
            "omega": WireField("float", doc="natural frequency ω_i, rad/s"),
        },
        "Phase of one Kuramoto oscillator after a step.",
    )
)


class KuramotoParams(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    n: int = Field(8, ge=2, le=100_000, description="number of oscillators")
    coupling: float = Field(1.0, ge=0, description="K, rad/s; reference 'K' overrides it during a run")
    omega_mean: float = Field(1.0, description="mean natural frequency, rad/s")
    omega_std: float = Field(0.2, ge=0, description="spread of natural frequencies, rad/s (Gaussian)")
    graph: Literal["all", "ring", "edges"] = "all"
    edges: list[tuple[int, int]] = Field(default_factory=list, description="undirected pairs, 1-based")

    @model_validator(mode="after")
    def _edges_given(self) -> KuramotoParams:
        if self.graph == "edges" and not self.edges:
            raise ValueError("graph = 'edges' needs a non-empty 'edges' list")
        return self


BLOCK_ELEMENTS = 1 << 20  # of one (rows, N) temporary, 8 MB: a shard host of 2 000 rows at N = 10 000 would
# otherwise hold (2 000 × 10 000) float temporaries of 160 MB each


def derivative(phi: Array, u_phase: Array, weight: Array, omega: Array, k_over_n: float,
               block: int = BLOCK_ELEMENTS) -> Array:
    """φ̇ for n rows; ``u_phase`` (1 or n, N) neighbour phases, ``weight`` (n, N) a_ij (0 where unheard).

    Taken a block of rows at a time (about ``block`` elements each): every row's sum is the same pairwise sum
    over its own N terms whatever the block, so the result does not depend on how many rows a process holds."""
    n, n_all = weight.shape
    coupling = np.empty(n)
    rows = max(1, block // max(n_all, 1))
    own_rows = u_phase.shape[0] > 1  # impaired: each row has its own view of its neighbours
    for a in range(0, n, rows):
        b = slice(a, a + rows)
        coupling[b] = (weight[b] * np.sin((u_phase[b] if own_rows else u_phase) - phi[b, None])).sum(axis=1)
    return omega + k_over_n * coupling


def rk4_step(phi: Array, u_phase: Array, weight: Array, omega: Array, k_over_n: float, dt: float) -> Array:
    """One RK4 step of own phase with neighbour phases held; result wrapped to [0, 2π)."""
    return np.mod(rk4(lambda y, _s: derivative(y, u_phase, weight, omega, k_over_n), phi, dt), TWO_PI)


@dataclass(frozen=True, eq=False)
class KuramotoSettings(Settings):
    coupling: float  # K, rad/s, unless the reference 'K' overrides it during a run


class KuramotoFamily(Family[KuramotoSettings]):
    name: ClassVar[str] = "kuramoto"
    channels: ClassVar[Mapping[str, MessageType]] = {"state": STATE}
    coupled: ClassVar[Mapping[str, tuple[str, ...]]] = {"state": ("phase",)}
    Params: ClassVar[type[BaseModel]] = KuramotoParams
    metric_names: ClassVar[tuple[str, ...]] = ("R_final", "R_last_tenth")
    default_metric: ClassVar[str | None] = "R_final"

    def population(self, scenario) -> Population:
        params = KuramotoParams.model_validate(scenario.family_params())
        rng = np.random.default_rng(scenario.run.seed)
        omega = rng.normal(params.omega_mean, params.omega_std, params.n)
        phase0 = rng.uniform(0.0, TWO_PI, params.n)
        return Population(
            ids=tuple(agent_id(self.name, i + 1) for i in range(params.n)),
            params={"omega": omega},  # the weights a_ij are the graph's 0/1: the listens mask itself
            x0=phase0,
            listens={"state": listens(params.n, params.graph, params.edges)},  # rows written on demand
            settings=KuramotoSettings(coupling=params.coupling),
        )

    def step(
        self, x: Array, u: Inputs, mask: Mapping[str, Array], refs: Mapping[str, float], p: Mapping[str, Array],
        settings: KuramotoSettings, t: float, dt: float,
    ) -> Array:
        # a_ij ∈ {0, 1}: the mask (listens, and heard) is the weight matrix — no (N, N) float copy of the graph,
        # which at N = 10 000 was 800 MB in every process
        n_total = mask["state"].shape[1]
        k = refs.get("K", settings.coupling)
        return rk4_step(x, u["state"]["phase"], mask["state"], p["omega"], k / n_total, dt)

    def fields(self, x: Array, p: Mapping[str, Array]) -> Published:
        return {"state": {"phase": x, "omega": p["omega"]}}

    def metrics(self, series: Series, population: Population) -> dict[str, float]:
        r = order_parameter(series("state", "phase"))
        return {"R_final": float(r[-1]), "R_last_tenth": float(r[series.tail()].mean())}


FAMILY = KuramotoFamily()
