"""Pure, vectorized models of thermostatically controlled loads (thesis ch. 3).

Every function works on arrays of n TCLs and any consistent time unit: the family converts Table 3.1's hours
to the runtime's seconds once, at parameter load, so ``rc`` (h or s), ``omega`` (rad per unit), ``dt`` agree.

* hybrid thermostat (3.1): ``Ṫ = −(T − T_a + s·PR)/(RC)``, s → 1 above T_max, → 0 below T_min; integrated exactly,
  switching inside a step at the exact crossing time;
* natural frequency (3.10) and duty cycle of that hybrid cycle, and the inverse (R·C, P·R from duty and frequency);
* phase model (3.8)/(3.9): ``s = H(sin φ − s_0)``, ``s_0 = sin((π − T_ON)/2)``, ``T_ON = 2π·duty``;
* Boolean Kuramoto coupling (3.6): ``K Σ_{j≠i} |H(sin φ_j) − H(sin(φ_i + α_ij))|`` as a count of discordant
  neighbours, so all-to-all coupling needs only the number of neighbours with ``H(sin φ_j) = 1`` (mean field);
* frequency consensus (3.14), integrated exactly (all-to-all) or exponentially with held inputs (a graph);
* the distributed-averaging phase (3.15), literal ``2π f_i t + α_i`` or integrated ``∫ 2π f_i dt + α_i``.
"""

from __future__ import annotations

import math

import numpy as np

Array = np.ndarray
TWO_PI = 2.0 * math.pi


# -- the hybrid thermostat (3.1) and its cycle (3.10) -----------------------------------------------------------
def heaviside(x: Array) -> Array:
    """Θ(x) of (3.4): 1.0 for x ≥ 0, else 0.0."""
    return (x >= 0.0).astype(float)


def on_off_times(rc: Array, pr: Array, t_a: Array, t_min: Array, t_max: Array) -> tuple[Array, Array]:
    """Length of the ON (T_max → T_min, towards T_a − PR) and OFF (T_min → T_max, towards T_a) branches of (3.1)."""
    t_on = rc * np.log((t_max - t_a + pr) / (t_min - t_a + pr))
    t_off = rc * np.log((t_a - t_min) / (t_a - t_max))
    return t_on, t_off


def natural_frequency(rc: Array, pr: Array, t_a: Array, t_min: Array, t_max: Array) -> Array:
    """ω of (3.10), rad per time unit: 2π over the full hybrid cycle."""
    t_on, t_off = on_off_times(rc, pr, t_a, t_min, t_max)
    return TWO_PI / (t_on + t_off)


def duty_cycle(rc: Array, pr: Array, t_a: Array, t_min: Array, t_max: Array) -> Array:
    """Fraction of the hybrid cycle spent ON."""
    t_on, t_off = on_off_times(rc, pr, t_a, t_min, t_max)
    return t_on / (t_on + t_off)


def thermal_from_switching(duty: Array, freq: Array, t_a: Array, t_min: Array, t_max: Array) -> tuple[Array, Array]:
    """(R·C, P·R) whose hybrid cycle (3.1) has this duty cycle and frequency (cycles per time unit).

    Inverts `on_off_times`: the OFF branch fixes R·C, the ON branch then fixes P·R in closed form.
    """
    t_on, t_off = duty / freq, (1.0 - duty) / freq
    rc = t_off / np.log((t_a - t_min) / (t_a - t_max))
    q = np.exp(t_on / rc)
    pr = ((t_max - t_a) - q * (t_min - t_a)) / (q - 1.0)
    return rc, pr


def temperature_step(temp: Array, s: Array, rc: Array, pr: Array, t_a: Array, dt: float) -> Array:
    """Exact solution of the first line of (3.1) over dt with the switching state s held."""
    target = t_a - s * pr
    return target + (temp - target) * np.exp(-dt / rc)


def thermostat_step(
    temp: Array, s: Array, rc: Array, pr: Array, t_a: Array, t_min: Array, t_max: Array, dt: float,
    max_switches: int = 8,
) -> tuple[Array, Array]:
    """(T, s) after dt of the hybrid model (3.1), exact: each switch happens at its crossing time inside the step.

    A TCL outside its band first takes the switching state that brings it back (the thesis's rule).
    """
    temp = np.asarray(temp, dtype=float).copy()
    s = np.where(temp > t_max, 1.0, np.where(temp < t_min, 0.0, s))
    left = np.full(temp.shape, float(dt))
    for _ in range(max_switches):
        active = left > 0.0
        if not active.any():
            break
        on = s > 0.5
        target = t_a - s * pr
        bound = np.where(on, t_min, t_max)
        # time to reach the bound; ON cools towards T_a − PR < T_min, OFF warms towards T_a > T_max
        with np.errstate(divide="ignore", invalid="ignore"):
            tau = rc * np.log((temp - target) / (bound - target))
        tau = np.where(np.isfinite(tau) & (tau >= 0.0), tau, 0.0)
        switch = active & (tau < left)
        run = np.where(switch, tau, left)
        decayed = target + (temp - target) * np.exp(-run / rc)
        temp = np.where(active, np.where(switch, bound, decayed), temp)
        s = np.where(switch, 1.0 - s, s)
        left = np.where(switch, left - tau, 0.0)
    return temp, s


def thermostat_phase(
    temp: Array, s: Array, rc: Array, pr: Array, t_a: Array, t_min: Array, t_max: Array, duty: Array,
) -> Array:
    """Where a hybrid TCL is in its cycle, as the phase φ of the phase model (3.9) that has the same switching.

    ON spans φ ∈ [a, π − a] with a = arcsin(s_0) = (π − T_ON)/2, OFF the rest; elapsed branch time maps linearly.
    """
    t_on, t_off = on_off_times(rc, pr, t_a, t_min, t_max)
    a = 0.5 * (math.pi - TWO_PI * duty)
    inside = np.clip(temp, t_min, t_max)
    with np.errstate(divide="ignore", invalid="ignore"):
        on_elapsed = rc * np.log((t_max - t_a + pr) / (inside - t_a + pr))
        off_elapsed = rc * np.log((t_a - t_min) / (t_a - inside))
    phi = np.where(
        s > 0.5,
        a + TWO_PI * duty * on_elapsed / t_on,
        math.pi - a + TWO_PI * (1.0 - duty) * off_elapsed / t_off,
    )
    return np.mod(phi, TWO_PI)


def thermostat_state_at_phase(
    phi: Array, rc: Array, pr: Array, t_a: Array, t_min: Array, t_max: Array, duty: Array,
) -> tuple[Array, Array]:
    """(T, s) of a hybrid TCL at cycle phase φ — the inverse of `thermostat_phase`, for consistent initial states."""
    t_on, t_off = on_off_times(rc, pr, t_a, t_min, t_max)
    a = 0.5 * (math.pi - TWO_PI * duty)
    phi = np.mod(phi, TWO_PI)
    on = (phi >= a) & (phi <= math.pi - a)
    on_elapsed = (phi - a) / (TWO_PI * duty) * t_on
    off_elapsed = np.mod(phi - (math.pi - a), TWO_PI) / (TWO_PI * (1.0 - duty)) * t_off
    cold = t_a - pr
    temp = np.where(
        on,
        cold + (t_max - cold) * np.exp(-on_elapsed / rc),
        t_a + (t_min - t_a) * np.exp(-off_elapsed / rc),
    )
    return temp, on.astype(float)


# -- the phase model (3.8)/(3.9) and the Boolean Kuramoto coupling (3.6) ----------------------------------------
def bias(duty: Array) -> Array:
    """s_0 = sin((π − T_ON)/2) of (3.8), T_ON = 2π·duty the phase-ON angle."""
    return np.sin(0.5 * (math.pi - TWO_PI * np.asarray(duty, dtype=float)))


def switching(phase: Array, s0: Array) -> Array:
    """s = H(sin φ − s_0) of (3.8): ON for a phase arc of length T_ON."""
    return heaviside(np.sin(phase) - s0)


def discordant_count(h_lagged: Array, up_others: Array, n_others: Array) -> Array:
    """Σ_{j≠i} |H(sin φ_j) − H(sin(φ_i + α))| of (3.6) from counts: neighbours that disagree with i's lagged bit.

    ``up_others`` = how many of i's neighbours have H(sin φ_j) = 1, ``n_others`` = how many neighbours i has.
    """
    return np.where(h_lagged > 0.5, n_others - up_others, up_others)


def kuramoto_step(phi: Array, omega: Array, k: Array, count: Array, dt: float) -> tuple[Array, Array]:
    """One step of (3.6) with the neighbour count held (it is piecewise constant): (phase in [0, 2π), rate φ̇)."""
    rate = omega + k * count
    return np.mod(phi + dt * rate, TWO_PI), rate


# -- distributed averaging (3.14)/(3.15) ------------------------------------------------------------------------
def consensus_all_to_all(f: Array, f_mean: float, rate: Array, dt: float) -> Array:
    """Exact all-to-all (3.14): ḟ_i = W Σ_{j≠i}(f_j − f_i) = W·N (f̄ − f_i) with f̄ conserved; ``rate`` = W·N."""
    return f_mean + (f - f_mean) * np.exp(-rate * dt)


def consensus_held(f: Array, neighbour_mean: Array, rate: Array, dt: float) -> Array:
    """(3.14) on a graph with the neighbours' values held over the step (a sampled controller), solved exactly:
    f_i → m_i + (f_i − m_i) e^{−W d_i dt}, m_i the neighbours' mean, ``rate`` = W·d_i. Unconditionally stable
    (a convex combination), so the stiff all-to-all case (rate W·N) needs no small step."""
    return neighbour_mean + (f - neighbour_mean) * np.exp(-rate * dt)


def consensus_exact(f0: Array, adjacency: Array, w: float, t: float) -> Array:
    """Reference solution of (3.14) on any undirected graph: f(t) = V e^{−W Λ t} Vᵀ f(0), L = V Λ Vᵀ."""
    lap = np.diag(adjacency.sum(axis=1)) - adjacency
    lam, vec = np.linalg.eigh(lap.astype(float))
    return vec @ (np.exp(-w * lam * t) * (vec.T @ f0))


def averaging_phase(f: Array, t: float, alpha: Array) -> Array:
    """Literal (3.15): the switching phase 2π f_i t + α_i, wrapped to [0, 2π)."""
    return np.mod(TWO_PI * f * t + alpha, TWO_PI)


# -- ensemble measures --------------------------------------------------------------------------------------------
def aggregate_power(s: Array, power: Array, eta: Array | float = 1.0) -> Array:
    """P_agg = Σ_i P_i η_i s_i over the last axis (§3.3.2)."""
    return (s * power * eta).sum(axis=-1)


