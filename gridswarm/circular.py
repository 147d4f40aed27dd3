"""Circular statistics of angles in radians — the one order parameter that models, reports and the viewer share.

An arithmetic mean of phases jumps at the 2π wrap; these work on the unit circle instead. Unheard values (NaN)
are left out, so a viewer's partial frame and a model's full state use the same function.
"""

from __future__ import annotations

import numpy as np

Array = np.ndarray


def _mean_phasor(angles: Array, harmonic: int, axis: int) -> Array:
    a = np.asarray(angles, dtype=float)
    heard = ~np.isnan(a)
    z = np.where(heard, np.exp(1j * harmonic * np.where(heard, a, 0.0)), 0).sum(axis=axis)
    return z / np.maximum(heard.sum(axis=axis), 1)


def order_parameter(angles: Array, harmonic: int = 1, axis: int = -1) -> Array:
    """R_m = |mean e^{i m θ}| over ``axis`` ∈ [0, 1]: R_1 = 1 in synchrony, R_2 = 1 for anti-phase pairs too
    (thesis eq. 3.3, Figs. 4.5, 4.9); 0 where no angle is heard."""
    return np.abs(_mean_phasor(angles, harmonic, axis))


def mean_phase(angles: Array, axis: int = -1) -> Array:
    """ψ = arg mean e^{iθ} over ``axis``, rad in (−π, π]: the circular mean."""
    return np.angle(_mean_phasor(angles, 1, axis))
