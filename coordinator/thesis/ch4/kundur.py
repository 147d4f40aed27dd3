"""Kundur's two-area four-machine system in CC-Kuramoto form (thesis §4.1.3, Figure 4.3), both readings.

A run starts as the shipped scenario ``scenarios/ch4_kundur.toml`` does (`generator.initial_state`, areas
near 0 and π with seeded noise) and is stepped by the agents' own scheme for all four rows. The steady phase
differences are δ_3 − δ_1 (inter-area) and δ_2 − δ_1 (intra-area), wrapped to (−π, π], averaged over the last
10 s. A run is locked when the inter-area difference stops moving; the equilibrium solver and the tie-line
budget of `generator_stability` say independently whether a locked state exists at all.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gridswarm.agents.generator.family import GeneratorParams, build_system, initial_state
from gridswarm.agents.generator.model import signed_coupling, simulate_rows
from gridswarm.agents.generator.stability import Locked, jacobian, lock_budget, locked_state, oscillatory_modes
from gridswarm.circular import mean_phase

Array = np.ndarray
WINDOW_S = 10.0  # s averaged for the steady numbers
DRIFT_TOL = 1e-3  # rad/s: slower inter-area slip than this counts as locked


@dataclass(frozen=True)
class KundurRun:
    case: int
    gain: float
    t: Array  # (T,) s
    delta: Array  # (T, 4) rad, unwrapped in time
    inter: float  # mean δ_3 − δ_1 over the window, rad (meaningless when drifting)
    intra: float  # mean δ_2 − δ_1, rad
    intra2: float  # mean δ_4 − δ_3, rad
    slip: float  # inter-area slip rate d(δ_3 − δ_1)/dt over the window, rad/s
    demand: float  # |Σ_area1 (ω_i − α Ω)|
    capacity: float  # Σ_area1→2 |W_ij|
    equilibrium: Locked | None

    @property
    def locked(self) -> bool:
        return abs(self.slip) < DRIFT_TOL

    @property
    def reading(self) -> str:
        return "literal (contrarian_gain = 1)" if self.gain == 1.0 else f"contrarian_gain = {self.gain:g}"


def kundur_run(case: int, gain: float, duration: float = 60.0, dt: float = 0.01, seed: int = 4,
               every: int = 10) -> KundurRun:
    """Simulate one case under one reading and measure its steady state."""
    p = GeneratorParams(system="kundur", case=case, contrarian_gain=gain)
    sys = build_system(p, seed)
    x0 = initial_state(p, sys, seed)
    weight = signed_coupling(sys.k, sys.areas, gain)
    steps = round(duration / dt)
    traj = simulate_rows(x0, weight, sys.lag, sys.omega, sys.damping, sys.inertia, dt, steps, every)
    delta = np.unwrap(traj[:, :, 0], axis=0)
    t = np.arange(len(delta)) * dt * every
    win = t >= t[-1] - WINDOW_S
    inter_t = delta[win, 2] - delta[win, 0]
    slip = float(np.polyfit(t[win], inter_t, 1)[0])

    def mean_diff(i: int, j: int) -> float:
        return float(mean_phase(delta[win, i] - delta[win, j], axis=0))

    demand, capacity = lock_budget(sys.omega, sys.damping, weight, sys.areas, 1)
    guess = traj[-1, :, 0] if abs(slip) < DRIFT_TOL else np.array([0.0, 0.0, np.pi, np.pi])
    eq = locked_state(sys.omega, sys.damping, sys.inertia, weight, sys.lag, guess)
    return KundurRun(case, gain, t, delta, mean_diff(2, 0), mean_diff(1, 0), mean_diff(3, 2), slip, demand,
                     capacity, eq)


def mode_shapes(run: KundurRun) -> tuple[Array, Array]:
    """(frequencies Hz, δ-parts of the right eigenvectors normalized to max modulus 1) of the oscillatory
    modes about the run's locked state — the compass plot of Figure 4.3 (a)."""
    if run.equilibrium is None:
        raise ValueError(f"Kundur case {run.case} under {run.reading} has no locked state to linearize")
    p = GeneratorParams(system="kundur", case=run.case, contrarian_gain=run.gain)
    sys = build_system(p, 0)
    weight = signed_coupling(sys.k, sys.areas, run.gain)
    ev, vec = np.linalg.eig(jacobian(run.equilibrium.delta, weight, sys.lag, sys.damping, sys.inertia))
    keep = ev.imag > 1e-9
    order = np.argsort(ev[keep].imag)
    shapes = vec[: sys.n, keep][:, order]
    shapes = shapes / shapes[np.argmax(np.abs(shapes), axis=0), np.arange(shapes.shape[1])]
    freqs, _ = oscillatory_modes(ev)
    return freqs, shapes.T


def all_runs(duration: float = 60.0) -> list[KundurRun]:
    """Both cases under both readings: literal κ = 1 and κ = 2."""
    return [kundur_run(case, gain, duration) for gain in (1.0, 2.0) for case in (1, 2)]
