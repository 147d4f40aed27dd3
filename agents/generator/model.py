"""Second-order conformist–contrarian Kuramoto generators — the pure model (thesis eqs. 4.12, 4.16–4.18).

    J_i δ̈_i = ω_i − α_i δ̇_i + Σ_{j≠i} W_ij sin(δ_j − δ_i − λ_ij),      W_ij = σ_ij κ_ij k_ij

σ_ij = +1 inside an area (conformist, 4.16) and −1 across areas (contrarian, 4.17); κ_ij = 1 inside and the
``contrarian_gain`` across; λ_ij is the Kuramoto–Sakaguchi phase lag atan2(G_ij, B_ij) of a lossy network
(zero in the thesis's lossless form). State rows are (δ_i, δ̇_i): rotor angle, rad, and its rate, rad/s.

Every array broadcasts over leading batch axes (``(..., n)`` rows, ``(..., n, N)`` couplings), and every sum
runs over the last (neighbour) axis only, row by row: one agent's row, a shard's rows and the engine's N rows
give the same bits, and a sweep can stack many systems in one call.

Neighbour angles reach an agent once per step. Held constant over the step they would be badly wrong here:
the thesis's frame spins at ω̄/α ≈ 140 rad/s, so an own angle moves 1.4 rad in a 10 ms step while the held
neighbour stands still. Each agent therefore extrapolates its neighbours with their published rates,
δ_j(t + s) ≈ δ_j + s δ̇_j (a first-order hold): exact for a common rotation, O(dt²) otherwise.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from gridswarm.agents.integrate import rk4

Array = np.ndarray
TWO_PI = 2.0 * math.pi


def wrap(angle: Array | float) -> Array:
    """Angle wrapped to (−π, π]."""
    return np.pi - np.mod(np.pi - np.asarray(angle), TWO_PI)


def signed_coupling(k: Array, areas: Array, contrarian_gain: float = 1.0, tie: float = 1.0) -> Array:
    """W = σ κ k (4.18): +k inside an area, −κ·tie·k across; ``tie`` scales only inter-area lines (0 = tripped)."""
    same = areas[..., :, None] == areas[..., None, :]
    return np.where(same, k, -contrarian_gain * tie * k)


def acceleration(
    delta: Array, rate: Array, nb_delta: Array, weight: Array, lag: Array, omega: Array, damping: Array,
    inertia: Array,
) -> Array:
    """δ̈ of n rows given neighbour angles ``nb_delta`` (1 or n, N) at the same instant (4.18)."""
    pull = (weight * np.sin(nb_delta - delta[..., None] - lag)).sum(axis=-1)
    return (omega - damping * rate + pull) / inertia


def rk4_step(
    x: Array, nb_delta: Array, nb_rate: Array, weight: Array, lag: Array, omega: Array, damping: Array,
    inertia: Array, dt: float,
) -> Array:
    """One classical RK4 step of rows ``x`` (..., n, 2) = (δ, δ̇); neighbours extrapolated from the previous
    step by their rates (first-order hold). ``weight`` is 0 where a row does not hear j. δ comes back in [0, 2π)."""
    d, v = x[..., 0], x[..., 1]

    def acc(dd: Array, vv: Array, s: float) -> Array:
        return acceleration(dd, vv, nb_delta + s * nb_rate, weight, lag, omega, damping, inertia)

    return rk4_second_order(d, v, acc, dt)


def simulate_rows(
    x0: Array, weight: Array, lag: Array, omega: Array, damping: Array, inertia: Array, dt: float, steps: int,
    every: int = 1,
) -> Array:
    """All rows stepped together exactly as the engine steps them (neighbours = previous step's published
    (δ, δ̇)); returns every ``every``-th state, (steps // every + 1, ..., n, 2). For sweeps over stacked systems."""
    x = x0.copy()
    out = [x.copy()]
    for k in range(1, steps + 1):
        x = rk4_step(x, x[..., None, :, 0], x[..., None, :, 1], weight, lag, omega, damping, inertia, dt)
        if k % every == 0:
            out.append(x.copy())
    return np.stack(out)


def mean_field_step(
    x: Array, areas: Array, area_coupling: Array, omega: Array, damping: Array, inertia: Array, dt: float,
) -> Array:
    """The step of `rk4_step` for all-to-all coupling W_ij = C[a(i), a(j)] in O(N·A) instead of O(N²):
    Σ_j W_ij sin(δ_j − δ_i) = Σ_b C_ab Im(Z_b e^{−iδ_i}), Z_b = Σ_{j∈b} e^{iδ_j} (the j = i term is sin 0 = 0).
    ``areas`` holds 0-based labels; ``area_coupling`` C is (A, A) per-pair coupling (signs included). The own
    term is taken out again: it is not zero, because a row's stage angle differs from its own extrapolation."""
    n_areas = area_coupling.shape[0]
    onehot = (areas[:, None] == np.arange(n_areas)[None, :]).astype(float)  # (N, A)
    d0, v0 = x[:, 0], x[:, 1]
    c_rows = area_coupling[areas]  # (N, A)
    c_self = area_coupling[areas, areas]

    def acc(dd: Array, vv: Array, s: float) -> Array:
        held = d0 + s * v0  # neighbour angles, extrapolated as rk4_step extrapolates them
        z = np.exp(1j * held) @ onehot  # (A,) area phasor sums
        pull = (c_rows * np.imag(z[None, :] * np.exp(-1j * dd)[:, None])).sum(axis=-1)
        pull -= c_self * np.sin(held - dd)
        return (omega - damping * vv + pull) / inertia

    return rk4_second_order(d0, v0, acc, dt)


def area_order(delta: Array, areas: Array) -> tuple[Array, Array]:
    """Per-area (R_a, ψ_a) of angle rows (..., N); areas are labels, sorted ascending in the output."""
    labels = np.unique(areas)
    z = np.stack([np.exp(1j * delta[..., areas == a]).mean(axis=-1) for a in labels], axis=-1)
    return np.abs(z), np.angle(z)


def rk4_second_order(d: Array, v: Array, acc: Callable[[Array, Array, float], Array], dt: float) -> Array:
    """One RK4 step of δ̇ = v, v̇ = acc(δ, v, s) (s: time into the step), as (δ, v) stacked in the last axis;
    δ wrapped to [0, 2π)."""

    def rate(y: Array, s: float) -> Array:
        return np.stack([y[..., 1], acc(y[..., 0], y[..., 1], s)], axis=-1)

    y = rk4(rate, np.stack([d, v], axis=-1), dt)
    y[..., 0] = np.mod(y[..., 0], TWO_PI)
    return y
