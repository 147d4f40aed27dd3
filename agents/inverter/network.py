"""The microgrid's electrical network: lossless lines, Kron reduction, the load bus and power flow (thesis (2.2)).

Inverters 1…N feed one constant-power load bus L through inductive lines; further passive buses, if any, are
Kron-reduced away (a Schur complement of the susceptance Laplacian), which leaves couplings among the inverters
and from each inverter to L. The load bus has no dynamics: its angle solves the power balance

    Σ_j b_Lj sin(θ_j − θ_L) = P_L   ⇒   θ_L = arg Z − arcsin(P_L / |Z|),   Z = Σ_j b_Lj e^{iθ_j}

in closed form (the branch near the inverters' angles, the stable one), and each inverter injects

    P_i = Σ_j b_ij sin(θ_i − θ_j) + b_iL sin(θ_i − θ_L),   b_ij = E_i E_j / X_ij   (2.2).

Topology is built here, apart from the dynamics; every function is pure and vectorized over rows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

Array = np.ndarray


@dataclass(frozen=True)
class Network:
    """Couplings after reduction: ``b`` (N, N) among inverters (zero diagonal), ``b_load`` (N,) to the load."""

    b: Array
    b_load: Array

    @property
    def n(self) -> int:
        return len(self.b_load)

    def listens(self) -> Array:
        """(N, N) who needs whose angle: everyone on the load bus couples to everyone else on it."""
        on_bus = self.b_load > 0
        out = (self.b != 0) | (on_bus[:, None] & on_bus[None, :])
        np.fill_diagonal(out, False)
        return out


def kron_reduce(lap: Array, keep: Array) -> Array:
    """Schur complement of ``lap`` onto the nodes ``keep`` (bool mask): L_kk − L_kp L_pp⁻¹ L_pk."""
    k, p = np.flatnonzero(keep), np.flatnonzero(~keep)
    if p.size == 0:
        return lap.copy()
    return lap[np.ix_(k, k)] - lap[np.ix_(k, p)] @ np.linalg.solve(lap[np.ix_(p, p)], lap[np.ix_(p, k)])


def susceptance_laplacian(n_nodes: int, lines: list[tuple[int, int, float]]) -> Array:
    """Laplacian of 1/x over 1-based nodes."""
    lap = np.zeros((n_nodes, n_nodes))
    for a, b, x in lines:
        i, j = a - 1, b - 1
        lap[i, i] += 1.0 / x
        lap[j, j] += 1.0 / x
        lap[i, j] -= 1.0 / x
        lap[j, i] -= 1.0 / x
    return lap


def build(n: int, E: Array, E_load: float, X: Array, lines: list[tuple[int, int, float]]) -> Network:
    """Star network (inverter i → load through X_i) or, with ``lines``, an explicit one Kron-reduced to the
    inverters and the load bus (node n+1)."""
    if not lines:
        return Network(b=np.zeros((n, n)), b_load=E * E_load / X)
    n_nodes = max(n + 1, *(max(a, b) for a, b, _ in lines))
    keep = np.arange(n_nodes) <= n  # inverters 0…n−1 and the load bus n
    reduced = kron_reduce(susceptance_laplacian(n_nodes, lines), keep)
    volts = np.append(E, E_load)
    coupling = -reduced * np.outer(volts, volts)
    np.fill_diagonal(coupling, 0.0)
    b, b_load = coupling[:n, :n], coupling[:n, n]
    if not (b_load > 1e-12).any():
        raise ValueError("no line reaches the load bus (node n+1); the inverters cannot serve the load")
    return Network(b=b, b_load=np.where(b_load > 1e-12, b_load, 0.0))


def load_angle(theta_all: Array, b_load: Array, p_load: float) -> Array:
    """θ_L (n,) from every inverter angle as each row sees them (n, N). Beyond the transfer limit P_L > |Z| the
    load cannot be served; the angle saturates at the limit (arcsin(1)) instead of failing."""
    z = (b_load * np.exp(1j * theta_all)).sum(axis=1)
    return np.angle(z) - np.arcsin(np.clip(p_load / np.maximum(np.abs(z), 1e-12), -1.0, 1.0))


def injections(theta: Array, theta_all: Array, b_rows: Array, b_load: Array, theta_load: Array) -> Array:
    """P_i (n,) of rows with own angle ``theta`` (n,), seen angles ``theta_all`` (n, N), their coupling rows
    ``b_rows`` (n, N) and own load coupling ``b_load`` (n,) — (2.2) over the reduced network."""
    return (b_rows * np.sin(theta[:, None] - theta_all)).sum(axis=1) + b_load * np.sin(theta - theta_load)


def droop_share(m: Array, p_star: Array, omega_sec: Array, p_load: float) -> tuple[float, Array]:
    """Steady frequency deviation and powers for given secondary inputs Ω_i: with one common frequency ω,
    P_i = P_i* + (Ω_i − ω)/m_i and Σ P_i = P_L (lossless lines)."""
    inv = 1.0 / m
    omega = (np.sum(p_star + omega_sec * inv) - p_load) / inv.sum()
    return float(omega), p_star + (omega_sec - omega) * inv


def angles_for(net: Network, p_target: Array, iters: int = 50) -> Array:
    """Inverter angles (θ_L = 0) that inject ``p_target``: Newton on (2.2)."""
    theta = np.arcsin(np.clip(p_target / np.maximum(net.b_load + net.b.sum(axis=1), 1e-12), -0.99, 0.99))
    for _ in range(iters):
        diff = theta[:, None] - theta[None, :]
        p = (net.b * np.sin(diff)).sum(axis=1) + net.b_load * np.sin(theta)
        jac = -net.b * np.cos(diff)
        np.fill_diagonal(jac, (net.b * np.cos(diff)).sum(axis=1) + net.b_load * np.cos(theta))
        step = np.linalg.solve(jac, p - p_target)
        theta = theta - step
        if np.max(np.abs(step)) < 1e-14:
            return theta
    raise ValueError(f"no power-flow solution for injections {np.round(p_target, 4).tolist()} pu; "
                     "lower the load or the line reactances")
