"""The benchmarks run end to end (``--quick``) and print one JSON object with their figures and ratios."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"

pytestmark = pytest.mark.timeout(180)


def run(script: str, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(BENCHMARKS / script), *args], capture_output=True, text=True,
                          timeout=170, check=False)


@pytest.mark.parametrize("script", ["lockstep.py", "messaging.py"])
def test_help(script: str) -> None:
    proc = run(script, "--help")
    assert proc.returncode == 0, proc.stderr
    assert "--json" in proc.stdout and "--quick" in proc.stdout


def test_lockstep_quick() -> None:
    proc = run("lockstep.py", "--quick", "--json")
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    (row,) = report["results"]
    assert row["n"] == 4 and row["framework_ms_per_step"] > 0 and row["floor_ms_per_step"] > 0
    assert row["floor_max_phase_error_rad"] < 1e-9  # the floor did the model's work
    assert report["ratios"]["4"] == row["ratio"]


def test_messaging_quick() -> None:
    proc = run("messaging.py", "--quick", "--json")
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    assert report["bare"]["lost"] == 0 and report["gridswarm"]["lost"] == 0
    assert report["gridswarm"]["dropped_by_validation"] == 0
    assert report["bare"]["msg_per_s"] > 0 and report["gridswarm"]["msg_per_s"] > 0
    assert 0 < report["ratio"] == pytest.approx(report["gridswarm"]["msg_per_s"] / report["bare"]["msg_per_s"],
                                                rel=1e-2)
