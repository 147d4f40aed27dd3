"""The workload as the peer processes see it: numpy only, because they run in venvs that cannot import gridswarm.

`rk4_step` and `derivative` are an exact copy of the arithmetic of ``gridswarm.agents.kuramoto`` (same operations
in the same order), so a peer agent's step is bit-for-bit the model's. `run.py` checks the copy against the
original on the actual workload before it uses it, and every peer's final phases against a vectorised run of the
original, so a drift in either would fail the benchmark rather than skew it.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

TWO_PI = 2.0 * math.pi


def derivative(phi: np.ndarray, u_phase: np.ndarray, weight: np.ndarray, omega: np.ndarray,
               k_over_n: float) -> np.ndarray:
    """φ̇ for n rows; ``u_phase`` (1 or n, N) neighbour phases, ``weight`` (n, N) a_ij."""
    return omega + k_over_n * (weight * np.sin(u_phase - phi[:, None])).sum(axis=1)


def rk4_step(phi: np.ndarray, u_phase: np.ndarray, weight: np.ndarray, omega: np.ndarray, k_over_n: float,
             dt: float) -> np.ndarray:
    """One RK4 step of own phase with neighbour phases held; result wrapped to [0, 2π)."""
    k1 = derivative(phi, u_phase, weight, omega, k_over_n)
    k2 = derivative(phi + 0.5 * dt * k1, u_phase, weight, omega, k_over_n)
    k3 = derivative(phi + 0.5 * dt * k2, u_phase, weight, omega, k_over_n)
    k4 = derivative(phi + dt * k3, u_phase, weight, omega, k_over_n)
    return np.mod(phi + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4), TWO_PI)


def now() -> float:
    """CLOCK_MONOTONIC, s: one system-wide clock, so stamps taken in different agent processes compare."""
    return time.clock_gettime(time.CLOCK_MONOTONIC)


@dataclass(frozen=True)
class Spec:
    """One run's numbers, written by `run.py` from the gridswarm scenario (JSON floats round-trip exactly)."""

    n: int
    steps: int
    dt: float
    omega: list[float]  # rad/s
    phase0: list[float]  # rad
    weight: list[list[float]]  # a_ij, 0 on the diagonal
    coupling: list[float]  # K of step k (k = 0…steps), rad/s

    @classmethod
    def load(cls, path: str | Path) -> Spec:
        return cls(**json.loads(Path(path).read_text()))

    def save(self, path: Path) -> None:
        path.write_text(json.dumps(self.__dict__))

    def heard_by(self, i: int) -> list[int]:
        """The agents whose phase agent i uses (a_ij ≠ 0)."""
        return [j for j, a in enumerate(self.weight[i]) if a != 0.0]


class Oscillator:
    """One agent: its phase and the step from the others' phases of the previous step."""

    def __init__(self, spec: Spec, i: int) -> None:
        self.spec, self.i = spec, i
        self.x = np.array([spec.phase0[i]])
        self.omega = np.array([spec.omega[i]])
        self.weight = np.array([spec.weight[i]])
        self.u = np.zeros((1, spec.n))  # others' phases; own slot unused (a_ii = 0)
        self.t_first = self.t_last = math.nan  # monotonic s: stepping started / last state out

    def step(self, k: int, others: dict[int, float]) -> float:
        """Phase of step k (1…steps) from the others' phases of step k − 1."""
        for j, phase in others.items():
            self.u[0, j] = phase
        s = self.spec
        self.x = rk4_step(self.x, self.u, self.weight, self.omega, s.coupling[k] / s.n, s.dt)
        return float(self.x[0])

    def report(self) -> dict[str, float | int]:
        return {"index": self.i, "phase": float(self.x[0]), "t_first": self.t_first, "t_last": self.t_last}
