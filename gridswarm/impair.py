"""Emulated network impairments, seeded and per link: delay (constant + jitter), loss (Bernoulli and bursty
Gilbert–Elliott), duplication, link-down windows and corrupted (malicious) values.

Every random draw is a counter-based hash of (seed, channel, source, destination, seq, draw), so the fate of a
message does not depend on which process computes it or when: the in-process engine (all pairs at once) and a
receiving agent (its own rows) reach the same fates bit for bit. Gilbert–Elliott is a Markov chain per link,
advanced once per seq in seq order — both runners see each link's seqs in order.

Semantics — lockstep: a message of step s delayed by d steps (d = round(delay / dt)) becomes usable at step
s + d; an agent computing step k uses, per link, the newest usable message of a step ≤ k−1 and otherwise holds
the value it used before. Real time: a message becomes visible ``delay`` after it arrives; lost ones never do.
"""

from __future__ import annotations

import fnmatch
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from gridswarm.config.scenario import LinkRule, NetConfig

if TYPE_CHECKING:
    from gridswarm.config.scenario import Scenario
    from gridswarm.family import Family, Population

_M64 = np.uint64(0xFFFFFFFFFFFFFFFF)
_DRAWS = {"loss": 1, "burst_move": 2, "burst_loss": 3, "jitter": 4, "jitter2": 5, "dup": 6, "noise": 7, "noise2": 8}


def _mix(x: np.ndarray) -> np.ndarray:
    """splitmix64 finalizer on uint64 arrays (wrapping arithmetic)."""
    x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return x ^ (x >> np.uint64(31))


def uniform(seed: int, channel: int, src: np.ndarray, dst: np.ndarray, seq: np.ndarray, draw: int) -> np.ndarray:
    """U[0, 1) per element, a pure function of its arguments (broadcast together)."""
    with np.errstate(over="ignore"):
        h = _mix(np.asarray(seed, dtype=np.uint64) + np.uint64(0x9E3779B97F4A7C15))
        for part in (channel, src, dst, seq, draw):
            h = _mix(h ^ (np.asarray(part, dtype=np.uint64) + np.uint64(0x9E3779B97F4A7C15)))
    return (h >> np.uint64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)


def _normal(u1: np.ndarray, u2: np.ndarray) -> np.ndarray:
    return np.sqrt(-2.0 * np.log1p(-u1)) * np.cos(2.0 * math.pi * u2)  # Box–Muller; log1p(-u) avoids log(0)


@dataclass(frozen=True)
class Fate:
    """Fates of messages of one seq on many links (arrays broadcast over the links asked for)."""

    lost: np.ndarray  # bool
    delay_s: np.ndarray
    duplicated: np.ndarray  # bool
    bias: np.ndarray  # added to the corrupted field (0 where not corrupted)


class Impairment:
    """The scenario's link rules resolved over a population: which rule governs each (channel, dst, src)."""

    def __init__(self, net: NetConfig, seed: int, ids: Sequence[str], channels: Sequence[str],
                 physical: Sequence[str], dt: float) -> None:
        self.net, self.seed, self.dt = net, seed if net.seed is None else net.seed, dt
        self.channels = list(channels)
        n = len(ids)
        self.rule_of: dict[str, np.ndarray] = {}  # channel → (N, N) index into net.links, −1 = unimpaired
        for ch in self.channels:
            table = np.full((n, n), -1, dtype=np.int64)
            for r, rule in reversed(list(enumerate(net.links))):  # first matching rule wins
                if not _channel_matches(rule, ch, physical):
                    continue
                dst = np.array([fnmatch.fnmatchcase(a, rule.dst) for a in ids])
                src = np.array([fnmatch.fnmatchcase(a, rule.src) for a in ids])
                table[np.ix_(dst, src)] = r
            self.rule_of[ch] = table
        self._burst_bad: dict[str, np.ndarray] = {ch: np.zeros((n, n), dtype=bool) for ch in self.channels}

    @property
    def active(self) -> bool:
        return self.net.mode == "emulated" and any((t >= 0).any() for t in self.rule_of.values())

    def history_steps(self) -> int:
        """How many past steps a receiver must keep to honour the largest possible delay."""
        worst = max((r.delay_s + r.jitter_bound() for r in self.net.links), default=0.0)
        return math.ceil(worst / self.dt) + 4

    def fate(self, channel: str, dst: np.ndarray, src: np.ndarray, seq: int, t_sim: float) -> Fate:
        """Fates of the step-``seq`` message on links src → dst (index arrays of equal shape). Advances the
        Gilbert–Elliott state of those links: call once per (link, seq), in seq order."""
        ch = self.channels.index(channel)
        rules = self.rule_of[channel][dst, src]
        shape = rules.shape
        lost = np.zeros(shape, dtype=bool)
        delay = np.zeros(shape)
        dup = np.zeros(shape, dtype=bool)
        bias = np.zeros(shape)
        for r in np.unique(rules[rules >= 0]):
            rule: LinkRule = self.net.links[int(r)]
            sel = rules == r
            d, s = dst[sel], src[sel]

            def u(draw: str, d: np.ndarray = d, s: np.ndarray = s) -> np.ndarray:
                return uniform(self.seed, ch, s, d, seq, _DRAWS[draw])

            gone = np.full(d.shape, any(a <= t_sim < b for a, b in rule.down))
            if rule.loss > 0:
                gone |= u("loss") < rule.loss
            if rule.burst is not None:
                bad = self._burst_bad[channel][d, s]
                move = u("burst_move")
                bad = np.where(bad, move >= rule.burst.p_leave, move < rule.burst.p_enter)
                self._burst_bad[channel][d, s] = bad
                gone |= u("burst_loss") < np.where(bad, rule.burst.loss_bad, rule.burst.loss_good)
            lost[sel] = gone
            delay[sel] = rule.delay_s + jitter(rule, u)
            if rule.duplicate > 0:
                dup[sel] = u("dup") < rule.duplicate
            c = rule.corrupt
            if c is not None and c.start <= t_sim < c.end:
                bias[sel] = c.bias + (c.noise * _normal(u("noise"), u("noise2")) if c.noise > 0 else 0.0)
        return Fate(lost, delay, dup, bias)

    def corrupted_field(self, channel: str, dst: int, src: int) -> str | None:
        r = int(self.rule_of[channel][dst, src])
        if r < 0 or self.net.links[r].corrupt is None:
            return None
        return self.net.links[r].corrupt.field

    def delay_steps(self, delay_s: np.ndarray) -> np.ndarray:
        return np.rint(delay_s / self.dt).astype(np.int64)


def jitter(rule: LinkRule, u) -> np.ndarray | float:
    """A link rule's jitter, s, from uniform draws ``u(name)``: the one definition emulated and real links share."""
    if rule.jitter == "none" or rule.jitter_s == 0:
        return 0.0
    if rule.jitter == "uniform":
        return rule.jitter_s * u("jitter")
    if rule.jitter == "exponential":
        return np.minimum(-rule.jitter_s * np.log1p(-u("jitter")), 5 * rule.jitter_s)
    return np.clip(rule.jitter_s * _normal(u("jitter"), u("jitter2")), -rule.delay_s, 4 * rule.jitter_s)


def _channel_matches(rule: LinkRule, channel: str, physical: Sequence[str]) -> bool:
    if rule.channel is None:  # the default: every communication channel, never physics
        return channel not in physical
    return fnmatch.fnmatchcase(channel, rule.channel)


class EngineExchange:
    """The engine's side of emulated links: every (dst, src) pair of a channel at once, choosing values exactly
    as each receiving agent's `NeighbourTable` does (newest usable step ≤ k−1 in the window, else hold)."""

    def __init__(self, impair: Impairment, channel: str, listens: np.ndarray, fields: Sequence[str]) -> None:
        self.impair, self.channel, self.listens, self.fields = impair, channel, listens, list(fields)
        n = listens.shape[0]
        self.dst, self.src = np.nonzero(listens)
        self.window = impair.history_steps()
        # ring buffers over the window: slot s % depth holds step s (its seq, usable-at step, values)
        depth = self.window + 1
        self._seq = np.full(depth, -1, dtype=np.int64)
        self._usable_at = np.full((depth, n, n), np.iinfo(np.int64).max)
        self._values = {f: np.zeros((depth, n, n)) for f in self.fields}
        self.chosen_seq = np.full((n, n), -1, dtype=np.int64)
        self.chosen = {f: np.zeros((n, n)) for f in self.fields}
        corrupting = {f: np.zeros((n, n), dtype=bool) for f in self.fields}
        for d, s in zip(self.dst, self.src, strict=True):
            f = impair.corrupted_field(channel, int(d), int(s))
            if f in corrupting:
                corrupting[f][d, s] = True
        self._corrupting = corrupting

    def push(self, seq: int, t_sim: float, published: dict[str, np.ndarray]) -> None:
        """Fates of step ``seq``'s messages on every link (call once per step, in order)."""
        n = self.listens.shape[0]
        fate = self.impair.fate(self.channel, self.dst, self.src, seq, t_sim)
        usable_at = np.full((n, n), np.iinfo(np.int64).max)
        ok = ~fate.lost
        usable_at[self.dst[ok], self.src[ok]] = seq + self.impair.delay_steps(fate.delay_s[ok])
        bias = np.zeros((n, n))
        bias[self.dst, self.src] = fate.bias
        slot = seq % len(self._seq)
        self._seq[slot] = seq
        self._usable_at[slot] = usable_at
        for f in self.fields:
            v = np.broadcast_to(published[f][None, :], (n, n))
            self._values[f][slot] = np.where(self._corrupting[f] & (bias != 0), v + bias, v)

    def inputs(self, k: int) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """field → (N, N) values and the (N, N) mask for computing step k."""
        seq = self._seq[:, None, None]
        usable = (seq >= 0) & (seq >= k - 1 - self.window) & (seq <= k - 1) & (self._usable_at <= k - 1)
        candidate = np.where(usable & self.listens[None], seq, -1)
        best_slot = candidate.argmax(axis=0)  # the newest usable step per link
        best = np.take_along_axis(candidate, best_slot[None], axis=0)[0]
        take = best > self.chosen_seq
        self.chosen_seq[take] = best[take]
        for f in self.fields:
            newest = np.take_along_axis(self._values[f], best_slot[None], axis=0)[0]
            self.chosen[f][take] = newest[take]
        return {f: v.copy() for f, v in self.chosen.items()}, self.chosen_seq >= 0


def impairment(scenario: Scenario, fam: Family, population: Population) -> Impairment | None:
    """The scenario's emulated impairments over this population, or None."""
    if scenario.net.mode != "emulated" or not scenario.net.links:
        return None
    return Impairment(scenario.net, scenario.run.seed, population.ids, list(fam.channels), sorted(fam.physical),
                      scenario.run.dt)
