"""Ch. 2 metrics as pure functions of a run's arrays (§2.4.1.1 and what the thesis could not measure).

- Metric 1, output frequency: settling time of max_i |ω_i − ω_0| into a band;
- Metric 2, control effort: settling time of the Ω consensus max_ij |Ω_i − Ω_j| into a band, plus the effort
  itself as the total variation Σ_i ∫ |Ω̇_i| dt;
- Metric 3, active power sharing: settling time of max_ij m_i P_i / (m_j P_j) − 1 (P_i/P_j → m_j/m_i);
- Net Gain (2.29) = (DAPI − RADAPI) / DAPI × 100.

The thesis reproduction reads a `Trace` from a recording (with the communication cost besides); the family's
run metrics (`run_metrics`) take it from the kernel's `Series` of any run.

A settling time is measured from the event that opens a window to the last exit from the band before the window
closes: the first sample after which the error stays inside. None means it never settled in that window.
Bands are relative to the step's scale |ΔP_L| / Σ_i (1/m_i) (the droop-only frequency change, which is also the
change of Ω the secondary control must supply): 2 % for frequency and Ω; 1 % for power sharing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gridswarm.series import Series

FREQUENCY_BAND = 0.02  # of the step's droop-only frequency change
CONSENSUS_BAND = 0.02  # of the same scale (the Ω change asked for)
SHARING_BAND = 0.01  # relative error of P_i/P_j against m_j/m_i


@dataclass(frozen=True)
class Trace:
    """Per step k (rows) and inverter (columns) of one run."""

    ids: tuple[str, ...]
    t: np.ndarray  # (T,) s of simulated time
    omega: np.ndarray  # (T, N) ω_i − ω_0, rad/s
    power: np.ndarray  # (T, N) P_i, pu
    theta: np.ndarray  # (T, N) rad
    omega_sec: np.ndarray  # (T, N) Ω_i, rad/s
    gains: np.ndarray  # (T, N, N) c_ij

    @classmethod
    def of(cls, series: Series) -> Trace:
        """The inverters' ``phys`` and ``cyber`` fields of a run."""
        return cls(series.ids, series.t, series("phys", "omega"), series("phys", "P"), series("phys", "theta"),
                   series("cyber", "Omega"), series("cyber", "c"))


def settling_time(t: np.ndarray, error: np.ndarray, band: float, t0: float, t1: float) -> float | None:
    """Seconds from ``t0`` until ``error`` enters ``band`` for good (last exit), within [t0, t1); None if it is
    still outside at the end of the window."""
    inside = (t >= t0 - 1e-9) & (t < t1 - 1e-9)
    tw, ew = t[inside], error[inside]
    outside = np.flatnonzero(ew > band)
    if outside.size == 0:
        return 0.0
    if outside[-1] == len(ew) - 1:
        return None
    return float(tw[outside[-1] + 1] - t0)


def frequency_error(tr: Trace) -> np.ndarray:
    return np.max(np.abs(tr.omega), axis=1)


def consensus_error(tr: Trace) -> np.ndarray:
    return np.max(tr.omega_sec, axis=1) - np.min(tr.omega_sec, axis=1)


def sharing_error(tr: Trace, m: np.ndarray) -> np.ndarray:
    """max_ij m_i P_i / (m_j P_j) − 1; infinite while some inverter does not deliver power."""
    weighted = tr.power * m[None, :]
    lo = np.min(weighted, axis=1)
    return np.where(lo > 0, np.max(weighted, axis=1) / np.where(lo > 0, lo, 1.0) - 1.0, np.inf)


def control_effort(tr: Trace, t0: float, t1: float) -> float:
    """Σ_i ∫ |Ω̇_i| dt over [t0, t1): the total variation of the secondary inputs, rad/s."""
    inside = (tr.t >= t0 - 1e-9) & (tr.t < t1 - 1e-9)
    return float(np.abs(np.diff(tr.omega_sec[inside], axis=0)).sum())


@dataclass(frozen=True)
class Window:
    """The part of a run one table cell is measured on, and the load step that sets the bands' scale."""

    t0: float
    t1: float
    step_pu: float  # |ΔP_L| of the event that opens the window (pu)


def metrics(tr: Trace, m: np.ndarray, window: Window) -> dict[str, float | None]:
    """Settling times (s) of metrics 1–3 and the control effort on one window."""
    scale = window.step_pu / float(np.sum(1.0 / m))
    w = (window.t0, window.t1)
    return {
        "frequency_s": settling_time(tr.t, frequency_error(tr), FREQUENCY_BAND * scale, *w),
        "consensus_s": settling_time(tr.t, consensus_error(tr), CONSENSUS_BAND * scale, *w),
        "sharing_s": settling_time(tr.t, sharing_error(tr, m), SHARING_BAND, *w),
        "effort": control_effort(tr, *w),
    }


def net_gain(dapi: float | None, radapi: float | None) -> float | None:
    """(2.29) in %; None when either side never settled or DAPI's metric is 0 (the ratio has no value)."""
    if dapi is None or radapi is None or dapi == 0:
        return None
    return (dapi - radapi) / dapi * 100.0


def gain_decay_rate(tr: Trace, t0: float, t1: float, i: int = 0, j: int = 1) -> float:
    """Least-squares rate r of c_ij(t) ≈ c_ij(t0) e^{−r (t − t0)} over [t0, t1) (the law (2.26) with c_* = 0)."""
    inside = (tr.t >= t0) & (tr.t < t1)
    c = tr.gains[inside, i, j]
    slope = np.polyfit(tr.t[inside] - t0, np.log(c), 1)[0]
    return float(-slope)


def load_window(t: np.ndarray, load: np.ndarray) -> Window:
    """From the first change of the load P_L(t) (pu, in force at each sample) to the next one, or the end; a run
    whose load never changes is one window from 0 whose scale is the whole load."""
    changes = np.flatnonzero(np.diff(load) != 0) + 1
    end = float(t[-1]) + 1e-6  # the last sample inside
    if changes.size == 0:
        return Window(float(t[0]), end, abs(float(load[0])))
    first = changes[0]
    t1 = float(t[changes[1]]) if changes.size > 1 else end
    return Window(float(t[first]), t1, abs(float(load[first] - load[first - 1])))


def run_metrics(series: Series, m: np.ndarray, p_load: float) -> dict[str, float]:
    """The family's metrics of one run (units in `gridswarm.agents.inverter.family`): metrics 1–3 and the effort
    on the first load step's window, the frequency deviation and sharing error over the last tenth of the run.
    ``p_load`` is the load (pu) where the scenario sets no ``P_load`` reference."""
    tr = Trace.of(series)
    window = load_window(tr.t, series.ref("P_load", p_load))
    settled = {k: math.nan if v is None else v for k, v in metrics(tr, m, window).items()}
    tail = series.tail()
    return {**settled, "frequency_final": float(frequency_error(tr)[tail].mean()),
            "sharing_final": float(sharing_error(tr, m)[tail].mean())}
