"""The generator family's pure model (thesis 4.12, 4.16–4.18): the equation, row = batch = engine bit for bit,
the events, and the Kundur numbers of §4.1.3 under both readings."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from support import SCENARIOS

from gridswarm.agents.generator.family import FAMILY, GeneratorParams, natural_frequencies
from gridswarm.agents.generator.model import (
    acceleration,
    mean_field_step,
    rk4_step,
    signed_coupling,
    simulate_rows,
)
from gridswarm.agents.generator.stability import jacobian, lock_budget
from gridswarm.agents.generator.systems import kundur
from gridswarm.config.scenario import load_scenario
from gridswarm.coordinator.launch.engine import neighbour_inputs, simulate
from gridswarm.coordinator.thesis.ch4.kundur import kundur_run

pytestmark = pytest.mark.timeout(90)


def test_acceleration_is_eq_4_18() -> None:
    rng = np.random.default_rng(1)
    s = kundur(2)
    d, v = rng.uniform(0, 6, 4), rng.normal(0, 1, 4)
    lag = rng.normal(0, 0.1, (4, 4))
    w = signed_coupling(s.k, s.areas, 2.0)
    got = acceleration(d, v, d[None, :], w, lag, s.omega, s.damping, s.inertia)
    sign = [[1 if s.areas[i] == s.areas[j] else -2 for j in range(4)] for i in range(4)]
    want = [(s.omega[i] - s.damping[i] * v[i]
             + sum(sign[i][j] * s.k[i, j] * np.sin(d[j] - d[i] - lag[i, j]) for j in range(4) if j != i))
            / s.inertia[i] for i in range(4)]
    np.testing.assert_allclose(got, want, rtol=1e-13)


def test_rk4_is_fourth_order_for_a_common_rotation() -> None:
    """First-order hold: neighbours extrapolated by their rates, so a rigid rotation is integrated exactly
    (a zero-order hold would lag by δ̇·dt/2 ≈ 0.7 rad per step at the thesis's 140 rad/s)."""
    s = kundur(1)
    x = np.stack([np.zeros(4), np.full(4, 140.0)], axis=1)
    nxt = rk4_step(x, x[None, :, 0], x[None, :, 1], s.k, s.lag, s.damping * 140.0, s.damping, s.inertia, 0.01)
    np.testing.assert_allclose(nxt[:, 0], np.full(4, 1.4), atol=1e-12)
    np.testing.assert_allclose(nxt[:, 1], 140.0, atol=1e-12)


def test_one_row_equals_the_batch_bit_for_bit() -> None:
    sc = load_scenario(SCENARIOS / "ch4_kundur.toml", ["generator.case=2"])
    pop = FAMILY.population(sc)
    u = neighbour_inputs(FAMILY, FAMILY.fields(pop.x0, pop.params))
    refs = {"tie": 0.5, "omega_4": 18.5, "contrarian_gain": 2.0}
    batch = FAMILY.step(pop.x0, u, pop.dense_listens(), refs, pop.params, pop.settings, 1.0, 0.01)
    listens = pop.listens["phys"]
    for i in range(pop.n):
        row_u = {"phys": {f: np.where(listens[i], u["phys"][f][0], 0.0)[None, :] for f in ("delta", "omega")}}
        row = FAMILY.step(pop.x0[i : i + 1], row_u, {"phys": listens[i : i + 1]}, refs, pop.rows([i]), pop.settings,
                          1.0, 0.01)
        assert np.array_equal(row[0], batch[i])
    shard = [1, 3]
    rows = FAMILY.step(pop.x0[shard], u, {"phys": listens[shard]}, refs, pop.rows(shard), pop.settings, 1.0, 0.01)
    assert np.array_equal(rows, batch[shard])


def test_engine_equals_the_sweep_runner_bit_for_bit() -> None:
    """Three runners, one model: the engine (family.step) and `simulate_rows` (used for the sweeps) agree."""
    sc = load_scenario(SCENARIOS / "ch4_kundur.toml", ["run.duration=1.0"])
    pop, traj = simulate(sc)
    s = kundur(1)
    ours = simulate_rows(pop.x0, signed_coupling(s.k, s.areas, 1.0), s.lag, s.omega, s.damping, s.inertia, 0.01, 100)
    assert np.array_equal(traj, ours)


def test_mean_field_step_equals_the_dense_step() -> None:
    n = 40
    rng = np.random.default_rng(3)
    areas = np.repeat([0, 1], n // 2)
    c = np.array([[4.0, -0.7], [-0.7, 4.0]]) / n
    w = c[areas][:, areas]
    np.fill_diagonal(w, 0.0)
    x = np.stack([rng.uniform(0, 6, n), rng.normal(140, 1, n)], axis=1)
    omega, damp, inert = rng.normal(17.6, 0.1, n), np.full(n, 0.125), np.full(n, 0.4)
    dense = rk4_step(x, x[None, :, 0], x[None, :, 1], w, np.zeros((n, n)), omega, damp, inert, 0.02)
    mf = mean_field_step(x, areas, c, omega, damp, inert, 0.02)
    np.testing.assert_allclose(mf, dense, rtol=0, atol=1e-11)


def test_events_trip_the_tie_and_ramp_omega() -> None:
    s = kundur(1)
    sc = load_scenario(SCENARIOS / "ch4_kundur.toml")
    pop = FAMILY.population(sc)
    u = neighbour_inputs(FAMILY, FAMILY.fields(pop.x0, pop.params))
    # tripped tie = two separate areas: the result equals a step with every inter-area weight removed
    tripped = FAMILY.step(pop.x0, u, pop.dense_listens(), {"tie": 0.0}, pop.params, pop.settings, 0.0, 0.01)
    w = np.where(s.areas[:, None] == s.areas[None, :], s.k, 0.0)
    alone = rk4_step(pop.x0, pop.x0[None, :, 0], pop.x0[None, :, 1], w, s.lag, s.omega, s.damping, s.inertia, 0.01)
    np.testing.assert_allclose(tripped, alone, atol=1e-15)
    refs = {"omega_4": 7.0, "omega_4_rate": 0.5, "omega_4_from": 10.0}
    assert natural_frequencies(s.omega, np.arange(1.0, 5.0), refs, 5.0)[3] == 7.0
    np.testing.assert_allclose(natural_frequencies(s.omega, np.arange(1.0, 5.0), refs, 14.0), [*s.omega[:3], 9.0])


def test_bad_parameters_say_what_to_fix() -> None:
    with pytest.raises(ValueError, match="needs k, omega and areas"):
        GeneratorParams(system="custom")
    with pytest.raises(ValueError, match="no locked state"):
        sc = load_scenario(SCENARIOS / "ch4_kundur.toml", ["generator.case=2", "generator.start=locked"])
        FAMILY.population(sc)


@pytest.mark.parametrize(("case", "gain", "inter", "intra"), [(1, 1.0, -3.09, 0.06), (1, 2.0, -3.12, 0.06),
                                                              (2, 2.0, -2.60, 0.05)])
def test_kundur_locks_at_the_numbers(case: int, gain: float, inter: float, intra: float) -> None:
    """Literal Case 1 ≈ −3.09 / 0.06 (thesis −3.12); κ = 2 gives the thesis's −3.12 / 0.06 and −2.60 / 0.05."""
    r = kundur_run(case, gain, duration=40.0)
    assert r.locked and r.equilibrium is not None and r.equilibrium.stable
    assert abs(r.inter - inter) < 0.01 and abs(r.intra - intra) < 0.01
    assert abs(r.inter - r.equilibrium.delta[2]) < 2e-3  # the run ends where the solver says


def test_literal_case_2_has_no_locked_state() -> None:
    """|Σ_area1(ω_i − ω̄)| = 0.907 > Σ inter-area k = 0.860: no solver start finds a lock and area 2 drifts."""
    r = kundur_run(2, 1.0, duration=40.0)
    assert r.demand == pytest.approx(0.9073, abs=1e-4) and r.capacity == pytest.approx(0.8603, abs=1e-4)
    assert r.demand > r.capacity and r.equilibrium is None
    assert not r.locked and abs(r.slip) > 1.0


def test_contrarian_inter_area_mode_is_anti_phase() -> None:
    s = kundur(1)
    w = signed_coupling(s.k, s.areas, 1.0)
    demand, capacity = lock_budget(s.omega, s.damping, w, s.areas, 1)
    assert demand < capacity
    ev, vec = np.linalg.eig(jacobian(np.array([0.0, 0.06, -3.09, -3.03]), w, s.lag, s.damping, s.inertia))
    slow = np.argmin(np.where(ev.imag > 1e-9, ev.imag, np.inf))  # lowest oscillatory mode: inter-area
    shape = vec[:4, slow] / vec[0, slow]
    assert shape[1].real > 0.9 and shape[2].real < -0.9 and shape[3].real < -0.9


@pytest.mark.parametrize("path", sorted(SCENARIOS.glob("ch4_*.toml")), ids=lambda p: p.stem)
def test_shipped_scenarios_build(path: Path) -> None:
    sc = load_scenario(path)
    pop = FAMILY.population(sc)
    assert pop.x0.shape == (pop.n, 2) and np.isfinite(pop.x0).all()
