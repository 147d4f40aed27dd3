"""The benchmarks run end to end (``--quick``) and print one JSON object with their figures and ratios (the peer
benchmark on its gridswarm side only: no HELICS or mosaik here)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from support import BENCHMARKS

pytestmark = pytest.mark.timeout(180)


def run(script: str, *args: str, timeout_s: float = 170) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(BENCHMARKS / script), *args], capture_output=True, text=True,
                          timeout=timeout_s, check=False)


@pytest.mark.parametrize("script", ["lockstep.py", "messaging.py", "scale.py", "peers/run.py", "realtime.py",
                                    "memory.py"])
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


def test_scale_quick(tmp_path: Path) -> None:
    proc = run("scale.py", "--quick", "--json", "--out-dir", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    assert json.loads((tmp_path / "scale.json").read_text())["rows"] == report["rows"]
    assert (tmp_path / "scale.png").read_bytes().startswith(b"\x89PNG")
    assert len(report["rows"]) == 2, {"failed": report["failed"], "skipped": report["skipped"]}
    per_agent, sharded = report["rows"]
    assert (per_agent["n"], per_agent["processes"]) == (4, 5)  # one process per agent, plus the coordinator
    assert (sharded["n"], sharded["processes"]) == (8, 3)  # two shard hosts
    for row in report["rows"]:
        for mode in ("lockstep", "realtime"):
            figures = row[mode]
            assert figures["cpu_ms_per_step"] > 0 and figures["peak_rss_mb"] > 20 * row["processes"]
        assert row["lockstep"]["ms_per_step"] > 0 and 0 <= row["realtime"]["overrun_pct"] <= 100
    (step,) = report["growth"]
    assert any("shard hosts" in why for why in step["why"])  # the switch is explained, not left as a jump


def test_peers_gridswarm_side_quick() -> None:
    proc = run("peers/run.py", "--quick", "--peers", "--exchange", "default", "--json")
    assert proc.returncode == 0, proc.stderr
    (row,) = json.loads(proc.stdout)["results"]
    cell = row["tools"]["gridswarm"]
    assert row["n"] == 4 and cell["median_ms"] > 0 and not cell["failed_runs"]
    assert cell["exchange"] in ("board", "mesh", None)


@pytest.mark.timeout(320)  # six real-time runs of 3 s each, plus start-up: ~1 min idle, more under load
def test_realtime_quick() -> None:
    proc = run("realtime.py", "--quick", "--json", timeout_s=300)
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    cells = {(c["dt_ms"], c["n"]): c for c in report["cells"]}
    assert set(cells) == {(50.0, 4), (50.0, 8)}
    for (_, n), cell in cells.items():
        assert cell["steps"] == 60
        for side in ("drained", "callback", "gridswarm"):
            got = cell[side]
            if "failed" in got:  # a failed run is reported, with its reason, never as a figure
                assert n != 4 and got["failed"], (side, got)
                continue
            assert len(got["late_per_agent"]) == n and 0 <= got["late_mean"] <= got["late_worst"] <= 1
            # at most all the cores, but for what runs on past the last due step (the coordinator gathering reports)
            assert got["cpu_us_per_agent_step"] > 0 and 0 < got["cores_busy"] < 1.5, (side, got)
    small = cells[(50.0, 4)]
    assert all("failed" not in small[side] for side in ("drained", "callback", "gridswarm")), small
    assert small["drained"]["received"] > 0 and small["gridswarm"]["processes"] == 4
    assert small["drained"]["late_mean"] <= 0.01  # 4 processes at 20 Hz: the bare floor keeps up
    (per_dt,) = report["per_dt"]
    assert per_dt["keep_up_n"]["drained"] in (4, 8)
    if small["drained"]["late_mean"] > 0:
        assert small["ratio_late"] == pytest.approx(small["gridswarm"]["late_mean"] / small["drained"]["late_mean"])


@pytest.mark.timeout(200)
def test_realtime_shards_quick() -> None:
    proc = run("realtime_shards.py", "--quick", "--json", timeout_s=180)
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    rows = {(r["n"], r["per_process"]): r for r in report["rows"]}
    assert set(rows) == {(4, 1), (16, 8)}
    assert all("failed" not in r for r in rows.values()), rows
    assert rows[(4, 1)]["processes"] == 4 and rows[(16, 8)]["processes"] == 2  # 8 agents share each host's clock
    for r in rows.values():
        assert 0 <= r["late_mean"] <= r["late_worst"] <= 1 and r["steps"] == 40 and r["peak_rss_mb"] > 0
    kept = [r["n"] for r in rows.values() if r["late_mean"] <= 0.01]
    assert report["shards_keep_up_n"] == max((n for n in kept if n == 16), default=None)


def test_memory_quick() -> None:
    proc = run("memory.py", "--quick", "--json")
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    agents, coordinator = report["peak_mb"]["agent"], report["peak_mb"]["coordinator"]
    assert agents["processes"] == 2 and coordinator["processes"] == 1 and report["baseline_mb"] > 10
    # the ratio is the printed peak over the unrounded baseline (printed to 0.1 MB): ≤ 0.005 off from rounding the
    # ratio, ≤ 0.003 more from rounding the baseline (the CI once had 75.2 / 41.0 MB printed and 1.84 = 75.2 / 40.9x)
    assert agents["min"] <= agents["max"]
    assert agents["ratio"] == pytest.approx(agents["max"] / report["baseline_mb"], abs=0.01)
    assert report["links_unsent"] == 0  # 399 senders fit in one report
