"""References in force at a simulated time, from a scenario's ``refs`` and ``timeline``."""

from __future__ import annotations

from gridswarm.config.scenario import Scenario


def refs_at(scenario: Scenario, t: float) -> dict[str, float]:
    """Initial references updated by every timeline entry with ``entry.t <= t`` (in time order)."""
    refs = dict(scenario.refs)
    for entry in sorted(scenario.timeline, key=lambda e: e.t):
        if entry.t <= t + 1e-12:
            refs.update(entry.set)
    return refs


def step_refs(scenario: Scenario, k: int) -> dict[str, float]:
    """References for the step from k−1 to k: those in force at t_{k−1} (k = 0: those at 0)."""
    return refs_at(scenario, max(k - 1, 0) * scenario.run.dt)
