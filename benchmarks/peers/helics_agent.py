"""One HELICS value federate of the peer benchmark (started by `helics_run.py`, one OS process each; HELICS venv).

Time k is step k. At granted time k the inputs hold the others' phases published at time k − 1 (HELICS applies
a value to an input only while it grants time, so a value another federate publishes at time k is not seen
before the grant of k + 1); the federate takes the step and publishes its phase at time k. Prints one JSON line.
"""

from __future__ import annotations

import argparse
import json

import helics as h
from _model import Oscillator, Spec, now


def main(spec: Spec, i: int, core: str, core_args: str) -> dict[str, float | int]:
    osc = Oscillator(spec, i)
    info = h.helicsCreateFederateInfo()
    h.helicsFederateInfoSetCoreTypeFromString(info, core)
    h.helicsFederateInfoSetCoreInitString(info, f"--federates=1 {core_args}")
    # No other input can interrupt a time request: every federate asks for exactly the next step.
    h.helicsFederateInfoSetFlagOption(info, h.helics_flag_uninterruptible, True)
    h.helicsFederateInfoSetIntegerProperty(info, h.helics_property_int_log_level, h.helics_log_level_error)
    fed = h.helicsCreateValueFederate(f"agent{i}", info)
    pub = h.helicsFederateRegisterGlobalTypePublication(fed, f"phase/{i}", "double", "rad")
    inputs = {j: h.helicsFederateRegisterSubscription(fed, f"phase/{j}", "rad") for j in spec.heard_by(i)}
    h.helicsFederateEnterExecutingMode(fed)
    osc.t_first = now()
    h.helicsPublicationPublishDouble(pub, spec.phase0[i])
    for k in range(1, spec.steps + 1):
        granted = h.helicsFederateRequestTime(fed, float(k))
        if granted != k:
            raise RuntimeError(f"agent {i}: asked for time {k}, granted {granted}")
        x = osc.step(k, {j: h.helicsInputGetDouble(sub) for j, sub in inputs.items()})
        h.helicsPublicationPublishDouble(pub, x)
    osc.t_last = now()
    h.helicsFederateDisconnect(fed)
    h.helicsFederateFree(fed)
    return osc.report()


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description="one HELICS agent (internal to helics_run.py)")
    ap.add_argument("--spec", required=True)
    ap.add_argument("--index", type=int, required=True)
    ap.add_argument("--core", required=True)
    ap.add_argument("--core-args", default="")
    a = ap.parse_args()
    print(json.dumps(main(Spec.load(a.spec), a.index, a.core, a.core_args)), flush=True)
