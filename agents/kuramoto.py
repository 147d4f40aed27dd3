"""First-order Kuramoto network — the runtime's test vehicle (thesis eq. 3.2).

    φ̇_i = ω_i + (K / N) Σ_{j≠i} a_ij sin(φ_j − φ_i)

Each agent integrates its own phase over one step by classical RK4 with its neighbours' phases held at the
values of the previous step (zero-order hold, as a sampled networked controller sees them). The engine does
the same for all N rows at once, so engine and lockstep runs agree exactly.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import ClassVar, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from gridswarm.family import Array, Inputs, Population, Published
from gridswarm.graphs import adjacency
from gridswarm.names import agent_id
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


def derivative(phi: Array, u_phase: Array, weight: Array, omega: Array, k_over_n: float) -> Array:
    """φ̇ for n rows; ``u_phase`` (1 or n, N) neighbour phases, ``weight`` (n, N) a_ij (0 where unheard)."""
    return omega + k_over_n * (weight * np.sin(u_phase - phi[:, None])).sum(axis=1)


def rk4_step(phi: Array, u_phase: Array, weight: Array, omega: Array, k_over_n: float, dt: float) -> Array:
    """One RK4 step of own phase with neighbour phases held; result wrapped to [0, 2π)."""
    k1 = derivative(phi, u_phase, weight, omega, k_over_n)
    k2 = derivative(phi + 0.5 * dt * k1, u_phase, weight, omega, k_over_n)
    k3 = derivative(phi + 0.5 * dt * k2, u_phase, weight, omega, k_over_n)
    k4 = derivative(phi + dt * k3, u_phase, weight, omega, k_over_n)
    return np.mod(phi + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4), TWO_PI)


def order_parameter(phi: Array) -> float:
    """R = |mean e^{iφ}| ∈ [0, 1]; 1 is full synchrony."""
    return float(np.abs(np.exp(1j * phi).mean()))


class KuramotoFamily:
    name: ClassVar[str] = "kuramoto"
    channels: ClassVar[Mapping[str, MessageType]] = {"state": STATE}
    coupled: ClassVar[Mapping[str, tuple[str, ...]]] = {"state": ("phase",)}
    Params: ClassVar[type[BaseModel]] = KuramotoParams

    def population(self, scenario) -> Population:
        params = KuramotoParams.model_validate(scenario.family_params())
        rng = np.random.default_rng(scenario.run.seed)
        omega = rng.normal(params.omega_mean, params.omega_std, params.n)
        phase0 = rng.uniform(0.0, TWO_PI, params.n)
        listens = adjacency(params.n, params.graph, params.edges)
        return Population(
            ids=tuple(agent_id(self.name, i + 1) for i in range(params.n)),
            params={
                "omega": omega,
                "weight": listens.astype(float),
                "coupling": np.full(params.n, params.coupling),
            },
            x0=phase0,
            listens={"state": listens},
        )

    def step(
        self, x: Array, u: Inputs, mask: Mapping[str, Array], refs: Mapping[str, float], p: Mapping[str, Array],
        t: float, dt: float,
    ) -> Array:
        n_total = p["weight"].shape[1]
        k = refs.get("K", float(p["coupling"][0]))
        return rk4_step(x, u["state"]["phase"], p["weight"] * mask["state"], p["omega"], k / n_total, dt)

    def fields(self, x: Array, p: Mapping[str, Array]) -> Published:
        return {"state": {"phase": x, "omega": p["omega"]}}

    default_metric: ClassVar[str] = "R_final"

    def utility(self, scenario, population: Population) -> None:
        return None  # the coordinator only relays K from the timeline

    def metrics(self, scenario, mcap) -> dict[str, float]:
        """From the recording: order parameter at the end and averaged over the last tenth of the run."""
        from gridswarm.coordinator.record.reader import trajectories

        tr = trajectories(mcap, STATE.name, "phase")
        phases = np.stack([tr[a].value for a in sorted(tr)], axis=1)
        r = np.abs(np.exp(1j * phases).mean(axis=1))
        return {"R_final": float(r[-1]), "R_last_tenth": float(r[-max(1, len(r) // 10) :].mean())}


FAMILY = KuramotoFamily()
