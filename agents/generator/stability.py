"""Locked states of the CC-Kuramoto generators and their linear stability (thesis §4.2, eqs. 4.15, 4.22–4.24).

A locked state rotates rigidly: δ_i(t) = δ*_i + Ω t with

    0 = ω_i − α_i Ω + Σ_j W_ij sin(δ*_j − δ*_i − λ_ij)        (4.22 / 4.23 in the co-rotating frame)

Summing over i (W symmetric, λ = 0) gives Ω = Σ ω_i / Σ α_i (undamped machines, α = 0, lock in a uniformly
accelerating frame instead: 0 = ω_i − J_i a + …, solved the same way). Summing over one area gives the lock
condition |Σ_{i∈a} (ω_i − α_i Ω)| ≤ Σ_{i∈a, j∉a} |W_ij| — what the tie lines must carry against what they can.
The linearization about a locked state is ẋ = A x with x = (δ − δ*, δ̇ − Ω).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import root

from gridswarm.agents.generator.model import wrap

Array = np.ndarray


@dataclass(frozen=True)
class Locked:
    """One locked state: angles δ* (δ*_0 = 0), common rate Ω, eigenvalues of the linearization, and whether it
    is stable (every eigenvalue but the rotation's neutral one in the open left half-plane)."""

    delta: Array
    rate: float
    eigenvalues: Array
    stable: bool

    @property
    def abscissa(self) -> float:
        """Largest real part among the eigenvalues other than the rotation's zero."""
        return float(np.max(without_rotation(self.eigenvalues).real))


def coupling_jacobian(delta: Array, weight: Array, lag: Array) -> Array:
    """∂/∂δ of Σ_j W_ij sin(δ_j − δ_i − λ_ij): the (weighted, signed) Laplacian L of the linearization."""
    c = weight * np.cos(delta[None, :] - delta[:, None] - lag)
    np.fill_diagonal(c, 0.0)
    return c - np.diag(c.sum(axis=1))


def jacobian(delta: Array, weight: Array, lag: Array, damping: Array, inertia: Array) -> Array:
    """A (2N, 2N) of ẋ = A x, x = (δ, δ̇): [[0, I], [J⁻¹ L, −J⁻¹ α]]."""
    n = len(delta)
    top = np.hstack([np.zeros((n, n)), np.eye(n)])
    bottom = np.hstack([coupling_jacobian(delta, weight, lag) / inertia[:, None], -np.diag(damping / inertia)])
    return np.vstack([top, bottom])


def without_rotation(eigenvalues: Array) -> Array:
    """Eigenvalues less the one closest to 0 (rotating every angle together changes nothing)."""
    return np.delete(eigenvalues, np.argmin(np.abs(eigenvalues)))


def oscillatory_modes(eigenvalues: Array, tol: float = 1e-9) -> tuple[Array, Array]:
    """(frequencies in Hz, damping ratios) of the eigenvalue pairs with Im > 0, by rising frequency."""
    ev = eigenvalues[eigenvalues.imag > tol]
    ev = ev[np.argsort(ev.imag)]
    return ev.imag / (2 * np.pi), -ev.real / np.abs(ev)


def lock_budget(omega: Array, damping: Array, weight: Array, areas: Array, area: int) -> tuple[float, float]:
    """(|Σ_{i∈area}(ω_i − α_i Ω)|, Σ_{i∈area, j∉area} |W_ij|): the power the tie lines must carry in a locked
    state of the lossless model, and the most they can. Demand > capacity means no locked state exists."""
    rate = omega.sum() / damping.sum()
    inside = areas == area
    demand = abs(float((omega[inside] - damping[inside] * rate).sum()))
    capacity = float(np.abs(weight[np.ix_(inside, ~inside)]).sum())
    return demand, capacity


def _residual(z: Array, omega: Array, drag: Array, weight: Array, lag: Array) -> Array:
    """z = (δ_1 … δ_{N−1} relative to δ_0, common rate or acceleration)."""
    delta = np.concatenate([[0.0], z[:-1]])
    return omega - drag * z[-1] + (weight * np.sin(delta[None, :] - delta[:, None] - lag)).sum(axis=1)


def _residual_jac(z: Array, omega: Array, drag: Array, weight: Array, lag: Array) -> Array:
    delta = np.concatenate([[0.0], z[:-1]])
    lap = coupling_jacobian(delta, weight, lag)
    return np.hstack([lap[:, 1:], -drag[:, None]])


def locked_state(
    omega: Array, damping: Array, inertia: Array, weight: Array, lag: Array, guess: Array, tol: float = 1e-10,
) -> Locked | None:
    """The locked state Newton's method reaches from angles ``guess``; None if it finds none. ``rate`` is the
    common δ̇ (rad/s), or for undamped machines the common δ̈ (rad/s²)."""
    drag = damping if damping.sum() > 0 else inertia
    z0 = np.concatenate([np.asarray(guess, float)[1:] - guess[0], [omega.sum() / drag.sum()]])
    sol = root(_residual, z0, args=(omega, drag, weight, lag), jac=_residual_jac, method="hybr",
               options={"xtol": 1e-13})
    if not sol.success or np.max(np.abs(_residual(sol.x, omega, drag, weight, lag))) > tol:
        return None
    delta = wrap(np.concatenate([[0.0], sol.x[:-1]]))
    ev = np.linalg.eigvals(jacobian(delta, weight, lag, damping, inertia))
    stable = bool(np.max(without_rotation(ev).real) < -1e-9)
    return Locked(delta, float(sol.x[-1]), ev, stable)


def locked_states(
    omega: Array, damping: Array, inertia: Array, weight: Array, lag: Array, guesses: Array,
) -> list[Locked]:
    """Every distinct locked state reached from the rows of ``guesses`` (angles equal mod 2π count once)."""
    found: list[Locked] = []
    for g in guesses:
        s = locked_state(omega, damping, inertia, weight, lag, g)
        if s is not None and not any(np.max(np.abs(wrap(s.delta - f.delta))) < 1e-6 for f in found):
            found.append(s)
    return found


def angle_grid(n: int, per_axis: int) -> Array:
    """Guesses for `locked_states`: δ_0 = 0 and every other angle on a ``per_axis`` grid over [0, 2π)."""
    axis = np.linspace(0.0, 2 * np.pi, per_axis, endpoint=False)
    rest = np.stack(np.meshgrid(*([axis] * (n - 1)), indexing="ij"), axis=-1).reshape(-1, n - 1)
    return np.hstack([np.zeros((len(rest), 1)), rest])


def pair_restoring(phi: Array, k: float, sign: float) -> Array:
    """λ(Φ*) of Φ̈ ≈ λ (Φ − Φ*) for two machines coupled by σ k sin (4.14–4.15): Φ̈ = −2σk sin Φ, so
    λ = −2 σ k cos Φ*. λ < 0 restores (a stable mode), λ > 0 repels, λ = 0 is neutral (4.24)."""
    return -2.0 * sign * k * np.cos(phi)
