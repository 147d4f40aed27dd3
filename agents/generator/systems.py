"""The generator systems of thesis ch. 4 as data: Kundur's two-area four-machine cases (§4.1.3), a three-area
six-machine system (Figure 4.4) and a two-area population of N machines (Figures 4.5–4.6).

A `System` is topology and constants only (built apart from the dynamics); the signed coupling W = σ κ k is formed
from it by `gridswarm.agents.generator.model.signed_coupling` with a reading's ``contrarian_gain``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

Array = np.ndarray

# Kundur two-area four-machine system, thesis §4.1.3: machines 1, 2 in area 1; 3, 4 in area 2.
KUNDUR_J = 0.4  # J, kg·m² (thesis: J_i = J = 0.4)
KUNDUR_ALPHA = 0.125  # α, dissipation constant (thesis: α_i = α = 0.125)
KUNDUR_AREAS = (1, 1, 2, 2)
KUNDUR_K = {  # k_ij, rad/s² — eq. (4.19) Case 1 (no transfer), eq. (4.20) Case 2 (400 MW area 1 → 2)
    1: ((0.0, 1.9689, 0.1766, 0.1782), (1.9689, 0.0, 0.1782, 0.1801),
        (0.1766, 0.1782, 0.0, 1.9363), (0.1782, 0.1801, 1.9363, 0.0)),
    2: ((0.0, 2.5960, 0.2130, 0.2151), (2.5960, 0.0, 0.2151, 0.2171),
        (0.2130, 0.2151, 0.0, 1.7214), (0.2151, 0.2171, 1.7214, 0.0)),
}
KUNDUR_OMEGA = {  # ω_i, rad/s — Table 4.2
    1: (17.5290, 17.7923, 17.5640, 17.8285),
    2: (16.8882, 17.1532, 17.7931, 18.0629),
}


@dataclass(frozen=True)
class System:
    """N machines: k (N, N) symmetric coupling magnitudes with zero diagonal, ω (N,) natural frequencies,
    areas (N,) integer labels, J and α per machine, λ (N, N) phase lags (zero for the lossless form)."""

    name: str
    k: Array
    omega: Array
    areas: Array
    inertia: Array
    damping: Array
    lag: Array = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        n = len(self.omega)
        if self.lag is None:
            object.__setattr__(self, "lag", np.zeros((n, n)))
        shapes = {"k": self.k.shape, "lag": self.lag.shape}
        bad = [f"{k} is {s}" for k, s in shapes.items() if s != (n, n)]
        bad += [f"{k} has {len(v)} rows" for k, v in
                (("areas", self.areas), ("inertia", self.inertia), ("damping", self.damping)) if len(v) != n]
        if bad:
            raise ValueError(f"system {self.name!r} with {n} machines: {'; '.join(bad)}")
        if np.any(np.diag(self.k) != 0.0):
            raise ValueError(f"system {self.name!r}: k_ii must be 0 (no self-coupling)")
        if np.any(self.inertia <= 0):
            raise ValueError(f"system {self.name!r}: every inertia J_i must be > 0")

    @property
    def n(self) -> int:
        return len(self.omega)

    def with_omega(self, omega: Array) -> System:
        return System(self.name, self.k, np.asarray(omega, float), self.areas, self.inertia, self.damping, self.lag)

    def with_k(self, k: Array) -> System:
        return System(self.name, np.asarray(k, float), self.omega, self.areas, self.inertia, self.damping, self.lag)


def _uniform(n: int, value: float) -> Array:
    return np.full(n, float(value))


def kundur(case: int) -> System:
    """Two-area four-machine system, Case 1 or 2 of §4.1.3 (K from 4.19/4.20, ω from Table 4.2)."""
    if case not in KUNDUR_K:
        raise ValueError(f"Kundur case {case!r} does not exist; the thesis has cases 1 and 2")
    return System(
        f"kundur_case{case}", np.array(KUNDUR_K[case]), np.array(KUNDUR_OMEGA[case]), np.array(KUNDUR_AREAS),
        _uniform(4, KUNDUR_J), _uniform(4, KUNDUR_ALPHA),
    )


def three_area() -> System:
    """Three areas of two machines (Figure 4.4). The thesis gives no data, so this is ours: areas 1 and 2 are
    Kundur Case 1; area 3 averages them machine by machine (k_56, ω_5, ω_6); every inter-area pair of areas is
    joined by Case 1's inter-area block [[0.1766, 0.1782], [0.1782, 0.1801]]."""
    k1 = np.array(KUNDUR_K[1])
    w1 = np.array(KUNDUR_OMEGA[1])
    block = k1[:2, 2:]
    k = np.zeros((6, 6))
    k[0, 1] = k[1, 0] = k1[0, 1]
    k[2, 3] = k[3, 2] = k1[2, 3]
    k[4, 5] = k[5, 4] = 0.5 * (k1[0, 1] + k1[2, 3])
    for a, b in ((0, 2), (0, 4), (2, 4)):
        k[a : a + 2, b : b + 2] = block
        k[b : b + 2, a : a + 2] = block.T
    omega = np.concatenate([w1, 0.5 * (w1[:2] + w1[2:])])
    return System("three_area", k, omega, np.array([1, 1, 2, 2, 3, 3]), _uniform(6, KUNDUR_J),
                  _uniform(6, KUNDUR_ALPHA))


def two_population(
    n: int, k_intra: float, k_inter: float, omega_mean: float, omega_std: float, area2_shift: float, seed: int,
    inertia: float = KUNDUR_J, damping: float = KUNDUR_ALPHA,
) -> System:
    """n machines in two equal areas, all-to-all: k_ij = k_intra/n inside, k_inter/n across (Figures 4.5–4.6).
    ω_i ~ N(omega_mean, omega_std²), area 2 shifted by ``area2_shift`` (a load change: the travelling wave)."""
    if n < 4 or n % 2:
        raise ValueError(f"a two-area population needs an even n >= 4, not {n}")
    rng = np.random.default_rng(seed)
    areas = np.repeat([1, 2], n // 2)
    omega = rng.normal(omega_mean, omega_std, n) + np.where(areas == 2, area2_shift, 0.0)
    same = areas[:, None] == areas[None, :]
    k = np.where(same, k_intra, k_inter) / n
    np.fill_diagonal(k, 0.0)
    return System(f"two_population_{n}", k, omega, areas, _uniform(n, inertia), _uniform(n, damping))
