"""Parameters of the ch. 2 microgrid (the ``[inverter]`` table), with units, bounds and where each value comes from.

Sources of the defaults:

- thesis §2.4 (Figure 2.5(a), §2.4.1.2, (2.27)): two inverters, the switching load P_load ∈ {0.33, 0.67} pu,
  the disturbance d_i ~ N(0, σ) with σ = 1e-4 (read as the standard deviation: §2.4.1.2 writes N(μ, σ)), and
  Δ_ij = 0.0005 (Table 2.4 also uses 0.5); "minimum gain of 1" (§2.4.3.1) is the optional floor ``c_min``;
- Simpson-Porco, Shafiee, Dörfler, Vasquez, Guerrero, Bullo, "Secondary frequency and voltage control of
  islanded microgrids via distributed averaging", IEEE Trans. Ind. Electron. 62(11), 2015 (the thesis's DAPI
  reference [44]): the model forms — droop with a power-measurement filter, DAPI (2.4), CAPI as the centralized
  averaging integrator, power sharing P_i/P_j = m_j/m_i.
- Ours (the thesis gives no numbers): E, X, m, τ_p, k, c, Γ. They are in per unit on a common power base, ω in
  rad/s as a deviation from ω_0: a 1 % frequency droop of 50 Hz (π rad/s) at ratings of 1.26 and 0.63 pu gives
  m = (2.5, 5.0) rad/(s·pu), so inverter 1 carries twice inverter 2's share; inverter-to-bus reactances of 0.2 and
  0.3 pu; τ_p = 0.05 s (a 3 Hz measurement filter) keeps the primary response damped (ζ ≈ 0.6). The secondary
  integrators k = (4, 6) s are slow enough to give the tens-of-seconds settling the thesis tables show, and unequal
  so that the Ω_i separate after a load step and the coupling c has something to do (with equal k_i two
  inverters integrate the same frequency error and stay in consensus whatever c is).
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

Control = Literal["none", "dapi", "radapi", "capi"]


class InverterParams(BaseModel):
    """The ``[inverter]`` table. Per-inverter lists shorter than ``n`` repeat cyclically (``m = [2.5, 5.0]`` for
    n = 10 alternates the two ratings)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    n: int = Field(2, ge=2, le=10, description="number of inverters (thesis: 2)")
    control: Control = Field("radapi", description="secondary control: none (droop only), dapi (2.4), radapi "
                                                   "(2.14/2.27), capi (centralized, run by the coordinator)")
    reading: Literal["literal", "fair"] = Field(
        "literal", description="literal: (2.27) as printed, RADAPI integrates with k = 1 s; fair: RADAPI uses the "
                               "same k_i as DAPI")
    output: Literal["local", "network"] = Field(
        "local", description="where a DAPI/RADAPI controller reads its output y_i = ω_i: local measurement, or its "
                             "own cyber message over the network (so 'output channel' impairments of §2.4.2/2.4.3 "
                             "reach it); CAPI's outputs always go to the coordinator")
    graph: Literal["all", "ring", "edges"] = Field("all", description="communication graph of the controllers")
    edges: list[tuple[int, int]] = Field(default_factory=list, description="graph = 'edges': undirected 1-based pairs")
    E: list[float] = Field([1.0], min_length=1, description="inverter voltage magnitudes E_i, pu (> 0)")
    E_load: float = Field(1.0, gt=0, description="load-bus voltage magnitude, pu")
    X: list[float] = Field([0.2, 0.3], min_length=1, description="reactance inverter i → load bus, pu (> 0); "
                                                                  "ignored when 'lines' is given")
    lines: list[tuple[int, int, float]] = Field(
        default_factory=list, description="explicit network (a, b, x_pu): nodes 1…n inverters, n+1 the load bus, "
                                          "n+2… passive buses (Kron-reduced away)")
    m: list[float] = Field([2.5, 5.0], min_length=1, description="droop coefficients m_i, rad/(s·pu) (> 0)")
    P_star: list[float] = Field([0.0], min_length=1, description="power set points P_i*, pu")
    tau: float = Field(0.05, gt=0, le=5, description="power-measurement filter time constant τ_p, s")
    k: list[float] = Field([4.0, 6.0], min_length=1, description="secondary integrator time constants k_i, s (> 0)")
    k_capi: float | None = Field(None, gt=0, description="CAPI integrator time constant, s (default: mean k_i)")
    c: float = Field(1.0, ge=0, description="DAPI coupling c_ij on every edge; RADAPI's c_ij(0)")
    gamma: float = Field(10.0, ge=0, description="RADAPI Γ_ij, 1/((rad/s)²·s) (thesis: left to the designer)")
    delta: float = Field(0.0005, ge=0, description="RADAPI Δ_ij, 1/s (thesis: 0.0005; Table 2.4: 0.5)")
    c_min: float = Field(0.0, ge=0, description="RADAPI floor: ċ = −Δ(c − c_min) + Γ(Ω_i − Ω_j)², i.e. c_* of "
                                                "(2.26); 1 is the thesis's 'minimum gain of 1' (§2.4.3.1)")
    sigma: float = Field(1e-4, ge=0, description="disturbance d_i ~ N(0, σ²) on each inverter's frequency, rad/s, "
                                                 "drawn afresh every step")
    P_load: float = Field(0.33, ge=0, description="load at t = 0, pu (the reference 'P_load' overrides it)")
    start: Literal["equilibrium", "flat"] = Field(
        "equilibrium", description="equilibrium: the controller's steady state at P_load; flat: θ = ω = Ω = 0")
    Omega0: list[float] = Field(default_factory=list, description="initial Ω_i, rad/s (default: the equilibrium's)")

    @model_validator(mode="after")
    def _consistent(self) -> InverterParams:
        for name in ("E", "X", "m", "k"):
            if any(v <= 0 for v in getattr(self, name)):
                raise ValueError(f"every {name} must be > 0")
        if self.graph == "edges" and not self.edges:
            raise ValueError("graph = 'edges' needs a non-empty 'edges' list")
        if self.Omega0 and len(self.Omega0) != self.n:
            raise ValueError(f"Omega0 needs one value per inverter ({self.n})")
        for a, b, x in self.lines:
            if not (1 <= a <= 100 and 1 <= b <= 100) or a == b or x <= 0:
                raise ValueError(f"line ({a}, {b}, {x}) must join two distinct nodes with x > 0")
        return self

    def per_inverter(self, name: str) -> np.ndarray:
        """A per-inverter list as an (n,) array, repeated cyclically."""
        return np.resize(np.asarray(getattr(self, name), dtype=float), self.n)

    def k_effective(self) -> np.ndarray:
        """Integrator time constants of this controller: the literal (2.27) has none (k = 1 s) for RADAPI."""
        if self.control == "radapi" and self.reading == "literal":
            return np.ones(self.n)
        return self.per_inverter("k")
