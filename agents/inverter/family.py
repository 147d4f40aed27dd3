"""Microgrid inverters as agents: droop primary control with DAPI, RADAPI or CAPI secondary control (thesis ch. 2).

Channels:

- ``phys`` — θ_i, ω_i, P_i: what the power flow couples. Every inverter on the load bus needs every other's
  angle; impairments never touch it unless a rule names it (``physical``).
- ``cyber`` — Ω_i, y_i and the row c_i· of coupling gains: what the secondary controllers share. DAPI/RADAPI
  controllers use their graph neighbours' Ω_j (and, with ``output = "network"``, their own y_i, which then
  travels the network like any controller input, so delay or corruption of the "output channel" reaches it).
  ``c`` is published for the record only — no controller reads another's gains — as an array of N values
  (zeros off the graph); that is why shard batches (``launch.batch``) are refused for this family.
- CAPI inverters listen to no one on ``cyber``: the coordinator's `CapiUtility` averages every y_i of the
  previous step and broadcasts the integral action as the reference ``Omega``.

References: ``P_load`` (pu) — the switching load of Figure 2.5(a) on the timeline; ``Omega`` (CAPI only).
Evaluation order inside a step: references → disturbance d_i(step) → held inputs → one RK4 step of
`gridswarm.agents.inverter.model.rk4_step`.

Metrics (`InverterFamily.metrics`, the three of §2.4.1.1 via `gridswarm.agents.inverter.metrics`), measured on the
window from the first load step to the next change of ``P_load`` (the whole run if the load never changes):
``frequency_s`` / ``consensus_s`` / ``sharing_s`` settling times (s; NaN: never settled in the window),
``effort`` Σ_i ∫|Ω̇_i| dt (rad/s), and at the end of the run (mean over its last tenth) ``frequency_final``
max_i |ω_i − ω_0| (rad/s) and ``sharing_final`` max_ij m_i P_i / (m_j P_j) − 1.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from pydantic import BaseModel

from gridswarm.agents.inverter.metrics import run_metrics
from gridswarm.agents.inverter.model import (
    OMEGA,
    THETA,
    C,
    Held,
    Law,
    W,
    capi_update,
    columns,
    disturbance,
    rk4_step,
)
from gridswarm.agents.inverter.network import Network, angles_for, build, droop_share, injections, load_angle
from gridswarm.agents.inverter.params import Control, InverterParams
from gridswarm.errors import ConfigError
from gridswarm.family import Array, Family, Inputs, Population, Published, Settings
from gridswarm.graphs import adjacency
from gridswarm.names import agent_id
from gridswarm.series import Series
from gridswarm.timeline import refs_at
from gridswarm.wire import Field as WireField
from gridswarm.wire import MessageType, register

PHYS = register(
    MessageType(
        "inverter.phys",
        {
            "theta": WireField("float", lo=-math.pi, hi=math.pi, doc="θ_i, rad, in the frame rotating at ω_0"),
            "omega": WireField("float", doc="ω_i − ω_0 = θ̇_i, rad/s (disturbance included)"),
            "P": WireField("float", doc="active power injected P_i, pu"),
        },
        "Power angle, frequency deviation and power of one inverter after a step.",
    )
)
CYBER = register(
    MessageType(
        "inverter.cyber",
        {
            "Omega": WireField("float", doc="secondary control input Ω_i, rad/s"),
            "y": WireField("float", doc="measured output y_i = ω_i − ω_0, rad/s"),
            "c": WireField("floats", lo=0.0, doc="coupling gains c_ij to every inverter j (0 off the graph)"),
        },
        "Secondary-control variables of one inverter after a step.",
    )
)


@dataclass(frozen=True)
class CapiUtility:
    """The centralized averaging integrator [57], run by the coordinator on the previous step's board."""

    k: float
    dt: float

    def refs(self, k: int, t: float, published: Published, refs: Mapping[str, float]) -> dict[str, float]:
        cyber = published["cyber"]
        return {**refs, "Omega": capi_update(cyber["Omega"], cyber["y"], self.k, self.dt)}


@dataclass(frozen=True, eq=False)
class InverterSettings(Settings):
    """What the scenario fixes for every inverter: the secondary control law, where a DAPI/RADAPI controller
    reads its output, the disturbance's seed, CAPI's integrator time constant (s), the load at t = 0 (pu), and
    the microgrid's load-bus couplings b_Lj (N,) and initial angles θ_j(0) (N,) that every row needs of all."""

    control: Control
    network_output: bool
    seed: int
    k_capi: float
    P_load: float
    b_load: Array
    theta0: Array


def params_of(scenario) -> InverterParams:
    return InverterParams.model_validate(scenario.family_params())


def network_of(p: InverterParams) -> Network:
    return build(p.n, p.per_inverter("E"), p.E_load, p.per_inverter("X"), list(p.lines))


def initial_state(p: InverterParams, net: Network, graph: Array, p_load: float) -> Array:
    """(N, 5 + N) rows: the controller's steady state at the load ``p_load`` in force at t = 0 (pu; restored
    frequency with a common Ω for the secondary controllers, the droop deviation without), or a flat start."""
    n = p.n
    m, p_star = p.per_inverter("m"), p.per_inverter("P_star")
    x = np.zeros((n, C + n + 2))
    cols = columns(n)
    if p.Omega0:
        omega_sec = np.asarray(p.Omega0, float)
    elif p.control == "none":
        omega_sec = np.zeros(n)
    else:
        omega_sec = np.full(n, (p_load - p_star.sum()) / (1.0 / m).sum())
    x[:, OMEGA] = omega_sec
    x[:, cols["c"]] = p.c * graph
    if p.start == "flat":
        theta = np.zeros(n)
        x[:, cols["P"]] = injections(theta, np.tile(theta, (n, 1)), net.b, net.b_load,
                                     load_angle(np.tile(theta, (n, 1)), net.b_load, p_load))
        return x
    omega, power = droop_share(m, p_star, omega_sec, p_load)
    x[:, THETA] = angles_for(net, power)
    x[:, W] = omega
    x[:, cols["P"]] = power
    x[:, cols["out"]] = omega
    return x


class InverterFamily(Family[InverterSettings]):
    name: ClassVar[str] = "inverter"
    channels: ClassVar[Mapping[str, MessageType]] = {"phys": PHYS, "cyber": CYBER}
    coupled: ClassVar[Mapping[str, tuple[str, ...]]] = {"phys": ("theta", "omega"), "cyber": ("Omega", "y")}
    physical: ClassVar[frozenset[str]] = frozenset({"phys"})
    Params: ClassVar[type[BaseModel]] = InverterParams
    metric_names: ClassVar[tuple[str, ...]] = (
        "frequency_s", "consensus_s", "sharing_s", "effort", "frequency_final", "sharing_final")
    default_metric: ClassVar[str | None] = "frequency_s"

    def population(self, scenario) -> Population:
        p = params_of(scenario)
        if scenario.launch.batch:
            raise ConfigError(scenario.source, [("launch.batch", "the inverter family publishes its gains c as an "
                                                 "array, which shard batches cannot carry; set it to false")])
        n = p.n
        net = network_of(p)
        graph = adjacency(n, p.graph, p.edges)
        distributed = p.control in ("dapi", "radapi")
        cyber = graph & distributed
        if distributed and p.output == "network":
            cyber = cyber | np.eye(n, dtype=bool)  # the own output comes back over the network
        # the reference in force at t = 0 overrides [inverter] P_load, so the start is its equilibrium (no step at 0)
        p_load = float(refs_at(scenario, 0.0).get("P_load", p.P_load))
        x0 = initial_state(p, net, graph, p_load)

        def full(v: float) -> Array:  # a scalar parameter, one row per agent
            return np.full(n, v, dtype=float)

        k_capi = p.k_capi if p.k_capi is not None else float(p.per_inverter("k").mean())
        return Population(
            ids=tuple(agent_id(self.name, i + 1) for i in range(n)),
            params={
                "index": np.arange(n), "m": p.per_inverter("m"), "P_star": p.per_inverter("P_star"),
                "tau": full(p.tau), "k": p.k_effective(), "gamma": full(p.gamma), "delta": full(p.delta),
                "c_min": full(p.c_min), "sigma": full(p.sigma), "graph": graph.astype(float), "b": net.b,
            },
            x0=x0,
            listens={"phys": net.listens(), "cyber": cyber},
            settings=InverterSettings(
                control=p.control, network_output=p.output == "network", seed=scenario.run.seed, k_capi=k_capi,
                P_load=p_load, b_load=net.b_load, theta0=x0[:, THETA].copy(),
            ),
        )

    def step(
        self, x: Array, u: Inputs, mask: Mapping[str, Array], refs: Mapping[str, float], p: Mapping[str, Array],
        settings: InverterSettings, t: float, dt: float,
    ) -> Array:
        n, n_all = x.shape[0], p["b"].shape[1]
        rows, own = np.arange(n), p["index"].astype(int)
        control = settings.control
        if control == "capi" and "Omega" in refs:
            x = x.copy()
            x[:, OMEGA] = refs["Omega"]
        y = None
        if control in ("dapi", "radapi") and settings.network_output:
            heard = mask["cyber"][rows, own]
            y = np.where(heard, np.broadcast_to(u["cyber"]["y"], (n, n_all))[rows, own], 0.0)  # unheard: no action
        graph = p["graph"] > 0
        held = Held(
            theta_all=np.where(mask["phys"], u["phys"]["theta"], settings.theta0),  # unheard yet: the initial angle
            omega_all=np.where(mask["phys"], u["phys"]["omega"], 0.0),
            own=own,
            omega_nb=u["cyber"]["Omega"],
            heard=graph & mask["cyber"],
            y=y,
            d=disturbance(settings.seed, own, round(t / dt) + 1, p["sigma"]),
            p_load=float(refs.get("P_load", settings.P_load)),
        )
        law = Law(
            control=control, m=p["m"], p_star=p["P_star"], tau=p["tau"], k=p["k"], gamma=p["gamma"],
            delta=p["delta"], c_min=p["c_min"], b_rows=p["b"], b_load_own=settings.b_load[own],
            b_load_all=settings.b_load, adj=graph,
        )
        return rk4_step(x, held, law, dt)

    def fields(self, x: Array, p: Mapping[str, Array]) -> Published:
        cols = columns(p["b"].shape[1])
        return {
            "phys": {"theta": x[:, THETA], "omega": x[:, cols["out"]], "P": x[:, cols["P"]]},
            "cyber": {"Omega": x[:, OMEGA], "y": x[:, cols["out"]], "c": x[:, cols["c"]]},
        }

    def utility(self, scenario, population: Population) -> CapiUtility | None:
        settings = population.settings
        assert isinstance(settings, InverterSettings)
        if settings.control != "capi":
            return None  # DAPI/RADAPI: the coordinator relays the load timeline only
        return CapiUtility(k=settings.k_capi, dt=scenario.run.dt)

    def metrics(self, series: Series, population: Population) -> dict[str, float]:
        settings = population.settings
        assert isinstance(settings, InverterSettings)
        return run_metrics(series, population.params["m"], settings.P_load)


FAMILY = InverterFamily()
