"""TCLs coupled over a communication graph through their neighbours' messages — family ``tcl_net``.

The models and the step are those of family ``tcl`` (see `gridswarm.agents.tcl.family`); only the coupling differs:
each TCL counts its own neighbours' bits H(sin φ_j) for the Boolean Kuramoto sum (3.6), and for the consensus
(3.14) it takes the mean m_i of its neighbours' f_j, held over the step, and solves ḟ_i = W d_i (m_i − f_i)
exactly (stable at any W·d_i·dt; on a complete graph this sampled form differs from ``tcl``'s exact all-to-all
solution by the hold). The utility still aggregates P_agg and runs DelayC; if it falls silent the neighbours
keep coupling (§3.3.5's autonomous frame).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import ClassVar, Literal

import numpy as np
from pydantic import BaseModel, Field, model_validator

from gridswarm import graphs
from gridswarm.agents.tcl import models as m
from gridswarm.agents.tcl.family import STATE, TclFamily
from gridswarm.agents.tcl.params import TclParams, TclSettings
from gridswarm.family import Array, Inputs
from gridswarm.graphs import Listens
from gridswarm.wire import MessageType


class TclNetParams(TclParams):
    graph: Literal["all", "ring", "lattice", "random_regular", "edges"] = Field(
        "lattice", description="all: complete; ring; lattice: each TCL linked to `degree` nearest on a ring; "
        "random_regular: random `degree`-regular (seeded); edges: the given pairs")
    degree: int = Field(4, ge=1, description="neighbours per TCL for lattice / random_regular")
    edges: list[tuple[int, int]] = Field(default_factory=list, description="undirected pairs, 1-based")

    @model_validator(mode="after")
    def _graph(self) -> TclNetParams:
        if self.graph in ("lattice", "random_regular") and not (self.degree < self.n and self.degree * self.n % 2 == 0):
            raise ValueError("degree must be below n, with degree·n even")
        if self.graph == "edges" and not self.edges:
            raise ValueError("graph = 'edges' needs a non-empty 'edges' list")
        return self


class TclNetFamily(TclFamily):
    name: ClassVar[str] = "tcl_net"
    channels: ClassVar[Mapping[str, MessageType]] = {"state": STATE}
    coupled: ClassVar[Mapping[str, tuple[str, ...]]] = {"state": ("h", "f")}
    Params: ClassVar[type[BaseModel]] = TclNetParams

    def config(self, scenario) -> TclNetParams:
        return TclNetParams.model_validate(scenario.family_params())

    def listens(self, scenario, cfg: TclParams) -> dict[str, Listens]:
        assert isinstance(cfg, TclNetParams)
        return {"state": graphs.listens(cfg.n, cfg.graph, cfg.edges, cfg.degree, scenario.run.seed)}

    def neighbours_up(self, h: Array, u: Inputs, mask: Mapping[str, Array], refs: Mapping[str, float],
                      settings: TclSettings) -> tuple[Array, Array]:
        heard = mask["state"]
        return (u["state"]["h"] * heard).sum(axis=1), heard.sum(axis=1).astype(float)

    def consensus(self, f: Array, u: Inputs, mask: Mapping[str, Array], refs: Mapping[str, float],
                  settings: TclSettings, dt: float) -> Array:
        heard = mask["state"]
        degree = heard.sum(axis=1).astype(float)
        mean = (u["state"]["f"] * heard).sum(axis=1) / np.maximum(degree, 1.0)
        return np.where(degree > 0, m.consensus_held(f, mean, settings.weight * degree, dt), f)


FAMILY = TclNetFamily()
