"""The Python API as a notebook uses it, in this process: scenarios and their one-line errors, a recording read
as arrays and tables, a sweep's DataFrame. Every run here is the in-process engine (no Zenoh, no processes);
the API in lockstep against the engine is tests/swarm/test_api_runs.py."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

import gridswarm
from gridswarm.api import MissingExtraError, UnknownSeriesError
from gridswarm.coordinator.launch.engine import simulate
from gridswarm.coordinator.record.reader import NotARecordingError
from gridswarm.errors import ConfigError, UsageError

N = 4


@pytest.fixture(scope="module")
def engine_run(tmp_path_factory: pytest.TempPathFactory) -> gridswarm.Run:
    scenario = gridswarm.Scenario.load("kuramoto").set("kuramoto.n", N).set("run.duration", 1.0)
    return gridswarm.run(scenario, mode="engine", out=tmp_path_factory.mktemp("k") / "run", progress_display="none")


def test_set_and_with_return_new_validated_scenarios_and_leave_the_original() -> None:
    base = gridswarm.Scenario.load("kuramoto")
    changed = base.set("kuramoto.n", 16).with_({"run.seed": 3}, kuramoto__graph="ring")
    assert (base.model.family_params()["n"], changed.model.family_params()["n"]) == (8, 16)
    assert changed.model.run.seed == 3 and changed.model.family_params()["graph"] == "ring"
    assert changed.overrides == ("kuramoto.n=16", "run.seed=3", 'kuramoto.graph="ring"')
    assert base.overrides == () and changed.validate() is changed.model


def test_a_typod_key_or_bad_value_is_the_clis_one_line_error() -> None:
    base = gridswarm.Scenario.load("kuramoto")
    with pytest.raises(ConfigError) as typo:
        base.set("kuramoto.nn", 16)
    assert str(typo.value).endswith("kuramoto.toml: --set kuramoto.nn=16: kuramoto.nn: unknown field (got 16)")
    with pytest.raises(ConfigError) as bad:
        base.set("run.dt", -1)
    assert "\n" not in str(bad.value) and "--set run.dt=-1: run.dt:" in str(bad.value)
    with pytest.raises(ConfigError, match=r"^kuramato: no shipped scenario 'kuramato'; shipped: .*kuramoto"):
        gridswarm.Scenario.load("kuramato")


def test_a_file_that_is_no_recording_is_refused(tmp_path: Path) -> None:
    text = tmp_path / "notes.mcap"
    text.write_text("not a recording")
    with pytest.raises(NotARecordingError, match=r"notes\.mcap: not an MCAP file"):
        gridswarm.open(text)
    with pytest.raises(NotARecordingError, match=r"holds no run\.mcap"):
        gridswarm.open(tmp_path)
    with pytest.raises(NotARecordingError, match="no such file"):
        gridswarm.open(tmp_path / "missing.mcap")


def test_series_are_the_engines_published_fields_bit_for_bit(engine_run: gridswarm.Run) -> None:
    published: list[np.ndarray] = []
    simulate(engine_run.scenario.model, on_step=lambda k, fields: published.append(fields["state"]["phase"]))
    phase = engine_run.series("kuramoto", "phase")
    assert phase.values.shape == (len(published), N) and phase.ids == engine_run.agents
    assert np.array_equal(phase.values, np.stack(published))
    assert np.array_equal(phase.t, engine_run.scenario.model.run.dt * np.arange(len(published)))
    assert np.array_equal(engine_run.series("kuramoto", "state.phase").values, phase.values)
    assert "rad" in phase.doc


def test_unknown_family_or_field_names_what_was_recorded(engine_run: gridswarm.Run) -> None:
    with pytest.raises(UnknownSeriesError, match=r"family 'tcl' did not run here; this run is of 'kuramoto'"):
        engine_run.series("tcl", "phase")
    with pytest.raises(UnknownSeriesError, match=r"kuramoto recorded no field 'phse'; it has state.phase, "
                                                 r"state.omega"):
        engine_run.series("kuramoto", "phse")
    assert issubclass(UnknownSeriesError, UsageError)


def test_frame_is_indexed_by_time_and_agent(engine_run: gridswarm.Run) -> None:
    frame = engine_run.frame("kuramoto", fields=["phase"])
    phase = engine_run.series("kuramoto", "phase")
    assert list(frame.index.names) == ["t", "agent"] and list(frame.columns) == ["phase"]
    assert len(frame) == phase.values.size
    assert frame.loc[(phase.t[5], "kuramoto/3"), "phase"] == phase.values[5, 2]
    assert np.array_equal(frame["phase"].unstack("agent")[list(phase.ids)].to_numpy(), phase.values)
    assert set(engine_run.frame("kuramoto").columns) == {"phase", "omega"}


def test_tables_without_pandas_say_which_extra_brings_it(engine_run: gridswarm.Run,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "pandas", None)  # import pandas now fails as if it were not installed
    for table in (lambda: engine_run.frame("kuramoto"), engine_run.links, engine_run.drops,
                  lambda: gridswarm.sweep("kuramoto", {"delay": [0, 0.1]})):
        with pytest.raises(MissingExtraError, match=r"pip install 'gridswarm\[pandas\]'"):
            table()
    assert engine_run.series("kuramoto", "phase").values.shape[1] == N  # arrays need no pandas


def test_metrics_summary_and_plot(engine_run: gridswarm.Run) -> None:
    import matplotlib

    matplotlib.use("Agg")
    assert engine_run.metrics() == engine_run.summary["metrics"]
    assert engine_run.summary["mode"] == "engine" and len(engine_run.summary["agents"]) == N
    ax = engine_run.plot("kuramoto", "phase")
    assert len(ax.lines) == N and "rad" in ax.get_ylabel()
    with pytest.raises(UnknownSeriesError, match="no agent kuramoto/99"):
        engine_run.plot("kuramoto", "phase", agents=["kuramoto/99"])


def test_a_run_into_no_folder_lives_as_long_as_its_run() -> None:
    scenario = gridswarm.Scenario.load("kuramoto").with_({"kuramoto.n": 2, "run.duration": 0.1})
    run = gridswarm.run(scenario, mode="engine", progress_display="none")
    folder = run.folder
    assert (folder / "run.mcap").is_file() and run.series("kuramoto", "omega").values.shape == (11, 2)
    del run
    import gc

    gc.collect()
    assert not folder.exists()


def test_sweep_is_a_dataframe_of_every_point(tmp_path: Path) -> None:
    scenario = gridswarm.Scenario.load("kuramoto").with_({"kuramoto.n": N, "run.duration": 1.0})
    table = gridswarm.sweep(scenario, grid={"kuramoto.omega_std": [0.1, 0.6]}, out=tmp_path, progress_display="none")
    assert list(table["kuramoto.omega_std"]) == [0.1, 0.6] and {"R_final", "folder"} <= set(table.columns)
    assert table.attrs["metric"] == "R_final" and (tmp_path / "sweep.json").is_file()
    for row in table.itertuples():
        assert gridswarm.open(row.folder).metrics()["R_final"] == row.R_final
    with pytest.raises(UsageError, match=r"grid axis 'kuramoto\.nope'"):
        gridswarm.sweep(scenario, grid={"kuramoto.nope": [1, 2]}, progress_display="none")
