"""`gridswarm reproduce ch3`: every experiment of thesis chapter 3 (TCLs) beside the thesis's numbers.

§3.1–3.3 (hybrid model, phase model, Boolean Kuramoto ensembles, DelayC, load following) are in
`gridswarm.coordinator.thesis.ch3.phase`, §3.4–3.6 (distributed averaging, P_red, P_norm, Table 3.4) in
`gridswarm.coordinator.thesis.ch3.averaging`.
All runs are in-process engine runs of the shipped ``scenarios/ch3_*.toml``
(the same model functions the agents run; a test holds lockstep equal to the engine). Figures go to ``OUT``.
"""

from __future__ import annotations

import time
from pathlib import Path

from gridswarm.coordinator.thesis.ch3 import averaging as ch3_averaging
from gridswarm.coordinator.thesis.ch3 import phase as ch3_phase
from gridswarm.coordinator.thesis.rows import Row, Step


def experiments(out: Path, quick: bool) -> list[Step]:
    """The chapter's experiments in the thesis's order, each run on its own (they share no state)."""
    out.mkdir(parents=True, exist_ok=True)
    p, a = ch3_phase, ch3_averaging
    return [("§3.1 hybrid model, single TCL", lambda: p.hybrid_and_single(out, quick)),
            ("§3.2 Boolean Kuramoto, N = 4", lambda: p.ensemble_n4(out, quick)),
            ("§3.2 heterogeneous TCLs", lambda: p.heterogeneous(out, quick)),
            ("§3.2 populations", lambda: p.population(out, quick)),
            ("§3.3 DelayC and load following", lambda: p.delayc_and_following(out, quick)),
            ("§3.4 distributed averaging cases", lambda: a.cases(out, quick)),
            ("§3.5 P_red", lambda: a.p_red(out, quick)),
            ("§3.5 load following by averaging", lambda: a.load_following(out, quick)),
            ("§3.6 hardware analogue", a.hardware_analogue),
            ("literature", a.literature)]


def reproduce(out: Path, quick: bool) -> list[Row]:
    t0 = time.perf_counter()
    rows = [r for _, run in experiments(out, quick) for r in run()]
    print(f"ch3: {len(rows)} rows, {len(list(out.glob('fig3_*.png')))} figures in {time.perf_counter() - t0:.0f} s")
    return rows
