"""Thermostatically controlled loads, all-to-all through the utility's aggregate (thesis ch. 3) — family ``tcl``.

One agent per TCL (``tcl/<i>``), one model per scenario (``[tcl] model``):

* ``thermostat`` — the hybrid model (3.1), uncoupled: the as-is population;
* ``kuramoto`` — the Boolean Kuramoto ensemble (3.8): φ̇_i = ω_i + K Σ_{j≠i} |H(sin φ_j) − H(sin(φ_i + α_ij))|,
  s_i = H(sin φ_i − s_0), with α_ij = α + α_i;
* ``averaging`` — distributed averaging (3.15): ḟ_i = W Σ_{j≠i}(f_j − f_i), s_i = H(sin(2π f_i t + α_i) − s_0),
  α_i = ψ_i + α·rank_i (α the spacing; 2π/N is the splay).

All-to-all coupling is exact in mean-field form: the Boolean sum is a count of discordant neighbours, which needs
only n_up = #{j : H(sin φ_j) = 1}; the consensus needs only f̄. The coordinator's utility publishes both from the
states of step k−1 (`TclUtility`), so a TCL agent's code and message are the same for N = 1 or 10 000, and it
subscribes to no other TCL. Sparse graphs use the neighbour channel instead: family ``tcl_net``.

Step (one row or many, the same arithmetic — written down once):
  1. T ← exact solution of (3.1) over dt with s held (the phase models drive s; the hybrid model switches itself);
  2. α ← the reference ``alpha`` if present; else, with ``utility = 0`` (signal lost), the load-minimizing
     fallback; else the scenario's α;
  3. the phase: Kuramoto — Euler with the discordant count held (its right-hand side is piecewise constant);
     averaging — the consensus solved exactly over dt, then the literal (or integrated) phase of (3.15);
  4. s ← H(sin φ − s_0); published: T, s, phase, f and h = H(sin φ) (the bit the Boolean coupling counts).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import ClassVar

import numpy as np
from pydantic import BaseModel

from gridswarm.agents.tcl import models as m
from gridswarm.agents.tcl.params import AUX, MODELS, PHASE, F, S, T, TclParams, build_params
from gridswarm.agents.tcl.utility import TclUtility
from gridswarm.family import Array, Inputs, Population, Published
from gridswarm.names import agent_id
from gridswarm.wire import Field as WireField
from gridswarm.wire import MessageType, register

STATE = register(
    MessageType(
        "tcl.state",
        {
            "T": WireField("float", lo=-100.0, hi=200.0, doc="indoor temperature, °C"),
            "s": WireField("float", lo=0.0, hi=1.0, doc="switching state, 1 = ON"),
            "phase": WireField("float", lo=0.0, hi=m.TWO_PI, doc="phase that sets s, rad in [0, 2π)"),
            "f": WireField("float", doc="switching frequency, Hz"),
            "h": WireField("float", lo=0.0, hi=1.0, doc="H(sin φ), the bit the Boolean coupling (3.6) counts"),
        },
        "State of one thermostatically controlled load after a step.",
    )
)
THERMOSTAT, KURAMOTO, AVERAGING = MODELS["thermostat"], MODELS["kuramoto"], MODELS["averaging"]


class TclFamily:
    name: ClassVar[str] = "tcl"
    channels: ClassVar[Mapping[str, MessageType]] = {"state": STATE}
    coupled: ClassVar[Mapping[str, tuple[str, ...]]] = {}  # the coupling comes through the utility's refs
    Params: ClassVar[type[BaseModel]] = TclParams

    def config(self, scenario) -> TclParams:
        return TclParams.model_validate(scenario.family_params())

    def population(self, scenario) -> Population:
        cfg = self.config(scenario)
        params, x0 = build_params(cfg, scenario.run.seed)
        return Population(
            ids=tuple(agent_id(self.name, i + 1) for i in range(cfg.n)), params=params, x0=x0,
            listens=self.listens(scenario, cfg),
        )

    def listens(self, scenario, cfg: TclParams) -> dict[str, Array]:
        """Nobody listens to another TCL: an all-False (N, N) view that costs no memory even at N = 10 000
        (an empty mapping would mean the same, but the engine's summary sums the listens per agent)."""
        return {"state": np.broadcast_to(np.zeros((1, 1), dtype=bool), (cfg.n, cfg.n))}

    # -- what differs between the all-to-all and the graph family --------------------------------------------
    def neighbours_up(self, h: Array, u: Inputs, mask: Mapping[str, Array], refs: Mapping[str, float],
                      p: Mapping[str, Array]) -> tuple[Array, Array] | None:
        """(#neighbours with H(sin φ_j) = 1, #neighbours) per row; None when unknown (no aggregate yet)."""
        if "n_up" not in refs:
            return None
        return refs["n_up"] - h, p["n_total"] - 1.0

    def consensus(self, f: Array, u: Inputs, mask: Mapping[str, Array], refs: Mapping[str, float],
                  p: Mapping[str, Array], dt: float) -> Array:
        """f after dt of (3.14); all-to-all solved exactly around the conserved mean f̄."""
        if "f_mean" not in refs:
            return f
        return m.consensus_all_to_all(f, refs["f_mean"], p["weight"] * p["n_total"], dt)

    # -- the contract ------------------------------------------------------------------------------------------
    def step(
        self, x: Array, u: Inputs, mask: Mapping[str, Array], refs: Mapping[str, float], p: Mapping[str, Array],
        t: float, dt: float,
    ) -> Array:
        model = int(p["model"][0])
        out = x.copy()
        temp, s, phase = x[:, T], x[:, S], x[:, PHASE]
        thermal = (p["rc"], p["pr"], p["t_a"], p["t_min"], p["t_max"])
        if model == THERMOSTAT:
            out[:, T], out[:, S] = m.thermostat_step(temp, s, *thermal, dt)
            out[:, PHASE] = m.thermostat_phase(out[:, T], out[:, S], *thermal, p["duty"])
            return out
        out[:, T] = m.temperature_step(temp, s, p["rc"], p["pr"], p["t_a"], dt)
        alpha = self.alpha(refs, p, model)
        if model == KURAMOTO:
            counts = self.neighbours_up(m.heaviside(np.sin(phase)), u, mask, refs, p)
            lagged = m.heaviside(np.sin(phase + alpha + p["alpha_offset"]))
            count = 0.0 if counts is None else m.discordant_count(lagged, *counts)
            out[:, PHASE], rate = m.kuramoto_step(phase, p["omega"], p["coupling"], count, dt)
            out[:, F] = rate / m.TWO_PI
        else:
            f_new = self.consensus(x[:, F], u, mask, refs, p, dt)
            offset = p["psi"] + alpha * p["rank"]
            integrated = p["integrated"] > 0.5
            out[:, AUX] = np.where(integrated, np.mod(x[:, AUX] + math.pi * (x[:, F] + f_new) * dt, m.TWO_PI), 0.0)
            out[:, PHASE] = np.where(integrated, np.mod(out[:, AUX] + offset, m.TWO_PI),
                                     m.averaging_phase(f_new, t + dt, offset))
            out[:, F] = f_new
        out[:, S] = m.switching(out[:, PHASE], p["s0"])
        return out

    @staticmethod
    def alpha(refs: Mapping[str, float], p: Mapping[str, Array], model: int) -> Array | float:
        """α of this step: the utility's, else the fallback when the signal is lost, else the scenario's."""
        if "alpha" in refs:
            return refs["alpha"]
        if refs.get("utility", 1.0) == 0.0:
            return p["fallback_alpha"] if model == KURAMOTO else m.TWO_PI / p["n_total"]
        return p["alpha"] if model == KURAMOTO else p["spacing"]

    def fields(self, x: Array, p: Mapping[str, Array]) -> Published:
        return {"state": {"T": x[:, T], "s": x[:, S], "phase": x[:, PHASE], "f": x[:, F],
                          "h": m.heaviside(np.sin(x[:, PHASE]))}}

    def utility(self, scenario, population: Population) -> TclUtility:
        names = set(scenario.refs) | {k for e in scenario.timeline for k in e.set}
        return TclUtility(self.config(scenario), population, scenario.run.dt, mean_field=not self.coupled,
                          load_following="demand" in names)


FAMILY = TclFamily()
