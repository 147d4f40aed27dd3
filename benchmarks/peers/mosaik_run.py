"""One mosaik run of the peer benchmark (run inside the mosaik venv by `run.py`): the mosaik scenario in this
process, one simulator process per agent (`mosaik_agent.py`, started by mosaik's ``cmd`` starter), all-to-all
time-shifted connections; writes {"agents": [per-agent report, …]} as JSON to ``--out``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import mosaik
from _model import Spec

HERE = Path(__file__).resolve().parent


def main(spec_path: str) -> dict:
    spec = Spec.load(spec_path)
    config = {"Agent": {"cmd": f"{sys.executable} {HERE / 'mosaik_agent.py'} %(addr)s"}}
    with mosaik.World(config, time_resolution=spec.dt, skip_greetings=True) as world:
        sims = [world.start("Agent", sim_id=f"A{i}", spec=spec_path, index=i) for i in range(spec.n)]
        entities = [sim.Oscillator() for sim in sims]
        for i, dest in enumerate(entities):
            for j in spec.heard_by(i):
                # time-shifted: j's output of step t reaches i at step t + 1 — a lockstep cycle mosaik accepts
                world.connect(entities[j], dest, "phase", time_shifted=True,
                              initial_data={"phase": spec.phase0[j]})
        world.run(until=spec.steps, print_progress=False)
        reports = [sim.report() for sim in sims]  # the extra method, after the last step
    return {"agents": reports}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description="one mosaik run (internal to run.py)")
    ap.add_argument("--spec", required=True)
    ap.add_argument("--out", required=True, help="JSON report file")
    a = ap.parse_args()
    Path(a.out).write_text(json.dumps(main(a.spec)))
