"""`Scenario`: a scenario file (or a shipped one, by name) and the overrides a notebook adds to it.

A `Scenario` is a value: `Scenario.set` and `Scenario.with_` return a new one and leave the original as it was,
so one base can fan out into many variants. Every change is validated at once, through the very loader the
command line uses, so a misspelt key fails where it was typed with the CLI's one-line error
(``kuramoto.toml: --set kuramoto.nn=16: kuramoto.nn: unknown field``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import tomli_w

from gridswarm.config import scenario as config
from gridswarm.config.environ import scenario_file
from gridswarm.errors import ConfigError


def toml_value(value: Any) -> str:
    """``value`` as the right-hand side of a ``--set`` (TOML syntax): 16 → ``16``, "ring" → ``"ring"``."""
    return tomli_w.dumps({"v": value}).removeprefix("v = ").strip()


@dataclass(frozen=True)
class Scenario:
    """A scenario as a run will read it: its TOML ``text`` (named ``source`` in errors) and ``overrides`` in
    ``--set`` syntax (``"kuramoto.n=16"``), applied in order. Build one with `Scenario.load`."""

    source: str
    text: str = field(repr=False)
    overrides: tuple[str, ...] = ()
    path: Path | None = None  # the file it was read from; None for a scenario read out of a recording

    @classmethod
    def load(cls, path_or_name: str | Path, overrides: Mapping[str, Any] | None = None) -> Scenario:
        """A scenario file (``"runs/k1/scenario.toml"``) or a shipped scenario by name (``"kuramoto"``,
        ``"ch4_kundur"``), with ``overrides`` (dotted key → value) applied; validated at once."""
        try:
            path = scenario_file(path_or_name)
        except FileNotFoundError as exc:
            raise ConfigError(str(path_or_name), [("", str(exc))]) from None
        try:
            text = path.read_text()
        except OSError as exc:
            raise ConfigError(str(path), [("", f"cannot read: {exc.strerror}")]) from None
        return cls(str(path), text, path=path).with_(overrides or {})

    @classmethod
    def from_text(cls, text: str, source: str) -> Scenario:
        """A scenario from TOML text, e.g. the one a recording ran (``source`` names it in errors)."""
        return cls(source, text).validated()

    def set(self, key: str, value: Any) -> Scenario:
        """A new scenario with ``key`` (dotted, e.g. ``"kuramoto.n"``) set to ``value``; validated at once."""
        return self.with_({key: value})

    def with_(self, values: Mapping[str, Any] | None = None, /, **more: Any) -> Scenario:
        """A new scenario with every dotted key of ``values`` set; keyword arguments spell the dot as ``__``
        (``with_(kuramoto__n=16, run__seed=3)``). Validated at once."""
        pairs = {**(values or {}), **{k.replace("__", "."): v for k, v in more.items()}}
        return self.overridden([f"{k}={toml_value(v)}" for k, v in pairs.items()])

    def overridden(self, assignments: Sequence[str]) -> Scenario:
        """A new scenario with ``--set`` assignments (``"kuramoto.n=16"``, value in TOML syntax) applied after
        this one's; validated at once."""
        return Scenario(self.source, self.text, (*self.overrides, *assignments), self.path).validated()

    def validated(self) -> Scenario:
        """This scenario, once `validate` has found nothing wrong with it."""
        self.validate()
        return self

    def validate(self) -> config.Scenario:
        """The validated scenario model; a `ConfigError` (one line: file, line, field, what was expected) if not."""
        return self.model

    @cached_property
    def model(self) -> config.Scenario:
        """The validated model (`gridswarm.config.scenario.Scenario`) the launcher resolves."""
        return config.parse_scenario(self.text, self.source, list(self.overrides))

    @property
    def family(self) -> str:
        """The device family that runs (``run.family``)."""
        return self.model.run.family

    @property
    def mode(self) -> config.Mode:
        """The mode the scenario runs in unless `gridswarm.run` is told another."""
        return self.model.run.mode

    def __str__(self) -> str:
        return " ".join([self.source, *(f"--set {o}" for o in self.overrides)])
