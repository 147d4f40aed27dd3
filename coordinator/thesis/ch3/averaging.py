"""Thesis ch. 3, §3.4–3.6: the distributed averaging model — N = 100 / 1000 / 10 000 (Tables 3.2/3.3), the
reduction of grid oscillations P_red (3.17), load following with P_norm (3.16), and Table 3.4 (runs of `Runs`)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from gridswarm.agents.tcl import metrics as cm
from gridswarm.agents.tcl.delayc import synchronized_reference
from gridswarm.coordinator.thesis.ch3 import figures as fig
from gridswarm.coordinator.thesis.ch3.runs import HOUR, Run, Runs
from gridswarm.coordinator.thesis.rows import Row

# Case 2 of §3.5.1 (Table 3.2, set point 24 °C); Case 1 (Table 3.3) is the scenario's own
CASE_2 = ["tcl.unit.setpoint_c=24.0", "tcl.unit.deadband_c=2.0", "tcl.unit.duty=[0.4812, 0.5354]",
          "tcl.unit.freq_hz=[0.0026, 0.0036]"]
RANDOM = ["tcl.averaging.weight=0.0", "tcl.averaging.spacing=0.0", "tcl.initial=random"]  # as-is: no protocol
SETTLE_S = 600.0  # the steady window starts after 10 min (the all-to-all consensus itself takes < 1 s)


def _steady(r: Run) -> np.ndarray:
    return r.p_agg[round(SETTLE_S / r.dt):]


def _case(runs: Runs, n: int, quick: bool, extra: list[str] | None = None) -> Run:
    hours = 0.5 if quick else 1.0
    base = CASE_2 if n == 10_000 else []
    return runs("ch3_averaging", [f"tcl.n={n}", f"run.duration={hours * HOUR + SETTLE_S}", *base, *(extra or [])])


def cases(out: Path, quick: bool, runs: Runs) -> list[Row]:
    """§3.5.1 Cases 1 and 2, Figures 3.15–3.17, and the distributed-averaging row of Table 3.4."""
    rows, by_n = [], {n: _case(runs, n, quick) for n in (100, 1000, 10_000)}
    c1, c2 = _steady(by_n[1000]), _steady(by_n[10_000])
    rows += [
        Row("§3.5.1 Case 1 (Table 3.3), N = 1000", "settled P_agg", 750.4472, float(c1.mean()),
            "mean over the steady window; α_i = rank·2π/N", "kW",
            f"N·P·mean(duty) = {by_n[1000].p_mean_duty:.1f} kW for our draws"),
        Row("§3.5.1 Case 1 (Table 3.3), N = 1000", "fluctuation ±", 2.67, cm.fluctuation_percent(c1),
            "half peak-to-peak / mean, dt = 5 s", "%"),
        Row("§3.5.1 Case 2 (Table 3.2), N = 10 000", "settled P_agg", 8.4453, float(c2.mean()) / 1000,
            "mean over the steady window", "MW", f"N·P·mean(duty) = {by_n[10_000].p_mean_duty / 1000:.4f} MW"),
        Row("§3.5.1 Case 2 (Table 3.2), N = 10 000", "fluctuation ±", 2.5, cm.fluctuation_percent(c2),
            "half peak-to-peak / mean, dt = 5 s", "%",
            "the thesis's ±2.5 % is not reachable from its own model: with a common frequency and α_i = rank·2π/N "
            f"the ripple falls as N grows (N = 1000: ±{cm.fluctuation_percent(c1):.2f} %), so 10 × the TCLs give "
            "less, not about the same"),
    ]
    for n, r in by_n.items():
        p = _steady(r)
        p_ref = r.p_mean_duty
        exp = f"Table 3.4 Distributed Averaging Model (N = {n})"
        rows += [Row(exp, "relative error |err| max", 2.49, float(np.abs(cm.relative_error(p_ref, p)).max()),
                     "P_ref = N·P·mean(duty), steady window", "%", "§3.6 text: < 2.4 %"),
                 Row(exp, "RMSE % (3.18)", 4.87, cm.rmse_percent(p_ref, p, p_ref), "P_base = P_ref", "%",
                     "§3.6 text: 4.8685 %")]
    panels = []
    for n, r in by_n.items():
        t = r.t_h * 60
        panels.append(("P_agg (kW)", f"N = {n}", {"P_agg": (t, r.p_agg), "N·P·mean(duty)": (t, t * 0 + r.p_mean_duty)}))
    fig.lines(out / "fig3_15_17_averaging.png", panels, "Figures 3.15–3.17: distributed averaging, α_i = rank·2π/N",
              xlabel="t (min)")
    r = by_n[10_000]
    pick = np.random.default_rng(0).choice(r.pop.n, 100, replace=False)
    tail = slice(-round(1800 / r.dt), None)
    portrait = {"100 random TCLs": (r.temp[tail][:, pick].ravel(), r.s[tail][:, pick].ravel())}
    fig.xy(out / "fig3_18_portrait.png", portrait,
           "Figure 3.18: phase portrait, N = 10 000", "T (°C)", "s", marker=".")
    return rows + _sparse(out, quick, runs)


def _sparse(out: Path, quick: bool, runs: Runs) -> list[Row]:
    """§3.4 over a sparse graph (family tcl_net): the consensus takes hours, the fluctuations die out with it —
    and the FFT of the switching signals (Figure 3.14) narrows from many peaks to one."""
    r = runs("ch3_net", [f"run.duration={(2 if quick else 4) * HOUR}"])
    first, last = r.p_agg[: round(1800 / r.dt)], r.p_agg[-round(1800 / r.dt):]
    f = r.traj[:, :, 3]
    spread = f.std(axis=1) / f.mean(axis=1)
    fig.lines(out / "fig3_16_sparse.png", [
        ("P_agg (kW)", "N = 100, ring lattice of degree 4, W = 0.06", {"P_agg": (r.t_h, r.p_agg)}),
        ("std f / mean f", "frequency consensus (3.14)", {"spread": (r.t_h, spread)}),
    ], "Figure 3.16 analogue: consensus over a sparse graph")
    hour = round(HOUR / r.dt)
    spectra = {}
    for label, window in (("first hour", slice(0, hour)), ("last hour", slice(-hour, None))):
        per_tcl = [cm.spectrum(r.s[window, i], r.dt) for i in range(r.pop.n)]
        spectra[label] = (per_tcl[0][0] * HOUR, np.mean([mag for _, mag in per_tcl], axis=0))
    fig.spectra(out / "fig3_14_fft.png", spectra, "Figure 3.14 analogue (thesis: FFT of switching signal at t = 0 h "
                "and 15 h)\nmean |FFT| of s_i(t) over 100 TCLs on a sparse graph", fmax=3 * float(f[0].mean()) * HOUR)
    exp = "§3.4 sparse graph (tcl_net, lattice k = 4), N = 100"
    return [Row(exp, "fluctuation ±, first 30 min → last 30 min", "dampens over time", cm.fluctuation_percent(last),
                f"first 30 min: {cm.fluctuation_percent(first):.1f} %",
                "%", "all-to-all it settles at once (rate W·N); on a sparse graph slowly"),
            Row(exp, "spread of the switching frequencies f_i, t = 0 → end (Figure 3.14)",
                "one frequency (their mean)", 100 * float(spread[-1]), "std / mean of the TCLs' f_i (3.14)", "%",
                f"t = 0: {100 * spread[0]:.2f} %, 1 % after {_first_below(r.t_h, spread, 0.01) * 60:.1f} min; an "
                "hour's FFT (fig3_14_fft.png) cannot resolve what is left, so its two spectra look alike. The "
                "thesis's 0 h / 15 h is all-to-all, where our consensus takes < 1 s: this is the sparse-graph "
                "analogue")]


def _first_below(t: np.ndarray, x: np.ndarray, level: float) -> float:
    below = np.flatnonzero(x < level)
    return float(t[below[0]]) if below.size else float("nan")


def p_red(out: Path, quick: bool, runs: Runs) -> list[Row]:
    """§3.5.3 / Figure 3.20: peak-to-peak P_agg of the as-is population against the de-synchronized one (3.17)."""
    rows = []
    for n, thesis in ((100, 40.0), (10_000, 2.0)):
        desync, random = _case(runs, n, quick), _case(runs, n, quick, RANDOM)
        a, b = cm.peak_to_peak(_steady(random)), cm.peak_to_peak(_steady(desync))
        rows.append(Row(f"§3.5.3 effects in a power grid, N = {n}", "P_red (3.17)", thesis, cm.p_red(a, b),
                        "peak-to-peak P_agg, random f and phases vs consensus + α_i = rank·2π/N", "%",
                        f"random {a:.1f} kW, de-synchronized {b:.1f} kW peak-to-peak"))
        _p_red_figure(out, n, random, desync)
    return rows


def _rolling_ptp(x: np.ndarray, window: int) -> np.ndarray:
    view = np.lib.stride_tricks.sliding_window_view(x, window)
    return view.max(axis=1) - view.min(axis=1)


def _p_red_figure(out: Path, n: int, random: Run, desync: Run) -> None:
    """Figures 3.20 (N = 100) and 3.21 (N = 10 000): (a) P_agg with and without the protocol, (b) P_red (3.17) of
    the peak-to-peak over a sliding 10 min window, from the end of the settling time on."""
    k0, window = round(SETTLE_S / random.dt), round(600 / random.dt)
    ptp_r, ptp_d = _rolling_ptp(random.p_agg[k0:], window), _rolling_ptp(desync.p_agg[k0:], window)
    t_end = (random.t_h[k0 + window - 1:] * 60)[: len(ptp_r)]
    number, words = ((20, "(a) P_agg for random and de-synchronized state, (b) P_red (%) vs time")
                     if n == 100 else (21, "calculation of P_red (%) for N = 10000 TCLs"))
    fig.lines(out / f"fig3_{number}_p_red.png", [
        ("P_agg (kW)", f"N = {n}", {"random": (random.t_h * 60, random.p_agg),
                                    "de-synchronized": (desync.t_h * 60, desync.p_agg)}),
        ("P_red (%)", "(3.17) of the peak-to-peak over the last 10 min", {"P_red": (t_end, cm.p_red(ptp_r, ptp_d))}),
    ], f"Figure 3.{number} (thesis: {words})", xlabel="t (min)")


def load_following(out: Path, quick: bool, runs: Runs) -> list[Row]:
    """§3.5.2 / Figure 3.19: random demand steps in rms through DelayC; P_norm (3.16) per step."""
    minutes = 10
    steps = 4 if quick else 8
    demands = np.round(np.random.default_rng(3).uniform(0.7, 1.0, steps), 3)
    timeline = ", ".join(f"{{t = {i * minutes * 60.0}, set = {{demand = {d}}}}}" for i, d in enumerate(demands))
    r = runs("ch3_averaging", ["tcl.n=100", f"run.duration={steps * minutes * 60.0}", "tcl.utility.track=rms",
                                 "refs.demand=1.0", f"timeline=[{timeline}]"])
    rms_max = synchronized_reference(r.power, r.pop.params["s0"], "rms")
    seg = round(minutes * 60 / r.dt)
    measured, norms, errors = [], [], []
    for i, d in enumerate(demands):
        window = r.p_agg[i * seg + seg // 2 : (i + 1) * seg]  # second half of each step
        got = cm.rms(window)
        measured.append(got / rms_max)
        norms.append(cm.p_norm(rms_max, got))
        errors.append(100 * (d - got / rms_max))
    t = r.t_h * 60
    demand_t = demands[np.minimum((np.arange(len(t)) // seg), steps - 1)]
    window = round(2 * math.pi / float(np.mean(r.pop.params["omega"])) / r.dt)
    fig.lines(out / "fig3_19_p_norm.png", [
        ("rms fraction", "demand and measured rms", {"demand": (t, demand_t),
                                                     "rms / synchronized rms": (t, cm.window_measure(
                                                         r.p_agg, window, "rms") / rms_max)}),
        ("P_norm (%)", "(3.16)", {"P_norm": (t, cm.p_norm(rms_max, cm.window_measure(r.p_agg, window, "rms")))}),
        ("P_agg (kW)", "aggregate power", {"P_agg": (t, r.p_agg)}),
    ], "Figure 3.19: load following by DelayC, N = 100, random steps", xlabel="t (min)")
    return [Row("§3.5.2 load following (Fig 3.19), N = 100", "rms tracking error, mean |demand − measured|",
                "follows", float(np.mean(np.abs(errors))), f"{steps} random steps of {minutes} min in [0.7, 1.0]",
                "% of sync rms", f"P_norm (3.16) ranged {min(norms):.1f}–{max(norms):.1f} %")]


def hardware_analogue(runs: Runs) -> list[Row]:
    """§3.5.4: four LEDs settle at α = π/2 and their aggregate drops — simulated with the same model."""
    r = runs("ch3_averaging", ["tcl.n=4", "tcl.averaging.spacing=1.5707963267948966", "run.duration=3600"])
    sync = runs("ch3_averaging", ["tcl.n=4", "tcl.averaging.spacing=0.0", "run.duration=3600"])
    return [Row("§3.5.4 hardware (4 LEDs), simulated", "peak P_agg at α = π/2 / synchronized", "minimized",
                float(_steady(r).max() / _steady(sync).max()), "averaging model, N = 4", "",
                "the LED/Arduino run itself: Figures 3.22–3.26, the firmware in simavr")]


def literature() -> list[Row]:
    """Table 3.4's other rows are the cited methods' own numbers: nothing of ours to set beside them."""
    cited = {"[101]": ("5", "1"), "[95]": ("30 − 50", "1.18 − 8"), "[49]": ("4 − 8", "2.31 − 5.89"),
             "[102]": ("-", "2.27")}
    rows = []
    for ref, (rel, rmse) in cited.items():
        for quantity, value in (("relative error", rel), ("RMSE %", rmse)):
            rows.append(Row(f"Table 3.4 {ref}", quantity, value, None, "literature", "%",
                            "a cited method's result; not a gridswarm experiment", kind="extra"))
    return rows
