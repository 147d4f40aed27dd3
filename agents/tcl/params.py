"""Scenario parameters of the TCL families and the population they build (thesis Table 3.1, Tables 3.2/3.3).

Units: the scenario states each value in the thesis's unit (hours for Table 3.1, Hz and seconds for §3.5); the
population holds everything in seconds, because the runtime's ``run.dt`` is seconds of simulated time. So a
scenario with ``dt = 18`` steps 0.005 h, and ``speed = 3600`` runs one simulated hour per wall second.

State of one TCL (one row of x): ``T`` °C, ``s`` ∈ {0, 1}, ``phase`` rad (the phase that sets s), ``f`` Hz (the
switching frequency: φ̇/2π for the phase model, the consensus variable f_i of (3.14), the natural one for the
hybrid model), ``aux`` (the integrated averaging phase without α; unused otherwise).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from gridswarm.agents.tcl import models as m
from gridswarm.family import Settings

HOUR = 3600.0  # s
T, S, PHASE, F, AUX = range(5)  # state columns
Model = Literal["thermostat", "kuramoto", "averaging"]
Track = Literal["peak", "rms"]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class UnitParams(_Strict):
    """One TCL, either by its physics (Table 3.1) or by its switching statistics (Tables 3.2/3.3)."""

    spec: Literal["physical", "switching"] = Field(
        "physical", description="physical: R, C, P give duty and ω by (3.10); switching: duty and f give R·C, P·R")
    ambient_c: float = Field(32.0, description="T_a, °C (Table 3.1)")
    setpoint_c: float = Field(20.0, description="T_s, °C; 20 gives Table 3.1's 42.9 % (14 kW) and 50 % (12 kW)")
    deadband_c: float = Field(0.5, gt=0, description="δ, °C; T_min,max = T_s ∓ δ/2")
    resistance: float = Field(2.0, gt=0, description="R, °C/kW (physical spec)")
    capacitance: float = Field(10.0, gt=0, description="C, kWh/°C (physical spec); R·C in hours")
    power_kw: float = Field(14.0, gt=0, description="P, kW drawn while ON")
    efficiency: float = Field(1.0, gt=0, le=1, description="η, performance ratio in P_agg = Σ P η s")
    freq_spread: float = Field(0.0, ge=0, lt=0.5, description="physical spec: ω_i = ω·U(1 ∓ spread) via R·C")
    omega_rad_h: float | None = Field(None, gt=0, description="override ω of the phase models, rad/h")
    duty: tuple[float, float] = Field((0.452, 0.452), description="switching spec: duty range (uniform), 0…1")
    freq_hz: tuple[float, float] = Field((0.0031, 0.0031), description="switching spec: f range (uniform), Hz")

    @model_validator(mode="after")
    def _feasible(self) -> UnitParams:
        t_min, t_max = self.setpoint_c - self.deadband_c / 2, self.setpoint_c + self.deadband_c / 2
        if self.ambient_c <= t_max:
            raise ValueError("ambient_c must exceed T_s + δ/2, or an OFF TCL never warms to its upper threshold")
        if self.spec == "physical" and self.ambient_c - self.power_kw * self.resistance >= t_min:
            raise ValueError("P·R too small: an ON TCL never cools to T_s − δ/2 (raise power_kw or resistance)")
        if not (0 < self.duty[0] <= self.duty[1] < 1 and 0 < self.freq_hz[0] <= self.freq_hz[1]):
            raise ValueError("duty needs 0 < lo ≤ hi < 1 and freq_hz 0 < lo ≤ hi")
        return self


class KuramotoParams(_Strict):
    """Boolean Kuramoto phase model (3.6)/(3.8)."""

    coupling: float = Field(0.267, ge=0, description="K, rad/h per discordant neighbour (Table 3.1, read as rad/h)")
    coupling_scale: Literal["per_neighbour", "per_n"] = Field(
        "per_neighbour", description="per_n: K = coupling/N (the ε/N of (3.3)), so K·N stays fixed as N grows")
    alpha: float = Field(math.pi / 2, ge=-math.pi, le=math.pi, description="α_ij, rad, when no reference sets it")
    alpha_offsets: list[float] = Field(default_factory=list, description="per-agent α_i added to α, rad (or empty)")
    fallback_alpha: float = Field(math.pi / 4, ge=-math.pi, le=math.pi,
                                  description="α a TCL uses when the utility's signal is lost (minimizes load)")


class AveragingParams(_Strict):
    """Distributed averaging model (3.14)/(3.15)."""

    weight: float = Field(0.06, ge=0, description="W, 1/s per neighbour (Figure 3.15)")
    weight_scale: Literal["per_neighbour", "per_n"] = Field("per_neighbour", description="per_n: W/N")
    phase: Literal["literal", "integrated"] = Field(
        "literal", description="literal (3.15): 2π f_i t + α_i; integrated: ∫2π f_i dt + α_i")
    spacing: float | None = Field(None, ge=0, le=2 * math.pi,
                                  description="α between consecutive TCLs, rad; None: 2π/N (the splay)")


class UtilityParams(_Strict):
    """The utility coordinator: aggregate, DelayC (reference → α) and load following (Figure 3.2)."""

    track: Track = Field("peak", description="quantity followed: peak or rms of P_agg over a window")
    window_s: float | None = Field(None, gt=0, description="measuring window, s; None: one nominal period")
    map: Literal["ensemble", "pair"] = Field(
        "ensemble", description="DelayC map: simulated with this population's model, or the thesis's pair (Fig 3.12)")
    map_points: int = Field(33, ge=3, le=721, description="α samples of the map over its range")
    map_periods: float = Field(30.0, gt=0, description="nominal periods simulated per α for the ensemble map")
    map_n: int = Field(64, ge=2, le=4096, description="TCLs simulated for the ensemble map (the first ones)")
    trim_gain: float = Field(0.0, ge=0, le=1, description="integral trim of the demand per step, 1 (0: feed-forward)")
    trim_deadband: float = Field(0.02, ge=0, description="no trim while |demand − measured| is below this fraction")


class TclParams(_Strict):
    n: int = Field(4, ge=1, le=100_000, description="number of TCLs")
    model: Model = Field("kuramoto", description="thermostat (3.1), kuramoto (3.8) or averaging (3.15)")
    initial: Literal["random", "synchronized"] = Field("random", description="initial phases")
    initial_phase: float = Field(1.0, description="synchronized start: common phase, rad")
    initial_spread: float = Field(0.0, ge=0, description="synchronized start: ± uniform spread, rad")
    unit: UnitParams = UnitParams()
    kuramoto: KuramotoParams = KuramotoParams()
    averaging: AveragingParams = AveragingParams()
    utility: UtilityParams = UtilityParams()

    @model_validator(mode="after")
    def _offsets(self) -> TclParams:
        if self.kuramoto.alpha_offsets and len(self.kuramoto.alpha_offsets) != self.n:
            raise ValueError(f"kuramoto.alpha_offsets needs {self.n} values (one per TCL) or none")
        return self


@dataclass(frozen=True, eq=False)
class TclSettings(Settings):
    """What the scenario fixes for every TCL of a population (times in seconds, angles in rad)."""

    model: Model
    n: int  # N: the all-to-all sums run over the N − 1 others
    coupling: float  # K of (3.6), rad/s per discordant neighbour (already /N if the scenario scales it so)
    alpha: float  # Kuramoto lag α of (3.6) while no reference sets one
    fallback_alpha: float  # the lag a Kuramoto TCL takes when the utility's signal is lost (§3.3.5)
    weight: float  # W of (3.14), 1/s per neighbour (already /N if the scenario scales it so)
    spacing: float  # averaging: α between consecutive TCLs in (3.15)
    integrated: bool  # averaging: the phase ∫ 2π f_i dt + α_i instead of the literal 2π f_i t + α_i
    track: Track  # what the utility follows: the peak or the rms of P_agg over a window
    window_s: float  # that window, s


def _draw(rng: np.random.Generator, lo_hi: tuple[float, float], n: int) -> np.ndarray:
    lo, hi = lo_hi
    return np.full(n, lo) if lo == hi else rng.uniform(lo, hi, n)


def build_params(cfg: TclParams, seed: int) -> tuple[dict[str, np.ndarray], TclSettings, np.ndarray]:
    """Per-row parameters and the settings (all in seconds) and the initial state x0 (n, 5) of a population."""
    n, u = cfg.n, cfg.unit
    rng = np.random.default_rng(seed)
    full = lambda v: np.full(n, float(v))  # noqa: E731  # one value for every row
    t_a, t_min, t_max = full(u.ambient_c), full(u.setpoint_c - u.deadband_c / 2), full(u.setpoint_c + u.deadband_c / 2)
    if u.spec == "physical":
        ratio = rng.uniform(1 - u.freq_spread, 1 + u.freq_spread, n) if u.freq_spread else np.ones(n)
        rc, pr = full(u.resistance * u.capacitance * HOUR) / ratio, full(u.power_kw * u.resistance)
        duty = m.duty_cycle(rc, pr, t_a, t_min, t_max)
        omega = m.natural_frequency(rc, pr, t_a, t_min, t_max)
    else:
        duty, freq = _draw(rng, u.duty, n), _draw(rng, u.freq_hz, n)
        rc, pr = m.thermal_from_switching(duty, freq, t_a, t_min, t_max)
        omega = m.TWO_PI * freq
    if u.omega_rad_h is not None:
        omega = full(u.omega_rad_h / HOUR)
    if cfg.initial == "random":
        phase0 = rng.uniform(0.0, m.TWO_PI, n)
    else:
        phase0 = cfg.initial_phase + rng.uniform(-cfg.initial_spread, cfg.initial_spread, n)
    k, a = cfg.kuramoto, cfg.averaging
    coupling = k.coupling / HOUR / (n if k.coupling_scale == "per_n" else 1)
    weight = a.weight / (n if a.weight_scale == "per_n" else 1)
    spacing = m.TWO_PI / n if a.spacing is None else a.spacing
    params = {
        "rank": np.arange(n, dtype=float), "rc": rc, "pr": pr, "t_a": t_a, "t_min": t_min, "t_max": t_max,
        "duty": duty, "s0": m.bias(duty), "power": full(u.power_kw), "eta": full(u.efficiency), "omega": omega,
        "alpha_offset": np.asarray(k.alpha_offsets or np.zeros(n), dtype=float), "psi": np.mod(phase0, m.TWO_PI),
    }
    nominal_period = float(np.mean(2 * math.pi / omega))
    settings = TclSettings(
        model=cfg.model, n=n, coupling=coupling, alpha=k.alpha, fallback_alpha=k.fallback_alpha, weight=weight,
        spacing=spacing, integrated=a.phase == "integrated", track=cfg.utility.track,
        window_s=cfg.utility.window_s or nominal_period,
    )
    return params, settings, initial_state(params, settings, phase0)


def initial_state(p: dict[str, np.ndarray], settings: TclSettings, phase0: np.ndarray) -> np.ndarray:
    """x0: the thermal state consistent with each TCL's starting phase, so every model starts on its cycle."""
    n = phase0.shape[0]
    x0 = np.zeros((n, 5))
    model = settings.model
    if model == "averaging":  # (3.15) at t = 0 with α_i = ψ_i + rank·α; the integrated part (aux) starts at 0
        phase0 = np.mod(p["psi"] + settings.spacing * p["rank"], m.TWO_PI)
    x0[:, T], s = m.thermostat_state_at_phase(phase0, p["rc"], p["pr"], p["t_a"], p["t_min"], p["t_max"], p["duty"])
    x0[:, S] = s if model == "thermostat" else m.switching(phase0, p["s0"])
    x0[:, PHASE] = np.mod(phase0, m.TWO_PI)
    x0[:, F] = p["omega"] / m.TWO_PI
    return x0
