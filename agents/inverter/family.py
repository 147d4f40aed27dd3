"""Microgrid inverters as agents: droop primary control with DAPI, RADAPI or CAPI secondary control (thesis ch. 2).

Channels (docs/architecture.md §1–2):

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
`inverter_model.rk4_step`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from pydantic import BaseModel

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
from gridswarm.agents.inverter.params import CONTROLS, InverterParams
from gridswarm.errors import ConfigError
from gridswarm.family import Array, Inputs, Population, Published
from gridswarm.graphs import adjacency
from gridswarm.names import agent_id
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


def params_of(scenario) -> InverterParams:
    return InverterParams.model_validate(scenario.family_params())


def network_of(p: InverterParams) -> Network:
    return build(p.n, p.per_inverter("E"), p.E_load, p.per_inverter("X"), list(p.lines))


def initial_state(p: InverterParams, net: Network, graph: Array) -> Array:
    """(N, 5 + N) rows: the controller's steady state at P_load (restored frequency with a common Ω for the
    secondary controllers, the droop deviation without), or a flat start."""
    n = p.n
    m, p_star = p.per_inverter("m"), p.per_inverter("P_star")
    x = np.zeros((n, C + n + 2))
    cols = columns(n)
    if p.Omega0:
        omega_sec = np.asarray(p.Omega0, float)
    elif p.control == "none":
        omega_sec = np.zeros(n)
    else:
        omega_sec = np.full(n, (p.P_load - p_star.sum()) / (1.0 / m).sum())
    x[:, OMEGA] = omega_sec
    x[:, cols["c"]] = p.c * graph
    if p.start == "flat":
        theta = np.zeros(n)
        x[:, cols["P"]] = injections(theta, np.tile(theta, (n, 1)), net.b, net.b_load,
                                     load_angle(np.tile(theta, (n, 1)), net.b_load, p.P_load))
        return x
    omega, power = droop_share(m, p_star, omega_sec, p.P_load)
    x[:, THETA] = angles_for(net, power)
    x[:, W] = omega
    x[:, cols["P"]] = power
    x[:, cols["out"]] = omega
    return x


class InverterFamily:
    name: ClassVar[str] = "inverter"
    channels: ClassVar[Mapping[str, MessageType]] = {"phys": PHYS, "cyber": CYBER}
    coupled: ClassVar[Mapping[str, tuple[str, ...]]] = {"phys": ("theta", "omega"), "cyber": ("Omega", "y")}
    physical: ClassVar[frozenset[str]] = frozenset({"phys"})
    Params: ClassVar[type[BaseModel]] = InverterParams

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
        x0 = initial_state(p, net, graph)

        def full(v: float) -> Array:  # a scalar parameter, one row per agent
            return np.full(n, v, dtype=float)

        k_capi = p.k_capi if p.k_capi is not None else float(p.per_inverter("k").mean())
        return Population(
            ids=tuple(agent_id(self.name, i + 1) for i in range(n)),
            params={
                "index": np.arange(n), "seed": np.full(n, scenario.run.seed, dtype=np.int64),
                "control": full(CONTROLS.index(p.control)), "network_output": full(p.output == "network"),
                "m": p.per_inverter("m"), "P_star": p.per_inverter("P_star"), "tau": full(p.tau),
                "k": p.k_effective(), "k_capi": full(k_capi), "gamma": full(p.gamma), "delta": full(p.delta),
                "c_min": full(p.c_min), "sigma": full(p.sigma), "P_load": full(p.P_load),
                "graph": graph.astype(float), "b": net.b, "b_load": np.tile(net.b_load, (n, 1)),
                "theta0": np.tile(x0[:, THETA], (n, 1)),
            },
            x0=x0,
            listens={"phys": net.listens(), "cyber": cyber},
        )

    def step(
        self, x: Array, u: Inputs, mask: Mapping[str, Array], refs: Mapping[str, float], p: Mapping[str, Array],
        t: float, dt: float,
    ) -> Array:
        n, n_all = x.shape[0], p["b"].shape[1]
        rows, own = np.arange(n), p["index"].astype(int)
        control = CONTROLS[int(p["control"][0])]
        if control == "capi" and "Omega" in refs:
            x = x.copy()
            x[:, OMEGA] = refs["Omega"]
        y = None
        if control in ("dapi", "radapi") and p["network_output"][0]:
            heard = mask["cyber"][rows, own]
            y = np.where(heard, np.broadcast_to(u["cyber"]["y"], (n, n_all))[rows, own], 0.0)  # unheard: no action
        graph = p["graph"] > 0
        held = Held(
            theta_all=np.where(mask["phys"], u["phys"]["theta"], p["theta0"]),  # unheard yet: the initial angle
            omega_all=np.where(mask["phys"], u["phys"]["omega"], 0.0),
            own=own,
            omega_nb=u["cyber"]["Omega"],
            heard=graph & mask["cyber"],
            y=y,
            d=disturbance(int(p["seed"][0]), own, round(t / dt) + 1, p["sigma"]),
            p_load=float(refs.get("P_load", p["P_load"][0])),
        )
        law = Law(
            control=control, m=p["m"], p_star=p["P_star"], tau=p["tau"], k=p["k"], gamma=p["gamma"],
            delta=p["delta"], c_min=p["c_min"], b_rows=p["b"], b_load_own=p["b_load"][rows, own],
            b_load_all=p["b_load"][0], adj=graph,
        )
        return rk4_step(x, held, law, dt)

    def fields(self, x: Array, p: Mapping[str, Array]) -> Published:
        cols = columns(p["b"].shape[1])
        return {
            "phys": {"theta": x[:, THETA], "omega": x[:, cols["out"]], "P": x[:, cols["P"]]},
            "cyber": {"Omega": x[:, OMEGA], "y": x[:, cols["out"]], "c": x[:, cols["c"]]},
        }

    def utility(self, scenario, population: Population) -> CapiUtility | None:
        if CONTROLS[int(population.params["control"][0])] != "capi":
            return None  # DAPI/RADAPI: the coordinator relays the load timeline only
        return CapiUtility(k=float(population.params["k_capi"][0]), dt=scenario.run.dt)


FAMILY = InverterFamily()
