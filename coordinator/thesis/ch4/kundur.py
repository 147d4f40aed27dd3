"""Kundur's two-area four-machine system in CC-Kuramoto form (thesis §4.1.3, Figure 4.3), both readings.

A run is a run of the generator family on the shipped scenario ``scenarios/ch4_kundur.toml`` (areas near 0 and π
with seeded noise): in process by the engine (`kundur_run`), or through the launcher in any mode, as agent
processes over Zenoh, and read back from its recording (`kundur_runs`). The steady phase
differences are δ_3 − δ_1 (inter-area) and δ_2 − δ_1 (intra-area), wrapped to (−π, π], averaged over the last
10 s. A run is locked when the inter-area difference stops moving; the equilibrium solver and the tie-line
budget of `generator_stability` say independently whether a locked state exists at all.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gridswarm import scenarios
from gridswarm.agents.generator.family import GeneratorParams, build_system
from gridswarm.agents.generator.model import signed_coupling
from gridswarm.agents.generator.stability import Locked, jacobian, lock_budget, locked_state, oscillatory_modes
from gridswarm.circular import mean_phase
from gridswarm.config.scenario import load_scenario
from gridswarm.coordinator.launch.engine import simulate
from gridswarm.coordinator.thesis.launched import Launched, run_all

Array = np.ndarray
SCENARIO = "ch4_kundur"
SEED, DT = 4, 0.01  # the scenario's run.seed and run.dt
CASES = ((1.0, 1), (1.0, 2), (2.0, 1), (2.0, 2))  # (contrarian_gain, case): literal κ = 1, then κ = 2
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


def overrides(case: int, gain: float, duration: float) -> list[str]:
    """The ``--set`` values that make ``ch4_kundur.toml`` one case under one reading."""
    return [f"generator.case={case}", f"generator.contrarian_gain={gain}", f"run.duration={duration}"]


def kundur_run(case: int, gain: float, duration: float = 60.0) -> KundurRun:
    """One case under one reading, run by the in-process engine."""
    _, traj = simulate(load_scenario(scenarios.path(SCENARIO), overrides(case, gain, duration)))
    return measure(case, gain, np.arange(len(traj)) * DT, traj[:, :, 0])


def kundur_runs(duration: float, mode: str, root: Path) -> list[Launched]:
    """Both cases under both readings (literal κ = 1, and κ = 2) through the launcher in ``mode``."""
    jobs = [(SCENARIO, overrides(case, gain, duration), root / f"kundur-case{case}-gain{gain:g}-{mode}")
            for gain, case in CASES]
    return run_all(jobs, mode)


def measured(runs: list[Launched]) -> list[KundurRun]:
    """Each launched run's steady state, from its recorded angles."""
    return [measure(case, gain, r.series.t, r.series("phys", "delta")) for (gain, case), r in zip(CASES, runs,
                                                                                                  strict=True)]


def measure(case: int, gain: float, t_all: Array, delta_all: Array, every: int = 10) -> KundurRun:
    """The steady state of one run from its angles (T, 4) at times (T,) s, sampled every ``every`` steps."""
    p = GeneratorParams(system="kundur", case=case, contrarian_gain=gain)
    sys = build_system(p, SEED)
    weight = signed_coupling(sys.k, sys.areas, gain)
    delta = np.unwrap(delta_all[::every], axis=0)
    t = t_all[::every]
    win = t >= t[-1] - WINDOW_S
    inter_t = delta[win, 2] - delta[win, 0]
    slip = float(np.polyfit(t[win], inter_t, 1)[0])

    def mean_diff(i: int, j: int) -> float:
        return float(mean_phase(delta[win, i] - delta[win, j], axis=0))

    demand, capacity = lock_budget(sys.omega, sys.damping, weight, sys.areas, 1)
    guess = delta[-1] if abs(slip) < DRIFT_TOL else np.array([0.0, 0.0, np.pi, np.pi])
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
