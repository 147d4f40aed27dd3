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
from gridswarm.coordinator.thesis.rows import Row


def reproduce(out: Path, quick: bool) -> list[Row]:
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    rows = [*ch3_phase.reproduce(out, quick), *ch3_averaging.reproduce(out, quick)]
    print(f"ch3: {len(rows)} rows, {len(list(out.glob('fig3_*.png')))} figures in {time.perf_counter() - t0:.0f} s")
    return rows
