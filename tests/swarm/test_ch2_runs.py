"""Inverters as separate processes over Zenoh: lockstep equals the engine bit for bit, DAPI/RADAPI controllers talk
to each other on ``cyber`` while the coordinator relays only the load, CAPI goes through the coordinator only,
and in real time the 250 ms emulated delay is what the receivers measure."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from support import SCENARIOS, gridswarm, summary

from gridswarm.coordinator.record.reader import iter_messages
from gridswarm.coordinator.thesis.ch2.trace import RecordedTrace, read_trace

pytestmark = pytest.mark.timeout(180)

FIELDS = ("omega", "power", "theta", "omega_sec", "gains")


def _pair(tmp: Path, scenario: str, *sets: str) -> tuple[RecordedTrace, RecordedTrace, Path]:
    """The same scenario in the engine and in lockstep (one process per inverter)."""
    args = [a for s in sets for a in ("--set", s)]
    gridswarm("run", str(SCENARIOS / f"{scenario}.toml"), "--mode", "engine", "--out", str(tmp / "engine"), *args)
    gridswarm("run", str(SCENARIOS / f"{scenario}.toml"), "--mode", "lockstep", "--out", str(tmp / "lockstep"), *args)
    return read_trace(tmp / "engine" / "run.mcap"), read_trace(tmp / "lockstep" / "run.mcap"), tmp / "lockstep"


def _coordinator_refs(out: Path) -> list[dict[str, float]]:
    return [m.envelope.body["refs"] for m in iter_messages(out / "run.mcap", topics="gs/*/coord/*")
            if m.envelope and m.envelope.type in ("coord.tick", "coord.ref")]


def test_radapi_lockstep_equals_engine_and_talks_only_peer_to_peer(tmp_path: Path) -> None:
    """The delayed scenario (emulated jittered delay, own output over the network, adaptive gains): the hardest
    ch. 2 case for bit-equality. 1.5 s covers the 200–300 ms delay many times over."""
    engine, lockstep, out = _pair(tmp_path, "ch2_delay", "inverter.reading=fair", "run.duration=1.5",
                                  "inverter.Omega0=[0.6, 0.5]")
    for f in FIELDS:
        assert np.array_equal(getattr(engine, f), getattr(lockstep, f)), f
    assert engine.omega_sec.shape == (76, 2) and np.ptp(engine.gains[:, 0, 1]) > 1e-4  # the gains did adapt
    assert len({a["pid"] for a in summary(out)["agents"]}) == 2
    refs = _coordinator_refs(out)
    assert refs and all(set(r) == {"P_load"} for r in refs)  # no secondary action from the coordinator
    heard = {(dst, src): s["received"] for (ch, dst, src), s in lockstep.links.items() if ch == "cyber"}
    assert heard[("inverter/1", "inverter/2")] >= 70 and heard[("inverter/2", "inverter/1")] >= 70


def test_capi_goes_through_the_coordinator_only(tmp_path: Path) -> None:
    engine, lockstep, out = _pair(tmp_path, "ch2_nominal", "inverter.control=capi", "run.duration=1.0",
                                  'timeline=[{t = 0.1, name = "load step up", set = {P_load = 0.67}}]')
    for f in FIELDS:
        assert np.array_equal(getattr(engine, f), getattr(lockstep, f)), f
    cyber = [k for k in lockstep.links if k[0] == "cyber"]
    assert cyber == []  # no inverter listens to another's cyber channel
    ticks = [r for r in _coordinator_refs(out) if "Omega" in r]
    assert len(ticks) >= 49
    # every Ω the inverters applied is the coordinator's broadcast, and the integrator moved (load 0.33 → 0.67 at
    # 0.1 s; refs.P_load alone would start the run at its equilibrium)
    assert np.array_equal(lockstep.omega_sec[1:, 0], lockstep.omega_sec[1:, 1])
    assert lockstep.omega_sec[-1, 0] > lockstep.omega_sec[0, 0] + 1e-3


def test_realtime_250_ms_delay_is_measured_on_the_links(tmp_path: Path) -> None:
    """DAPI in real time (1×), 200–300 ms uniform emulated delay on every cyber link: receive − publish has a
    median of 250 ± 20 ms on each, while the undelayed physical links stay fast."""
    out = tmp_path / "rt"
    gridswarm("run", str(SCENARIOS / "ch2_delay.toml"), "--mode", "realtime", "--set", "inverter.control=dapi",
              "--set", "run.duration=4.0", "--out", str(out))
    tr = read_trace(out / "run.mcap")
    cyber = {k: v for k, v in tr.links.items() if k[0] == "cyber"}
    assert set(cyber) == {("cyber", d, s) for d in tr.ids for s in tr.ids}  # own output and the other's Ω
    for key, stats in cyber.items():
        assert 230.0 <= stats["delay_p50_ms"] <= 270.0, (key, stats)
        assert stats["delay_max_ms"] >= 280.0 and stats["received"] >= 150
    phys = [v["delay_p50_ms"] for k, v in tr.links.items() if k[0] == "phys"]
    assert phys and max(phys) < 100.0
    assert all(set(r) <= {"P_load"} for r in _coordinator_refs(out))
