"""Metrics of thesis ch. 3 as pure functions of arrays: P_agg, errors (3.18), P_norm (3.16), P_red (3.17),
switching statistics and the FFT of s(t) — and the TCL families' run metrics (`run_metrics`) from a `Series`.
Time series are sampled every ``dt`` seconds along axis 0."""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping

import numpy as np

from gridswarm.agents.tcl.delayc import synchronized_reference, window_steps
from gridswarm.agents.tcl.params import TclSettings
from gridswarm.family import Tracking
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


def cycle_duty(s: Array) -> float:
    """Fraction of samples ON over whole cycles of one 0/1 signal: from its first ON switching to its last, so a
    cycle cut off by either end of the run cannot bias it (the plain `duty` of a 60 h run of a 5.6 h cycle can be
    off by a fifth of a point). Raises ValueError with fewer than two ON switchings (no whole cycle)."""
    s = np.asarray(s, dtype=float)
    on = np.flatnonzero((s[1:] > 0.5) & (s[:-1] < 0.5)) + 1
    if len(on) < 2:
        raise ValueError(f"no whole cycle: the signal turns ON {len(on)} time(s)")
    return float(s[on[0] : on[-1]].mean())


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


def run_tracking(series: Series, p: Mapping[str, Array], settings: TclSettings) -> Tracking | None:
    """Demand against delivered: the utility's requested peak (or rms) of P_agg over its window, kW, while it
    follows a demand and is online (NaN elsewhere), the delivered one, and P_agg itself; None without a demand."""
    if "demand" not in series.refs:
        return None
    tracked, reference, _ = reference_track(series, p, settings)
    online = series.ref("utility", 1.0) != 0.0
    p_agg = aggregate(series("state", "s"), p["power"] * p["eta"])
    return Tracking(f"{settings.track} of P_agg over {settings.window_s:.0f} s", "kW", series.t,
                    np.where(online, reference, np.nan), tracked, p_agg, "P_agg")


SETTLE_BAND_PCT = 5.0  # settled: the tracked quantity stays within ± this % of the synchronized peak of its reference


def settling_time(t: Array, error_pct: Array, band_pct: float) -> float:
    """Seconds from ``t[0]`` until |error| stays ≤ ``band_pct`` to the end of the samples; NaN if it never does."""
    outside = np.flatnonzero(np.abs(error_pct) > band_pct)
    if outside.size == 0:
        return 0.0
    return float(t[outside[-1] + 1] - t[0]) if outside[-1] + 1 < len(t) else float("nan")


def phase_bounds(*columns: Array) -> list[tuple[int, int]]:
    """[start, end) sample ranges over which every column keeps one value (NaN counts as one value)."""
    key = np.stack([np.nan_to_num(c, nan=-np.inf) for c in columns])
    change = np.flatnonzero(np.any(np.diff(key, axis=1) != 0, axis=0)) + 1
    edges = [0, *change.tolist(), key.shape[1]]
    return list(itertools.pairwise(edges))


def run_phases(series: Series, p: Mapping[str, Array], settings: TclSettings) -> list[dict[str, object]]:
    """Load following phase by phase — one row per stretch of constant demand and utility state: the requested and
    delivered tracked quantity (peak or rms of P_agg over the utility's window, kW), tracking error RMS and worst
    (% of the synchronized peak Σ P_i η_i, compared once the window holds only this phase), settling time (s from
    the phase's start until the error stays within ``SETTLE_BAND_PCT``; None if it never does); with the utility's
    signal lost, what the fallback made of P_agg instead: its delivered (steady windowed) peak or rms, and its mean
    and fluctuation against the population's mean draw Σ P_i η_i duty_i (the least a peak can be)."""
    power = p["power"] * p["eta"]
    peak = float(power.sum())
    tracked, reference, compared = reference_track(series, p, settings)
    if "demand" not in series.refs:
        return []
    p_agg = aggregate(series("state", "s"), power)
    demand, online = series.refs["demand"], series.ref("utility", 1.0) != 0.0
    dt = float(np.median(np.diff(series.t))) if len(series.t) > 1 else 1.0
    window = window_steps(settings.window_s, dt)
    rows: list[dict[str, object]] = []
    for a, b in phase_bounds(demand, online.astype(float)):
        t = series.t[a:b]
        end = series.t[b] if b < len(series.t) else series.t[-1]
        row: dict[str, object] = {"t_start_s": float(t[0]), "t_end_s": float(end)}
        if online[a] and not np.isnan(demand[a]):
            error = (tracked[a:b] - reference[a:b]) / peak * 100.0
            kept = error[compared[a:b]]
            settle = settling_time(t, error, SETTLE_BAND_PCT)
            row |= {"phase": f"demand {demand[a]:.0%}", f"requested_{settings.track}_kw": float(reference[a]),
                    f"delivered_{settings.track}_kw": float(np.mean(tracked[a:b][compared[a:b]])) if kept.size
                    else None,
                    "rms_error_pct": rms(kept) if kept.size else None,
                    "worst_error_pct": float(np.max(np.abs(kept))) if kept.size else None,
                    "settling_s": None if math.isnan(settle) else settle}
        else:
            steady = slice(a + min(window - 1, b - a - 1), b)  # the window holds only this phase
            row |= {"phase": "utility signal lost" if not online[a] else "no demand",
                    f"requested_{settings.track}_kw": None,
                    f"delivered_{settings.track}_kw": float(np.max(tracked[steady])),
                    "fallback": "minimizing load (α = 2π/N)" if not online[a] else None,
                    "mean_kw": float(np.mean(p_agg[a:b])), "mean_draw_kw": float(power @ p["duty"]),
                    "fluctuation_pct": fluctuation_percent(p_agg[a:b])}
        rows.append(row)
    return rows
