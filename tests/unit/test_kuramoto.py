"""The test vehicle's pure model (thesis eq. 3.2): correct, vectorized, and the same row by row as in batch."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gridswarm.agents.kuramoto import KuramotoFamily, derivative
from gridswarm.circular import order_parameter
from gridswarm.config.scenario import load_scenario
from gridswarm.coordinator.launch.engine import neighbour_inputs, simulate

pytestmark = pytest.mark.timeout(60)


def test_derivative_matches_the_equation() -> None:
    rng = np.random.default_rng(0)
    n = 5
    phi, omega = rng.uniform(0, 6, n), rng.normal(1, 0.2, n)
    a = np.ones((n, n)) - np.eye(n)
    got = derivative(phi, np.broadcast_to(phi, (n, n)), a, omega, 2.0 / n)
    want = [omega[i] + 2.0 / n * sum(np.sin(phi[j] - phi[i]) for j in range(n) if j != i) for i in range(n)]
    np.testing.assert_allclose(got, want, rtol=1e-13)


def test_the_coupling_sum_does_not_depend_on_how_many_rows_are_taken_at_once() -> None:
    """A shard host takes its rows a block at a time (no (rows × N) temporaries of 160 MB): same bits."""
    rng = np.random.default_rng(1)
    n, n_all = 37, 1_000
    phi, omega = rng.uniform(0, 6, n), rng.normal(1, 0.2, n)
    weight = rng.random((n, n_all)) > 0.3
    for u in (rng.uniform(0, 6, (1, n_all)), rng.uniform(0, 6, (n, n_all))):  # one view for all rows, or its own
        whole = omega + 0.1 * (weight * np.sin(u - phi[:, None])).sum(axis=1)
        for block in (1, 999, 3_000, 5_500, 10**8):
            assert np.array_equal(derivative(phi, u, weight, omega, 0.1, block=block), whole)


def test_one_row_equals_the_batch_bit_for_bit(kuramoto: Path) -> None:
    sc = load_scenario(kuramoto, ["kuramoto.n=33", "kuramoto.graph=ring"])
    fam = KuramotoFamily()
    pop = fam.population(sc)
    u = neighbour_inputs(fam, fam.fields(pop.x0, pop.params))
    batch = fam.step(pop.x0, u, pop.dense_listens(), {"K": 3.0}, pop.params, pop.settings, 0.0, 0.01)
    listens = pop.listens["state"]
    for i in range(pop.n):
        # an agent knows only its neighbours' values; the rest of its row is zero
        row_u = {"state": {"phase": np.where(listens[i], u["state"]["phase"][0], 0.0)[None, :]}}
        row = fam.step(pop.x0[i : i + 1], row_u, {"state": listens[i : i + 1]}, {"K": 3.0}, pop.rows([i]),
                       pop.settings, 0.0, 0.01)
        assert row[0] == batch[i]
    shard = [3, 7, 8, 20]  # a shard host steps a few rows at once: still the same bits
    rows = fam.step(pop.x0[shard], u, {"state": listens[shard]}, {"K": 3.0}, pop.rows(shard), pop.settings, 0.0, 0.01)
    assert np.array_equal(rows, batch[shard])


def test_strong_coupling_synchronizes_and_none_does_not(kuramoto: Path) -> None:
    strong = load_scenario(kuramoto, ["kuramoto.n=20", "refs.K=6.0", "run.duration=20", "timeline=[]"])
    _, traj = simulate(strong)
    assert order_parameter(traj[-1]) > 0.98
    free = load_scenario(kuramoto, ["kuramoto.n=20", "refs.K=0.0", "run.duration=20", "timeline=[]",
                                    "kuramoto.omega_std=1.0"])
    _, traj = simulate(free)
    assert order_parameter(traj[-1]) < 0.6
