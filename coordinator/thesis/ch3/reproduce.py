"""`gridswarm reproduce ch3`: every experiment of thesis chapter 3 (TCLs) beside the thesis's numbers.

§3.1–3.3 (hybrid model, phase model, Boolean Kuramoto ensembles, DelayC, load following) are in
`gridswarm.coordinator.thesis.ch3.phase`, §3.4–3.6 (distributed averaging, P_red, P_norm, Table 3.4) in
`gridswarm.coordinator.thesis.ch3.averaging`.
Every run is of a shipped ``scenarios/ch3_*.toml``: by the in-process engine, or with ``--runner lockstep`` as
agent processes over Zenoh through the launcher (shard hosts for populations beyond 8), every number then computed
from the recording, and each experiment closed by a ``check`` row: max |lockstep − engine| over the published
states, which must be 0. Populations beyond `runs.LOCKSTEP_MAX_N` stay in the engine; an experiment that has one
says so in a row and labels all its rows ``engine``. ch. 3 has no delay or fault experiment, so it offers no
real-time runner. Figures go to ``OUT``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

from gridswarm.coordinator.thesis.ch3 import averaging as ch3_averaging
from gridswarm.coordinator.thesis.ch3 import phase as ch3_phase
from gridswarm.coordinator.thesis.ch3.hardware import simavr_rows
from gridswarm.coordinator.thesis.ch3.runs import Runs
from gridswarm.coordinator.thesis.rows import Row, Step, with_runner

RUNNERS = ("engine", "lockstep")


def experiments(out: Path, quick: bool, runner: str = "engine") -> list[Step]:
    """The chapter's experiments in the thesis's order, each run on its own (they share no state)."""
    out.mkdir(parents=True, exist_ok=True)
    p, a = ch3_phase, ch3_averaging
    runs = Runs(runner, out / "runs")

    def step(name: str, run: Callable[[], list[Row]]) -> Step:
        def rows() -> list[Row]:
            got = run()
            return with_runner(got, runs.runner()) + runs.check_rows(name)  # type: ignore[arg-type]

        return Step(name, rows, runner)  # type: ignore[arg-type]

    return [step("§3.1 hybrid model, single TCL", lambda: p.hybrid_and_single(out, quick, runs)),
            step("§3.2 Boolean Kuramoto, N = 4", lambda: p.ensemble_n4(out, quick, runs)),
            step("§3.2 heterogeneous TCLs", lambda: p.heterogeneous(out, quick, runs)),
            step("§3.2 populations", lambda: p.population(out, quick, runs)),
            step("§3.3 DelayC and load following", lambda: p.delayc_and_following(out, quick, runs)),
            step("§3.4 distributed averaging cases", lambda: a.cases(out, quick, runs)),
            step("§3.5 P_red", lambda: a.p_red(out, quick, runs)),
            step("§3.5 load following by averaging", lambda: a.load_following(out, quick, runs)),
            step("§3.6 hardware analogue", lambda: a.hardware_analogue(runs)),
            Step("§3.5.4 hardware: the firmware in simavr", lambda: simavr_rows(out), "simavr"),
            Step("literature", a.literature, "cited")]


def reproduce(out: Path, quick: bool, runner: str = "engine") -> list[Row]:
    t0 = time.perf_counter()
    rows = [r for step in experiments(out, quick, runner) for r in step.rows()]
    print(f"ch3: {len(rows)} rows, {len(list(out.glob('fig3_*.png')))} figures in {time.perf_counter() - t0:.0f} s")
    return rows
