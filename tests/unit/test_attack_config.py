"""The ``[[attack]]`` tables: shape errors at load, family errors before a run, the forger's pure parts."""

from __future__ import annotations

import math

import numpy as np
import pytest
from support import SCENARIOS

from gridswarm.config.scenario import load_scenario
from gridswarm.coordinator.attack.attacker import ReplayMemory, false_value, gaussian
from gridswarm.coordinator.launch.attacks import check_attacks
from gridswarm.errors import ConfigError
from gridswarm.wire import Envelope

pytestmark = pytest.mark.timeout(30)
BIAS = 'attack=[{kind = "bias", victim = "inverter/1", channel = "cyber", field = "y", bias = 0.05}]'


def _ch2(*sets: str):
    return load_scenario(SCENARIOS / "attack_ch2.toml", list(sets))


def test_the_shipped_scenarios_load_and_pass_the_family_check() -> None:
    for name in ("attack_ch2", "attack_kinds"):
        scenario = load_scenario(SCENARIOS / f"{name}.toml")
        check_attacks(scenario)
        assert scenario.attack and all(a.end > a.start for a in scenario.attack)


@pytest.mark.parametrize(("attack", "says"), [
    ('{kind = "bias", victim = "inverter/1", channel = "cyber", field = "y"}', "bias ≠ 0"),
    ('{kind = "noise", victim = "inverter/1", channel = "cyber", field = "y"}', "noise > 0"),
    ('{kind = "spoof", victim = "inverter/1", channel = "cyber", field = "y", bias = 1.0}', "claim or key_of"),
    ('{kind = "bias", victim = "inverter/1", channel = "cyber", field = "y", bias = 1.0, start = 5.0, end = 2.0}',
     "must be after start"),
    ('{kind = "bias", victim = "inverter 1", channel = "cyber", field = "y", bias = 1.0}', "not an agent id"),
    ('{kind = "flood", victim = "inverter/1", channel = "cyber", field = "y"}', "attack.0.kind"),
])
def test_bad_attack_tables_are_refused_at_load(attack: str, says: str) -> None:
    with pytest.raises(ConfigError, match=says):
        _ch2(f"attack=[{attack}]")


@pytest.mark.parametrize(("sets", "says"), [
    ([BIAS.replace("inverter/1", "inverter/7")], "attack\\[0\\].victim"),
    (['attack=[{kind = "bias", victim = "inverter/1", channel = "cyber", field = "c", bias = 1.0}]'],
     "float fields are Omega, y"),
    (['attack=[{kind = "bias", victim = "inverter/1", channel = "power", field = "y", bias = 1.0}]'],
     "channels are phys, cyber"),
    (["run.mode=engine"], "process on the bus"),
    (['attack=[{kind = "spoof", victim = "inverter/1", channel = "cyber", field = "y", bias = 1.0, '
      'key_of = "tcl/1"}]'], "unheard"),
])
def test_attacks_the_family_cannot_carry_are_refused_before_a_run(sets: list[str], says: str) -> None:
    with pytest.raises(ConfigError, match=says):
        check_attacks(_ch2(*sets))


def test_forged_noise_is_seeded_per_seq_and_standard_normal() -> None:
    z = np.array([gaussian(3, 0, s) for s in range(4000)])
    assert gaussian(3, 0, 17) == z[17] and gaussian(4, 0, 17) != z[17]
    assert abs(z.mean()) < 0.06 and abs(z.std() - 1.0) < 0.05
    attack = _ch2().attack[0].model_copy(update={"noise": 0.2})
    assert false_value(attack, 1.0, 3, 0, 17) == pytest.approx(1.0 + 0.05 + 0.2 * z[17])


def test_replay_memory_gives_each_old_message_once() -> None:
    memory = ReplayMemory(lag=0.05, dt=0.01)
    sent = []
    for k in range(20):
        env = Envelope("x", "a/1", k, round(k * 0.01, 10), 0, {})
        memory.push(env, bytes([k]), None)
        old = memory.take(env.t_sim)
        sent.append(None if old is None else old[0].seq)
    assert sent[:5] == [None] * 5 and sent[5:] == list(range(15))
    assert math.isclose(memory.lag, 0.05)
