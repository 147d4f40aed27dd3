"""`gridswarm sweep`: grid axes with units, one run per point, the family's metric in a table and a heat map."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from support import gridswarm

from gridswarm.coordinator.sweep.grid import SweepError, overrides_for, parse_axis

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
