"""DelayC, the delay calculator of §3.3.5: a precomputed map of aggregate power against α, inverted.

A phase shift moves the *peak* and the *rms* of P_agg, never its mean (each TCL keeps its duty cycle), so the map
is of peak or rms over a window, as a fraction of the synchronized ensemble's (every TCL in phase):

* ``pair`` — the thesis's own map (Figure 3.12): two switching signals of duty d, the second delayed by α (and
  optionally ±5 % off in frequency), over one nominal period;
* ``kuramoto`` — the Boolean Kuramoto ensemble (3.6) simulated to steady state for each α, with the very model
  functions the agents run (mean-field coupling, the scenario's step);
* ``averaging`` — the distributed-averaging ensemble (3.15) at consensus, where α is the phase spacing between
  consecutive TCLs and the phases are explicit, so one common period is evaluated exactly.

For speed a map may use the first ``n`` TCLs of a larger population: the Kuramoto coupling is rescaled to keep
K·(N − 1), the averaging spacing to keep the spread α·N.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gridswarm.agents.tcl import models as m
from gridswarm.agents.tcl.params import Track

Array = np.ndarray
_SAMPLES = 512  # samples per nominal period when a period is evaluated explicitly


@dataclass(frozen=True)
class DelayC:
    """Map α (rad) → tracked fraction; `alpha_for` inverts it for a reference."""

    alphas: Array
    values: Array  # fraction of the synchronized peak or rms, per α
    track: Track

    def alpha_for(self, target: float) -> float:
        """The α whose value is nearest the target, refined linearly where a neighbouring sample brackets it.

        Deterministic (ties go to the first α), so the engine and the coordinator choose the same α.
        """
        v, a = self.values, self.alphas
        i = int(np.argmin(np.abs(v - target)))
        for j in (i - 1, i + 1):
            if 0 <= j < len(v) and v[j] != v[i] and min(v[i], v[j]) <= target <= max(v[i], v[j]):
                return float(a[i] + (target - v[i]) / (v[j] - v[i]) * (a[j] - a[i]))
        return float(a[i])

    @property
    def span(self) -> tuple[float, float]:
        return float(self.values.min()), float(self.values.max())


def window_steps(window_s: float, dt: float) -> int:
    """Samples in a measuring window of ``window_s`` seconds (at least one)."""
    return max(1, round(window_s / dt))


def measure(p_agg: Array, track: Track, axis: int = 0) -> Array:
    """Peak or rms of P_agg samples along ``axis``."""
    return p_agg.max(axis=axis) if track == "peak" else np.sqrt((p_agg**2).mean(axis=axis))


def synchronized_reference(power: Array, s0: Array, track: Track) -> float:
    """Peak or rms of P_agg over one period with every TCL at the same phase (the 100 % of every map)."""
    theta = np.linspace(0.0, m.TWO_PI, _SAMPLES, endpoint=False)[:, None]
    p_agg = (m.switching(theta, s0[None, :]) * power[None, :]).sum(axis=1)
    return float(measure(p_agg, track))


def pair_map(duty: float, alphas: Array, track: Track, freq_ratio: float = 1.0, periods: float = 1.0) -> Array:
    """Figure 3.12: two signals of duty d, the second delayed by α and running at ``freq_ratio`` × the first's."""
    s0 = float(m.bias(duty))
    theta = np.linspace(0.0, m.TWO_PI * periods, round(_SAMPLES * periods), endpoint=False)[:, None]
    p_agg = m.switching(theta, s0) + m.switching(freq_ratio * theta + alphas[None, :], s0)
    return measure(p_agg, track) / synchronized_reference(np.ones(2), np.full(2, s0), track)


def averaging_map(p: dict[str, Array], spacings: Array, track: Track, n_full: int) -> Array:
    """(3.15) at consensus: θ_i = 2π f̄ t + ψ_i + α·rank_i over one common period, for each spacing α."""
    rank = p["rank"][None, None, :] * (n_full / len(p["rank"]))  # keep the spread α·N of the full population
    theta = np.linspace(0.0, m.TWO_PI, _SAMPLES, endpoint=False)[:, None, None]
    phase = theta + p["psi"][None, None, :] + spacings[None, :, None] * rank
    p_agg = (m.switching(phase, p["s0"]) * p["power"] * p["eta"]).sum(axis=2)
    return measure(p_agg, track) / synchronized_reference(p["power"] * p["eta"], p["s0"], track)


def kuramoto_map(
    p: dict[str, Array], coupling: float, phase0: Array, alphas: Array, track: Track, n_full: int, dt: float,
    steps: int, window: int,
) -> Array:
    """(3.6) mean-field ensemble, one copy per α, from the same initial phases; measured over the last window.
    ``coupling`` is the full population's K."""
    n = len(phase0)
    k = coupling * (n_full - 1) / max(n - 1, 1)  # the same K·(N − 1) as the full population
    lag = alphas[:, None] + p["alpha_offset"][None, :]
    phi = np.tile(phase0, (len(alphas), 1))
    power = p["power"] * p["eta"]
    tail = np.empty((window, len(alphas)))
    for step in range(steps):
        h = m.heaviside(np.sin(phi))
        up_others = h.sum(axis=1, keepdims=True) - h
        count = m.discordant_count(m.heaviside(np.sin(phi + lag)), up_others, n - 1.0)
        phi, _ = m.kuramoto_step(phi, p["omega"], k, count, dt)
        if step >= steps - window:
            tail[step - (steps - window)] = (m.switching(phi, p["s0"]) * power).sum(axis=1)
    return measure(tail, track) / synchronized_reference(power, p["s0"], track)


def alpha_grid(model: str, n_full: int, points: int) -> Array:
    """The α range a map spans: the lag over [−π, π] (Kuramoto), the spacing over [0, 2π/N] (averaging)."""
    if model == "averaging":
        return np.linspace(0.0, m.TWO_PI / n_full, points)
    return np.linspace(-math.pi, math.pi, points)
