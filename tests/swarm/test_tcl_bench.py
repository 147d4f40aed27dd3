"""benchmarks/tcl_scale.py runs end to end (``--quick``: 1 000 agents in two shard hosts over Zenoh) and its
plain numpy baseline does exactly the engine's work."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from support import BENCHMARKS

SCRIPT = BENCHMARKS / "tcl_scale.py"

pytestmark = pytest.mark.timeout(120)



def test_tcl_scale_quick() -> None:
    proc = subprocess.run([sys.executable, str(SCRIPT), "--quick", "--json"], capture_output=True, text=True,
                          timeout=110, check=False)
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    engine, zenoh = report["engine"], report["zenoh"]
    assert engine["agents"] == 1000 and engine["max_phase_difference_rad"] == 0.0
    assert engine["engine_s"] > 0 and engine["numpy_loop_s"] > 0
    assert zenoh["completed"] and zenoh["clean_exit"], zenoh
    assert zenoh["agents"] == 1000 and zenoh["processes"] == 2 and zenoh["steps"] == 30
    assert zenoh["speed_x_real_time"] > 1.0  # even a loaded machine outruns the clock at dt = 36 s
