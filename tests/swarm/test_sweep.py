"""`gridswarm sweep`: grid axes with units, one run per point, the family's metric in a table and a heat map — for
the test vehicle and a scenario of each thesis chapter, with each family's default metric."""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import pytest
import tomli_w
from support import SCENARIOS, gridswarm

from gridswarm.agents.inverter.metrics import Window, metrics
from gridswarm.config.scenario import load_scenario
from gridswarm.coordinator.sweep.grid import SweepError, overrides_for, parse_axis
from gridswarm.coordinator.thesis.ch2.experiments import FIRST_STEP
from gridswarm.coordinator.thesis.ch2.trace import read_trace
from gridswarm.family import family

pytestmark = pytest.mark.timeout(120)


def test_axes_read_units() -> None:
    axis = parse_axis("delay=0,100ms,0.25s")
    assert axis.values == (0.0, 0.1, 0.25) and axis.labels == ("0", "100ms", "0.25s")
    assert parse_axis("loss=0,5%,0.1").values == (0.0, 0.05, 0.1)
    with pytest.raises(SweepError, match="cannot read value"):
        parse_axis("delay=fast")
    assert overrides_for({"delay": 0.1, "kuramoto.coupling": 2.0}) == [
        "kuramoto.coupling=2.0", "net.mode=emulated", "net.links=[{ delay_s = 0.1 }]"]


def test_a_delay_loss_grid_degrades_synchrony(tmp_path: Path, kuramoto: Path) -> None:
    out = tmp_path / "sweep"
    proc = gridswarm("sweep", str(kuramoto), "--grid", "delay=0,500ms", "--grid", "loss=0,30%", "--out", str(out))
    result = json.loads((out / "sweep.json").read_text())
    (clean, lossy), (slow, worst) = result["values"]
    # the grid is seeded, so these orderings are facts of the model, not luck: loss alone (with held values)
    # hardly matters at K = 4, half a second of delay loosens the lock, delay plus loss breaks it
    assert clean > 0.99 and abs(lossy - clean) < 0.01
    assert worst < slow - 0.1 < clean - 0.1
    assert (out / "sweep.png").stat().st_size > 10_000 and "R_final" in proc.stdout
    assert len(list(out.glob("delay*/run.mcap"))) == 4


def shortened(scenario: str, folder: Path, duration: float) -> Path:
    """A copy of a shipped scenario that runs ``duration`` s of simulated time (a user's edited copy)."""
    data = tomllib.loads((SCENARIOS / scenario).read_text())
    data["run"]["duration"] = duration
    path = folder / scenario
    path.write_text(tomli_w.dumps(data))
    return path


def _sweep(scenario: Path, out: Path, *grid: str) -> tuple[dict, str]:
    args = [arg for g in grid for arg in ("--grid", g)]
    proc = gridswarm("sweep", str(scenario), *args, "--out", str(out))
    return json.loads((out / "sweep.json").read_text()), proc.stdout


def test_a_ch2_sweep_maps_the_frequency_settling_time(tmp_path: Path) -> None:
    scenario = shortened("ch2_nominal.toml", tmp_path, 25.0)  # the load step at 5 s, not the one back at 45 s
    result, stdout = _sweep(scenario, tmp_path / "sweep", "delay=0,300ms")
    assert result["metric"] == "frequency_s" and "frequency_s" in stdout
    (clean, delayed) = result["values"]
    # the family's metric read from the sweep's recording is the thesis's Metric 1 of Table 2.1, on the same window
    tr = read_trace(Path(result["points"][0]["folder"]) / "run.mcap")
    window = Window(FIRST_STEP.t0, 25.0 + 1e-6, FIRST_STEP.step_pu)
    assert clean == metrics(tr, family("inverter").population(load_scenario(scenario)).params["m"],
                            window)["frequency_s"]
    assert 0 < clean < delayed < 40  # settled inside the window, later when every cyber link lags 300 ms


def test_a_ch3_sweep_maps_the_demand_tracking_error(tmp_path: Path) -> None:
    result, stdout = _sweep(SCENARIOS / "ch3_load_following.toml", tmp_path / "sweep", "tcl.n=8,32")
    assert result["metric"] == "tracking_rms_pct" and "tracking_rms_pct" in stdout
    eight, many = (p["metrics"] for p in result["points"])
    # 100, 50 and 75 % of 8 TCLs' peak are whole TCLs: DelayC hits them exactly once the window has filled;
    # with 32 TCLs it misses some, by no more than one TCL's share of the peak
    assert eight["tracking_rms_pct"] == 0.0 and eight["tracking_worst_pct"] == 0.0
    assert 0.0 < many["tracking_rms_pct"] <= many["tracking_worst_pct"] <= 100 / 32 + 1e-9


def test_a_ch4_sweep_maps_the_synchrony_of_the_areas(tmp_path: Path) -> None:
    result, stdout = _sweep(shortened("ch4_kundur.toml", tmp_path, 20.0), tmp_path / "sweep", "delay=0,200ms")
    assert result["metric"] == "R_area_min" and "R_area_min" in stdout
    locked, delayed = (p["metrics"] for p in result["points"])
    # undelayed, each area locks and the two settle near the π-state (Case 1's unequal ω keep them 0.05 rad off
    # it); 200 ms on every coupling breaks the areas' own synchrony, and they slip against each other
    assert locked["R_area_min"] > 0.99 and abs(locked["inter_area_angle_final"] - math.pi) < 0.1
    assert locked["inter_area_drift"] < 0.05
    assert delayed["R_area_min"] < 0.9 and delayed["inter_area_drift"] > 1.0


def test_sweep_refuses_a_wrong_metric_or_a_void_axis_before_running(tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    proc = gridswarm("sweep", str(SCENARIOS / "ch4_kundur.toml"), "--grid", "delay=0,200ms", "--metric", "R",
                     "--out", str(out), check=False)
    assert proc.returncode == 2 and proc.stderr.strip() == (
        "error: family 'generator' has no metric 'R'; its metrics: R_final, R_area_min, "
        "inter_area_angle_final, inter_area_drift")
    proc = gridswarm("sweep", str(SCENARIOS / "ch2_nominal.toml"), "--grid", "inverter.colour=1,2", "--out", str(out),
                     check=False)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert "grid axis 'inverter.colour': unknown field" in proc.stderr
    assert not out.exists()  # nothing ran
