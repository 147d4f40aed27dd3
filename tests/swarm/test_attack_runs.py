"""A real attacker process against real agent processes: every forgery on record, every one detected, a bias that
moves an inverter's frequency unless the run signs its messages, and a transport that keeps the attacker out."""

from __future__ import annotations

import math
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from support import SCENARIOS

from gridswarm.coordinator.attack.audit import read_log
from gridswarm.coordinator.launch.launcher import launch, resolve
from gridswarm.coordinator.thesis.ch2.attack import emulated
from gridswarm.coordinator.thesis.ch2.attack_response import deviation, predicted_deviation
from gridswarm.coordinator.thesis.ch2.trace import RecordedTrace, read_trace

pytestmark = pytest.mark.timeout(180)
TWO_PI = 2 * math.pi


def _agent(summary: dict, agent: str) -> dict:
    return next(a for a in summary["agents"] if a["id"] == agent)


def test_every_kind_is_on_record_and_detected(tmp_path: Path) -> None:
    summary = launch(resolve(SCENARIOS / "attack_kinds.toml", None, []), tmp_path)
    attacks, log = summary["attacks"], read_log(tmp_path)
    assert attacks["session"] == "open" and all(a["injected"] > 150 for a in attacks["attacks"]), attacks["attacks"]
    assert len(log) == sum(attacks["injected"].values())
    # every injected message travelled the bus and is on record — but those on a key outside the run's plan,
    # which the recorder only counts (a receiver could use none of them)
    own_key = sum(line["key"].endswith("/kuramoto/99/state") for line in log)
    assert attacks["recording"]["in_recording"] == len(log) - own_key
    assert summary["recorder"]["rejected"].get("unknown_key") == own_key, summary["recorder"]
    for line in log:
        if line["kind"] == "bias" and line["false"] < TWO_PI:
            assert line["false"] == line["genuine"] + 0.3 and line["seq"] == line["genuine_seq"] + 1
    # a receiver checks the key's source, then the bounds (decoding), then that src matches the key
    heard = [line for line in log if not line["key"].endswith("/kuramoto/99/state")]
    out_of_range = sum(line["kind"] != "replay" and not 0 <= line["false"] <= TWO_PI for line in heard)
    spoofed = sum(line["kind"] == "spoof" and 0 <= line["false"] <= TWO_PI for line in heard)
    assert own_key == 200 and out_of_range >= 200 and spoofed > 150
    for receiver in [*(_agent(summary, f"kuramoto/{i}") for i in range(1, 5)), summary["coordinator"]]:
        assert receiver["dropped"].get("src_mismatch") == spoofed, receiver
        assert receiver["dropped"].get("unknown_source") == own_key, receiver
        assert receiver["dropped"].get("out_of_range") == out_of_range, receiver
    # each usable forgery or replay shows at each listener: as a duplicate (it, or the genuine copy after it), or,
    # when it comes after the receiver has moved on (the attacker shares two cores with the run), as reordered; a
    # forgery that overtakes the genuine message it was made from leaves that one reordered too
    usable = Counter(line["genuine_key"].split("/", 2)[2].removesuffix("/state") for line in log
                     if line["kind"] in ("bias", "noise", "replay") and 0 <= line["false"] <= TWO_PI)
    links = attacks["recording"]["links"]
    for i in range(1, 5):
        for src, counts in links[f"kuramoto/{i}:state"].items():
            assert usable[src] <= counts["duplicated"] + counts["reordered"] <= 2 * usable[src], (i, src, counts)
        assert _agent(summary, f"kuramoto/{i}")["dropped"].get("duplicate", 0) == sum(
            c["duplicated"] for c in links[f"kuramoto/{i}:state"].values())
    assert all(a["state"] == "done" for a in summary["agents"])


BIAS = ('{kind = "bias", victim = "inverter/1", channel = "cyber", field = "y", bias = 0.1, lead = 2, start = 1.0, '
        'end = 5.0}')  # two seqs ahead: 40 ms of margin over the genuine copy at 1×
REPLAY = ('{kind = "replay", victim = "inverter/2", channel = "cyber", field = "Omega", lag = 1.5, start = 2.0, '
          'end = 5.0}')  # 75 steps: older than the receivers' replay window


def _inverter_runs(tmp: Path) -> dict[str, tuple[dict, RecordedTrace]]:
    """RADAPI (literal) under a bias on y_1 from 1 s to 5 s: unsigned in real time (at 1×, 20 ms a step, the
    forgery of seq k+1 always beats the genuine one; a lockstep run as fast as two shared cores allow makes that a
    race), signed in lockstep (with a replay too), and the engine without the attack and with the same bias
    emulated on the link."""
    sets = ["run.duration=8", f"attack=[{BIAS}]"]
    bias = resolve(SCENARIOS / "attack_ch2.toml", None, sets).attack[0]
    runs = {
        "attacked": ("realtime", sets),
        "signed": ("lockstep", [*sets, "security.hmac=true", f"attack=[{BIAS}, {REPLAY}]"]),
        "no-attack": ("engine", [*sets, "attack=[]"]),
        "emulated": ("engine", [*sets, *emulated(bias)]),
    }
    out = {}
    for name, (mode, s) in runs.items():
        summary = launch(resolve(SCENARIOS / "attack_ch2.toml", mode, s), tmp / name)
        out[name] = (summary, read_trace(tmp / name / "run.mcap"))
    return out


def test_a_bias_moves_the_frequency_and_a_signed_run_rejects_it(tmp_path: Path) -> None:
    runs = _inverter_runs(tmp_path)
    (attacked, tr), (signed, tr_signed) = runs["attacked"], runs["signed"]
    tr_none, tr_emulated = runs["no-attack"][1], runs["emulated"][1]
    tail, late = (tr.t >= 4.0) & (tr.t < 5.0), tr.t >= 7.5
    shift, emulated_shift = tr.omega[tail].mean(), tr_emulated.omega[tail].mean()
    steady = predicted_deviation(resolve(SCENARIOS / "attack_ch2.toml", None, [f"attack=[{BIAS}]"]).attack[0], 2)
    # the forged y_1 steers inverter 1's integrator: the frequency heads for −b/N, as with the emulated corruption;
    # a forgery that comes after the genuine copy does nothing, and on two shared cores the attacker can stall for
    # hundreds of ms, so the real attack may fall short of the emulated one (`gridswarm attack ch2` measures how far)
    assert emulated_shift < 0.8 * steady < 0, (emulated_shift, steady)
    assert 1.2 * emulated_shift < shift < 0.2 * emulated_shift, (shift, emulated_shift)
    assert abs(tr.omega[late].mean()) < 0.1 * abs(steady)  # and recovers once the attack ends
    assert abs(tr_none.omega[tail].mean()) < 0.05 * abs(steady)
    injected = attacked["attacks"]["injected"]["bias"]
    assert injected >= 190 and attacked["attacks"]["recording"]["in_recording"] == injected
    for agent in ("inverter/1", "inverter/2"):
        link = attacked["attacks"]["recording"]["links"][f"{agent}:cyber"]["inverter/1"]
        assert injected <= link["duplicated"] + link["reordered"] <= 2 * injected, link
    # signed: every forgery fails its MAC, every replay (75 steps old, valid MAC) is older than the window
    counts = signed["attacks"]["injected"]
    # 200 genuine messages in the window; a lockstep run outpaces an attacker descheduled on loaded cores, so it
    # may inject fewer before the run ends — what must hold exactly is that every one it sent was rejected
    assert 0 < counts["bias"] <= 200 and counts["replay"] > 0, counts
    for agent in ("inverter/1", "inverter/2"):
        dropped = _agent(signed, agent)["dropped"]
        assert dropped.get("bad_mac") == counts["bias"] and dropped.get("replay") == counts["replay"], dropped
    assert signed["coordinator"]["dropped"].get("bad_mac") == counts["bias"]
    assert deviation(tr_signed, tr_none) == 0.0  # not one bit of the frequency moved
    assert np.array_equal(tr_signed.power, tr_none.power)


def test_an_authenticated_transport_refuses_the_attacker(tmp_path: Path) -> None:
    sets = ["kuramoto.n=2", "run.duration=1", "security.transport=usrpwd",
            'attack=[{kind = "bias", victim = "kuramoto/1", channel = "state", field = "phase", bias = 0.3}]']
    summary = launch(resolve(SCENARIOS / "kuramoto.toml", "lockstep", sets), tmp_path)
    attacks = summary["attacks"]
    assert attacks["session"] == "refused" and attacks["injected"]["bias"] == 0, attacks
    assert attacks["recording"]["injected"] == 0
    assert all(a["state"] == "done" and a["dropped"] == {} for a in summary["agents"])
