"""Thesis ch. 4 beyond Kundur's numbers: the N = 500 π-state and travelling wave, three areas, the r1 and r2
bifurcations, the chimera and the eigenvalue signs of (4.24) — engine-side science checks."""

from __future__ import annotations

import numpy as np
import pytest

from gridswarm.agents.generator.stability import locked_states, pair_restoring
from gridswarm.agents.generator.systems import kundur
from gridswarm.coordinator.thesis.ch4 import bifurcation as bif
from gridswarm.coordinator.thesis.ch4.systems import population_run, three_area_run

pytestmark = pytest.mark.timeout(120)


def test_500_generators_form_a_pi_state() -> None:
    """Figure 4.5: per-area R > 0.9 and the two clusters π ± 0.1 apart; global R near 0."""
    run = population_run(500, area2_shift=0.0, duration=20.0)
    assert (run.final_r(10) > 0.9).all()
    assert abs(run.separation(0, 1, 10) - np.pi) < 0.1
    assert run.r_global[-10:].mean() < 0.1


def test_a_load_change_turns_the_pi_state_into_a_travelling_wave() -> None:
    """Figure 4.6: area 2's ω shifted by 0.35 rad/s: still two coherent clusters, now clearly less than π apart
    (the tie carries power: sin(π − sep) = shift / (k_inter R₁R₂) = 0.5 → sep ≈ 2.62 rad)."""
    run = population_run(500, area2_shift=0.35, duration=20.0)
    assert (run.final_r(10) > 0.9).all()
    assert abs(run.separation(0, 1, 10) - (np.pi - np.arcsin(0.5))) < 0.05


def test_three_contrarian_areas_split_into_three_clusters() -> None:
    run = three_area_run(duration=40.0)
    assert (run.final_r() > 0.99).all()
    for a, b in ((0, 1), (0, 2), (1, 2)):
        assert abs(run.separation(a, b) - 2 * np.pi / 3) < 0.15


def test_r1_exchanges_in_phase_and_pi_state_stability() -> None:
    """(4.22): for r1 < 0 (conformist tie) only the in-phase state is stable, for r1 > 0 only the π-state."""
    sweep = bif.r1_sweep(np.array([-0.5, 0.5]), duration=5.0)
    for r1, eqs in zip(sweep.values, sweep.equilibria, strict=True):
        def inter(e):
            return abs(np.angle(np.exp(1j * (e.delta[2] - e.delta[0]))))

        stable = [e for e in eqs if e.stable]
        assert len(stable) == 1
        assert inter(stable[0]) == pytest.approx(0.0 if r1 < 0 else np.pi, abs=1e-6)
        # the other state exists too, unstable: the two swap stability through r1 = 0
        assert any(not e.stable and abs(inter(e) - (np.pi if r1 < 0 else 0.0)) < 1e-6 for e in eqs)


def test_r2_sweep_breaks_area_2_and_keeps_area_1() -> None:
    """(4.23), homogeneous reading ω_1..3 = 7: locked at 7 and 8, area 2 slips as a whole past the tie budget
    (r2 ≈ 8.43), and falls apart by 11 while area 1 stays locked."""
    sweep = bif.r2_sweep(np.array([7.0, 8.0, 8.8, 11.0]), "homogeneous", duration=80.0, window=30.0)
    slip, intra = np.abs(sweep.slip), np.abs(sweep.intra_slip)
    assert (slip[:2] < bif.SLIP_TOL).all() and slip[2] > 1.0
    assert intra[2, 1] < bif.SLIP_TOL and intra[3, 1] > 0.1  # area 2 whole at 8.8, broken at 11
    assert (intra[:, 0] < bif.SLIP_TOL).all()
    assert [bool(e) for e in sweep.equilibria] == [True, True, False, False]


def test_chimera_area_2_falls_apart_while_area_1_holds() -> None:
    ch = bif.chimera(duration=400.0, dt=0.02)
    assert ch.t_inter is not None and ch.t_break is not None and ch.t_inter < ch.t_break
    assert 8.3 < ch.omega4_inter < 8.7  # the tie budget: (ω_4 − 7)/2 = 0.717
    assert 10.0 < ch.omega4_break < 11.5
    assert ch.r1_min > 0.99


def test_eigenvalue_signs_of_4_24() -> None:
    """Contrarian pair: λ < 0 (restoring) at anti-phase, > 0 at in-phase, 0 at π/2; conformist: reversed."""
    assert pair_restoring(np.pi, 1.0, -1.0) < 0 < pair_restoring(0.0, 1.0, -1.0)
    assert abs(pair_restoring(np.pi / 2, 1.0, -1.0)) < 1e-12
    assert pair_restoring(0.0, 1.0, 1.0) < 0 < pair_restoring(np.pi, 1.0, 1.0)


def test_locked_states_are_distinct() -> None:
    s = kundur(1)
    w = np.where(s.areas[:, None] == s.areas[None, :], s.k, -0.5)
    found = locked_states(np.full(4, 17.0), s.damping, s.inertia, w, s.lag, bif.initial_guesses())
    for i, a in enumerate(found):
        for b in found[i + 1 :]:
            assert np.max(np.abs(np.angle(np.exp(1j * (a.delta - b.delta))))) > 1e-6
