"""Generators as agents: second-order conformist–contrarian Kuramoto machines (thesis eqs. 4.12, 4.16–4.18).

    J_i δ̈_i = ω_i − α_i δ̇_i + Σ_{j≠i} σ_ij κ_ij k_ij sin(δ_j − δ_i − λ_ij)

Each agent owns one row (δ_i, δ̇_i) and publishes it on ``phys``; the coupling k_ij sin(δ_j − δ_i) is physics
and travels there too (physics, not communication). The coordinator's references are the events of a run:

- ``tie`` — factor on every inter-area coupling (1 = normal; 0 = tie lines tripped);
- ``contrarian_gain`` — κ across areas (default: the scenario's, 1 in the literal model);
- ``inter_k`` — replaces the inter-area magnitude k_ij of every coupled pair (the bifurcation parameter r1 of 4.22);
- ``omega_<i>`` — ω of generator i (an overload is an ω step); ``omega_<i>_rate`` (rad/s²) with
  ``omega_<i>_from`` (s) ramps it: ω_i(t) = ω_i + rate · max(0, t − from) (the r2 sweep of 4.23 in time).

Evaluation order inside a step: references → ω_i(t) and W_ij for the own rows → one RK4 step of
`gridswarm.agents.generator.model.rk4_step` with neighbours extrapolated from their published (δ, δ̇) of the
previous step.

Metrics (`run_metrics`): ``R_final`` the global order parameter |mean_j e^{iδ_j}| at the last sample (thesis
Fig. 4.9(b)); ``R_area_min`` the least synchronized area's own order parameter, averaged over the last tenth of
the run (1 in the π-state, where the global R of two areas is 0); ``inter_area_angle_final`` the largest
|ψ_a − ψ_b| between the areas' mean phases at the last sample, rad in [0, π] (π: the π-state of Fig. 4.5);
``inter_area_drift`` the largest mean |d(ψ_a − ψ_b)/dt| over the last tenth, rad/s (0 while the areas stay
locked; areas whose tie is tripped drift apart).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import ClassVar, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from gridswarm.agents.generator.model import TWO_PI, area_order, rk4_step, signed_coupling, wrap
from gridswarm.agents.generator.stability import locked_state
from gridswarm.agents.generator.systems import System, kundur, three_area, two_population
from gridswarm.circular import order_parameter
from gridswarm.family import Array, Family, Inputs, Population, Published, Settings
from gridswarm.names import agent_id
from gridswarm.series import Series
from gridswarm.wire import Field as WireField
from gridswarm.wire import MessageType, register

PHYS = register(
    MessageType(
        "generator.phys",
        {
            "delta": WireField("float", lo=0.0, hi=TWO_PI, doc="rotor angle δ_i, rad, wrapped to [0, 2π)"),
            "omega": WireField("float", doc="rotor speed δ̇_i, rad/s"),
        },
        "Rotor angle and speed of one generator after a step.",
    )
)


class GeneratorParams(BaseModel):
    """The ``[generator]`` table. ``system`` picks the thesis data; ``custom`` takes k, ω, areas (and λ) as
    given, e.g. from `gridswarm.agents.generator.network.NetworkCase.family_table`."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    system: Literal["kundur", "three_area", "two_population", "custom"] = "kundur"
    case: Literal[1, 2] = Field(1, description="Kundur case: 1 no transfer (4.19), 2 400 MW area 1 → 2 (4.20)")
    contrarian_gain: float = Field(
        1.0, ge=0, description="κ across areas; 1 = literal (4.18), 2 = a reading fitted to the thesis's Case 2")
    inertia: float | list[float] | None = Field(None, description="J_i, kg·m² (one or per machine), > 0")
    damping: float | list[float] | None = Field(None, description="α_i, dissipation (one or per machine), ≥ 0")
    k: list[list[float]] = Field(default_factory=list, description="custom: k_ij, rad/s², symmetric, zero diagonal")
    lag: list[list[float]] = Field(default_factory=list, description="custom: λ_ij, rad (empty: lossless)")
    omega: list[float] = Field(default_factory=list, description="custom: natural frequencies ω_i, rad/s")
    areas: list[int] = Field(default_factory=list, description="custom: area label of each machine")
    n: int = Field(500, ge=4, le=20_000, description="two_population: machines, even")
    k_intra: float = Field(4.0, ge=0, description="two_population: Σ-coupling inside an area, rad/s² (k_ij·n)")
    k_inter: float = Field(0.7, ge=0, description="two_population: Σ-coupling across areas, rad/s² (k_ij·n)")
    omega_mean: float = Field(17.6, description="two_population: mean ω, rad/s")
    omega_std: float = Field(0.05, ge=0, description="two_population: spread of ω, rad/s")
    area2_shift: float = Field(0.0, description="two_population: ω offset of area 2 (a load change), rad/s")
    start: Literal["areas", "random", "locked", "given"] = Field(
        "areas", description="initial angles: area a at 2π(a−1)/A ± spread, uniform ± spread, locked, delta0")
    spread: float = Field(0.5, ge=0, le=math.pi, description="areas/random start: seeded noise half-width, rad")
    delta0: list[float] = Field(default_factory=list, description="given start: δ_i(0), rad")
    rate0: float | None = Field(None, description="δ̇_i(0), rad/s; default the lock rate Ω = Σω/Σα")

    @model_validator(mode="after")
    def _custom_complete(self) -> GeneratorParams:
        for name, lo, strict in (("inertia", 0.0, True), ("damping", 0.0, False)):
            v = getattr(self, name)
            values = [] if v is None else (v if isinstance(v, list) else [v])
            if any(x <= lo if strict else x < lo for x in values):
                raise ValueError(f"{name} must be {'>' if strict else '≥'} {lo:g}")
        if self.system == "custom" and not (self.k and self.omega and self.areas):
            raise ValueError("system = 'custom' needs k, omega and areas")
        if self.start == "given" and not self.delta0:
            raise ValueError("start = 'given' needs delta0")
        if self.system == "two_population" and self.n % 2:
            raise ValueError("two_population needs an even n")
        return self


def build_system(p: GeneratorParams, seed: int) -> System:
    """The `System` a parameter table describes, with the table's J and α overrides applied."""
    if p.system == "kundur":
        sys = kundur(p.case)
    elif p.system == "three_area":
        sys = three_area()
    elif p.system == "two_population":
        sys = two_population(p.n, p.k_intra, p.k_inter, p.omega_mean, p.omega_std, p.area2_shift, seed)
    else:
        n = len(p.omega)
        lag = np.array(p.lag, float) if p.lag else np.zeros((n, n))
        sys = System("custom", np.array(p.k, float), np.array(p.omega, float), np.array(p.areas), np.ones(n),
                     np.zeros(n), lag)  # J = 1, α = 0 unless the table says otherwise

    def per_machine(value: float | list[float] | None, default: Array) -> Array:
        if value is None:
            return default
        return np.broadcast_to(np.asarray(value, float), (sys.n,)).copy()

    return System(sys.name, sys.k, sys.omega, sys.areas, per_machine(p.inertia, sys.inertia),
                  per_machine(p.damping, sys.damping), sys.lag)


def area_offsets(areas: Array) -> Array:
    """Area a of A at angle 2π(a−1)/A: contrarian areas repel, so this is near their locked state (π apart
    for two areas); an in-phase start can fall into a drifting state instead (second-order Kuramoto is bistable)."""
    labels = np.unique(areas)
    return TWO_PI * np.searchsorted(labels, areas) / len(labels)


def initial_state(p: GeneratorParams, sys: System, seed: int) -> Array:
    """(N, 2) rows (δ_i(0), δ̇_i(0))."""
    rate = sys.omega.sum() / sys.damping.sum() if p.rate0 is None and sys.damping.sum() > 0 else (p.rate0 or 0.0)
    if p.start == "given":
        if len(p.delta0) != sys.n:
            raise ValueError(f"delta0 has {len(p.delta0)} angles for {sys.n} machines")
        delta = np.array(p.delta0, float)
    elif p.start == "locked":
        weight = signed_coupling(sys.k, sys.areas, p.contrarian_gain)
        state = locked_state(sys.omega, sys.damping, sys.inertia, weight, sys.lag, area_offsets(sys.areas))
        if state is None:
            raise ValueError(f"{sys.name} has no locked state under contrarian_gain = {p.contrarian_gain:g}; "
                             "use start = 'areas'")
        delta, rate = state.delta, state.rate
    else:
        noise = np.random.default_rng(seed).uniform(-p.spread, p.spread, sys.n)
        delta = noise + (area_offsets(sys.areas) if p.start == "areas" else 0.0)
    return np.stack([np.mod(delta, TWO_PI), np.full(sys.n, rate)], axis=1)


def natural_frequencies(omega: Array, index: Array, refs: Mapping[str, float], t: float) -> Array:
    """ω_i(t) of the rows with 1-based ``index``: the scenario's, overridden and ramped by references."""
    if not any(name.startswith("omega_") for name in refs):
        return omega
    out = omega.copy()
    for r, i in enumerate(index.astype(int)):
        base = refs.get(f"omega_{i}", out[r])
        rate = refs.get(f"omega_{i}_rate", 0.0)
        out[r] = base + rate * max(0.0, t - refs.get(f"omega_{i}_from", 0.0))
    return out


@dataclass(frozen=True, eq=False)
class GeneratorSettings(Settings):
    contrarian_gain: float  # κ across areas, unless the reference 'contrarian_gain' overrides it during a run


def run_metrics(series: Series, areas: Array) -> dict[str, float]:
    """The family's metrics (see the module docstring) from the recorded angles and each machine's area label."""
    delta = series("phys", "delta")
    r_area, psi = area_order(delta, areas)
    pairs = [(a, b) for a in range(psi.shape[1]) for b in range(a + 1, psi.shape[1])]
    gaps = np.stack([wrap(psi[:, b] - psi[:, a]) for a, b in pairs], axis=1) if pairs else np.zeros((len(delta), 1))
    tail = series.tail()
    drift = np.abs(np.diff(np.unwrap(gaps[tail], axis=0), axis=0) / np.diff(series.t[tail])[:, None])
    return {
        "R_final": float(order_parameter(delta[-1])),
        "R_area_min": float(r_area[tail].mean(axis=0).min()),
        "inter_area_angle_final": float(np.abs(gaps[-1]).max()),
        "inter_area_drift": float(drift.mean(axis=0).max()) if drift.size else 0.0,
    }


class GeneratorFamily(Family[GeneratorSettings]):
    name: ClassVar[str] = "generator"
    channels: ClassVar[Mapping[str, MessageType]] = {"phys": PHYS}
    coupled: ClassVar[Mapping[str, tuple[str, ...]]] = {"phys": ("delta", "omega")}
    Params: ClassVar[type[BaseModel]] = GeneratorParams
    metric_names: ClassVar[tuple[str, ...]] = (
        "R_final", "R_area_min", "inter_area_angle_final", "inter_area_drift")
    default_metric: ClassVar[str | None] = "R_area_min"

    def population(self, scenario) -> Population:
        params = GeneratorParams.model_validate(scenario.family_params())
        sys = build_system(params, scenario.run.seed)
        listens = sys.k != 0.0
        n = sys.n
        return Population(
            ids=tuple(agent_id(self.name, i + 1) for i in range(n)),
            params={
                "index": np.arange(1, n + 1, dtype=float),
                "area": sys.areas.astype(float),
                "k": sys.k,
                "same_area": (sys.areas[:, None] == sys.areas[None, :]).astype(float),
                "lag": sys.lag,
                "omega": sys.omega,
                "damping": sys.damping,
                "inertia": sys.inertia,
            },
            x0=initial_state(params, sys, scenario.run.seed),
            listens={"phys": listens},
            settings=GeneratorSettings(contrarian_gain=params.contrarian_gain),
        )

    def step(
        self, x: Array, u: Inputs, mask: Mapping[str, Array], refs: Mapping[str, float], p: Mapping[str, Array],
        settings: GeneratorSettings, t: float, dt: float,
    ) -> Array:
        kappa = refs.get("contrarian_gain", settings.contrarian_gain)
        inter = p["k"] if "inter_k" not in refs else np.full_like(p["k"], refs["inter_k"])
        across = -kappa * refs.get("tie", 1.0) * inter
        weight = np.where(p["same_area"] > 0, p["k"], across) * mask["phys"]
        omega = natural_frequencies(p["omega"], p["index"], refs, t)
        phys = u["phys"]
        return rk4_step(x, phys["delta"], phys["omega"], weight, p["lag"], omega, p["damping"], p["inertia"], dt)

    def fields(self, x: Array, p: Mapping[str, Array]) -> Published:
        return {"phys": {"delta": x[:, 0], "omega": x[:, 1]}}

    def metrics(self, series: Series, population: Population) -> dict[str, float]:
        return run_metrics(series, population.params["area"])


FAMILY = GeneratorFamily()
