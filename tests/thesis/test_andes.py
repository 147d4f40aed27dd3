"""The network-case importer against ANDES (PyPI ``andes``): GENCLS rotor-angle differences before and after the
shipped line trip at t = 2 s within 0.01°, electromechanical modes to 1e-5 relative, and nothing in $HOME.

ANDES generates its numerical code on first use (seconds); it goes to `generator_network.pycode_dir()`, a
per-version folder under the system's temporary directory, once per machine. $HOME points at a temporary folder
for the whole module, and the test checks that ANDES wrote nothing there.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from gridswarm.agents.generator.network import bus_admittance, load_andes, network_case, shipped_case
from gridswarm.coordinator.thesis.ch4.andes import validate

pytestmark = pytest.mark.timeout(300)  # the first ANDES load generates code: slow on a busy machine
TF = 4.0  # s: the trip at 2 s and two seconds of the swing after it, at ANDES's tstep = 2 ms (2 000 steps)


@pytest.fixture(scope="module")
def home(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    path = tmp_path_factory.mktemp("home")
    old = os.environ.get("HOME")
    os.environ["HOME"] = str(path)
    try:
        yield path
    finally:
        if old is None:
            del os.environ["HOME"]
        else:
            os.environ["HOME"] = old


@pytest.fixture(scope="module")
def result(home: Path) -> dict:
    return validate(None, tf=TF)


def test_angles_match_andes_before_and_after_the_trip(result: dict) -> None:
    before, after = result["error_exact_deg"]
    assert result["run"].t_trip == 2.0 and result["t"][-1] == pytest.approx(TF)
    assert before < 0.01 and after < 0.01
    # most of what is left is where ANDES's trapezoid puts the switch: tripped 50 µs later, ours is much closer
    assert result["error_event_deg"][1] < 0.5 * after
    # the swing is real: the trip moves the angle differences by degrees, so the agreement is not trivial
    rel = result["andes_delta"] - result["andes_delta"][:, :1]
    assert np.degrees(np.ptp(rel[result["t"] > 2.0], axis=0)).max() > 1.0


def test_the_agents_step_matches_andes_too(result: dict) -> None:
    assert max(result["error_agents_deg"]) < 0.01


def test_modes_match_ss_eig(result: dict) -> None:
    andes_hz, ours = result["andes_hz"], result["ours_hz"]
    assert len(andes_hz) == len(ours) == 3
    np.testing.assert_allclose(ours, andes_hz, rtol=1e-5)
    assert andes_hz[0] == pytest.approx(0.4618, abs=1e-4)  # inter-area; local modes 0.8740 / 0.9035
    np.testing.assert_allclose(andes_hz[1:], [0.8740, 0.9035], atol=1e-4)


def test_the_lossless_form_costs_accuracy(result: dict) -> None:
    assert result["lossless_hz"][0] > 1.1 * result["andes_hz"][0]
    assert max(result["error_lossless_deg"]) > 5.0


def test_coupling_has_the_thesis_block_structure(result: dict) -> None:
    k = result["k"]
    assert (k[0, 1] > 2 * k[:2, 2:].max()) and (k[2, 3] > 2 * k[:2, 2:].max())
    assert 4.0 < result["k_ratio"] < 6.0


def test_importer_network_is_andes_network_and_in_balance(home: Path) -> None:
    raw, dyr = shipped_case("kundur")
    ss = load_andes(raw, dyr)
    # our Y_bus carries ANDES's solved power flow: V conj(Y V) = generation − load at every bus
    v = ss.Bus.v.v * np.exp(1j * ss.Bus.a.v)
    pos = {b: i for i, b in enumerate(ss.Bus.idx.v)}
    injected = np.zeros(len(v), complex)
    for model, sign in ((ss.PV, 1), (ss.Slack, 1), (ss.PQ, -1)):
        p, q = (model.p0.v, model.q0.v) if model is ss.PQ else (model.p.v, model.q.v)
        np.add.at(injected, [pos[b] for b in model.bus.v], sign * (p + 1j * q))
    np.testing.assert_allclose(v * np.conj(bus_admittance(ss) @ v), injected, atol=1e-10)
    case = network_case(ss)
    np.testing.assert_allclose(case.electrical_power(case.delta0), case.pm, atol=1e-9)  # a power-flow equilibrium


def test_nothing_landed_in_home(result: dict, home: Path) -> None:
    assert not (home / ".andes").exists()


def test_the_imported_case_runs_as_agents(home: Path) -> None:
    """The importer's table drives the family: engine run of the Kundur case, no disturbance: the power-flow
    angles are its equilibrium, so nothing moves (to round-off)."""
    from gridswarm.config.scenario import scenario_from_dict
    from gridswarm.coordinator.launch.engine import simulate

    case = network_case(load_andes(*shipped_case("kundur")))
    sc = scenario_from_dict({"run": {"name": "andes-kundur", "family": "generator", "dt": 0.01, "duration": 1.0},
                             "generator": case.family_table()})
    _, traj = simulate(sc)
    d = np.unwrap(traj[:, :, 0], axis=0)
    assert np.max(np.abs((d - d[:, :1]) - (d[0] - d[0, 0]))) < 1e-9
