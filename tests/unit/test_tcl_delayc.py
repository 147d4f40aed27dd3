"""DelayC (§3.3.5), the TCL utility (aggregate, mean field, α, lost signal) and a slice of `reproduce ch3`."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from support import SCENARIOS

from gridswarm.agents.tcl import delayc as dc
from gridswarm.agents.tcl.family import FAMILY as TCL
from gridswarm.config.scenario import load_scenario
from gridswarm.coordinator.thesis.ch3 import reproduce as ch3_reproduce
from gridswarm.coordinator.thesis.rows import Row

pytestmark = pytest.mark.timeout(60)



@pytest.mark.parametrize("duty", [0.3, 0.43])
def test_pair_map_is_the_overlap_of_two_square_waves(duty: float) -> None:
    """Two ON intervals of length d·period overlap by max(0, d − α/2π): rms² ∝ 2d + 2·overlap, peak 2 → 1."""
    alphas = np.linspace(0.0, math.pi, 50)
    overlap = np.maximum(0.0, duty - alphas / (2 * math.pi))
    want = np.sqrt((2 * duty + 2 * overlap) / (4 * duty))
    np.testing.assert_allclose(dc.pair_map(duty, alphas, "rms"), want, atol=0.01)
    peak = dc.pair_map(duty, alphas, "peak")
    assert peak[0] == 1.0 and np.all(peak[alphas > 2 * math.pi * duty + 0.02] == 0.5)


def test_alpha_for_inverts_a_monotone_map() -> None:
    alphas = np.linspace(0.0, 1.0, 11)
    delayc = dc.DelayC(alphas, 1.0 - 0.5 * alphas, "rms")
    for target in (1.0, 0.8, 0.63, 0.5):
        assert 1.0 - 0.5 * delayc.alpha_for(target) == pytest.approx(target, abs=1e-12)
    assert delayc.alpha_for(0.2) == 1.0  # out of reach: the nearest end
    assert delayc.span == (0.5, 1.0)


def test_averaging_map_spans_synchrony_to_splay() -> None:
    sc = load_scenario(SCENARIOS / "ch3_load_following.toml")
    pop = TCL.population(sc)
    values = dc.averaging_map(pop.params, np.array([0.0, 2 * math.pi / 8]), "peak", 8)
    assert values[0] == 1.0 and values[1] == 0.5  # 8 × 45 % duty: 4 of 8 ON at most in the splay


def test_utility_aggregates_and_maps_demand_to_alpha() -> None:
    sc = load_scenario(SCENARIOS / "ch3_load_following.toml")
    pop = TCL.population(sc)
    utility = TCL.utility(sc, pop)
    board = {"state": {f: v.astype(float) for f, v in TCL.fields(pop.x0, pop.params)["state"].items()}}
    refs = utility.refs(1, 0.0, board, {"demand": 0.5})
    assert refs["P_agg"] == pytest.approx(float((board["state"]["s"] * 1.66).sum()))
    assert refs["n_up"] == board["state"]["h"].sum() and refs["f_mean"] == board["state"]["f"].mean()
    assert refs["alpha"] == utility.delayc.alpha_for(0.5) > 0.0
    lost = utility.refs(2, sc.run.dt, board, {"demand": 0.5, "alpha": 0.3, "utility": 0.0})
    assert "alpha" not in lost  # nothing for the TCLs to follow: they fall back


def test_lost_signal_falls_back_to_minimum_load() -> None:
    sc = load_scenario(SCENARIOS / "ch3_ensemble.toml")
    kuramoto = TCL.population(sc).settings
    assert kuramoto.model == "kuramoto" and kuramoto.fallback_alpha != kuramoto.alpha
    averaging = replace(kuramoto, model="averaging")
    assert TCL.alpha({"alpha": 0.1}, kuramoto) == 0.1
    assert TCL.alpha({"utility": 0.0}, kuramoto) == kuramoto.fallback_alpha
    assert TCL.alpha({"utility": 0.0}, averaging) == 2 * math.pi / 4  # averaging: the 2π/N splay
    assert TCL.alpha({}, kuramoto) == kuramoto.alpha


def test_reproduce_rows_and_figures(tmp_path: Path) -> None:
    """A slice of `gridswarm reproduce ch3 --quick`: rows are JSON-able with a kind and a runner each, have a
    number of ours, figures exist."""
    steps = {s.name: s for s in ch3_reproduce.experiments(tmp_path, True)}
    rows = [r for name in ("§3.3 DelayC and load following", "§3.6 hardware analogue", "literature")
            for r in steps[name].rows()]
    assert all(isinstance(r, Row) for r in rows)
    dicts = [r.as_dict() for r in rows]
    json.dumps(dicts)
    assert {d["runner"] for d in dicts} == {"engine", "closed-form", "cited"}
    assert {d["kind"] for d in dicts} <= {"reproduction", "check", "extra"}
    ours = {r.quantity: r.ours for r in rows if r.experiment.startswith("§3.3.5 load following")}
    assert ours["tracked peak before the step"] == pytest.approx(100.0, abs=1.0)
    assert ours["tracked peak after the step to 50 %"] == pytest.approx(50.0, abs=5.0)
    assert all(r.ours is None and r.runner == "cited" for r in rows if r.reading == "literature")
    assert (tmp_path / "fig3_12_delayc.png").stat().st_size > 10_000
    assert (tmp_path / "fig3_13_load_following.png").stat().st_size > 10_000
