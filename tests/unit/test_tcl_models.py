"""TCL models of thesis ch. 3 (pure functions and the engine): the hybrid cycle, the phase model against it,
de-synchronization, distributed averaging, and one row equal to the batch bit for bit."""

from __future__ import annotations

import math

import numpy as np
import pytest
from support import SCENARIOS

from gridswarm.agents.tcl import metrics as cm
from gridswarm.agents.tcl import models as m
from gridswarm.agents.tcl.params import PHASE, S, UnitParams
from gridswarm.circular import order_parameter
from gridswarm.config.scenario import load_scenario
from gridswarm.coordinator.launch.engine import neighbour_inputs, simulate
from gridswarm.family import family

pytestmark = pytest.mark.timeout(90)

TABLE_3_1 = {"rc": 20.0, "t_a": 32.0, "t_min": 19.75, "t_max": 20.25}  # R·C in hours, °C
HOUR = 3600.0


@pytest.mark.parametrize(("power", "duty"), [(14.0, 0.429), (12.0, 0.500)])
def test_hybrid_cycle_of_table_3_1(power: float, duty: float) -> None:
    p = TABLE_3_1
    got = m.duty_cycle(p["rc"], power * 2.0, p["t_a"], p["t_min"], p["t_max"])
    assert got == pytest.approx(duty, abs=5e-4)
    if power == 14.0:  # (3.10)
        assert m.natural_frequency(p["rc"], 28.0, p["t_a"], p["t_min"], p["t_max"]) == pytest.approx(4.31, abs=5e-3)


def test_thermal_parameters_invert_the_cycle() -> None:
    rc, pr = m.thermal_from_switching(np.array([0.452]), np.array([0.0031]), 32.0, 25.5, 28.5)
    assert m.duty_cycle(rc, pr, 32.0, 25.5, 28.5)[0] == pytest.approx(0.452, rel=1e-12)
    assert m.natural_frequency(rc, pr, 32.0, 25.5, 28.5)[0] == pytest.approx(2 * math.pi * 0.0031, rel=1e-12)


def test_hybrid_step_is_exact_whatever_the_step() -> None:
    """Switching inside a step at the crossing time: one 0.7 h step lands where 700 small ones do."""
    p = TABLE_3_1
    args = (p["rc"], 28.0, p["t_a"], p["t_min"], p["t_max"])
    big = m.thermostat_step(np.array([20.1]), np.array([1.0]), *args, 0.7)
    small = (np.array([20.1]), np.array([1.0]))
    for _ in range(700):
        small = m.thermostat_step(*small, *args, 0.001)
    assert big[1] == small[1]
    assert big[0] == pytest.approx(small[0], abs=1e-9)


def _single(model: str, power: float) -> tuple[np.ndarray, float]:
    sc = load_scenario(SCENARIOS / "ch3_single.toml",
                       [f"tcl.model={model}", f"tcl.unit.power_kw={power}", "run.dt=36", "run.duration=216000"])
    _, traj = simulate(sc)
    return traj[:, 0, S], sc.run.dt


@pytest.mark.parametrize("power", [14.0, 12.0])
def test_phase_model_matches_the_hybrid_model(power: float) -> None:
    """(3.9) against (3.1) over 60 h: duty cycle and the dominant FFT frequency of s(t) within 1 %."""
    hybrid, dt = _single("thermostat", power)
    phase, _ = _single("kuramoto", power)
    f_hybrid, f_phase = cm.dominant_frequency(hybrid, dt), cm.dominant_frequency(phase, dt)
    assert cm.cycle_duty(phase) == pytest.approx(cm.cycle_duty(hybrid), rel=0.01)
    assert f_phase == pytest.approx(f_hybrid, rel=0.01)
    want = {14.0: (0.429, 4.31), 12.0: (0.500, 3.77)}[power]  # duty, ω rad/h from (3.10)
    assert cm.cycle_duty(hybrid) == pytest.approx(want[0], abs=0.001)
    assert 2 * math.pi * HOUR * f_hybrid == pytest.approx(want[1], rel=0.005)
    assert 2 * math.pi * HOUR / cm.mean_period(hybrid, dt) == pytest.approx(want[1], rel=0.005)


def test_cycle_duty_counts_whole_cycles_only() -> None:
    """A hand-made 3-on / 4-off cycle (duty 3/7) cut at both ends: the plain mean is biased by the partial cycles,
    the whole-cycle duty is exactly 3/7; a signal without two ON switchings has no whole cycle."""
    cycle = [1, 1, 1, 0, 0, 0, 0]
    s = np.array([1, 0, 0] + cycle * 5 + [1, 1])  # starts in a cut-off cycle, ends inside an ON interval
    assert cm.duty(s) != pytest.approx(3 / 7, abs=0.01)
    assert cm.cycle_duty(s) == pytest.approx(3 / 7, abs=1e-12)
    with pytest.raises(ValueError, match="no whole cycle"):
        cm.cycle_duty(np.array([0, 0, 1, 1, 1]))


def test_ensemble_desynchronizes_from_a_synchronized_start() -> None:
    """N = 20, ±5 % ω, α = π/2: R = |mean e^{iφ}| starts at 1 and stays below 0.2 over the last 2 h of 24 h."""
    sc = load_scenario(SCENARIOS / "ch3_population.toml", ["tcl.n=20", "run.dt=18"])
    pop, traj = simulate(sc)
    r = order_parameter(traj[:, :, PHASE])
    assert r[0] > 0.99
    tail = r[-round(2 * HOUR / sc.run.dt):]
    assert tail.mean() < 0.2
    # every TCL keeps its duty cycle: the mean load does not move, only its peak
    assert cm.duty(traj[len(r) // 2:, :, S]).mean() == pytest.approx(pop.params["duty"].mean(), rel=0.03)


def test_distributed_averaging_settles_to_n_p_mean_duty() -> None:
    """§3.5.1 Case 1: N = 1000 settles to N·P·mean(duty) within 3 %, and so do its fluctuations (thesis ±2.67 %)."""
    sc = load_scenario(SCENARIOS / "ch3_averaging.toml", ["run.duration=1800"])
    pop, traj = simulate(sc)
    p_agg = cm.aggregate(traj[:, :, S], pop.params["power"] * pop.params["eta"])
    settled = p_agg[len(p_agg) // 4:]
    target = 1000 * 1.66 * pop.params["duty"].mean()
    assert settled.mean() == pytest.approx(target, rel=0.03)
    assert np.abs(settled - target).max() / target < 0.03
    assert np.ptp(traj[-1, :, 3]) < 1e-12  # frequencies agree


def test_consensus_integrators_agree_with_the_eigen_solution() -> None:
    rng = np.random.default_rng(0)
    n, w = 12, 0.06
    ring = np.roll(np.eye(n, dtype=bool), 1, axis=1) | np.roll(np.eye(n, dtype=bool), -1, axis=1)
    f0 = rng.uniform(0.0029, 0.0033, n)
    want = m.consensus_exact(f0, ring, w, 20.0)
    f, dt = f0.copy(), 0.01
    for _ in range(2000):  # held neighbours, exact own decay: first order in dt, stable at any dt
        f = m.consensus_held(f, (ring * f).sum(axis=1) / 2, w * 2, dt)
    np.testing.assert_allclose(f, want, rtol=1e-5)
    full = ~np.eye(n, dtype=bool)
    exact = m.consensus_all_to_all(f0, f0.mean(), w * n, 3.0)
    np.testing.assert_allclose(exact, m.consensus_exact(f0, full, w, 3.0), rtol=1e-12)


def test_switching_bias_keeps_the_duty_cycle() -> None:
    phase = np.linspace(0, 2 * math.pi, 100_000, endpoint=False)
    for duty in (0.2, 0.429, 0.5, 0.7):
        assert m.switching(phase, m.bias(duty)).mean() == pytest.approx(duty, abs=1e-4)


def test_unit_parameters_reject_an_infeasible_tcl() -> None:
    with pytest.raises(ValueError, match="never cools"):
        UnitParams(power_kw=5.0)


@pytest.mark.parametrize(("scenario", "model", "graph"), [
    ("ch3_ensemble", "kuramoto", ""), ("ch3_ensemble", "averaging", ""), ("ch3_ensemble", "thermostat", ""),
    ("ch3_net", "kuramoto", "random_regular"), ("ch3_net", "averaging", "lattice"),
])
def test_one_row_equals_the_batch_bit_for_bit(scenario: str, model: str, graph: str) -> None:
    name = "tcl_net" if graph else "tcl"
    heterogeneous = [f"{name}.graph={graph}"] if graph else [f"{name}.unit.freq_spread=0.05"]
    sc = load_scenario(SCENARIOS / f"{scenario}.toml", [f"{name}.n=24", f"{name}.model={model}", *heterogeneous])
    fam = family(sc.run.family)
    pop = fam.population(sc)
    published = fam.fields(pop.x0, pop.params)
    refs = {"n_up": float(published["state"]["h"].sum()), "f_mean": float(published["state"]["f"].mean())}
    u = neighbour_inputs(fam, published)
    batch = fam.step(pop.x0, u, pop.dense_listens(), refs, pop.params, pop.settings, 36.0, 18.0)
    assert not np.array_equal(batch, pop.x0)
    for shard in ([5], [0, 7, 8, 20]):
        listens = {ch: a[shard] for ch, a in pop.listens.items()}
        # an agent knows only its neighbours' values; the rest of its row is zero
        heard = listens["state"].any(axis=0)
        mine = {ch: {f: np.where(heard, v, 0.0) for f, v in fields.items()} for ch, fields in u.items()}
        rows = fam.step(pop.x0[shard], mine, listens, refs, pop.rows(shard), pop.settings, 36.0, 18.0)
        assert np.array_equal(rows, batch[shard])
