"""The utility coordinator of the TCL families (Figure 3.2): aggregate, mean-field service, DelayC, load following.

Each step it sees every TCL's published fields of step k−1 and returns the references of step k:

* ``P_agg`` (kW) = Σ P_i η_i s_i, and ``measured``: the tracked quantity (peak or rms of P_agg over the last
  window) as a fraction of the synchronized ensemble's;
* the mean-field aggregates of the all-to-all family — ``n_up`` = #{j : H(sin φ_j) = 1} for the Boolean coupling
  (3.6), ``f_mean`` = mean f_j for the consensus (3.14) — so each TCL needs one number, not N − 1 neighbours;
* ``alpha``: when the timeline sets a ``demand`` (fraction of the synchronized peak/rms), DelayC maps it to α,
  optionally trimmed by an integral of (demand − measured) outside a dead band (the feedback of Figure 3.2).
  With ``utility = 0`` (the signal lost) no α is sent and every TCL falls back to minimizing load (§3.3.5).

It keeps the history of P_agg by step, so it is a deterministic function of the fields published in steps 0…k−1; the
engine and the coordinator each call it once per step in order, and agree exactly.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from gridswarm.agents.tcl import delayc as dc
from gridswarm.agents.tcl.params import TclParams, TclSettings
from gridswarm.family import Population, Published


class TclUtility:
    def __init__(self, cfg: TclParams, pop: Population, dt: float, mean_field: bool, load_following: bool) -> None:
        settings = pop.settings
        assert isinstance(settings, TclSettings)
        self.cfg = cfg
        self.dt = dt
        self.mean_field = mean_field
        self.power = pop.params["power"] * pop.params["eta"]
        self.track = settings.track
        self.reference = dc.synchronized_reference(self.power, pop.params["s0"], self.track)
        self.window = dc.window_steps(settings.window_s, dt)
        self.history: dict[int, float] = {}
        self.trim: dict[int, float] = {0: 0.0}
        self.delayc = build_delayc(cfg, pop, dt) if load_following else None

    def measured(self, k: int) -> float:
        """Tracked quantity over the steps k−window…k−1 (fewer at the start), as a fraction of the reference."""
        window = np.array([self.history[j] for j in range(max(0, k - self.window), k) if j in self.history])
        return float(dc.measure(window, self.track)) / self.reference if window.size else 1.0

    def refs(self, k: int, t: float, published: Published, refs: Mapping[str, float]) -> dict[str, float]:
        state = published["state"]
        out = dict(refs)
        self.history[k - 1] = float((self.power * state["s"]).sum())
        out["P_agg"] = self.history[k - 1]
        out["measured"] = self.measured(k)
        if self.mean_field:
            out["n_up"] = float(state["h"].sum())
            out["f_mean"] = float(state["f"].mean())
        online = refs.get("utility", 1.0) != 0.0
        if self.delayc is not None and "demand" in refs and online:
            out["alpha"] = self.delayc.alpha_for(refs["demand"] + self._trim(k, refs["demand"], out["measured"]))
        if not online:
            out.pop("alpha", None)  # lost signal: the TCLs fall back on their own
        return out

    def _trim(self, k: int, demand: float, measured: float) -> float:
        ucfg = self.cfg.utility
        if k not in self.trim:
            error = demand - measured
            previous = self.trim.get(k - 1, 0.0)
            step = ucfg.trim_gain * error if abs(error) > ucfg.trim_deadband else 0.0
            self.trim[k] = float(np.clip(previous + step, -1.0, 1.0))
        return self.trim[k]


def build_delayc(cfg: TclParams, pop: Population, dt: float) -> dc.DelayC:
    """The map the utility inverts: the thesis's pair map, or one simulated with the population's own model."""
    ucfg, n = cfg.utility, pop.n
    settings = pop.settings
    assert isinstance(settings, TclSettings)
    rows = list(range(min(n, ucfg.map_n)))
    p = pop.rows(rows)
    if ucfg.map == "pair" or cfg.model == "thermostat":
        alphas = np.linspace(0.0, math.pi, ucfg.map_points)
        values = dc.pair_map(float(np.mean(p["duty"])), alphas, ucfg.track)
        return dc.DelayC(alphas, values, ucfg.track)
    alphas = dc.alpha_grid(cfg.model, n, ucfg.map_points)
    if cfg.model == "averaging":
        return dc.DelayC(alphas, dc.averaging_map(p, alphas, ucfg.track, n), ucfg.track)
    period = float(np.mean(2 * math.pi / p["omega"]))
    steps = max(1, round(ucfg.map_periods * period / dt))
    window = max(1, min(steps, round(period / dt)))
    # the steady state, not this run's start: every α from the same seeded random phases
    phase0 = np.random.default_rng(0).uniform(0.0, 2 * math.pi, len(rows))
    values = dc.kuramoto_map(p, settings.coupling, phase0, alphas, ucfg.track, n, dt, steps, window)
    return dc.DelayC(alphas, values, ucfg.track)
