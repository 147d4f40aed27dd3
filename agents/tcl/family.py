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

Metrics (`gridswarm.agents.tcl.metrics.run_metrics`): the aggregate P_agg(t) = Σ P_i η_i s_i(t) against its
reference — while the utility follows a ``demand``, the peak (or rms) of P_agg over its window against the
demand's share of the synchronized one (once the window has filled under that demand); else P_agg against the
population's mean draw Σ P_i η_i duty_i (a flat aggregate, the goal of de-synchronization). ``tracking_rms_pct``
and ``tracking_worst_pct``: RMS and largest |tracked − reference| in % of the synchronized peak Σ P_i η_i;
``fluctuation_pct``: half the peak-to-peak of P_agg over the second half of the run, in % of its mean;
``duty``: the fraction of TCL-samples ON. Phase by phase (`gridswarm.agents.tcl.metrics.run_phases`): requested
and delivered, tracking error, settling time, and what the fallback did once the utility's signal is lost.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import ClassVar

import numpy as np
from pydantic import BaseModel

from gridswarm.agents.tcl import models as m
from gridswarm.agents.tcl.metrics import METRIC_NAMES, run_metrics, run_phases, run_tracking
from gridswarm.agents.tcl.params import AUX, PHASE, F, S, T, TclParams, TclSettings, build_params
from gridswarm.agents.tcl.utility import TclUtility
from gridswarm.family import Array, Family, Inputs, Population, Published, Tracking
from gridswarm.graphs import Listens, nobody
from gridswarm.names import agent_id
from gridswarm.series import Series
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


class TclFamily(Family[TclSettings]):
    name: ClassVar[str] = "tcl"
    channels: ClassVar[Mapping[str, MessageType]] = {"state": STATE}
    coupled: ClassVar[Mapping[str, tuple[str, ...]]] = {}  # the coupling comes through the utility's refs
    Params: ClassVar[type[BaseModel]] = TclParams
    metric_names: ClassVar[tuple[str, ...]] = METRIC_NAMES
    default_metric: ClassVar[str | None] = "tracking_rms_pct"

    def config(self, scenario) -> TclParams:
        return TclParams.model_validate(scenario.family_params())

    def population(self, scenario) -> Population:
        cfg = self.config(scenario)
        params, settings, x0 = build_params(cfg, scenario.run.seed)
        return Population(
            ids=tuple(agent_id(self.name, i + 1) for i in range(cfg.n)), params=params, x0=x0,
            listens=self.listens(scenario, cfg), settings=settings,
        )

    def listens(self, scenario, cfg: TclParams) -> dict[str, Listens]:
        """Nobody listens to another TCL (an empty mapping would mean the same, but the engine's summary sums
        the listens per agent)."""
        return {"state": nobody(cfg.n)}

    # -- what differs between the all-to-all and the graph family --------------------------------------------
    def neighbours_up(self, h: Array, u: Inputs, mask: Mapping[str, Array], refs: Mapping[str, float],
                      settings: TclSettings) -> tuple[Array, Array | float] | None:
        """(#neighbours with H(sin φ_j) = 1, #neighbours) per row; None when unknown (no aggregate yet)."""
        if "n_up" not in refs:
            return None
        return refs["n_up"] - h, settings.n - 1.0

    def consensus(self, f: Array, u: Inputs, mask: Mapping[str, Array], refs: Mapping[str, float],
                  settings: TclSettings, dt: float) -> Array:
        """f after dt of (3.14); all-to-all solved exactly around the conserved mean f̄."""
        if "f_mean" not in refs:
            return f
        return m.consensus_all_to_all(f, refs["f_mean"], settings.weight * settings.n, dt)

    # -- the contract ------------------------------------------------------------------------------------------
    def step(
        self, x: Array, u: Inputs, mask: Mapping[str, Array], refs: Mapping[str, float], p: Mapping[str, Array],
        settings: TclSettings, t: float, dt: float,
    ) -> Array:
        out = x.copy()
        temp, s, phase = x[:, T], x[:, S], x[:, PHASE]
        thermal = (p["rc"], p["pr"], p["t_a"], p["t_min"], p["t_max"])
        if settings.model == "thermostat":
            out[:, T], out[:, S] = m.thermostat_step(temp, s, *thermal, dt)
            out[:, PHASE] = m.thermostat_phase(out[:, T], out[:, S], *thermal, p["duty"])
            return out
        out[:, T] = m.temperature_step(temp, s, p["rc"], p["pr"], p["t_a"], dt)
        alpha = self.alpha(refs, settings)
        if settings.model == "kuramoto":
            counts = self.neighbours_up(m.heaviside(np.sin(phase)), u, mask, refs, settings)
            lagged = m.heaviside(np.sin(phase + alpha + p["alpha_offset"]))
            count = 0.0 if counts is None else m.discordant_count(lagged, *counts)
            out[:, PHASE], rate = m.kuramoto_step(phase, p["omega"], settings.coupling, count, dt)
            out[:, F] = rate / m.TWO_PI
        else:
            f_new = self.consensus(x[:, F], u, mask, refs, settings, dt)
            offset = p["psi"] + alpha * p["rank"]
            if settings.integrated:
                out[:, AUX] = np.mod(x[:, AUX] + math.pi * (x[:, F] + f_new) * dt, m.TWO_PI)
                out[:, PHASE] = np.mod(out[:, AUX] + offset, m.TWO_PI)
            else:
                out[:, AUX] = 0.0
                out[:, PHASE] = m.averaging_phase(f_new, t + dt, offset)
            out[:, F] = f_new
        out[:, S] = m.switching(out[:, PHASE], p["s0"])
        return out

    @staticmethod
    def alpha(refs: Mapping[str, float], settings: TclSettings) -> float:
        """α of this step: the utility's, else the fallback when the signal is lost, else the scenario's."""
        kuramoto = settings.model == "kuramoto"
        if "alpha" in refs:
            return refs["alpha"]
        if refs.get("utility", 1.0) == 0.0:
            return settings.fallback_alpha if kuramoto else m.TWO_PI / settings.n
        return settings.alpha if kuramoto else settings.spacing

    def fields(self, x: Array, p: Mapping[str, Array]) -> Published:
        return {"state": {"T": x[:, T], "s": x[:, S], "phase": x[:, PHASE], "f": x[:, F],
                          "h": m.heaviside(np.sin(x[:, PHASE]))}}

    def utility(self, scenario, population: Population) -> TclUtility:
        names = set(scenario.refs) | {k for e in scenario.timeline for k in e.set}
        return TclUtility(self.config(scenario), population, scenario.run.dt, mean_field=not self.coupled,
                          load_following="demand" in names)

    def metrics(self, series: Series, population: Population) -> dict[str, float]:
        settings = population.settings
        assert isinstance(settings, TclSettings)
        return run_metrics(series, population.params, settings)

    def tracking(self, series: Series, population: Population) -> Tracking | None:
        settings = population.settings
        assert isinstance(settings, TclSettings)
        return run_tracking(series, population.params, settings)

    def phases(self, series: Series, population: Population) -> list[dict[str, object]]:
        settings = population.settings
        assert isinstance(settings, TclSettings)
        return run_phases(series, population.params, settings)


FAMILY = TclFamily()
