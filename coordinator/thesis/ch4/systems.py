"""More systems of thesis §4.1.3: three areas of two machines (Figure 4.4) and a two-area population of
N = 500 machines in the π-state and the travelling-wave state (Figures 4.5–4.6).

The population couples all-to-all with one magnitude inside and one across areas, so `mean_field_step` runs
it in O(N) — the same step as the agents' `rk4_step` with W_ij = C[a(i), a(j)], to round-off.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gridswarm.agents.generator.family import GeneratorParams, build_system, initial_state
from gridswarm.agents.generator.model import (
    area_order,
    mean_field_step,
    signed_coupling,
    simulate_rows,
    wrap,
)
from gridswarm.agents.generator.stability import lock_budget
from gridswarm.circular import order_parameter

Array = np.ndarray


@dataclass(frozen=True)
class ClusterRun:
    """Angles over time and the clusters they end in."""

    name: str
    t: Array  # (T,) s
    delta: Array  # (T, N) rad in [0, 2π)
    areas: Array  # (N,)
    r_area: Array  # (T, A) per-area order parameter
    psi_area: Array  # (T, A) per-area mean phase
    r_global: Array  # (T,)

    def final_r(self, window: int = 50) -> Array:
        """Per-area R averaged over the last ``window`` samples."""
        return self.r_area[-window:].mean(axis=0)

    def separation(self, a: int, b: int, window: int = 50) -> float:
        """|ψ_b − ψ_a| wrapped to [0, π], averaged over the last samples (0-based area positions)."""
        return float(np.abs(wrap(self.psi_area[-window:, b] - self.psi_area[-window:, a])).mean())


def _cluster_run(name: str, t: Array, delta: Array, areas: Array) -> ClusterRun:
    r_area, psi_area = area_order(delta, areas)
    return ClusterRun(name, t, delta, areas, r_area, psi_area, order_parameter(delta))


def three_area_run(gain: float = 1.0, duration: float = 80.0, dt: float = 0.01, seed: int = 4) -> ClusterRun:
    """Three mutually contrarian areas (Figure 4.4), started near 0, 2π/3, 4π/3."""
    p = GeneratorParams(system="three_area", contrarian_gain=gain)
    sys = build_system(p, seed)
    x0 = initial_state(p, sys, seed)
    weight = signed_coupling(sys.k, sys.areas, gain)
    every = 10
    traj = simulate_rows(x0, weight, sys.lag, sys.omega, sys.damping, sys.inertia, dt, round(duration / dt), every)
    return _cluster_run("three_area", np.arange(len(traj)) * dt * every, traj[:, :, 0], sys.areas)


def population_params(n: int, area2_shift: float) -> GeneratorParams:
    """Our parameters for Figures 4.5–4.6 (the thesis gives none): Kundur's J and α, Σ-coupling 4 inside and
    0.7 across (per machine: 2 and 0.35, like Kundur's 1.95 and 0.36), ω ~ N(17.6, 0.05²)."""
    return GeneratorParams(system="two_population", n=n, k_intra=4.0, k_inter=0.7, omega_mean=17.6, omega_std=0.05,
                           area2_shift=area2_shift, start="areas", spread=1.0)


def population_run(n: int = 500, area2_shift: float = 0.0, duration: float = 60.0, dt: float = 0.02,
                   seed: int = 5, every: int = 10) -> ClusterRun:
    """π-state (no shift) or travelling wave (area 2's ω shifted: a load change, power crosses the tie)."""
    p = population_params(n, area2_shift)
    sys = build_system(p, seed)
    x = initial_state(p, sys, seed)
    areas0 = np.searchsorted(np.unique(sys.areas), sys.areas)
    c = np.array([[p.k_intra, -p.k_inter], [-p.k_inter, p.k_intra]]) / n  # W_ij = C[a(i), a(j)] (4.18)
    out = [x[:, 0].copy()]
    for k in range(1, round(duration / dt) + 1):
        x = mean_field_step(x, areas0, c, sys.omega, sys.damping, sys.inertia, dt)
        if k % every == 0:
            out.append(x[:, 0].copy())
    delta = np.stack(out)
    return _cluster_run(f"population_{n}_shift_{area2_shift:g}", np.arange(len(delta)) * dt * every, delta,
                        sys.areas)


def population_budget(n: int, area2_shift: float, seed: int = 5) -> tuple[float, float]:
    """Tie-line budget (demand, capacity) of the population, as for Kundur."""
    p = population_params(n, area2_shift)
    sys = build_system(p, seed)
    return lock_budget(sys.omega, sys.damping, signed_coupling(sys.k, sys.areas), sys.areas, 1)
