"""Bifurcation and partial stability of the CC-Kuramoto Kundur system (thesis §4.2, eqs. 4.22–4.24, Figures
4.8–4.9).

- r1 sweep (4.22): homogeneous ω (the mean of Table 4.2 Case 1), intra-area k from (4.19), every inter-area
  coupling −r1 sin(…) with r1 ∈ [−1, 1].
- r2 sweep (4.23): K from (4.19), literal κ = 1, ω_4 = r2 ∈ [5, 12] rad/s, ω_1..3 either 7 rad/s
  (``homogeneous`` reading) or Table 4.2 Case 1 (``literal`` reading).
- chimera (Figure 4.9): the r2 sweep in time — ω_4 ramps from 7 to 12 rad/s (homogeneous reading) by the
  family's own ``omega_4_rate`` reference, and area 2 falls apart while area 1 stays locked.

Equilibria come from `generator_stability.locked_states` (Newton from many starts), their stability from the
eigenvalues of the linearization. The simulation side steps all sweep points at once through the agents' step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gridswarm.agents.generator.family import area_offsets, natural_frequencies
from gridswarm.agents.generator.model import area_order, rk4_step, simulate_rows, wrap
from gridswarm.agents.generator.stability import Locked, locked_state, locked_states, pair_restoring
from gridswarm.agents.generator.systems import KUNDUR_OMEGA, System, kundur

Array = np.ndarray
SLIP_TOL = 1e-3  # rad/s: a phase difference moving slower than this is locked


@dataclass(frozen=True)
class Sweep:
    """One parameter sweep: equilibria per value and the simulated steady state per value."""

    name: str
    values: Array  # (P,)
    equilibria: list[list[Locked]]  # per value, every locked state found
    r_area: Array  # (P, 2) time-averaged per-area R over the last window
    r_global: Array  # (P,)
    inter: Array  # (P,) final inter-area difference δ_3 − δ_1, wrapped, rad
    slip: Array  # (P,) inter-area slip rate d(δ_3 − δ_1)/dt over the last window, rad/s
    intra_slip: Array  # (P, 2) slip rates of δ_2 − δ_1 (area 1) and δ_4 − δ_3 (area 2), rad/s
    wobble: Array  # (P,) peak-to-peak of δ_2 − δ_1 and δ_4 − δ_3 over the last window, rad


def initial_guesses(seed: int = 0, extra: int = 8) -> Array:
    """Starting points for the locked-state search: every corner of {0, π}³ (δ_1 = 0) and ``extra`` random ones."""
    corners = np.array([[0.0, a, b, c] for a in (0, np.pi) for b in (0, np.pi) for c in (0, np.pi)])
    rand = np.random.default_rng(seed).uniform(0, 2 * np.pi, (extra, 4))
    rand[:, 0] = 0.0
    return np.vstack([corners, rand])


def _x0(n_systems: int, seed: int = 4, spread: float = 0.5) -> Array:
    base = area_offsets(np.array([1, 1, 2, 2])) + np.random.default_rng(seed).uniform(-spread, spread, 4)
    x = np.stack([np.mod(base, 2 * np.pi), np.zeros(4)], axis=-1)
    return np.broadcast_to(x, (n_systems, 4, 2)).copy()


def _simulate(systems: list[System], weights: Array, duration: float, dt: float, window: float) -> tuple:
    """Every sweep point stepped together: rows (P, 4, 2), couplings (P, 4, 4)."""
    omega = np.stack([s.omega for s in systems])
    sys0 = systems[0]
    x0 = _x0(len(systems))
    x0[..., 1] = (omega.sum(axis=1) / sys0.damping.sum())[:, None]
    every = 10
    traj = simulate_rows(x0, weights, sys0.lag, omega, sys0.damping, sys0.inertia, dt, round(duration / dt), every)
    t = np.arange(len(traj)) * dt * every
    win = t >= t[-1] - window
    d = np.unwrap(traj[..., 0], axis=0)  # (T, P, 4)
    r_area, _ = area_order(d[win], sys0.areas)  # (W, P, 2)
    r_global = np.abs(np.exp(1j * d[win]).mean(axis=-1)).mean(axis=0)
    inter_t = d[win, :, 2] - d[win, :, 0]
    intra_t = np.stack([d[win, :, 1] - d[win, :, 0], d[win, :, 3] - d[win, :, 2]], axis=-1)  # (W, P, 2)
    slip = np.polyfit(t[win], inter_t, 1)[0]
    intra_slip = np.polyfit(t[win], intra_t.reshape(len(intra_t), -1), 1)[0].reshape(-1, 2)
    wobble = np.ptp(intra_t, axis=0).max(axis=-1)
    return r_area.mean(axis=0), r_global, wrap(inter_t[-1]), slip, intra_slip, wobble


def r1_sweep(values: Array, duration: float = 150.0, dt: float = 0.01, window: float = 20.0) -> Sweep:
    """(4.22): inter-area coupling −r1 sin(…), homogeneous ω."""
    base = kundur(1)
    omega = np.full(4, np.mean(KUNDUR_OMEGA[1]))
    same = base.areas[:, None] == base.areas[None, :]
    weights = np.stack([np.where(same, base.k, -r1) for r1 in values])
    systems = [base.with_omega(omega)] * len(values)
    eq = [locked_states(omega, base.damping, base.inertia, w, base.lag, initial_guesses()) for w in weights]
    sim = _simulate(systems, weights, duration, dt, window)
    return Sweep("r1", np.asarray(values, float), eq, *sim)


def r2_omega(r2: float, reading: str) -> Array:
    """ω̂ = [ω_1, ω_2, ω_3, r2] of (4.23) under a reading."""
    if reading == "homogeneous":
        return np.array([7.0, 7.0, 7.0, r2])
    if reading == "literal":
        return np.array([*KUNDUR_OMEGA[1][:3], r2])
    raise ValueError(f"unknown r2 reading {reading!r}; expected 'homogeneous' or 'literal'")


def r2_sweep(values: Array, reading: str, duration: float = 150.0, dt: float = 0.01, window: float = 40.0) -> Sweep:
    """(4.23): ω_4 = r2, literal K (4.19) and κ = 1; equilibria followed by continuation in r2."""
    base = kundur(1)
    same = base.areas[:, None] == base.areas[None, :]
    weight = np.where(same, base.k, -base.k)
    systems = [base.with_omega(r2_omega(r2, reading)) for r2 in values]
    eq: list[list[Locked]] = []
    guess = np.array([0.0, 0.0, np.pi, np.pi])
    for s in systems:
        found = locked_state(s.omega, s.damping, s.inertia, weight, s.lag, guess)
        eq.append([] if found is None else [found])
        if found is not None:
            guess = found.delta
    sim = _simulate(systems, np.broadcast_to(weight, (len(values), 4, 4)), duration, dt, window)
    return Sweep(f"r2_{reading}", np.asarray(values, float), eq, *sim)


@dataclass(frozen=True)
class Chimera:
    t: Array  # (T,) s
    omega4: Array  # (T,) rad/s
    r_area: Array  # (T, 2)
    delta: Array  # (T, 4) rad, unwrapped in time
    t_break: float | None  # first full phase slip of δ_4 − δ_3 after the start-up (area 2 falls apart), s
    omega4_break: float | None
    t_inter: float | None  # first full slip of δ_3 − δ_1 (area 2 loses area 1, stays whole), s
    omega4_inter: float | None
    r1_min: float  # smallest R_1 after the start-up


def chimera(duration: float = 400.0, dt: float = 0.01, start: float = 7.0, stop: float = 12.0,
            settle: float = 30.0) -> Chimera:
    """Figure 4.9: ω_4 ramps linearly from ``start`` to ``stop`` over ``duration`` (homogeneous reading)."""
    base = kundur(1)
    omega = r2_omega(start, "homogeneous")
    same = base.areas[:, None] == base.areas[None, :]
    weight = np.where(same, base.k, -base.k)
    refs = {"omega_4": start, "omega_4_rate": (stop - start) / duration, "omega_4_from": 0.0}
    index = np.arange(1, 5, dtype=float)
    x = _x0(1)[0]
    x[:, 1] = omega.sum() / base.damping.sum()
    every = 10
    ts, w4, ds = [0.0], [start], [x[:, 0].copy()]
    for k in range(1, round(duration / dt) + 1):
        t = (k - 1) * dt
        w = natural_frequencies(omega, index, refs, t)  # exactly what each agent computes from the references
        x = rk4_step(x, x[None, :, 0], x[None, :, 1], weight, base.lag, w, base.damping, base.inertia, dt)
        if k % every == 0:
            ts.append(k * dt)
            w4.append(w[3])
            ds.append(x[:, 0].copy())
    t_arr, delta = np.array(ts), np.unwrap(np.stack(ds), axis=0)
    r_area, _ = area_order(delta, base.areas)
    after = t_arr >= settle
    w4_arr = np.array(w4)

    def first_slip(diff: Array) -> tuple[float | None, float | None]:
        moved = np.abs(diff - diff[after][0]) > np.pi
        hit = np.flatnonzero(after & moved)
        return (float(t_arr[hit[0]]), float(w4_arr[hit[0]])) if len(hit) else (None, None)

    t_break, w_break = first_slip(delta[:, 3] - delta[:, 2])
    t_inter, w_inter = first_slip(delta[:, 2] - delta[:, 0])
    return Chimera(t_arr, w4_arr, r_area, delta, t_break, w_break, t_inter, w_inter, float(r_area[after, 0].min()))


def eigen_signs(k: float = 1.0) -> dict[str, dict[str, float]]:
    """(4.24): λ(Φ*) of a coupled pair at Φ* = 0, π/2, π, for contrarian (σ = −1) and conformist (σ = +1)."""
    points = {"in-phase (0)": 0.0, "incoherent (π/2)": np.pi / 2, "anti-phase (π)": np.pi}
    return {name: {p: float(pair_restoring(phi, k, sign)) for p, phi in points.items()}
            for name, sign in (("contrarian", -1.0), ("conformist", 1.0))}


def summary_r2(sweep: Sweep) -> dict[str, float | None]:
    """Where the r2 sweep synchronizes and where area 2 breaks up (simulation), and where the locked state ends."""
    v = sweep.values
    area_locked = np.abs(sweep.intra_slip) < SLIP_TOL  # (P, 2)
    locked = (np.abs(sweep.slip) < SLIP_TOL) & area_locked.all(axis=1)
    above = v >= 7.0 - 1e-9
    has_eq = np.array([bool(e) for e in sweep.equilibria])

    def first(mask: Array) -> float | None:
        return float(v[mask].min()) if mask.any() else None

    return {
        "locked_min": float(v[locked].min()) if locked.any() else None,
        "locked_max": float(v[locked].max()) if locked.any() else None,
        "inter_break": first(above & (np.abs(sweep.slip) >= SLIP_TOL) & area_locked[:, 1]),
        "area2_break": first(above & ~area_locked[:, 1]),
        "area2_never": bool((~area_locked[:, 1]).all()),
        "area1_always": bool(area_locked[:, 0].all()),
        "equilibrium_max": float(v[has_eq].max()) if has_eq.any() else None,
    }
