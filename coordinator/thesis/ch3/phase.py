"""Thesis ch. 3, §3.1–3.3: the hybrid thermostat, the single-TCL phase model, the Boolean Kuramoto ensemble,
heterogeneity, a congregation of N = 100, DelayC and load following — rows and figures (runs of `Runs`)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from gridswarm.agents.tcl import delayc as dc
from gridswarm.agents.tcl import metrics as cm
from gridswarm.agents.tcl import models as m
from gridswarm.circular import order_parameter
from gridswarm.coordinator.thesis.ch3 import figures as fig
from gridswarm.coordinator.thesis.ch3.runs import HOUR, Run, Runs
from gridswarm.coordinator.thesis.rows import Row, check
from gridswarm.family import family

PI_2 = math.pi / 2


def _rad_h(f_hz: float) -> float:
    return 2 * math.pi * HOUR * f_hz


def hybrid_and_single(out: Path, quick: bool, runs: Runs) -> list[Row]:
    """§3.1.1 / §3.3.1: Table 3.1's duty cycles and ω, the phase model (3.9) against the hybrid model (3.1)."""
    hours = 20 if quick else 60
    rows, by_model = [], {}
    for power in (14.0, 12.0):
        for model in ("thermostat", "kuramoto"):
            by_model[model, power] = runs("ch3_single", [f"tcl.model={model}", f"tcl.unit.power_kw={power}",
                                                       "run.dt=36", f"run.duration={hours * HOUR}"])
        hyb, pha = by_model["thermostat", power], by_model["kuramoto", power]
        d_h, d_p = cm.cycle_duty(hyb.s[:, 0]), cm.cycle_duty(pha.s[:, 0])
        rows.append(Row("§3.1.1 hybrid model (3.1), Table 3.1", f"duty cycle at P = {power:g} kW",
                        43.0 if power == 14 else 50.0, 100 * d_h, "T_s = 20 °C; s(t) every 36 s, over whole cycles",
                        "%", f"(3.10) cycle: {100 * hyb.pop.params['duty'][0]:.2f} %"))
        f_h, f_p = cm.dominant_frequency(hyb.s[:, 0], hyb.dt), cm.dominant_frequency(pha.s[:, 0], pha.dt)
        rows.append(check("§3.3.1 / Fig 3.9 single TCL", f"phase model (3.9) vs hybrid, P = {power:g} kW: duty",
                          100 * (d_p / d_h - 1), "ω from (3.10), s_0 from the hybrid duty", "% diff",
                          "equal by construction: the phase model is given the hybrid cycle's duty and ω; the "
                          "thesis: 'matches'", expected=0))
        rows.append(check("§3.3.1 / Fig 3.9 single TCL", f"phase model vs hybrid, P = {power:g} kW: FFT peak",
                          100 * (f_p / f_h - 1), "dominant |FFT| of s(t), 8× zero-padded", "% diff",
                          "equal by construction (ω from (3.10)); the thesis: 'matches'", expected=0))
    hyb = by_model["thermostat", 14.0]
    omega = _rad_h(1 / cm.mean_period(hyb.s[:, 0], hyb.dt))
    rows.append(Row("§3.3.1 single TCL", "natural frequency ω (3.10)", 2.15, omega,
                    "measured between ON switchings of (3.1)", "rad/h",
                    "the thesis runs (3.9) at 2.15 rad/h, half of (3.10)'s 4.31 for Table 3.1; ours uses (3.10)"))
    pha = by_model["kuramoto", 14.0]
    window = slice(0, round(6 * HOUR / hyb.dt))
    t = hyb.t_h[window]
    fig.lines(out / "fig3_01_06_single_tcl.png", [
        ("T (°C)", "hybrid (3.1) and phase model (3.9)", {"hybrid": (t, hyb.temp[window, 0]),
                                                          "phase model": (t, pha.temp[window, 0])}),
        ("s", "switching state", {"hybrid": (t, hyb.s[window, 0]), "phase model": (t, pha.s[window, 0] * 0.95)}),
    ], "Figures 3.1 / 3.6: one TCL, Table 3.1, P = 14 kW")
    fig.xy(out / "fig3_01b_portrait.png", {"hybrid": (hyb.temp[window, 0], hyb.s[window, 0])},
           "Figure 3.1b: phase portrait", "T (°C)", "s", marker=".")
    spectra = {}
    for model, r in (("hybrid (3.1)", hyb), ("phase model (3.9)", pha)):
        f, mag = cm.spectrum(r.s[:, 0], r.dt)
        spectra[model] = (f * HOUR, mag)
    fig.spectra(out / "fig3_09_fft.png", spectra, "Figure 3.9: FFT of s(t), P = 14 kW", fmax=4.0)
    return rows


def _classify(r1: float, r2: float) -> str:
    if r1 > 0.9:
        return "synchronized"
    if r2 > 0.9:
        return "anti-phase pairs"
    if r1 < 0.15 and r2 < 0.15:
        return "splay"
    return "other"


def _ensemble(runs: Runs, power: float, seed: int, hours: float, extra: list[str] | None = None) -> Run:
    return runs("ch3_ensemble", [f"tcl.unit.power_kw={power}", f"run.seed={seed}",
                                   f"run.duration={hours * HOUR}", *(extra or [])])


def ensemble_n4(out: Path, quick: bool, runs: Runs) -> list[Row]:
    """§3.3.2: N = 4, α = π/2, 50 % and 43 % duty; what the phases do, over several random starts."""
    rows = []
    seeds, hours = (range(2), 12) if quick else (range(8), 48)
    for power, duty, sec, omega_thesis in ((12.0, 50, "§3.3.2.1", 0.27), (14.0, 43, "§3.3.2.2", 0.55)):
        kinds, r2s, peaks, ratios = [], [], [], []
        for seed in seeds:
            r = _ensemble(runs, power, seed, hours)
            tail = r.tail(6)
            r1 = float(order_parameter(r.phase[tail]).mean())
            r2 = float(order_parameter(r.phase[tail], 2).mean())
            kinds.append(_classify(r1, r2))
            r2s.append(r2)
            peaks.append(float(r.p_agg[tail].max()))
            ratios.append(cm.dominant_frequency(r.s[tail, 0], r.dt) * 2 * math.pi / r.pop.params["omega"][0])
            if seed == 0:
                _ensemble_figures(out, r, duty)
        counts = ", ".join(f"{kinds.count(k)} {k}" for k in sorted(set(kinds)))
        exp = f"{sec} N = 4, {duty} % duty, α = π/2"
        rows += [
            Row(exp, "steady phase arrangement", "splay 2π/N", counts, f"{len(kinds)} random starts, {hours} h",
                "", "classified by R1 = |⟨e^{iφ}⟩| and R2 = |⟨e^{2iφ}⟩| over the last 6 h"),
            Row(exp, "R2 (splay 0, anti-phase pairs 1)", 0.0, float(np.mean(r2s)), "mean over starts", ""),
            Row(exp, "steady peak P_agg", "minimum", float(np.mean(peaks)), "mean over starts", "kW",
                f"the least possible is ⌈N·d⌉·P = {math.ceil(4 * duty / 100) * power:g} kW"),
            Row(exp, "switching frequency ω_FFT / ω", 1.0, float(np.mean(ratios)), "K = 0.267 rad/h", "",
                "the positive coupling speeds every TCL up (the thesis's §3.3.6 complaint)"),
        ]
        r = _ensemble(runs, power, 0, hours, [f"tcl.unit.omega_rad_h={omega_thesis}"])
        rows.append(Row(exp, "thesis ω_i (rad/h) → our ω_FFT", omega_thesis,
                        _rad_h(cm.dominant_frequency(r.s[r.tail(12), 0], r.dt)), "ω_i as printed, K = 0.267 rad/h",
                        "rad/h", f"the hybrid TCL of Table 3.1 switches at {_hyb_omega(power):.2f} rad/h"))
    return rows + _coupling_sweep(quick, runs)


def _hyb_omega(power: float) -> float:
    return float(m.natural_frequency(20.0, 2.0 * power, 32.0, 19.75, 20.25))


def _coupling_sweep(quick: bool, runs: Runs) -> list[Row]:
    """The independent check: N = 4, α = π/2 drifts towards two anti-phase pairs as K grows (fine step)."""
    rows = []
    seeds, hours = (range(1), 6) if quick else (range(2), 36)
    for k in (0.267, 1.0, 2.67):
        r2 = [float(order_parameter(r.phase[r.tail(3)], 2).mean())
              for r in (_ensemble(runs, 14.0, s, hours, [f"tcl.kuramoto.coupling={k}", "run.dt=3.6"]) for s in seeds)]
        rows.append(Row("§3.3.2 N = 4, α = π/2 (independent check)", f"R2 at K = {k:g} rad/h", None,
                        float(np.mean(r2)), f"dt = 3.6 s, {hours} h, {len(seeds)} start(s)", "",
                        "R2 → 1 is two anti-phase pairs, 0 the 2π/N splay; the thesis reports the splay"))
    return rows


def _ensemble_figures(out: Path, r: Run, duty: int) -> None:
    phi = r.phase
    unwrapped = np.unwrap(phi, axis=0)
    err = unwrapped.sum(axis=1, keepdims=True) - phi.shape[1] * unwrapped  # err_i = Σ_j (φ_j − φ_i) (Fig 3.7b)
    step = max(1, len(r.t_h) // 4000)
    t = r.t_h[::step]
    fig.circles(out / f"fig3_{7 if duty == 50 else 8:02d}a_circle.png",
                {"t = 0": phi[0], "t = end": phi[-1]}, f"Figure 3.{7 if duty == 50 else 8}a: N = 4, {duty} % duty")
    fig.lines(out / f"fig3_{7 if duty == 50 else 8:02d}bc_ensemble.png", [
        ("err(φ_i) (rad)", "Σ_j (φ_j − φ_i), unwrapped", {f"TCL {i + 1}": (t, err[::step, i]) for i in range(4)}),
        ("P_agg (kW)", "aggregate power", {"P_agg": (t, r.p_agg[::step])}),
    ], f"Figure 3.{7 if duty == 50 else 8}: N = 4, {duty} % duty, α = π/2")


def heterogeneous(out: Path, quick: bool, runs: Runs) -> list[Row]:
    """§3.3.3 / Fig 3.10: ±5 % natural frequencies — do the switching frequencies become one?"""
    hours = 24 if quick else 48
    r = _ensemble(runs, 12.0, 1, hours, ["tcl.unit.freq_spread=0.05"])
    first, last = slice(0, round(12 * HOUR / r.dt)), r.tail(12)
    f0 = np.array([1 / cm.mean_period(r.s[first, i], r.dt) for i in range(4)])
    f1 = np.array([1 / cm.mean_period(r.s[last, i], r.dt) for i in range(4)])
    spread = lambda f: 100 * float(np.ptp(f) / np.mean(f))  # noqa: E731
    fa, ma = cm.spectrum(r.s[first, 0], r.dt)
    fb, mb = cm.spectrum(r.s[last, 0], r.dt)
    fig.spectra(out / "fig3_10_heterogeneous_fft.png", {"first 12 h": (fa * HOUR, ma), "last 12 h": (fb * HOUR, mb)},
                "Figure 3.10: FFT of s_1(t), N = 4, ±5 % ω", fmax=4.0)
    return [Row("§3.3.3 heterogeneous N = 4, ±5 % ω", "spread of switching frequencies (max−min)/mean",
                "becomes homogeneous", spread(f1), f"last 12 h of {hours} h; first 12 h: {spread(f0):.2f} %", "%")]


def population(out: Path, quick: bool, runs: Runs) -> list[Row]:
    """§3.3.4 / Fig 3.11 / Fig 3.27 / Table 3.4: N = 100 from a synchronized start."""
    hours = 16 if quick else 48  # from synchronized, α = 2π/N needs ~12 h to spread the phases
    dur = f"run.duration={hours * HOUR}"
    lag = runs("ch3_population", [dur])
    splay = runs("ch3_population", [dur, f"tcl.kuramoto.alpha={2 * math.pi / 100}"])
    homog = runs("ch3_population", [dur, f"tcl.kuramoto.alpha={2 * math.pi / 100}", "tcl.unit.freq_spread=0"])
    tail = lag.tail(hours / 4)
    rows = [
        Row("§3.3.4 N = 100, α = π/2", "steady peak P_agg", 700.0, float(lag.p_agg[tail].max()),
            "P(N/2) read as 14 kW × 50", "kW", f"mean {lag.p_agg[tail].mean():.0f} kW = N·P·d̄"),
        Row("§3.3.4 N = 100, α = 2π/N", "steady peak P_agg", 700.0, float(splay.p_agg[tail].max()),
            "P(N/2) read as 14 kW × 50", "kW", f"least possible ⌈N·d̄⌉·P = {math.ceil(splay.p_mean_duty / 14) * 14} kW"),
    ]
    for name, r, rel_thesis, rmse_thesis in (("heterogeneous", splay, 2.0, 6.3), ("homogeneous", homog, 0.0, None)):
        p_ref = r.p_mean_duty
        err = cm.relative_error(p_ref, r.p_agg[tail])
        exp = f"Table 3.4 Phase Oscillator Model ({name} N = 100, α = 2π/N)"
        rows.append(Row(exp, "relative error |err| max", rel_thesis, float(np.abs(err).max()),
                        f"P_ref = N·P·mean(duty), last {hours / 4:g} h", "%", f"mean |err| {np.abs(err).mean():.2f} %"))
        if rmse_thesis is not None:
            rows.append(Row(exp, "RMSE % (3.18)", rmse_thesis, cm.rmse_percent(p_ref, r.p_agg[tail], p_ref),
                            f"P_base = P_ref = N·P·mean(duty), last {hours / 4:g} h", "%"))
    rows += _frequency_rise(quick, runs)
    step = max(1, len(lag.t_h) // 4000)
    fig.lines(out / "fig3_11_population.png", [("P_agg (kW)", "N = 100, ±5 % ω, synchronized start", {
        "α = π/2": (lag.t_h[::step], lag.p_agg[::step]), "α = 2π/N": (splay.t_h[::step], splay.p_agg[::step])})],
        "Figure 3.11: aggregate power of 100 TCLs")
    fig.lines(out / "fig3_27_relative_error.png", [("err (%)", "(P_ref − P_agg)/P_ref, α = 2π/N", {
        "heterogeneous": (splay.t_h[::step], cm.relative_error(splay.p_mean_duty, splay.p_agg)[::step]),
        "homogeneous": (homog.t_h[::step], cm.relative_error(homog.p_mean_duty, homog.p_agg)[::step])})],
        "Figure 3.27: relative error, N = 100")
    return rows


def _frequency_rise(quick: bool, runs: Runs) -> list[Row]:
    """§3.3.6: the coupling lifts the switching frequency as N grows; (3.11) then asks for ω_i = ω_FFT − K⟨Σ|·|⟩."""
    rows = []
    omega = _hyb_omega(14.0)
    for n, thesis in ((4, None), (16, 8.81), (100, 62.18)):
        r = runs("ch3_population", [f"tcl.n={n}", "tcl.initial=random", f"run.duration={(3 if quick else 12) * HOUR}",
                                      "tcl.unit.freq_spread=0"])
        lift = _rad_h(cm.dominant_frequency(r.s[r.tail(4), 0], r.dt)) - omega  # K⟨Σ|·|⟩ measured
        rows.append(Row("§3.3.6 shortcomings", f"ω_i for ω_FFT = {omega:.2f} rad/h at N = {n}, by (3.11)", thesis,
                        omega - lift, "K = 0.267 rad/h per neighbour; K⟨Σ|·|⟩ measured at ω_i = ω", "rad/h",
                        f"coupling adds {lift:.2f} rad/h. Not only units (the thesis's are Hz, ω_FFT = 0.298): its "
                        "values rise with N, while (3.11) with K > 0 must lower ω_i as N grows"
                        + ("; ω_i < 0: no TCL's own cycle could give this ω_FFT — the coupling alone outruns it"
                           if omega - lift < 0 else "")))
    return rows


def delayc_and_following(out: Path, quick: bool, runs: Runs) -> list[Row]:
    """§3.3.5: the pair map of Figure 3.12 and the 100 % → 50 % step of Figure 3.13 (Kuramoto, N = 4)."""
    alphas = np.arange(0.0, math.pi + 1e-9, 0.01)
    maps = {f"{t} {label}": dc.pair_map(0.43, alphas, t, ratio)
            for t in ("rms", "peak") for label, ratio in (("homogeneous", 1.0), ("+5 %", 1.05), ("−5 %", 0.95))}
    rms = maps["rms homogeneous"]
    rows = [Row("§3.3.5 DelayC (Fig 3.12)", "pair rms at α = π, fraction of α = 0", None, float(rms[-1]),
                "duty 43 %, α in 0.01 rad steps", "", "rms can fall only to 1/√2 of the synchronized pair; "
                "the peak falls to 1/2 — so 100 % → 50 % is followed in peak", runner="closed-form"),
            Row("§3.3.5 DelayC (Fig 3.12)", "α where the pair's rms stops falling", None,
                float(alphas[np.argmax(rms <= rms.min() + 1e-9)]),
                "duty 43 %", "rad", "= 2π·d: the ON intervals no longer overlap", runner="closed-form")]
    hours = 48  # the ±5 % ensemble needs ~8 h to leave synchrony after the step
    half = hours / 2 * HOUR
    r = _ensemble(runs, 14.0, 0, hours, ["refs.demand=1.0", "tcl.initial=synchronized", "tcl.initial_spread=0.1",
                                   "tcl.unit.freq_spread=0.05",
                                   f'timeline=[{{t = {half}, name = "demand 50 %", set = {{demand = 0.5}}}}]'])
    fam = family("tcl")
    delayc = fam.utility(r.scenario, r.pop).delayc
    reference = dc.synchronized_reference(r.power, r.pop.params["s0"], "peak")
    window = round(2 * math.pi / r.pop.params["omega"][0] / r.dt)
    measured = cm.window_measure(r.p_agg, window, "peak") / reference
    k_half = round(half / r.dt)
    before, after = measured[k_half - round(4 * HOUR / r.dt):k_half], measured[-round(4 * HOUR / r.dt):]
    rows += [
        Row("§3.3.5 load following (Fig 3.13), N = 4, ±5 % ω", "tracked peak before the step", 100.0,
            100 * float(before.mean()),
            "peak of P_agg over one period, % of the synchronized peak", "%", f"α = {delayc.alpha_for(1.0):.2f} rad"),
        Row("§3.3.5 load following (Fig 3.13), N = 4, ±5 % ω", "tracked peak after the step to 50 %", 50.0,
            100 * float(after.mean()), "last 4 h", "%", f"α = {delayc.alpha_for(0.5):.2f} rad"),
        Row("§3.3.5 load following (Fig 3.13), N = 4, ±5 % ω", "mean P_agg after / before", 1.0,
            float(r.p_agg[-k_half:].mean() / r.p_agg[:k_half].mean()), "phase shifts move peak, never mean", ""),
    ]
    fig.xy(out / "fig3_12_delayc.png", {**{k: (alphas, v) for k, v in maps.items()},
           "peak, Kuramoto N = 4 (simulated)": (delayc.alphas, delayc.values)},
           "Figure 3.12: DelayC maps (fraction of the synchronized value)", "α (rad)", "fraction")
    step = max(1, len(r.t_h) // 4000)
    demand = np.where(r.t_h < half / HOUR, 1.0, 0.5)
    fig.lines(out / "fig3_13_load_following.png", [
        ("fraction", "demand and tracked peak", {"demand": (r.t_h[::step], demand[::step]),
                                                 "peak / synchronized peak": (r.t_h[::step], measured[::step])}),
        ("P_agg (kW)", "aggregate power", {"P_agg": (r.t_h[::step], r.p_agg[::step])}),
    ], "Figure 3.13: load following 100 % → 50 %, Boolean Kuramoto, N = 4, ±5 % ω")
    return rows
