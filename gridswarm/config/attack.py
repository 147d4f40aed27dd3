"""The ``[[attack]]`` tables of a scenario: false data injected on a victim's link by an attacker process.

Each entry is one attack (thesis §2.4.3, issue #7 "malicious data"), carried out by `gridswarm attack run`, an
outsider with its own Zenoh session and no keys (see `gridswarm.coordinator.attack.attacker`):

- ``bias`` / ``noise`` — copies of the victim's genuine messages with one field falsified,
  ``false = genuine + bias + noise · z`` (z ~ N(0, 1), seeded per seq), sent with seq ``genuine + lead``;
- ``replay`` — a genuine message recorded ``lag`` s of simulated time earlier, re-sent verbatim (its MAC too);
- ``spoof`` — a falsified copy that claims ``claim`` as its source and/or travels on ``key_of``'s key.

Only the shape is checked here; what needs the device family (the victim exists, the field is a float of the
channel's message type) is checked by `gridswarm.coordinator.launch.attacks.check_attacks` before a run.
"""

from __future__ import annotations

import math
import re
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

AttackKind = Literal["bias", "noise", "replay", "spoof"]
KINDS: tuple[str, ...] = ("bias", "noise", "replay", "spoof")
_AGENT = re.compile(r"^[A-Za-z0-9_\-]+/[A-Za-z0-9_\-]+$")


class Attack(BaseModel):
    """One ``[[attack]]`` table. Times are simulated seconds; values are in the attacked field's unit."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    kind: AttackKind = Field(description="bias | noise (falsified copies), replay (old genuine messages re-sent), "
                                         "spoof (a falsified copy under another source or key)")
    victim: str = Field(description="agent whose messages are attacked, e.g. 'inverter/1'")
    channel: str = Field(description="the victim's channel, e.g. 'cyber'")
    field: str = Field(description="body field falsified (bias, noise, spoof) or logged (replay), e.g. 'y'")
    bias: float = Field(0.0, description="added to the field, in its unit (bias, spoof)")
    noise: float = Field(0.0, ge=0, description="σ of Gaussian noise added to the field, in its unit")
    lead: int = Field(1, ge=0, le=64, description="falsified copies carry seq = genuine seq + lead: 0 competes with "
                                                  "the genuine message itself, 1 (default) pre-empts the next one")
    lag: float = Field(1.0, gt=0, description="replay: age of the re-sent message, s of simulated time")
    start: float = Field(0.0, ge=0, description="first simulated time attacked, s")
    end: float = Field(math.inf, gt=0, description="attack ends before this simulated time, s")
    seed: int | None = Field(None, ge=0, description="noise seed (default: run.seed)")
    claim: str | None = Field(None, description="spoof: the src the message claims (default: the victim)")
    key_of: str | None = Field(None, description="spoof: whose key it is published on (default: the victim's); an "
                                                 "id outside the population, e.g. 'inverter/99', is the attacker's own")

    @model_validator(mode="after")
    def _consistent(self) -> Attack:
        problems = []
        for name in ("victim", "claim", "key_of"):
            value = getattr(self, name)
            if value is not None and not _AGENT.match(value):
                problems.append(f"{name} {value!r} is not an agent id like 'inverter/1'")
        if self.end <= self.start:
            problems.append(f"end ({self.end}) must be after start ({self.start})")
        if self.kind == "bias" and self.bias == 0:
            problems.append("a bias attack needs bias ≠ 0")
        if self.kind == "noise" and self.noise == 0:
            problems.append("a noise attack needs noise > 0")
        if self.kind == "spoof" and self.source == self.victim and self.key == self.victim:
            problems.append("a spoof needs claim or key_of other than the victim")
        if problems:
            raise ValueError("; ".join(problems))
        return self

    @property
    def source(self) -> str:
        """The src the injected messages carry."""
        return self.claim if self.kind == "spoof" and self.claim else self.victim

    @property
    def key(self) -> str:
        """The agent whose key the injected messages travel on."""
        return self.key_of if self.kind == "spoof" and self.key_of else self.victim

    def active(self, t_sim: float) -> bool:
        return self.start <= t_sim < self.end
