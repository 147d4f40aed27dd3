"""Runs of the shipped ch. 3 scenarios, with the arrays the reproduction reads off them: in process by the engine,
or through the launcher as agent processes over Zenoh (`Runs`), read back from the recording and checked against
the engine's run of the same scenario."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gridswarm import scenarios
from gridswarm.agents.tcl.metrics import aggregate
from gridswarm.agents.tcl.params import PHASE, F, S, T
from gridswarm.config.scenario import Scenario, load_scenario
from gridswarm.coordinator.launch.engine import simulate
from gridswarm.coordinator.thesis.launched import run_all
from gridswarm.coordinator.thesis.rows import Row, beside_engine
from gridswarm.family import Population

HOUR = 3600.0
PUBLISHED = {"T": T, "s": S, "phase": PHASE, "f": F}  # state column of each field a TCL publishes
PROCESSES = 8  # a population larger than this runs in this many shard hosts, batched
LOCKSTEP_MAX_N = 100  # larger populations stay in the engine under --runner lockstep (see `Runs.check_rows`)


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


def _process_plan(n: int) -> list[str]:
    """Launch overrides for a population of ``n``: one process per TCL up to `PROCESSES`, shard hosts beyond —
    with scenarios/ch3_scale.toml's timeouts, generous for a loaded two-core machine."""
    if n <= PROCESSES:
        return []
    return [f"launch.agents_per_process={math.ceil(n / PROCESSES)}", "launch.batch=true",
            "timing.join_timeout_s=300", "timing.step_timeout_s=60", "timing.end_timeout_s=60"]


@dataclass
class Runs:
    """Runs the experiments ask for, in ``mode``: ``engine`` in process; ``lockstep`` through the launcher (the
    returned `Run` is built from the recording), each also run by the engine so `check_rows` can say how far apart
    they are (they must not be)."""

    mode: str
    root: Path
    diffs: list[tuple[str, float, int]] = field(default_factory=list)  # (scenario, max |Δ|, steps) since the last
    kept: list[tuple[str, int]] = field(default_factory=list)  # (scenario, N) kept in the engine since the last
    _count: int = 0

    def __call__(self, name: str, overrides: list[str] | None = None) -> Run:
        eng = engine(name, overrides)
        if self.mode == "engine":
            return eng
        if eng.pop.n > LOCKSTEP_MAX_N:
            self.kept.append((name, eng.pop.n))
            return eng
        self._count += 1
        out = self.root / f"{self._count:03d}-{name}-{self.mode}"
        (got,) = run_all([(name, [*(overrides or []), *_process_plan(eng.pop.n)], out)], self.mode)
        traj = np.full_like(eng.traj[: len(got.series.t)], np.nan)
        for f, col in PUBLISHED.items():
            traj[:, :, col] = got.series("state", f)
        k = min(len(traj), len(eng.traj))
        diff = max(float(np.max(np.abs(traj[:k, :, col] - eng.traj[:k, :, col]))) for col in PUBLISHED.values())
        self.diffs.append((name, diff, k))
        return Run(got.scenario, got.population, traj)

    def runner(self) -> str:
        """What produced the experiment's numbers so far: the mode, or ``engine`` once any run was kept there."""
        return "engine" if self.kept else self.mode

    def check_rows(self, experiment: str) -> list[Row]:
        """The experiment's runs beside their engine twins (none in the engine), and a row naming the runs kept in
        the engine; forgets them."""
        diffs, self.diffs = self.diffs, []
        kept, self.kept = self.kept, []
        rows = [] if not kept else [Row(
            experiment, "runs kept in the engine", None, ", ".join(f"N = {n}" for _, n in kept), "all", "",
            f"populations beyond {LOCKSTEP_MAX_N} are kept in the engine (in lockstep the N = 10 000 averaging run "
            "got no state of step 0 within 60 s on two cores); every row of this experiment is labelled engine",
            kind="extra", runner="engine")]
        if self.mode == "engine" or not diffs:
            return rows
        note = f"{len(diffs)} run(s) of agent processes over Zenoh, {sum(k for *_, k in diffs)} steps in all"
        return [*rows, beside_engine(experiment, self.mode, "T, s, φ, f",  # type: ignore[arg-type]
                                     max(d for _, d, _ in diffs), "", note)]
