"""Validation of the network-case importer against ANDES (issue: GENCLS time domain and ``ss.EIG``).

ANDES simulates the shipped Kundur case (classical machines, constant-impedance loads, the line trip the case
ships at t = 2 s) with its trapezoidal DAE solver; we simulate the conformist CC-Kuramoto model the importer
builds from the same case — before the trip from the full network, after it from the network without the line —
and compare rotor-angle differences δ_i − δ_1. The model is integrated two ways: to round-off (DOP853, tol
1e-12, the model itself) and by the agents' own scheme (`generator_model.rk4_step`, first-order hold, at the
ANDES step). Modes: eigenvalues of `generator_stability.jacobian` at the power-flow angles vs ANDES's EIG.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

from gridswarm.agents.generator.model import acceleration, simulate_rows
from gridswarm.agents.generator.network import NetworkCase, load_andes, network_case, shipped_case, shipped_trips
from gridswarm.agents.generator.stability import jacobian, locked_state, oscillatory_modes
from gridswarm.agents.generator.systems import System

Array = np.ndarray
DEG = 180.0 / np.pi
EVENT_EPS = 1e-4  # s: ANDES steps to t_event − ε, t_event, t_event + ε (System.store_switch_times)


@dataclass(frozen=True)
class AndesRun:
    t: Array  # (T,) s
    delta: Array  # (T, n) rad, GENCLS rotor angles
    modes_hz: Array  # oscillatory mode frequencies from ss.EIG, rising
    eigenvalues: Array
    before: NetworkCase  # importer output, full network
    after: NetworkCase  # importer output, tripped line out
    t_trip: float
    line: str
    seconds: dict[str, float]  # wall time of load / eig / tds


def run_andes(pycode_path: Path | None, tf: float, tstep: float = 2e-3, tol: float = 1e-9) -> AndesRun:
    """ANDES: load + power flow, EIG at the operating point, then TDS to ``tf`` (the shipped trip included)."""
    raw, dyr = shipped_case("kundur")
    t0 = time.perf_counter()
    ss = load_andes(raw, dyr, pycode_path)
    trips = shipped_trips(ss)
    if len(trips) != 1:
        raise ValueError(f"expected the one shipped line trip of the Kundur case, found {trips}")
    t_trip, line = trips[0]
    before, after = network_case(ss), network_case(ss, out_of_service=(line,))
    t1 = time.perf_counter()
    ss.TDS.config.tol = tol
    ss.EIG.run()
    eig = np.asarray(ss.EIG.mu, complex)
    t2 = time.perf_counter()
    for name, value in {"tf": tf, "tstep": tstep, "tol": tol, "no_tqdm": 1, "criteria": 0}.items():
        setattr(ss.TDS.config, name, value)
    ss.TDS.run()
    t3 = time.perf_counter()
    t = np.asarray(ss.dae.ts.t, float)
    delta = np.asarray(ss.dae.ts.x, float)[:, ss.GENCLS.delta.a]
    freqs, _ = oscillatory_modes(eig, tol=1e-6)
    return AndesRun(t, delta, freqs, eig, before, after, t_trip, line,
                    {"load": t1 - t0, "eig": t2 - t1, "tds": t3 - t2})


def _derivative(system: System):
    weight = system.k  # conformist everywhere: the physical network has no contrarian lines

    def f(_t: float, z: Array) -> Array:
        n = system.n
        d, v = z[:n], z[n:]
        a = acceleration(d, v, d[None, :], weight, system.lag, system.omega, system.damping, system.inertia)
        return np.concatenate([v, a])

    return f


def model_exact(before: System, after: System, x0: Array, t_trip: float, t_eval: Array) -> Array:
    """δ(t) (T, n) of the model to round-off: DOP853 on each side of the trip."""
    n = before.n
    out = np.empty((len(t_eval), n))
    pre = t_eval <= t_trip
    s1 = solve_ivp(_derivative(before), (0.0, t_trip), x0, method="DOP853", rtol=1e-12, atol=1e-12,
                   dense_output=True)
    out[pre] = s1.sol(t_eval[pre])[:n].T
    s2 = solve_ivp(_derivative(after), (t_trip, float(t_eval[-1])), s1.y[:, -1], method="DOP853", rtol=1e-12,
                   atol=1e-12, dense_output=True)
    out[~pre] = s2.sol(t_eval[~pre])[:n].T
    return out


def model_agents(before: System, after: System, x0: Array, t_trip: float, dt: float, tf: float) -> tuple[Array, Array]:
    """(t, δ) of the agents' scheme, conformist weights, network switched at the trip; the trip must fall on
    the step grid."""
    k_trip = round(t_trip / dt)
    if abs(k_trip * dt - t_trip) > 1e-9:
        raise ValueError(f"the trip at {t_trip} s is not on the {dt} s step grid")
    x = x0.reshape(2, -1).T
    a = simulate_rows(x, before.k, before.lag, before.omega, before.damping, before.inertia, dt, k_trip)
    b = simulate_rows(a[-1], after.k, after.lag, after.omega, after.damping, after.inertia, dt,
                      round((tf - t_trip) / dt))
    traj = np.concatenate([a, b[1:]])[:, :, 0]
    return np.arange(len(traj)) * dt, np.unwrap(traj, axis=0)


def angle_error_deg(t: Array, ref: Array, ours: Array, t_trip: float) -> tuple[float, float]:
    """Largest |(δ_i − δ_1)_ref − (δ_i − δ_1)_ours|, degrees, before and after the trip."""
    err = np.abs((ref - ref[:, :1]) - (ours - ours[:, :1])) * DEG
    return float(err[t < t_trip].max()), float(err[t >= t_trip].max())


def lossless_modes(case: NetworkCase) -> Array:
    """Mode frequencies (Hz) of the thesis's lossless form, linearized about its own locked state."""
    s = case.system(lossless=True)
    state = locked_state(s.omega, s.damping, s.inertia, s.k, s.lag, case.delta0)
    if state is None:
        raise ValueError("the lossless form of the case has no locked state")
    return oscillatory_modes(state.eigenvalues, tol=1e-6)[0]  # undamped: the rotation is a double zero


def validate(pycode_path: Path | None, tf: float, tstep: float = 2e-3) -> dict[str, object]:
    """Every number of the ANDES validation table (ANDES at ``tstep``, tol 1e-9; the agents' step at 2 ms)."""
    run = run_andes(pycode_path, tf, tstep)
    lossy_b, lossy_a = run.before.system(), run.after.system()
    x0 = np.concatenate([run.before.delta0, np.zeros(lossy_b.n)])
    exact = model_exact(lossy_b, lossy_a, x0, run.t_trip, run.t)
    # ANDES switches at t_event and then takes one trapezoidal step to t_event + ε whose old end still holds the
    # pre-trip network: the rule averages both, i.e. the trip acts at t_event + ε/2. The same model tripped there:
    shifted = model_exact(lossy_b, lossy_a, x0, run.t_trip + EVENT_EPS / 2, run.t)
    t_ag, d_ag = model_agents(lossy_b, lossy_a, x0, run.t_trip, 2e-3, float(run.t[-1]))
    agents_on_andes_t = np.stack([np.interp(run.t, t_ag, d_ag[:, i]) for i in range(lossy_b.n)], axis=1)
    lossless = model_exact(run.before.system(True), run.after.system(True), x0, run.t_trip, run.t)
    ev = np.linalg.eigvals(jacobian(run.before.delta0, lossy_b.k, lossy_b.lag, lossy_b.damping, lossy_b.inertia))
    ours_hz = oscillatory_modes(ev, tol=1e-6)[0]
    k = lossy_b.k
    same = lossy_b.areas[:, None] == lossy_b.areas[None, :]
    off = ~np.eye(lossy_b.n, dtype=bool)
    return {
        "run": run,
        "t": run.t,
        "andes_delta": run.delta,
        "exact_delta": exact,
        "lossless_delta": lossless,
        "error_exact_deg": angle_error_deg(run.t, run.delta, exact, run.t_trip),
        "error_agents_deg": angle_error_deg(run.t, run.delta, agents_on_andes_t, run.t_trip),
        "error_event_deg": angle_error_deg(run.t, run.delta, shifted, run.t_trip),
        "error_lossless_deg": angle_error_deg(run.t, run.delta, lossless, run.t_trip),
        "andes_hz": run.modes_hz,
        "ours_hz": ours_hz,
        "lossless_hz": lossless_modes(run.before),
        "k_ratio": float(k[same & off].mean() / k[~same].mean()),
        "k": k,
    }
