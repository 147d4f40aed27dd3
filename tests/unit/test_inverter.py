"""The inverter family in process: droop sharing, frequency restoration, RADAPI's gain law, the network, the
disturbance and CAPI — each against what the thesis's equations (or the algebra behind them) predict."""

from __future__ import annotations

import numpy as np
import pytest
from support import SCENARIOS

from gridswarm.agents.inverter.family import FAMILY, CapiUtility
from gridswarm.agents.inverter.metrics import FREQUENCY_BAND, SHARING_BAND, Trace, settling_time, sharing_error
from gridswarm.agents.inverter.model import columns, disturbance
from gridswarm.agents.inverter.network import build, kron_reduce, load_angle, susceptance_laplacian
from gridswarm.config.scenario import load_scenario
from gridswarm.coordinator.launch.engine import neighbour_inputs, simulate
from gridswarm.errors import ConfigError

pytestmark = pytest.mark.timeout(90)

M = np.array([2.5, 5.0])  # the shipped droop coefficients, rad/(s·pu)


def _run(*overrides: str, scenario: str = "ch2_nominal") -> Trace:
    sc = load_scenario(SCENARIOS / f"{scenario}.toml", list(overrides))
    pop, x = simulate(sc)
    cols = columns(pop.n)
    return Trace(ids=pop.ids, t=np.arange(len(x)) * sc.run.dt, omega=x[:, :, cols["out"]], power=x[:, :, cols["P"]],
                 theta=x[:, :, 0], omega_sec=x[:, :, 2], gains=x[:, :, cols["c"]])


@pytest.fixture(scope="module")
def dapi() -> Trace:
    """DAPI through the 0.33 → 0.67 pu step at 5 s, until just before the step back at 45 s."""
    return _run("inverter.control=dapi", "run.duration=44")


def test_droop_alone_shares_power_as_m2_over_m1_and_keeps_its_deviation() -> None:
    """From a flat start (θ = ω = 0) the droop law (2.3) alone finds P_1/P_2 = m_2/m_1 and ω = −P_L / Σ 1/m_i."""
    tr = _run("inverter.control=none", "inverter.start=flat", "refs.P_load=0.67", "timeline=[]", "run.duration=10")
    assert abs(tr.power[-1, 0] / tr.power[-1, 1] / (M[1] / M[0]) - 1) < 0.01
    assert tr.omega[-1] == pytest.approx(-0.67 / np.sum(1 / M), rel=0.01)
    assert abs(tr.power[-1].sum() - 0.67) < 1e-3  # lossless lines: the inverters serve exactly the load


@pytest.mark.parametrize("control", ["dapi", "radapi", "none"])
def test_the_load_reference_alone_sets_the_equilibrium_start(control: str) -> None:
    """``refs.P_load = 0.40`` with ``[inverter] P_load`` left at 0.33 starts at the 0.40 pu equilibrium: nothing
    moves at t = 0 without the disturbance (the old start sat at 0.33 and stepped to 0.40 on the first step)."""
    tr = _run(f"inverter.control={control}", "inverter.sigma=0", "refs.P_load=0.40", "timeline=[]", "run.duration=2")
    assert tr.power[0].sum() == pytest.approx(0.40, abs=1e-9)
    assert np.max(np.abs(tr.power - tr.power[0])) < 1e-9
    assert np.max(np.abs(tr.omega - tr.omega[0])) < 1e-9
    assert np.max(np.abs(tr.omega_sec - tr.omega_sec[0])) < 1e-9
    if control == "none":  # droop alone keeps its deviation −P_L / Σ 1/m_i
        assert tr.omega[0] == pytest.approx(-0.40 / np.sum(1 / M), rel=1e-9)


def test_dapi_restores_the_frequency_and_keeps_the_sharing(dapi: Trace) -> None:
    scale = 0.34 / np.sum(1 / M)  # the droop-only deviation of the step
    settle = settling_time(dapi.t, np.max(np.abs(dapi.omega), axis=1), FREQUENCY_BAND * scale, 5.0, 44.0)
    assert settle is not None and 5.0 < settle < 35.0
    assert np.max(np.abs(dapi.omega[-1])) < FREQUENCY_BAND * scale
    assert abs(dapi.power[-1, 0] / dapi.power[-1, 1] / (M[1] / M[0]) - 1) < 0.01
    assert sharing_error(dapi, M)[-1] < SHARING_BAND
    assert np.max(np.abs(dapi.omega[300])) > 0.1  # the step did move the frequency (t = 6 s)


def test_radapi_gains_decay_as_c0_exp_minus_delta_t_once_omegas_agree() -> None:
    """(2.26): with equal k_i the Ω_i never separate, Γ(Ω_i − Ω_j)² vanishes and c_ij(t) = c_ij(0) e^{−Δt};
    with the floor, c_ij(t) = c_min + (c_ij(0) − c_min) e^{−Δt}."""
    delta = 0.2
    base = ("inverter.control=radapi", "inverter.reading=literal", f"inverter.delta={delta}", "timeline=[]",
            "run.duration=10")
    tr = _run(*base)
    expected = np.exp(-delta * tr.t)
    assert np.max(np.abs(tr.gains[:, 0, 1] / expected - 1)) < 1e-6
    assert np.max(np.abs(tr.omega_sec[:, 0] - tr.omega_sec[:, 1])) < 1e-4  # they did agree all along
    floor = _run(*base, "inverter.c=3.0", "inverter.c_min=1.0")
    assert np.max(np.abs(floor.gains[:, 1, 0] - (1.0 + 2.0 * expected))) < 1e-6


def test_radapi_gains_grow_while_omegas_disagree(dapi: Trace) -> None:
    fair = _run("inverter.control=radapi", "inverter.reading=fair", "run.duration=44")
    assert fair.gains[:, 0, 1].max() > 1.05 > 1.0 == dapi.gains[:, 0, 1].max()
    # each side integrates its own Ω against the other's held value, so c_12 and c_21 differ slightly
    assert fair.gains[:, 0, 1] == pytest.approx(fair.gains[:, 1, 0], rel=0.02)
    # the stronger coupling closes the Ω gap sooner than DAPI's constant c
    gap = lambda tr: np.abs(tr.omega_sec[:, 0] - tr.omega_sec[:, 1])  # noqa: E731
    assert gap(fair)[1000] < gap(dapi)[1000]


def test_ten_inverters_on_a_ring_restore_frequency_and_share_by_droop() -> None:
    tr = _run("inverter.n=10", "inverter.graph=ring", "inverter.control=dapi", "run.duration=44")
    m = np.resize(M, 10)
    assert np.max(np.abs(tr.omega[-1])) < FREQUENCY_BAND * 0.34 / np.sum(1 / m)
    weighted = tr.power[-1] * m
    assert np.max(weighted) / np.min(weighted) - 1 < SHARING_BAND


def test_kron_reduction_turns_a_passive_star_into_its_delta() -> None:
    """A passive hub joined to inverters 1, 2 and the load (admittances y_k) reduces to y_i y_j / Σ y."""
    x = (0.1, 0.2, 0.4)
    lines = [(1, 4, x[0]), (2, 4, x[1]), (3, 4, x[2])]
    y = 1 / np.array(x)
    net = build(2, np.ones(2), 1.0, np.ones(2), lines)
    assert net.b[0, 1] == pytest.approx(y[0] * y[1] / y.sum())
    assert net.b_load == pytest.approx(y[:2] * y[2] / y.sum())
    lap = susceptance_laplacian(4, lines)
    assert np.allclose(kron_reduce(lap, np.array([True, True, True, False])).sum(axis=1), 0.0)


def test_load_angle_balances_the_load() -> None:
    rng = np.random.default_rng(1)
    theta = rng.uniform(-0.3, 0.3, (5, 3))
    b = np.array([5.0, 3.0, 4.0])
    theta_l = load_angle(theta, b, 0.9)
    assert np.allclose((b * np.sin(theta - theta_l[:, None])).sum(axis=1), 0.9)


def test_disturbance_is_a_pure_gaussian_function_of_agent_and_step() -> None:
    idx = np.arange(4)
    draws = np.stack([disturbance(2, idx, k, np.full(4, 1e-4)) for k in range(1, 5001)])
    assert np.array_equal(draws[7], disturbance(2, idx, 8, np.full(4, 1e-4)))
    assert np.array_equal(draws[7, 2:3], disturbance(2, idx[2:3], 8, np.full(1, 1e-4)))  # one row alone: same
    assert abs(draws.mean()) < 5e-6 and draws.std() == pytest.approx(1e-4, rel=0.03)
    assert not np.array_equal(draws[7], disturbance(3, idx, 8, np.full(4, 1e-4)))


def test_every_row_alone_steps_to_the_same_bits_as_all_rows_at_once() -> None:
    """The contract behind lockstep = engine: an agent stepping its own row gets the engine's row exactly."""
    sc = load_scenario(SCENARIOS / "ch2_nominal.toml", ["inverter.control=radapi", "inverter.reading=fair",
                                                          "inverter.n=4", "inverter.Omega0=[0.5, 0.6, 0.7, 0.4]"])
    pop = FAMILY.population(sc)
    u = neighbour_inputs(FAMILY, FAMILY.fields(pop.x0, pop.params))
    refs = {"P_load": 0.67}
    together = FAMILY.step(pop.x0, u, pop.dense_listens(), refs, pop.params, pop.settings, 1.0, 0.02)
    for r in range(pop.n):
        mask = {ch: a[r : r + 1] for ch, a in pop.listens.items()}
        alone = FAMILY.step(pop.x0[r : r + 1], u, mask, refs, pop.rows([r]), pop.settings, 1.0, 0.02)
        assert np.array_equal(alone[0], together[r])
    assert not np.array_equal(together, pop.x0)


def test_capi_broadcasts_the_integral_of_the_average_frequency() -> None:
    util = CapiUtility(k=5.0, dt=0.02)
    board = {"cyber": {"Omega": np.array([0.7, 0.7]), "y": np.array([-0.2, -0.4]), "c": np.zeros((2, 2))}}
    refs = util.refs(3, 0.04, board, {"P_load": 0.67})
    assert refs == {"P_load": 0.67, "Omega": pytest.approx(0.7 + 0.02 * 0.3 / 5.0)}


@pytest.mark.parametrize("override, what", [("inverter.m=[-1.0]", "every m must be > 0"),
                                            ("inverter.Omega0=[1.0]", "Omega0 needs one value per inverter"),
                                            ("launch.batch=true", "shard batches")])
def test_bad_parameters_say_what_to_fix(override: str, what: str) -> None:
    with pytest.raises(ConfigError, match=what):
        sc = load_scenario(SCENARIOS / "ch2_nominal.toml", [override])
        FAMILY.population(sc)
