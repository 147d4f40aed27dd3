"""Emulated impairments: seeded per link, a pure function of their counters; which rule governs a link."""

from __future__ import annotations

import numpy as np
import pytest

from gridswarm.config.scenario import NetConfig
from gridswarm.impair import Impairment, uniform

pytestmark = pytest.mark.timeout(120)

def test_draws_are_a_pure_function_of_their_counters() -> None:
    src, dst, seq = np.arange(50_000) % 9, np.arange(50_000) // 9, np.arange(50_000)
    u = uniform(7, 1, src, dst, seq, 2)
    assert np.array_equal(u, uniform(7, 1, src, dst, seq, 2))
    assert not np.array_equal(u, uniform(8, 1, src, dst, seq, 2))
    assert abs(u.mean() - 0.5) < 0.01 and u.min() >= 0.0 and u.max() < 1.0
    assert uniform(7, 1, src[5], dst[5], seq[5], 2) == u[5]  # one message alone gets the same draw


def test_first_matching_rule_wins_and_physics_is_spared_by_default() -> None:
    net = NetConfig.model_validate({"mode": "emulated", "links": [
        {"src": "gen/1", "loss": 0.5}, {"loss": 0.1}, {"channel": "phys", "dst": "gen/2", "delay_s": 0.2}]})
    imp = Impairment(net, 0, ["gen/1", "gen/2", "gen/3"], ["phys", "cyber"], ["phys"], 0.01)
    assert imp.rule_of["cyber"][1, 0] == 0 and imp.rule_of["cyber"][0, 1] == 1
    assert imp.rule_of["phys"][1, 0] == 2 and imp.rule_of["phys"][2, 0] == -1
