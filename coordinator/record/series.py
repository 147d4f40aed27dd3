"""A run's `Series` read back from its recording: what a family's metrics are computed from.

Every numeric field of every channel of the family, one pass over ``run.mcap``, on the steps every agent has on
record (a run whose network lost an agent's state for a step has that step left out, not guessed), agents in
population order; the references are the scenario's timeline at each sample's simulated time.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gridswarm.config.scenario import Scenario
from gridswarm.coordinator.record.reader import RecordingError, trajectories_of
from gridswarm.family import Family, Population
from gridswarm.series import Series, ref_columns
from gridswarm.timeline import refs_at

NUMERIC = ("float", "int", "floats", "ints")  # wire field kinds a series can hold


def read_series(path: str | Path, fam: Family, population: Population, scenario: Scenario | None = None) -> Series:
    """The ``fam`` fields of ``population`` recorded in ``path``; with ``scenario``, its references too."""
    wanted = {mt.name: [f for f, spec in mt.fields.items() if spec.kind in NUMERIC and spec.required]
              for mt in fam.channels.values()}
    recorded = trajectories_of(path, wanted)
    per_agent = [recorded[(mt.name, f)] for mt in fam.channels.values() for f in wanted[mt.name]]
    missing = sorted({a for by_src in per_agent for a in population.ids if a not in by_src})
    if missing:
        shown = ", ".join(missing[:8]) + (" …" if len(missing) > 8 else "")
        raise RecordingError(path, f"no recorded state of {len(missing)} agent(s): {shown}")
    seqs = np.array(sorted(set.intersection(*(set(tr.seq.tolist()) for by_src in per_agent
                                               for tr in by_src.values()))), dtype=np.int64)
    if seqs.size == 0:
        raise RecordingError(path, "no step has every agent's state on record")

    def column(by_src: dict) -> np.ndarray:
        return np.stack([by_src[a].value[np.searchsorted(by_src[a].seq, seqs)] for a in population.ids], axis=1)

    first = recorded[(next(iter(wanted)), wanted[next(iter(wanted))][0])][population.ids[0]]
    t = first.t_sim[np.searchsorted(first.seq, seqs)]
    values = {ch: {f: column(recorded[(mt.name, f)]) for f in wanted[mt.name]} for ch, mt in fam.channels.items()}
    refs = ref_columns([refs_at(scenario, float(ti)) for ti in t]) if scenario is not None else {}
    return Series(population.ids, t, values, refs)
