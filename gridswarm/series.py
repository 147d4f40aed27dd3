"""Recorded series of one population: the arrays a family's metrics are computed from.

Per channel and body field a (T, N) array — row k is the k-th sample (a step), column j the agent ``ids[j]`` in
population order; an array field (e.g. a row of gains) is (T, N, k) — with the simulated time of every sample and
the scenario's references in force at it. The coordinator fills one from a recording
(`gridswarm.coordinator.record.series`); the engine can fill one from what it publishes each step (`Series.stack`).
A metric never reads a file: it is a pure function of a `Series` and the population.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from gridswarm.errors import GridswarmError

Array = np.ndarray


class SeriesError(GridswarmError):
    """A metric asked for a series the run did not record."""


@dataclass(frozen=True)
class Series:
    """``values[channel][field]`` (T, N, …); ``t`` (T,) s of simulated time; ``refs[name]`` (T,) the timeline's
    reference in force at each sample (NaN before the scenario first sets it; absent: it never does)."""

    ids: tuple[str, ...]
    t: Array
    values: Mapping[str, Mapping[str, Array]]
    refs: Mapping[str, Array] = field(default_factory=dict)

    def __post_init__(self) -> None:
        shape = (len(self.t), len(self.ids))
        bad = [f"{ch}.{f} is {v.shape}" for ch, fields in self.values.items() for f, v in fields.items()
               if v.shape[:2] != shape]
        bad += [f"reference {n} is {v.shape}" for n, v in self.refs.items() if v.shape != shape[:1]]
        if bad:
            raise SeriesError(f"series of {shape[1]} agents over {shape[0]} samples: {'; '.join(bad)}")

    @property
    def n(self) -> int:
        return len(self.ids)

    def __call__(self, channel: str, name: str) -> Array:
        """The (T, N, …) samples of ``channel``'s field ``name``."""
        try:
            return self.values[channel][name]
        except KeyError:
            have = ", ".join(f"{ch}.{f}" for ch, fields in self.values.items() for f in fields) or "nothing"
            raise SeriesError(f"no series {channel}.{name} was recorded (have: {have})") from None

    def ref(self, name: str, default: float) -> Array:
        """(T,) reference ``name`` at every sample, ``default`` where the scenario does not set it."""
        column = self.refs.get(name)
        return np.full(len(self.t), float(default)) if column is None else np.where(np.isnan(column), default, column)

    def tail(self, fraction: float = 0.1) -> slice:
        """The last ``fraction`` of the samples (at least one)."""
        return slice(len(self.t) - max(1, int(len(self.t) * fraction)), None)

    @classmethod
    def stack(
        cls, ids: Sequence[str], t: Sequence[float], published: Sequence[Mapping[str, Mapping[str, Array]]],
        refs: Sequence[Mapping[str, float]] = (),
    ) -> Series:
        """From the fields published at each sample (channel → field → (N, …), rows in population order) and,
        optionally, the references in force at each sample."""
        values = {ch: {f: np.stack([np.asarray(b[ch][f], dtype=float) for b in published]) for f in fields}
                  for ch, fields in published[0].items()} if published else {}
        return cls(tuple(ids), np.asarray(t, dtype=float), values, ref_columns(refs))


def ref_columns(refs: Sequence[Mapping[str, float]]) -> dict[str, Array]:
    """One (T,) column per reference name from the references in force at each of T samples; NaN where a
    name is not yet in force."""
    names = sorted({n for r in refs for n in r})
    return {n: np.array([r.get(n, np.nan) for r in refs], dtype=float) for n in names}
