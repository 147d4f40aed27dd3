"""One mosaik simulator of the peer benchmark: one oscillator entity in its own OS process (mosaik venv).

Time-based; step at time t computes the phase of step k = t + 1 from the others' phases of step t, which the
scenario's time-shifted connections deliver (from `initial_data` at t = 0). `report` is an extra method the
scenario calls after the run: final phase and stepping time stamps.
"""

from __future__ import annotations

import mosaik_api_v3
from _model import Oscillator, Spec, now

META = {
    "api_version": "3.0",
    "type": "time-based",
    "models": {"Oscillator": {"public": True, "params": [], "attrs": ["phase"]}},
    "extra_methods": ["report"],
}


class Agent(mosaik_api_v3.Simulator):
    def __init__(self) -> None:
        super().__init__(META)
        self.osc: Oscillator | None = None

    def init(self, sid, time_resolution=1.0, spec: str = "", index: int = 0):
        self.osc = Oscillator(Spec.load(spec), index)
        return self.meta

    def create(self, num, model, **model_params):
        return [{"eid": "X", "type": model}]

    def step(self, time, inputs, max_advance):
        osc = self.osc
        if time == 0:
            osc.t_first = now()
        # source full ids are "A<j>.X": the sender's index is in its simulator id
        others = {int(src.split(".", 1)[0][1:]): v for src, v in inputs.get("X", {}).get("phase", {}).items()}
        osc.step(time + 1, others)
        if time + 1 == osc.spec.steps:
            osc.t_last = now()
        return time + 1

    def get_data(self, outputs):
        return {"X": {"phase": float(self.osc.x[0])}}

    def report(self):
        return self.osc.report()


if __name__ == "__main__":
    mosaik_api_v3.start_simulation(Agent(), "one Kuramoto oscillator (internal to mosaik_run.py)")
