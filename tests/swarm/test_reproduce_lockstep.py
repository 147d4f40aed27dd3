"""`gridswarm reproduce chN --runner lockstep --quick` as a user runs it: every experiment it runs goes through the
launcher as agent processes over Zenoh, and the chapter's JSON — read with plain ``json``, no project code — says
for every row what it is and what produced it, and that lockstep equals the engine to the bit.

Each test takes the cheapest experiment of its chapter (``--only``) so the three stay within CI's budget; the
full ``--runner lockstep`` runs every experiment the same way."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from support import gridswarm

pytestmark = pytest.mark.timeout(300)

KINDS = {"reproduction", "check", "extra"}
RUNNERS = {"engine", "lockstep", "realtime", "numpy-direct", "closed-form", "andes", "simavr", "cited"}


def _lockstep(tmp_path: Path, chapter: str, *only: str) -> list[dict]:
    args = [a for text in only for a in ("--only", text)]
    proc = gridswarm("reproduce", chapter, "--runner", "lockstep", "--quick", "--out", str(tmp_path), *args,
                     timeout=280)
    rows = json.loads((tmp_path / f"{chapter}.json").read_text())
    assert f"{len(rows)} rows" in proc.stdout
    assert all(r["kind"] in KINDS and r["runner"] in RUNNERS for r in rows), rows
    twins = [r for r in rows if r["quantity"].startswith("max |lockstep − engine|")]
    assert twins and all(r["kind"] == "check" and r["ours"] == 0 and r["thesis"] is None for r in twins), twins
    assert "must be 0" in twins[0]["note"] and "agent processes over Zenoh" in twins[0]["note"]
    # every number of the experiment came from the lockstep recording, none from an in-process run
    assert {r["runner"] for r in rows} == {"lockstep"}
    runs = [d for d in (tmp_path / "runs").iterdir() if d.name.endswith("lockstep")]
    assert runs and all((d / "run.mcap").stat().st_size > 0 for d in runs)
    assert all(json.loads((d / "summary.json").read_text())["mode"] == "lockstep" for d in runs)
    return rows


def test_ch2_table_2_1_in_lockstep_equals_the_engine(tmp_path: Path) -> None:
    rows = _lockstep(tmp_path, "ch2", "Table 2.1")
    assert any(r["kind"] == "reproduction" and r["thesis"] == 20.0 for r in rows)  # RADAPI's 20 s, beside ours


def test_ch3_hardware_analogue_in_lockstep_equals_the_engine(tmp_path: Path) -> None:
    rows = _lockstep(tmp_path, "ch3", "hardware analogue")
    assert next(r for r in rows if r["kind"] == "reproduction")["ours"] == pytest.approx(0.5, abs=0.01)


def test_ch4_kundur_in_lockstep_equals_the_engine(tmp_path: Path) -> None:
    rows = _lockstep(tmp_path, "ch4")
    case1 = next(r for r in rows if r["quantity"] == "inter-area δ3 − δ1" and r["reading"].startswith("literal"))
    assert case1["ours"] == pytest.approx(-3.09, abs=0.01)
    fitted = [r for r in rows if r["reading"] == "contrarian_gain = 2" and r["kind"] == "reproduction"]
    assert fitted and all("fitted to the thesis's Case 2" in r["note"] for r in fitted if r["ours"] is not None)


def test_a_runner_the_chapter_does_not_offer_or_a_step_it_lacks_is_refused(tmp_path: Path) -> None:
    proc = gridswarm("reproduce", "ch3", "--runner", "realtime", "--out", str(tmp_path), check=False)
    assert proc.returncode != 0 and "ch3 offers engine | lockstep" in proc.stderr + proc.stdout
    proc = gridswarm("reproduce", "ch4", "--only", "Table 9", "--out", str(tmp_path), check=False)
    assert proc.returncode != 0 and "matches no step of ch4" in proc.stderr + proc.stdout
