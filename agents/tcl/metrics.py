"""Metrics of thesis ch. 3 as pure functions of arrays: P_agg, errors (3.18), P_norm (3.16), P_red (3.17),
switching statistics and the FFT of s(t) — and the TCL families' run metrics (`run_metrics`) from a `Series`.
Time series are sampled every ``dt`` seconds along axis 0."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from gridswarm.agents.tcl.delayc import synchronized_reference, window_steps
from gridswarm.agents.tcl.params import TclSettings
from gridswarm.series import Series

Array = np.ndarray
METRIC_NAMES = ("tracking_rms_pct", "tracking_worst_pct", "fluctuation_pct", "duty")


def aggregate(s: Array, power: Array) -> Array:
    """P_agg(t) = Σ_i P_i η_i s_i(t), kW; ``power`` = P_i η_i."""
    return s @ power


def relative_error(p_ref: Array | float, p_agg: Array) -> Array:
    """err(t) = (P_ref − P_agg)/P_ref × 100 % (§3.6)."""
    return (p_ref - p_agg) / p_ref * 100.0


def rmse_percent(p_ref: Array | float, p_agg: Array, p_base: float) -> float:
    """(3.18): sqrt((1/T) ∫ (P_ref − P_agg)² dt / P_base²) × 100, on uniform samples."""
    return float(np.sqrt(np.mean((p_ref - p_agg) ** 2)) / p_base * 100.0)


def rms(x: Array) -> float:
    return float(np.sqrt(np.mean(np.asarray(x) ** 2)))


def p_norm(rms_max: float, rms_alpha: float) -> float:
    """(3.16): (P_rms,agg − P_rms,α)/P_rms,agg × 100 — how much of the synchronized rms a shift α removed."""
    return (rms_max - rms_alpha) / rms_max * 100.0


def p_red(p_random: float, p_desync: float) -> float:
    """(3.17): (P_random − P_de-synchronized)/P_random × 100, here of peak-to-peak P_agg."""
    return (p_random - p_desync) / p_random * 100.0


def peak_to_peak(x: Array) -> float:
    return float(np.max(x) - np.min(x))


def fluctuation_percent(p_agg: Array) -> float:
    """Half the peak-to-peak as a percentage of the mean: the thesis's "fluctuations ±x %"."""
    return 0.5 * peak_to_peak(p_agg) / float(np.mean(p_agg)) * 100.0


def window_measure(p_agg: Array, window: int, track: str) -> Array:
    """Peak or rms of P_agg over the trailing ``window`` samples, at every sample (shorter at the start)."""
    out = np.empty(len(p_agg))
    for k in range(len(p_agg)):
        w = p_agg[max(0, k - window + 1) : k + 1]
        out[k] = w.max() if track == "peak" else np.sqrt(np.mean(w**2))
    return out


def duty(s: Array) -> Array:
    """Fraction of samples ON, per TCL (axis 0 is time)."""
    return np.asarray(s, dtype=float).mean(axis=0)


def switch_on_times(s: Array, dt: float) -> Array:
    """Sample times (s) at which a 0/1 signal turns ON."""
    s = np.asarray(s, dtype=float)
    return (np.flatnonzero((s[1:] > 0.5) & (s[:-1] < 0.5)) + 1) * dt


def mean_period(s: Array, dt: float) -> float:
    """Mean time between successive ON switchings, s (NaN with fewer than two)."""
    on = switch_on_times(s, dt)
    return float(np.mean(np.diff(on))) if len(on) > 1 else float("nan")


def spectrum(s: Array, dt: float, pad: int = 8) -> tuple[Array, Array]:
    """|FFT| of a signal minus its mean (zero-padded ``pad``×): (frequencies Hz, magnitudes)."""
    x = np.asarray(s, dtype=float) - np.mean(s)
    n = len(x) * pad
    return np.fft.rfftfreq(n, dt), np.abs(np.fft.rfft(x, n)) / len(x)


def dominant_frequency(s: Array, dt: float, pad: int = 8) -> float:
    """Frequency (Hz) of the largest FFT peak, refined by a parabola through the peak bin and its neighbours."""
    freq, mag = spectrum(s, dt, pad)
    i = int(np.argmax(mag[1:])) + 1
    if 1 <= i < len(mag) - 1:
        a, b, c = np.log(mag[i - 1 : i + 2] + 1e-300)
        shift = 0.5 * (a - c) / (a - 2 * b + c) if (a - 2 * b + c) != 0 else 0.0
        return float(freq[i] + shift * (freq[1] - freq[0]))
    return float(freq[i])


def reference_track(series: Series, p: Mapping[str, Array], settings: TclSettings) -> tuple[Array, Array, Array]:
    """(what is tracked, its reference), kW per sample, and where the two are compared. While the utility follows
    a ``demand`` (a share of the synchronized peak or rms), the tracked quantity is that peak or rms of P_agg over
    the utility's trailing window, compared while the utility is online and once the window holds only samples
    of the demand in force (before, it still measures the previous one); else P_agg itself against the
    population's mean draw Σ P_i η_i duty_i, at every sample."""
    power = p["power"] * p["eta"]
    p_agg = aggregate(series("state", "s"), power)
    if "demand" not in series.refs:
        return p_agg, np.full(len(p_agg), float(power @ p["duty"])), np.ones(len(p_agg), dtype=bool)
    dt = float(np.median(np.diff(series.t))) if len(series.t) > 1 else 1.0
    window = window_steps(settings.window_s, dt)
    tracked = window_measure(p_agg, window, settings.track)
    demand, online = series.ref("demand", np.nan), series.ref("utility", 1.0) != 0.0
    reference = demand * synchronized_reference(power, p["s0"], settings.track)
    changed = np.flatnonzero(np.diff(demand) != 0) + 1  # NaN → value counts as a change: NaN != anything
    filled = np.ones(len(p_agg), dtype=bool)
    for k in (0, *changed):
        filled[k : k + window - 1] = False
    return tracked, reference, ~np.isnan(reference) & online & filled


def run_metrics(series: Series, p: Mapping[str, Array], settings: TclSettings) -> dict[str, float]:
    """The TCL families' metrics of one run (see `gridswarm.agents.tcl.family`); ``p`` the population's rows."""
    power = p["power"] * p["eta"]
    tracked, reference, compared = reference_track(series, p, settings)
    error = (tracked - reference)[compared] / power.sum() * 100.0
    second_half = aggregate(series("state", "s"), power)[len(series.t) // 2 :]
    return {
        "tracking_rms_pct": rms(error) if error.size else float("nan"),
        "tracking_worst_pct": float(np.max(np.abs(error))) if error.size else float("nan"),
        "fluctuation_pct": fluctuation_percent(second_half),
        "duty": float(np.mean(series("state", "s"))),
    }
