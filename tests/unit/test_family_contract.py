"""The family contract: every family declares every member, its metrics come from a `Series` that a recording and
the engine's own arrays fill alike, sweeps refuse what cannot work before anything runs, and the shared pieces
(graphs, RK4) are what the families relied on."""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import ClassVar

import networkx as nx
import numpy as np
import pytest
from pydantic import BaseModel
from support import SCENARIOS

from gridswarm.agents.integrate import rk4
from gridswarm.config.scenario import load_scenario
from gridswarm.coordinator.launch.engine import run_engine, simulate
from gridswarm.coordinator.record.series import read_series
from gridswarm.coordinator.sweep.grid import SweepError, check_axes, check_metric, parse_axis
from gridswarm.errors import GridswarmError
from gridswarm.family import Family, Population, Settings, check_family, families, family
from gridswarm.graphs import KINDS, Dense, adjacency, listens
from gridswarm.series import Series
from gridswarm.timeline import refs_at
from gridswarm.wire import MessageType

pytestmark = pytest.mark.timeout(60)

SHORT = {  # one small run of each family: a scenario and what keeps it short
    "kuramoto": ("kuramoto.toml", ["run.duration=1"]),
    "inverter": ("ch2_nominal.toml", ["run.duration=10"]),  # over the 5 s load step, settled after it
    "tcl": ("ch3_load_following.toml", ["run.duration=1500"]),  # over the first demand step
    "tcl_net": ("ch3_net.toml", ["run.duration=300", "tcl_net.n=20"]),
    "generator": ("ch4_tie_trip.toml", ["run.duration=6"]),  # over the trip at 5 s
}


def test_every_registered_family_has_a_short_run_here() -> None:
    assert sorted(SHORT) == families()


@pytest.mark.parametrize("name", sorted(SHORT))
def test_metrics_from_the_recording_equal_metrics_from_the_engine_arrays(name: str, tmp_path: Path) -> None:
    file, sets = SHORT[name]
    sc = load_scenario(SCENARIOS / file, [*sets, "run.mode=engine"])
    fam = family(name)
    assert isinstance(fam, Family) and fam.default_metric in fam.metric_names
    boards: list = []
    pop, _ = simulate(sc, lambda k, published: boards.append(published))
    t = [k * sc.run.dt for k in range(len(boards))]
    from_engine = Series.stack(pop.ids, t, boards, [refs_at(sc, ti) for ti in t])
    run_engine(sc, tmp_path)
    from_file = read_series(tmp_path / "run.mcap", fam, pop, sc)
    assert from_file.ids == from_engine.ids and np.array_equal(from_file.t, from_engine.t)
    assert from_file.refs.keys() == from_engine.refs.keys()
    for ch, fields in from_engine.values.items():
        for f, v in fields.items():
            assert np.array_equal(from_file(ch, f), v), f"{ch}.{f}"
    metrics = fam.metrics(from_file, pop)
    assert list(metrics) == list(fam.metric_names) and all(isinstance(v, float) for v in metrics.values())
    assert not math.isnan(metrics[fam.default_metric])  # each short run is long enough for its default metric
    assert metrics == fam.metrics(from_engine, pop)


class Minimal(Family[Settings]):
    name: ClassVar[str] = "minimal"
    channels: ClassVar[Mapping[str, MessageType]] = {"state": MessageType("minimal.state", {}, "")}
    coupled: ClassVar[Mapping[str, tuple[str, ...]]] = {}
    Params: ClassVar[type[BaseModel]] = BaseModel

    def population(self, scenario: object) -> Population:
        return Population(("minimal/1",), {}, np.zeros(1), {})

    def step(self, x, u, mask, refs, p, settings, t, dt):  # type: ignore[no-untyped-def]
        return x

    def fields(self, x, p):  # type: ignore[no-untyped-def]
        return {"state": {}}


def test_the_base_class_gives_every_optional_member_a_default() -> None:
    fam = Minimal()
    pop = fam.population(None)
    assert fam.physical == frozenset() and fam.metric_names == () and fam.default_metric is None
    assert fam.utility(None, pop) is None  # type: ignore[arg-type]
    assert fam.metrics(Series(pop.ids, np.zeros(1), {}), pop) == {}
    assert isinstance(pop.settings, Settings)
    check_family(fam, "here")
    with pytest.raises(SweepError, match="family 'minimal' defines no metrics to sweep"):
        check_metric(fam, "anything")


def test_a_family_without_a_step_or_with_contradicting_members_is_refused() -> None:
    class NoStep(Family[Settings]):
        name = "nostep"

    with pytest.raises(TypeError, match="abstract"):
        NoStep()  # type: ignore[abstract]

    class Contradicting(Minimal):
        physical: ClassVar[frozenset[str]] = frozenset({"phys"})
        metric_names: ClassVar[tuple[str, ...]] = ("a",)
        default_metric: ClassVar[str | None] = "b"

    with pytest.raises(GridswarmError, match=r"physical channel 'phys' is not among its channels; default_metric"):
        check_family(Contradicting(), "here")


def test_sweep_refuses_an_unknown_metric_naming_the_familys_own() -> None:
    with pytest.raises(SweepError) as err:
        check_metric(family("inverter"), "R_final")
    assert str(err.value) == ("family 'inverter' has no metric 'R_final'; its metrics: frequency_s, consensus_s, "
                              "sharing_s, effort, frequency_final, sharing_final")
    check_metric(family("generator"), "inter_area_drift")


def test_sweep_refuses_an_axis_that_changes_nothing(kuramoto: Path) -> None:
    check_axes(kuramoto, [parse_axis("kuramoto.coupling=1,2"), parse_axis("delay=0,100ms")])
    for axis, why in (("foo=1,2", "grid axis 'foo': unknown section; known sections: run, "),
                      ("inverter.c=1,2", "grid axis 'inverter.c': the 'inverter' family's table, but run.family is "
                                         "'kuramoto'"),
                      ("kuramoto.colour=1,2", "grid axis 'kuramoto.colour': unknown field"),
                      ("kuramoto.coupling=0.5", "changes nothing"),  # the scenario's own value
                      ("kuramoto.coupling=3,3", "every value gives the same scenario")):
        with pytest.raises(SweepError, match=why):
            check_axes(kuramoto, [parse_axis(axis)])


def test_graph_builders_are_the_networkx_graphs_tcl_net_was_built_from() -> None:
    for n, degree in ((10, 4), (101, 6), (9, 2)):
        want = nx.to_numpy_array(nx.watts_strogatz_graph(n, degree, 0.0), nodelist=range(n), dtype=bool)
        assert np.array_equal(adjacency(n, "lattice", degree=degree), want)
    for n in (2, 3, 12):
        assert np.array_equal(adjacency(n, "ring"), nx.to_numpy_array(nx.cycle_graph(n), nodelist=range(n), dtype=bool))
    regular = adjacency(30, "random_regular", degree=4, seed=3)
    assert np.all(regular.sum(axis=1) == 4) and np.array_equal(regular, regular.T) and not regular.diagonal().any()
    assert np.array_equal(regular, adjacency(30, "random_regular", degree=4, seed=3))
    drawn = nx.random_regular_graph(4, 30, seed=3)  # the very graph networkx draws with that seed
    assert np.array_equal(regular, nx.to_numpy_array(drawn, nodelist=range(30), dtype=bool))
    big = adjacency(3000, "all")  # written directly: no 4.5 M edge objects
    assert big.sum() == 3000 * 2999 and not big.diagonal().any()
    with pytest.raises(ValueError, match="must join two distinct agents"):
        adjacency(4, "edges", [(1, 1)])


def test_a_graph_gives_any_rows_as_its_dense_matrix_does() -> None:
    rows = np.array([5, 0, 11, 5])
    for kind in KINDS:
        graph = listens(12, kind, [(1, 2), (3, 12), (2, 1)], degree=4, seed=2)
        whole = graph.dense()
        assert whole.shape == (12, 12) and whole.dtype == bool and not whole.diagonal().any()
        assert np.array_equal(graph[rows], whole[rows]) and np.array_equal(graph[3], whole[3])
        assert np.array_equal(graph[2:5], whole[2:5]) and np.array_equal(graph.degree(), whole.sum(axis=1))
        assert np.array_equal(Dense(whole)[rows], whole[rows])
    with pytest.raises(TypeError, match="indexed by rows only"):
        listens(4, "all")[0, 1]


def test_a_process_builds_only_its_rows_of_a_large_population(kuramoto: Path) -> None:
    """N = 10 000 all-to-all: the population itself is O(N); a shard host of 2 000 agents writes its 2 000 rows
    (20 MB of bool), never the (N, N) 100 MB."""
    import tracemalloc

    scenario = load_scenario(kuramoto, ["kuramoto.n=10000"])
    tracemalloc.start()
    try:
        pop = family("kuramoto").population(scenario)
        built = tracemalloc.get_traced_memory()[1]
        mine = pop.listens["state"][np.arange(2_000, 4_000)]
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert mine.shape == (2_000, 10_000) and mine.sum() == 2_000 * 9_999
    assert built < 5e6, f"building the population took {built / 1e6:.0f} MB"
    assert peak < 30e6, f"building the population and one host's rows took {peak / 1e6:.0f} MB"


def test_rk4_is_exact_for_a_quartic_in_time_and_fourth_order_for_growth() -> None:
    """RK4 integrates ẏ = p(s) exactly for polynomials of degree ≤ 3 (Simpson's rule) and ẏ = y to O(dt⁵)."""
    dt = 0.3
    got = rk4(lambda y, s: np.full_like(y, 1 + 2 * s + 3 * s**2 + 4 * s**3), np.zeros(2), dt)
    np.testing.assert_allclose(got, dt + dt**2 + dt**3 + dt**4, rtol=1e-14)
    errors = [abs(rk4(lambda y, s: y, np.ones(1), h)[0] - math.exp(h)) for h in (0.1, 0.05)]
    assert 28 < errors[0] / errors[1] < 36  # halving dt divides a local error ∝ dt⁵ by 32
