"""The controller's response to a bias on an inverter's output channel, measured from the recording (ch. 2).

A bias b on y_i, the output inverter i's own controller reads off the network, enters its integrator like a
frequency error: k_i Ω̇_i = −(y_i + b) − Σ_j c_ij (Ω_i − Ω_j). With symmetric c the coupling cancels from
Σ_i k_i Ω̇_i = −Σ_i y_i − b, so in steady state every inverter runs at ω − ω_0 = −b / N, for DAPI and RADAPI alike:
the adaptive gains change how the Ω_i share the error (and with it the power sharing), not the frequency.

Every number here comes from the inverters' ``phys`` messages, which the attack does not touch (the forged
copies are on ``cyber``), so the trace is the genuine one.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gridswarm.agents.inverter.metrics import Trace, frequency_error, settling_time, sharing_error
from gridswarm.config.attack import Attack

RECOVERY_BAND = 0.1  # of the steady-state deviation |b| / N: "recovered" once max_i |ω_i| stays inside
TAIL_S = 1.0  # s: the end of the attack window averaged for the deviation it reached


def predicted_deviation(attack: Attack, n: int) -> float:
    """ω − ω_0 the bias leads to in steady state, rad/s."""
    return -attack.bias / n


def response(tr: Trace, attack: Attack, m: np.ndarray, duration: float) -> dict[str, Any]:
    """Frequency deviation (rad/s) during and after the attack window, recovery time (s), sharing error."""
    n = len(tr.ids)
    t, err = tr.t, frequency_error(tr)
    during = (t >= attack.start) & (t < attack.end)
    tail = (t >= attack.end - TAIL_S) & (t < attack.end)
    after = t >= attack.end
    band = RECOVERY_BAND * abs(attack.bias) / n
    sharing = sharing_error(tr, m)
    return {
        "predicted_rad_s": round(predicted_deviation(attack, n), 6),
        "end_of_attack_rad_s": round(float(tr.omega[tail].mean()), 6),
        "peak_during_rad_s": round(float(err[during].max()), 6),
        "peak_after_rad_s": round(float(err[after].max()), 6),
        "recovery_s": settling_time(t, err, band, attack.end, duration + 1e-9),
        "sharing_peak": round(float(sharing[during | after].max()), 6),
    }


def deviation(a: Trace, b: Trace) -> float:
    """max_t,i |ω_a − ω_b| over the steps both traces have, rad/s (0.0 exactly when they are bit-equal)."""
    k = min(len(a.t), len(b.t))
    if not np.array_equal(a.t[:k], b.t[:k]):
        raise ValueError("traces do not share their time steps")
    return float(np.max(np.abs(a.omega[:k] - b.omega[:k])))
