"""Engine runs of the shipped ch. 3 scenarios, with the arrays the reproduction reads off them."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gridswarm import scenarios
from gridswarm.agents.tcl.metrics import aggregate
from gridswarm.agents.tcl.params import PHASE, S, T
from gridswarm.config.scenario import Scenario, load_scenario
from gridswarm.coordinator.launch.engine import simulate
from gridswarm.family import Population

HOUR = 3600.0


@dataclass(frozen=True)
class Run:
    scenario: Scenario
    pop: Population
    traj: np.ndarray  # (steps+1, N, 5)

    @property
    def dt(self) -> float:
        return self.scenario.run.dt

    @property
    def t_h(self) -> np.ndarray:
        return np.arange(len(self.traj)) * self.dt / HOUR

    @property
    def s(self) -> np.ndarray:
        return self.traj[:, :, S]

    @property
    def phase(self) -> np.ndarray:
        return self.traj[:, :, PHASE]

    @property
    def temp(self) -> np.ndarray:
        return self.traj[:, :, T]

    @property
    def power(self) -> np.ndarray:
        return self.pop.params["power"] * self.pop.params["eta"]

    @property
    def p_agg(self) -> np.ndarray:
        return aggregate(self.s, self.power)

    @property
    def p_mean_duty(self) -> float:
        """N·P·mean(duty): the mean load every phase arrangement keeps."""
        return float((self.power * self.pop.params["duty"]).sum())

    def tail(self, hours: float) -> slice:
        """The last ``hours`` of the run (the steady window)."""
        return slice(max(0, len(self.traj) - round(hours * HOUR / self.dt)), None)


def engine(name: str, overrides: list[str] | None = None) -> Run:
    """Run a shipped scenario (``scenarios/<name>.toml``) in the in-process engine."""
    sc = load_scenario(scenarios.path(name), overrides)
    pop, traj = simulate(sc)
    return Run(sc, pop, traj)
