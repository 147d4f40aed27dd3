"""Droop-controlled inverters with secondary control, as pure vectorized functions of n rows (thesis ch. 2).

Per inverter i, with ω measured as the deviation from ω_0 (rad/s):

    θ̇_i = w_i + d_i                                        (2.1a/2.3a; d_i the disturbance of (2.27))
    τ_p ẇ_i = −w_i − m_i (P_i − P_i*) + Ω_i                (2.3b with the secondary input of (2.4a))
    DAPI   k_i Ω̇_i = −y_i − Σ_j c_ij (Ω_i − Ω_j)           (2.4b),  y_i = ω_i = w_i + d_i
    RADAPI same, with ċ_ij = −Δ_ij (c_ij − c_min) + Γ_ij (Ω_i − Ω_j)²   (2.14/2.27; c_min = c_* of 2.26)
    CAPI   Ω_i = the coordinator's broadcast (see `capi_update`); none: Ω_i held.

P_i comes from `gridswarm.agents.inverter.network` with the row's own angle and the neighbours' angles of the
previous step, extrapolated along their published frequencies (θ_j + ω_j s at s into the step: without it a drooped
frequency of 1 rad/s shifts every seen angle by ω·dt and biases the power sharing by several per cent). One step is
classical RK4 (`gridswarm.agents.integrate.rk4`) over (θ, w, Ω, c) with the disturbance, the neighbours' Ω_j and
(network output) the received y_i held.

State columns: θ, w, Ω, c_1…c_N, then two outputs kept for publishing: P (at the end of the step) and
ω_out = w + d (what the inverter measures and sends).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gridswarm.agents.integrate import rk4
from gridswarm.agents.inverter.network import injections, load_angle
from gridswarm.impair import uniform

Array = np.ndarray
THETA, W, OMEGA, C = 0, 1, 2, 3  # C: first of the N coupling-gain columns
DRAW_CHANNEL = 97  # counter-hash stream of the disturbance (impairment draws use channel indices 0, 1, …)


def columns(n_all: int) -> dict[str, int | slice]:
    """Where each quantity sits in a state row of a population of ``n_all`` inverters."""
    return {"theta": THETA, "w": W, "Omega": OMEGA, "c": slice(C, C + n_all), "P": C + n_all, "out": C + n_all + 1}


def disturbance(seed: int, index: Array, step: int, sigma: Array) -> Array:
    """d_i ~ N(0, σ_i²) for step ``step`` of inverters ``index``: a pure function of (seed, i, step), so every
    runner draws the same numbers (Box–Muller on two counter-based uniforms)."""
    if not np.any(sigma):
        return np.zeros(index.shape)
    u = uniform(seed, DRAW_CHANNEL, index[:, None], index[:, None], step, np.array([1, 2]))  # (n, 2) at once
    return sigma * np.sqrt(-2.0 * np.log1p(-u[:, 0])) * np.cos(2.0 * math.pi * u[:, 1])


@dataclass(frozen=True)
class Held:
    """What rows hold constant over one step: seen angles and frequencies (n, N), own column per row, neighbours'
    Ω (1|n, N), the heard graph links (n, N) (zero on the own column), the received output or None (local)."""

    theta_all: Array
    omega_all: Array
    own: Array
    omega_nb: Array
    heard: Array
    y: Array | None
    d: Array
    p_load: float


@dataclass(frozen=True)
class Law:
    """Parameters of n rows: ``control`` one of none | dapi | radapi | capi; arrays (n,) unless noted."""

    control: str
    m: Array
    p_star: Array
    tau: Array
    k: Array
    gamma: Array
    delta: Array
    c_min: Array
    b_rows: Array  # (n, N)
    b_load_own: Array
    b_load_all: Array  # (N,)
    adj: Array  # (n, N) communication graph, bool, zero on the own column


def power(theta: Array, held: Held, law: Law, s: float) -> Array:
    """P_i of the rows for own angles ``theta``, ``s`` seconds into the step, neighbours extrapolated."""
    seen = held.theta_all + s * held.omega_all
    seen[np.arange(len(theta)), held.own] = theta
    theta_load = load_angle(seen, law.b_load_all, held.p_load)
    return injections(theta, seen, law.b_rows, law.b_load_own, theta_load)


def derivative(s: Array, held: Held, law: Law, at: float) -> Array:
    """d/dt of the core state (n, 3 + N) = (θ, w, Ω, c), ``at`` seconds into the step."""
    theta, w, omega_sec, c = s[:, THETA], s[:, W], s[:, OMEGA], s[:, C:]
    ds = np.zeros_like(s)
    ds[:, THETA] = w + held.d
    ds[:, W] = (-w - law.m * (power(theta, held, law, at) - law.p_star) + omega_sec) / law.tau
    if law.control in ("dapi", "radapi"):
        y = w + held.d if held.y is None else held.y
        diff = omega_sec[:, None] - held.omega_nb
        ds[:, OMEGA] = (-y - (c * held.heard * diff).sum(axis=1)) / law.k
        if law.control == "radapi":
            grow = law.gamma[:, None] * diff**2 * held.heard
            ds[:, C:] = (-law.delta[:, None] * (c - law.c_min[:, None]) + grow) * law.adj
    return ds


def rk4_step(x: Array, held: Held, law: Law, dt: float) -> Array:
    """One RK4 step of every row; θ wrapped to [−π, π), P and ω_out refreshed for publishing."""
    n_all = held.theta_all.shape[1]
    cols = columns(n_all)
    core = rk4(lambda s, at: derivative(s, held, law, at), x[:, : C + n_all], dt)
    out = x.copy()
    core[:, THETA] = np.mod(core[:, THETA] + math.pi, 2.0 * math.pi) - math.pi
    out[:, : C + n_all] = core
    out[:, cols["P"]] = power(core[:, THETA], held, law, dt)
    out[:, cols["out"]] = core[:, W] + held.d
    return out


def capi_update(omega_sec: Array, y: Array, k_capi: float, dt: float) -> float:
    """Centralized averaging integral control [57]: k Ω̇ = −mean_i(y_i), one explicit Euler step from the Ω the
    inverters applied (every Ω_i is the previous broadcast, so their mean is the integrator's state)."""
    return float(np.mean(omega_sec)) - dt * float(np.mean(y)) / k_capi
